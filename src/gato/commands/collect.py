"""``gato collect``: run task experts into the episode store (:mod:`gato.data.collect`, paper §3.1)."""

from __future__ import annotations

import argparse
import json
import os
import sys

NAME = "collect"
HELP = "collect expert episodes: gato collect TASK... --episodes N --out DIR (resumable)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gato.commands._options import TaskModules

    parser.add_argument("tasks", nargs="+", help="task ids, 'DOMAIN/*' globs or 'all'")
    parser.add_argument("--episodes", type=int, required=True, help="episodes to store per task")
    parser.add_argument("--out", required=True, help="dataset directory (one sub-directory per task)")
    parser.add_argument("--workers", type=int, default=max(1, min(8, (os.cpu_count() or 2) - 1)))
    parser.add_argument("--seed", type=int, default=0, help="base seed: expert episode i is reset with seed+i")
    parser.add_argument("--random-episodes", type=int, default=20, help="random-policy episodes for the card")
    parser.add_argument("--shard-episodes", type=int, default=64, help="episodes per Parquet shard")
    parser.add_argument(
        "--filter-mode",
        choices=["paper", "random-shifted"],
        default="paper",
        help="how the 80%% expert-return threshold treats negative returns (gato.data.filter)",
    )
    TaskModules.add_arguments(parser)
    parser.add_argument("--no-progress", action="store_true", help="no tqdm progress bars")
    parser.add_argument("--json", action="store_true", help="print the summaries as JSON after the table")


def run(args: argparse.Namespace) -> int:
    from gato.commands._options import TaskModules
    from gato.data.collect import collect, format_summaries
    from gato.utils.checks import require

    require(
        [
            ("--episodes", args.episodes, args.episodes >= 1, ">= 1"),
            ("--workers", args.workers, args.workers >= 1, ">= 1"),
            ("--random-episodes", args.random_episodes, args.random_episodes >= 0, ">= 0"),
            ("--shard-episodes", args.shard_episodes, args.shard_episodes >= 1, ">= 1"),
        ]
    )
    TaskModules.load(args)
    try:
        summaries = collect(
            args.tasks,
            args.out,
            episodes=args.episodes,
            workers=args.workers,
            seed=args.seed,
            random_episodes=args.random_episodes,
            shard_episodes=args.shard_episodes,
            filter_mode=args.filter_mode,
            progress=not args.no_progress,
        )
    except KeyboardInterrupt:
        print("interrupted: finished episodes were flushed; rerun the same command to resume", file=sys.stderr)
        return 130
    print(format_summaries(summaries))
    if args.json:
        print(json.dumps([s.to_dict() for s in summaries]))
    named = set(args.tasks)
    bad = [s.task for s in summaries if s.stored == 0 and (not s.skipped or s.task in named)]
    if bad:
        print(f"error: no episodes for {bad}", file=sys.stderr)
        return 1
    return 0
