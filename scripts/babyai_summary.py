"""Per-domain success summary of a merged headline report (the README's sentences under the headline table).

    python scripts/babyai_summary.py docs/results/headline-rope-2h/eval_info.json [DOMAIN]

Prints, for DOMAIN (default babyai): tasks scored, tasks with any successful episode and the highest success
rate, tasks scoring above random (normalized > 0), and tasks where neither random actions nor the model ever
return anything (random and model returns both 0, so the score is 0).
"""

from __future__ import annotations

import json
import sys


def main() -> None:
    path = sys.argv[1]
    domain = sys.argv[2] if len(sys.argv) > 2 else "babyai"
    tasks = {k: t for k, t in json.load(open(path))["tasks"].items() if k.split("/", 1)[0] == domain}
    if not tasks:
        raise SystemExit(f"{path}: no {domain} tasks")
    succ = {k: t["success_rate"] for k, t in tasks.items() if t.get("success_rate")}
    above = {k: t["normalized_score"] for k, t in tasks.items() if (t.get("normalized_score") or 0) > 0}
    zero = [k for k, t in tasks.items() if t.get("random_return") == 0 and t.get("mean_return") == 0]
    print(f"{domain}: {len(tasks)} tasks scored")
    print(f"any success: {len(succ)} tasks, highest rate {max(succ.values(), default=0):.0%}")
    for k, v in sorted(succ.items(), key=lambda kv: -kv[1]):
        print(f"  {k}: success {v:.0%}, normalized {tasks[k]['normalized_score']:.1f}")
    print(f"above random: {len(above)} tasks: " + ", ".join(f"{k.split('/')[-1]} {v:.1f}" for k, v in above.items()))
    print(f"random and model returns both 0: {len(zero)} tasks")


if __name__ == "__main__":
    main()
