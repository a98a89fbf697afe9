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
    from gato.utils.precision import PRECISIONS
    from gato.utils.seeds import EVAL_SEED_BASE

    a = parser.add_argument
    a("--presets", nargs="+", required=True, help="model presets, e.g. tiny small (or gato-79m gato-364m gato-1.18b)")
    a("--tokens", type=int, required=True, help="training tokens per preset (steps = tokens / (batch x seq_len))")
    a("--data", nargs="+", required=True, help="dataset dirs for the training sampler (as gato train --data)")
    a("--out", required=True, help="output dir: one run dir per preset, scaling.json, scaling.png")
    a("--batch-size", type=int, default=None, help="global batch in sequences (default: each preset's)")
    a("--seq-len", type=int, default=None, help="sequence length, shared by all presets (default: the presets')")
    a("--eval-points", type=int, default=4, help="checkpoints evaluated per preset (evenly spaced)")
    a(
        "--eval-tasks",
        nargs="*",
        default=[],
        help="agent task ids / globs to score (default: every agent task in --data)",
    )
    a("--eval-episodes", type=int, default=5, help="rollouts per task per checkpoint")
    a("--eval-batch", type=int, default=16, help="environments stepped at once")
    a("--seed", type=int, default=0,
      help=f"training seed; evaluation episode i uses env seed {EVAL_SEED_BASE} + SEED + i (apart from the "
           "collection seeds)")  # fmt: skip
    a("--device", default="auto", choices=("auto", "cpu", "cuda"))
    a("--precision", default="auto", choices=PRECISIONS,
      help="auto (default): bf16 where the device runs it natively (CUDA, a CPU with AMX or AVX512-BF16), "
           "else fp32")  # fmt: skip
    a("--tokenizer", default=None, help="SentencePiece model for text data (default: trained by the sampler)")
    a("--num-threads", type=int, default=0, help="torch CPU threads per process (0: PyTorch's default)")
    a("--progress", action=argparse.BooleanOptionalAction, default=True, help="tqdm progress bars")


def run(args: argparse.Namespace) -> int:
    from gato.finetune.scaling import ScalingConfig, run_scaling

    cfg = ScalingConfig(
        presets=args.presets, tokens=args.tokens, data=args.data, out=args.out, batch_size=args.batch_size,
        seq_len=args.seq_len, eval_points=args.eval_points, eval_tasks=args.eval_tasks,
        eval_episodes=args.eval_episodes, eval_batch=args.eval_batch, seed=args.seed, device=args.device,
        precision=args.precision, tokenizer=args.tokenizer, num_threads=args.num_threads, progress=args.progress,
    )  # fmt: skip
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
