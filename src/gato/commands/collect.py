"""``gato collect``: run task experts into the episode store (:mod:`gato.data.collect`, paper §3.1)."""

from __future__ import annotations

import argparse
import json
import os
import sys
from dataclasses import dataclass

from gato.utils.config_cli import add_config_arguments, config_from_args, option

NAME = "collect"
HELP = "collect expert episodes: gato collect TASK... --episodes N --out DIR (resumable)"


def _default_workers() -> int:
    """One worker per core but one (the main process writes the shards), at most 8."""
    return max(1, min(8, (os.cpu_count() or 2) - 1))


@dataclass(frozen=True)
class CollectConfig:
    """Options of ``gato collect`` (``--tasks-module`` is :class:`gato.commands._options.TaskModules`)."""

    tasks: tuple[str, ...] = option(help="task ids, 'DOMAIN/*' globs or 'all'", positional=True)
    episodes: int = option(help="episodes to store per task")
    out: str = option(help="dataset directory (one sub-directory per task)")
    workers: int = option(factory=_default_workers, help="episode worker processes (default: CPU cores - 1, at most 8)")
    seed: int = option(0, "base seed: expert episode i is reset with seed+i")
    random_episodes: int = option(20, "random-policy episodes for the card")
    shard_episodes: int = option(64, "episodes per Parquet shard")
    filter_mode: str = option(
        "paper",
        "how the 80% expert-return threshold treats negative returns (gato.data.filter)",
        choices=["paper", "random-shifted"],
    )
    noise: float = option(
        0.0,
        "noise injection (DART): probability that a step executes a random action while the stored action stays "
        "the expert's, so the data shows how the expert recovers; the card's expert return then comes from "
        "--random-episodes clean expert episodes (gato.envs.rollout.ActionNoise)",
    )
    no_progress: bool = option(False, "no tqdm progress bars")
    json: bool = option(False, "print the summaries as JSON after the table")

    def validate(self) -> None:
        from gato.utils.checks import require

        require(
            [
                ("--episodes", self.episodes, self.episodes >= 1, ">= 1"),
                ("--workers", self.workers, self.workers >= 1, ">= 1"),
                ("--random-episodes", self.random_episodes, self.random_episodes >= 0, ">= 0"),
                ("--shard-episodes", self.shard_episodes, self.shard_episodes >= 1, ">= 1"),
                ("--noise", self.noise, 0.0 <= self.noise < 1.0, "in [0, 1)"),
                (
                    "--random-episodes",
                    self.random_episodes,
                    not self.noise or self.random_episodes >= 1,
                    ">= 1 with --noise (its clean expert episodes give the card's expert return)",
                ),
            ]
        )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gato.commands._options import TaskModules

    add_config_arguments(parser, CollectConfig)
    TaskModules.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from gato.commands._options import TaskModules
    from gato.data.collect import collect, format_summaries

    cfg = config_from_args(args, CollectConfig)
    cfg.validate()
    TaskModules.load(args)
    try:
        summaries = collect(
            list(cfg.tasks),
            cfg.out,
            episodes=cfg.episodes,
            workers=cfg.workers,
            seed=cfg.seed,
            random_episodes=cfg.random_episodes,
            shard_episodes=cfg.shard_episodes,
            filter_mode=cfg.filter_mode,
            progress=not cfg.no_progress,
            noise=cfg.noise,
        )
    except KeyboardInterrupt:
        print("interrupted: finished episodes were flushed; rerun the same command to resume", file=sys.stderr)
        return 130
    print(format_summaries(summaries))
    if cfg.json:
        print(json.dumps([s.to_dict() for s in summaries]))
    named = set(cfg.tasks)
    bad = [s.task for s in summaries if s.stored == 0 and (not s.skipped or s.task in named)]
    if bad:
        print(f"error: no episodes for {bad}", file=sys.stderr)
        return 1
    return 0
