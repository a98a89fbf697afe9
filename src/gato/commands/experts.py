"""``gato experts``: train, list and measure the RL experts of Atari, MuJoCo and DM Control (:mod:`gato.experts`)."""

from __future__ import annotations

import argparse
import json
import sys

NAME = "experts"
HELP = "train (resumable, on a wall-clock budget), list or evaluate RL experts for atari/mujoco/dmc tasks"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="experts_command", metavar="ACTION", required=True)
    t = sub.add_parser("train", help="train or resume TASK's expert; writes policy.safetensors + card.json")
    t.add_argument("task", help="task id, e.g. atari/Breakout or mujoco/Hopper-v5 (see `gato experts list --all`)")
    t.add_argument(
        "--budget-minutes",
        type=float,
        default=None,
        help="total training wall time, counting earlier runs in --out (default: the task's recipe)",
    )
    t.add_argument("--out", default="runs/experts", help="run folder; holds the resumable checkpoint")
    t.add_argument("--no-keep", action="store_true", help="do not copy the result into gato/assets/experts")
    t.add_argument("--seed", type=int, default=0)
    t.add_argument("--eval-episodes", type=int, default=20, help="episodes for the card's expert and random returns")
    t.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's choice)")
    ls = sub.add_parser("list", help="kept experts with their measured returns and training cost")
    ls.add_argument("--all", action="store_true", help="also list trainable tasks without a kept expert")
    ls.add_argument("--json", action="store_true")
    ls.add_argument("--markdown", action="store_true", help="a Markdown table (the README's is this output)")
    e = sub.add_parser("eval", help="re-measure a kept expert against random")
    e.add_argument("task")
    e.add_argument("--episodes", type=int, default=20)
    e.add_argument("--seed", type=int, default=10_000)


def _rows(include_missing: bool) -> list[dict]:
    from gato.experts.policy import CARD, KEPT_DIR
    from gato.experts.zoo import expert_specs

    rows = []
    for task, spec in expert_specs().items():
        card_path = KEPT_DIR / task / CARD
        if card_path.is_file():
            c = json.loads(card_path.read_text())
            rows.append(
                {
                    "task": task,
                    "kept": True,
                    "algorithm": c["spec"]["algorithm"],
                    "env_steps": c["env_steps"],
                    "train_minutes": round(c["train_wall_s"] / 60, 1),
                    "expert_return": c.get("expert_return_mean"),
                    "expert_std": c.get("expert_return_std"),
                    "random_return": c.get("random_return_mean"),
                    "random_std": c.get("random_return_std"),
                    "threads": c.get("train_threads"),
                    "eval_episodes": c.get("eval_episodes"),
                }
            )
        elif include_missing:
            rows.append(
                {
                    "task": task,
                    "kept": False,
                    "algorithm": spec.algorithm,
                    "env_steps": None,
                    "train_minutes": None,
                    "expert_return": None,
                    "random_return": None,
                    "eval_episodes": None,
                }
            )
    return rows


def run(args: argparse.Namespace) -> int:
    if args.experts_command == "list":
        rows = _rows(args.all)
        if args.json:
            print(json.dumps(rows, indent=1))
            return 0
        if args.markdown:
            print(
                "| task | algorithm | env steps | training (min, threads) | expert return | random return | episodes |"
            )
            print("|---|---|---|---|---|---|---|")
            for r in rows:
                if not r["kept"]:
                    print(f"| {r['task']} | {r['algorithm']} | – | not trained | – | – | – |")
                    continue
                print(
                    f"| {r['task']} | {r['algorithm']} | {r['env_steps']:,} | {r['train_minutes']:.1f}, {r['threads']} "
                    f"| {r['expert_return']:.1f} ± {r['expert_std']:.1f} | {r['random_return']:.1f} ± "
                    f"{r['random_std']:.1f} | {r['eval_episodes']} |"
                )
            return 0
        print(f"{'task':34s} {'algo':5s} {'env steps':>10s} {'train min':>9s} {'expert':>10s} {'random':>10s}")
        for r in rows:

            def f(v, fmt):
                return "-" if v is None else format(v, fmt)

            print(
                f"{r['task']:34s} {r['algorithm']:5s} {f(r['env_steps'], 'd'):>10s} {f(r['train_minutes'], '.1f'):>9s} "
                f"{f(r['expert_return'], '.1f'):>10s} {f(r['random_return'], '.1f'):>10s}"
            )
        print(f"{sum(r['kept'] for r in rows)} kept experts", file=sys.stderr)
        return 0
    if args.experts_command == "train":
        from gato.utils.checks import require

        require(
            [
                (
                    "--threads",
                    args.threads,
                    args.threads is None or args.threads >= 1,
                    ">= 1 (omit it for torch's choice)",
                ),
                ("--eval-episodes", args.eval_episodes, args.eval_episodes >= 1, ">= 1"),
                (
                    "--budget-minutes",
                    args.budget_minutes,
                    args.budget_minutes is None or args.budget_minutes > 0,
                    "> 0",
                ),
            ]
        )
        if args.threads is not None:
            import torch

            torch.set_num_threads(args.threads)
        from gato.experts.train import train_expert

        card = train_expert(
            args.task,
            args.budget_minutes,
            out=args.out,
            keep=not args.no_keep,
            seed=args.seed,
            eval_episodes=args.eval_episodes,
        )
        print(
            f"{args.task}: {card['env_steps']} env steps in {card['train_wall_s'] / 60:.1f} min; return "
            f"{card['expert_return_mean']:.1f} ± {card['expert_return_std']:.1f} "
            f"(random {card['random_return_mean']:.1f} ± {card['random_return_std']:.1f}) "
            f"over {card['eval_episodes']} episodes"
        )
        return 0
    from gato.experts.evaluate import evaluate_returns
    from gato.experts.policy import KEPT_DIR

    if not (KEPT_DIR / args.task / "card.json").is_file():
        print(
            f"error: no kept expert for {args.task!r}; train one with `gato experts train {args.task}`", file=sys.stderr
        )
        return 1
    print(json.dumps(evaluate_returns(args.task, KEPT_DIR / args.task, args.episodes, args.seed)))
    return 0
