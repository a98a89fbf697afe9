"""Meta-World episodes cut K steps after the step whose reward first reaches 90% of the episode's maximum.

usage: python trim.py SRC_TASK_DIR DST_TASK_DIR K (the card keeps the full episodes' references)."""
import json, sys, shutil
from pathlib import Path
import numpy as np, pyarrow as pa, pyarrow.parquet as pq
src, dst, K = Path(sys.argv[1]), Path(sys.argv[2]), int(sys.argv[3])
dst.mkdir(parents=True, exist_ok=True)
card = json.loads((src / "card.json").read_text())
steps = 0
for shard in card["shards"]:
    t = pq.read_table(src / shard)
    d = t.to_pydict()
    for i in range(t.num_rows):
        r = np.asarray(d["rewards"][i]); n = len(r)
        ts = int(np.argmax(r >= 0.9 * r.max()))
        keep = min(n, ts + K)
        d["observations"][i] = d["observations"][i][: keep + 1]
        d["actions"][i] = d["actions"][i][:keep]
        d["rewards"][i] = d["rewards"][i][:keep]
        d["length"][i] = keep; d["truncated"][i] = True; d["terminated"][i] = False
        steps += keep
    pq.write_table(pa.Table.from_pydict(d, schema=t.schema), dst / shard)
card["steps"] = steps
card["filter"]["threshold"] = None  # a trimmed episode's return is below the 80% filter (§3.1)
(dst / "card.json").write_text(json.dumps(card, indent=1))
print(src.name, "steps", steps)
