"""``gato eval``: roll out a checkpoint as a prompted control policy and score it against experts (§2.4, §4.1).

Example: ``gato eval --checkpoint runs/tiny --tasks 'control/*' --episodes 50 --data DATA --out eval/tiny``
writes ``eval/tiny/eval_info.json`` (per-task returns, success rates, normalized scores, failures; per-domain
mean, IQM and bootstrap interval) and ``eval/tiny/figure5.png``.
"""

from __future__ import annotations

import argparse

NAME = "eval"
HELP = "evaluate a checkpoint on control tasks: batched rollouts, expert-normalized scores, figure 5"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gato.utils.decoding import DECODES
    from gato.utils.precision import PRECISIONS
    from gato.utils.seeds import EVAL_SEED_BASE

    a = parser.add_argument
    a("--checkpoint", required=True, help="checkpoint directory (model.safetensors) or a training run directory")
    a("--tasks", nargs="+", required=True, help="task ids, globs ('babyai/*') or 'all'")
    a("--episodes", type=int, default=50, help="episodes per task (the paper uses 50)")
    a("--out", required=True, help="output directory for eval_info.json, figure5.png and videos/")
    a("--batch", type=int, default=16, help="environments stepped at once (one batched forward per token)")
    a("--seed", type=int, default=EVAL_SEED_BASE,
      help=f"episode i of a task uses environment seed SEED + i (default: {EVAL_SEED_BASE}, apart from the seeds "
           "gato collect trained on: 0 + i by default)")  # fmt: skip
    a("--data", default=None,
      help="dataset directory (the one gato collect --out wrote) or one task's directory in it: prompts (kept "
           "demonstrations) and card.json returns")  # fmt: skip
    a("--tasks-module", nargs="+", default=[], metavar="MODULE",
      help="your tasks: a module that calls gato.register_task, MODULE:FUNCTION returning tasks, or a .py file; "
           "workers import it too (docs/byo_env.md)")  # fmt: skip
    a("--temperature", type=float, default=0.0, help="0 = greedy; > 0 samples within each action token's range")
    a("--continuous-decode", choices=DECODES, default="median",
      help="greedy point of a continuous action dimension's bin distribution: median (default), mean, or mode "
           "(the argmax bin; docs/design.md measures them)")  # fmt: skip
    a("--parallel-actions", nargs="*", default=None, metavar="PATTERN",
      help="sample all action tokens in one forward (appendix G; model trained with zero_action_inputs); "
           "no PATTERN = every task, else only tasks matching a glob")  # fmt: skip
    a("--timeout-s", type=float, default=None, help="per-episode environment time budget (default: the task's)")
    a("--video", action="store_true", help="write mp4s of the first --video-episodes episodes per task")
    a("--video-episodes", type=int, default=1)
    a("--max-context", type=int, default=None, help="context window in tokens (default: training seq_len, or 1024)")
    a("--prompt-tokens", type=int, default=None, help="prompt budget in tokens (default: max_context / 2)")
    a("--prompt-from", choices=("start", "end"), default="start", help="first (paper §2.4) or last timesteps")
    a("--reference-episodes", type=int, default=20, help="episodes to measure random/expert returns without a card")
    a("--max-steps", type=int, default=None,
      help="cap every episode at this many env steps (below a task's own cap, its random/expert returns are "
           "then measured under the same cap instead of read from its card)")  # fmt: skip
    a("--backend", choices=("process", "ray"), default="process", help="environment workers: processes or Ray actors")
    a("--envs-per-worker", type=int, default=1, help="environments per worker process / Ray actor")
    a("--tokenizer", default=None, help="SentencePiece model for text observations (default: the checkpoint's)")
    a("--device", default="cpu", help="torch device of the model")
    a(
        "--precision",
        choices=PRECISIONS,
        default="auto",
        help="auto (default): bf16 where the device runs it natively (CUDA, or a CPU with AMX or AVX512-BF16), "
        "else fp32; bf16: forwards under bf16 autocast (as in training) with bf16 KV caches; fp32: exact reference",
    )


def run(args: argparse.Namespace) -> int:
    from gato.evaluate.suite import SuiteConfig, run_suite

    if args.tasks_module:
        from gato.data.registry import load_task_modules

        load_task_modules(args.tasks_module)
    cfg = SuiteConfig(
        checkpoint=args.checkpoint, tasks=args.tasks, episodes=args.episodes, out=args.out, batch=args.batch,
        seed=args.seed, data=args.data, temperature=args.temperature, continuous_decode=args.continuous_decode,
        parallel_actions=args.parallel_actions,
        timeout_s=args.timeout_s, video=args.video, video_episodes=args.video_episodes,
        max_context=args.max_context, prompt_tokens=args.prompt_tokens, prompt_from=args.prompt_from,
        reference_episodes=args.reference_episodes, max_steps=args.max_steps, backend=args.backend,
        envs_per_worker=args.envs_per_worker,
        tokenizer=args.tokenizer, device=args.device, precision=args.precision,
    )  # fmt: skip
    info = run_suite(cfg, log=lambda m: print(m, flush=True))
    print_summary(info)
    print(f"wrote {args.out}/eval_info.json")
    return 0


def print_summary(info: dict) -> None:
    """Per-task and per-domain table of an ``eval_info.json`` dict."""
    print(f"\n{'task':40s} {'eps':>4s} {'mean return':>12s} {'normalized':>11s} {'failures':>8s}")
    for tid, t in info["tasks"].items():
        mean = "-" if t["mean_return"] is None else f"{t['mean_return']:.2f}"
        norm = "-" if t["normalized_score"] is None else f"{t['normalized_score']:.1f}%"
        print(f"{tid:40s} {t['episodes']:4d} {mean:>12s} {norm:>11s} {len(t['failures']):8d}")
    for d, s in info["domains"].items():
        ci = f"[{s['ci_low']:.1f}, {s['ci_high']:.1f}]"
        print(f"{d:20s} mean {s['mean']:.1f}%  IQM {s['iqm']:.1f}% {ci}  ({s['tasks']} tasks)")
    for tid, m in info.get("vl", {}).items():
        shown = {k: v for k, v in m.items() if isinstance(v, int | float) and k not in ("n", "seconds")}
        print(f"{tid:40s} " + "  ".join(f"{k} {v:.4g}" for k, v in shown.items()))
