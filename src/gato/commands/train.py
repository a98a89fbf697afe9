"""``gato train``: pretrain or fine-tune a Gato model on collected datasets (appendices D and E).

Single process: ``gato train --preset tiny --data DATA/* --out runs/tiny --steps 2000``.
Data parallel: ``torchrun --nproc-per-node N -m gato.cli train ...`` (gloo on CPU, NCCL on GPU).
The flags are :class:`gato.train.config.TrainConfig`'s fields (:mod:`gato.utils.config_cli`).
"""

from __future__ import annotations

import argparse
import os
import sys

NAME = "train"
HELP = "train a Gato model (pretraining, --finetune, --resume); checkpoints load with GatoModel.from_pretrained"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gato.train.config import TrainConfig
    from gato.utils.config_cli import add_config_arguments

    add_config_arguments(parser, TrainConfig)


def run(args: argparse.Namespace) -> int:
    from gato.train.config import TrainConfig
    from gato.train.loop import train
    from gato.utils.config_cli import config_from_args

    try:
        cfg = config_from_args(args, TrainConfig)
        if cfg.tasks_module:
            from gato.data.registry import load_task_modules

            load_task_modules(cfg.tasks_module)
        if cfg.init_from and cfg.preset:
            from gato.model import GatoConfig
            from gato.train.config import PRESET_DEFAULTS

            name = GatoConfig.load(cfg.init_from).name
            if name in PRESET_DEFAULTS and name != cfg.preset:  # a custom model needs --preset for its defaults
                raise ValueError(
                    f"--preset {cfg.preset} conflicts with --init-from {cfg.init_from}, a {name!r} model: the model's "
                    "shape comes from the checkpoint, so drop --preset (its batch, lr and schedule defaults belong "
                    "to another model)"
                )
        history = train(cfg)
    except ValueError as e:
        print(f"gato train: error: {e}", file=sys.stderr)
        return 2
    if history and os.environ.get("RANK", "0") == "0":
        print(f"done: step {history[-1]['step']} loss {history[-1]['loss']:.4f} -> {args.out}", flush=True)
    return 0
