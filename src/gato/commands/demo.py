"""``gato demo``: collect a default suite, train one ``tiny`` generalist, evaluate it, write demo/report.md."""

from __future__ import annotations

import argparse

NAME = "demo"
HELP = "the main job: collect → train → resume → evaluate → report (≈30 min on 2 CPU cores)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="demo", help="output directory (default: demo)")
    parser.add_argument("--minutes", type=float, default=30.0, help="wall-clock budget after install (default: 30)")
    parser.add_argument("--preset", default="tiny", help="model preset (default: tiny)")
    parser.add_argument("--tasks", nargs="+", default=None, help="control tasks (default: the built-in suite)")
    parser.add_argument("--episodes", type=int, default=0, help="expert episodes per task (0: scaled to budget)")
    parser.add_argument("--eval-episodes", type=int, default=0, help="evaluation episodes per task (0: scaled)")
    parser.add_argument("--text-sources", default="shakespeare,python-docs,python-code", help="text corpora")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--precision", default="auto", choices=("auto", "bf16", "fp32"),
                        help="auto (default): bf16 where the hardware runs it natively, else fp32")  # fmt: skip
    parser.add_argument("--fresh", action="store_true", help="delete a previous demo directory first")


def run(args: argparse.Namespace) -> int:
    from gato.demo.pipeline import DEFAULT_TASKS, DemoConfig, run_demo

    cfg = DemoConfig(
        out=args.out, minutes=args.minutes, preset=args.preset, tasks=tuple(args.tasks or DEFAULT_TASKS),
        episodes=args.episodes, eval_episodes=args.eval_episodes, seed=args.seed, fresh=args.fresh,
        text_sources=args.text_sources, precision=args.precision,
    )  # fmt: skip
    run_demo(cfg)
    return 0
