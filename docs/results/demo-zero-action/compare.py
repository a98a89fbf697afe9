"""Per-task and per-domain normalized scores of two evaluations side by side (the ablation's table).

python docs/results/demo-zero-action/compare.py BASELINE/eval_info.json ABLATION/eval_info.json [LABEL_A LABEL_B]
"""

from __future__ import annotations

import json
import sys


def main() -> None:
    a, b = (json.load(open(p)) for p in sys.argv[1:3])
    la, lb = sys.argv[3:5] if len(sys.argv) >= 5 else ("demo", "zero action inputs")
    if set(a["tasks"]) != set(b["tasks"]):
        raise SystemExit(f"the two evaluations hold different tasks: {sorted(set(a['tasks']) ^ set(b['tasks']))}")

    def cell(t: dict) -> str:
        s = "–" if t.get("success_rate") is None else f"{t['success_rate']:.0%}"
        return f"{t['normalized_score']:.1f} | {t['mean_return']:.2f} | {s}"

    print(f"| task | normalized ({la}) | return | success | normalized ({lb}) | return | success |")
    print("|---|---|---|---|---|---|---|")
    for k in sorted(a["tasks"]):
        print(f"| {k} | {cell(a['tasks'][k])} | {cell(b['tasks'][k])} |")
    print()
    print(f"| domain | IQM ({la}) | IQM ({lb}) |")
    print("|---|---|---|")
    for d in a["domains"]:
        print(f"| {d} | {a['domains'][d]['iqm']:.1f} | {b['domains'][d]['iqm']:.1f} |")


if __name__ == "__main__":
    main()
