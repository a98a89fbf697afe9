"""``gato import``: convert Minari or JAT datasets into the episode store (:mod:`gato.data.importers`)."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass

from gato.utils.config_cli import add_config_arguments, config_from_args, option

NAME = "import"
HELP = "import an offline dataset: gato import {minari,jat} PATH --out DIR"


@dataclass(frozen=True)
class ImportConfig:
    """Options of ``gato import``; the ``JAT:`` ones are read for ``jat`` only."""

    source: str = option(help="dataset layout", positional=True, choices=["minari", "jat"])
    path: str = option(help="Minari dataset dir, or a JAT Parquet file / directory", positional=True)
    out: str = option(help="dataset directory (the task dir is created inside)")
    task_id: str | None = option(None, "task id (default: derived from the dataset name)")
    domain: str | None = option(None, "sampler domain (default: the task id's prefix)")
    shard_episodes: int = option(64, "episodes per Parquet shard")
    filter_mode: str = option(
        "paper",
        "how the 80% expert-return threshold treats negative returns (gato.data.filter)",
        choices=["paper", "random-shifted"],
    )
    split: str = option("train", "JAT: file prefix to read (train-*.parquet)")
    num_actions: int | None = option(None, "JAT: size of the discrete action space")
    action_low: float | None = option(None, "JAT: continuous action lower bound")
    action_high: float | None = option(None, "JAT: continuous action upper bound")


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser, ImportConfig)


def run(args: argparse.Namespace) -> int:
    from gato.data.importers import import_jat, import_minari

    cfg = config_from_args(args, ImportConfig)
    kw = {
        "task_id": cfg.task_id,
        "domain": cfg.domain,
        "shard_episodes": cfg.shard_episodes,
        "filter_mode": cfg.filter_mode,
    }
    if cfg.source == "minari":
        card = import_minari(cfg.path, cfg.out, **kw)
    else:
        card = import_jat(
            cfg.path,
            cfg.out,
            split=cfg.split,
            num_actions=cfg.num_actions,
            action_low=cfg.action_low,
            action_high=cfg.action_high,
            **kw,
        )
    f = card["filter"] or {}
    print(
        json.dumps(
            {
                "task": card["task"],
                "episodes": card["episodes"],
                "steps": card["steps"],
                "kept": f.get("kept"),
                "threshold": f.get("threshold"),
            }
        )
    )
    return 0
