"""``gato scaling``: model-size scaling curves (paper §5.1, figure 8).

CPU: ``gato scaling --presets tiny small --tokens 2000000 --data DATA/* --out scaling/`` trains each preset for
the same number of tokens (steps = tokens / (batch x seq_len)) and writes ``scaling/scaling.json`` and
``scaling/scaling.png`` (training loss and mean normalized score against tokens processed).

GPUs (the paper's presets; same flags, one process per GPU)::

    torchrun --nproc-per-node 8 -m gato.cli scaling --presets gato-79m gato-364m gato-1.18b \\
        --tokens 50000000000 --data DATA/* --out scaling-paper --eval-episodes 10 --device cuda
"""

from __future__ import annotations

import argparse
import sys

NAME = "scaling"
HELP = "train several presets for the same tokens; loss and normalized score vs tokens (figure 8)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gato.finetune.scaling import ScalingConfig
    from gato.utils.config_cli import add_config_arguments

    add_config_arguments(parser, ScalingConfig)


def run(args: argparse.Namespace) -> int:
    from gato.finetune.scaling import ScalingConfig, run_scaling
    from gato.utils.config_cli import config_from_args

    cfg = config_from_args(args, ScalingConfig)
    try:
        summary = run_scaling(cfg, log=lambda m: print(m, flush=True))
    except ValueError as e:
        print(f"gato scaling: error: {e}", file=sys.stderr)
        return 2
    if summary is None:  # not rank 0
        return 0
    for p, v in summary["presets"].items():
        last = v["loss"][-1]["loss"] if v["loss"] else float("nan")
        scores = [e["score"] for e in v["evals"] if e["score"] is not None]
        best = f"{max(scores):.1f}" if scores else "n/a"
        print(f"{p:10s} {v.get('params', 0):>12,} params  {v['steps']} steps  final loss {last:.4f}  best score {best}")
    print(f"wrote {args.out}/scaling.json and {summary['plot']}")
    return 0
