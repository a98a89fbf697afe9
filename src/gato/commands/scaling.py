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


def field_help() -> dict:
    """Help and choices of :class:`gato.finetune.scaling.ScalingConfig`'s fields, which carry no metadata
    themselves; types and defaults come from the dataclass (:mod:`gato.utils.config_cli`)."""
    from gato.utils.precision import PRECISIONS
    from gato.utils.seeds import EVAL_SEED_BASE

    return {
        "presets": "model presets, e.g. tiny small (or gato-79m gato-364m gato-1.18b)",
        "tokens": "training tokens per preset (steps = tokens / (batch x seq_len))",
        "data": "dataset dirs for the training sampler (as gato train --data)",
        "out": "output dir: one run dir per preset, scaling.json, scaling.png",
        "batch_size": "global batch in sequences (default: each preset's)",
        "seq_len": "sequence length, shared by all presets (default: the presets')",
        "eval_points": "checkpoints evaluated per preset (evenly spaced)",
        "eval_tasks": {"help": "agent task ids / globs to score (default: every agent task in --data)", "nargs": "*"},
        "eval_episodes": "rollouts per task per checkpoint",
        "eval_batch": "environments stepped at once",
        "seed": f"training seed; evaluation episode i uses env seed {EVAL_SEED_BASE} + SEED + i (apart from the "
        "collection seeds)",
        "device": {"help": "torch device: auto (CUDA when available), cpu or cuda", "choices": ("auto", "cpu", "cuda")},
        "precision": {
            "help": "auto (default): bf16 where the device runs it natively (CUDA, a CPU with AMX or AVX512-BF16), "
            "else fp32",
            "choices": PRECISIONS,
        },
        "tokenizer": "SentencePiece model for text data (default: trained by the sampler)",
        "num_threads": "torch CPU threads per process (0: PyTorch's default)",
        "progress": {"help": "tqdm progress bars", "negatable": True},
    }


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gato.finetune.scaling import ScalingConfig
    from gato.utils.config_cli import add_config_arguments

    add_config_arguments(parser, ScalingConfig, field_help())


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
