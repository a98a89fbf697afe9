"""Per-domain summary of a collected dataset: tasks, episodes, expert quality, collection speed.

    python bench/collection_report.py data/all

Reads every ``card.json`` under the given directories (written by ``gato collect``) and prints a markdown
table per domain: task count, episodes stored and failed (timeouts, expert errors), steps, mean expert
success rate over attempted episodes (tasks with a success signal), mean expert vs random return, and
collection speed (stored episodes / collection wall time).
The last stdout line is one JSON object with the figures and the machine.
"""

from __future__ import annotations

import json
import sys
from collections import defaultdict

from _machine import machine_info


def main(paths: list[str]) -> dict:
    from gato.data.store import find_task_dirs, read_card

    rows = defaultdict(list)
    for d in find_task_dirs(paths or ["data/all"]):
        card = read_card(d)
        if card.get("format", "episodes") == "episodes" and card.get("episodes"):
            rows[card["domain"]].append(card)
    out = {}
    print(
        "| domain | tasks | episodes | failed | steps | expert success | expert return (mean over tasks) | "
        "random return | episodes/s |\n|---|---|---|---|---|---|---|---|---|"
    )
    for dom, cards in sorted(rows.items()):
        # expert success over all attempted episodes: failed ones (timeouts, expert errors) count as failures
        succ = [
            c["success_rate"] * c["episodes"] / (c["episodes"] + (c.get("failures") or {}).get("count", 0))
            for c in cards
            if c.get("success_rate") is not None
        ]
        failed = sum((c.get("failures") or {}).get("count", 0) for c in cards)
        wall = sum(c.get("wall_time_s") or 0 for c in cards)
        eps = sum(c["episodes"] for c in cards)
        fig = {
            "tasks": len(cards),
            "episodes": eps,
            "steps": sum(c["steps"] for c in cards),
            "failed_episodes": failed,
            "expert_success": sum(succ) / len(succ) if succ else None,
            "expert_return": sum(c["mean_return"] for c in cards) / len(cards),
            "random_return": sum(c["random_return"] or 0 for c in cards) / len(cards),
            "episodes_per_s": eps / wall if wall else None,
        }
        out[dom] = fig
        s = "–" if fig["expert_success"] is None else f"{100 * fig['expert_success']:.1f}%"
        speed = "–" if fig["episodes_per_s"] is None else f"{fig['episodes_per_s']:.1f}"
        print(
            f"| {dom} | {fig['tasks']} | {eps} | {failed} | {fig['steps']} | {s} | {fig['expert_return']:.2f} | "
            f"{fig['random_return']:.2f} | {speed} |"
        )
    result = {"domains": out, "machine": machine_info(torch=False, python=True)}
    print(json.dumps(result))
    return result


if __name__ == "__main__":
    main(sys.argv[1:])
