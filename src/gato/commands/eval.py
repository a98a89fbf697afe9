"""``gato eval``: roll out a checkpoint as a prompted control policy and score it against experts (§2.4, §4.1).

Example: ``gato eval --checkpoint runs/tiny --tasks 'control/*' --episodes 50 --data DATA --out eval/tiny``
writes ``eval/tiny/eval_info.json`` (per-task returns, success rates, normalized scores, failures; per-domain
mean, IQM and bootstrap interval) and ``eval/tiny/figure5.png``. The flags are
:class:`gato.evaluate.config.SuiteConfig`'s fields (:mod:`gato.utils.config_cli`) and ``--tasks-module``.
"""

from __future__ import annotations

import argparse

NAME = "eval"
HELP = "evaluate a checkpoint on control tasks: batched rollouts, expert-normalized scores, figure 5"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gato.commands._options import TaskModules
    from gato.evaluate.config import SuiteConfig
    from gato.utils.config_cli import add_config_arguments

    add_config_arguments(parser, SuiteConfig)
    TaskModules.add_arguments(parser)


def run(args: argparse.Namespace) -> int:
    from gato.commands._options import TaskModules
    from gato.evaluate.suite import SuiteConfig, run_suite
    from gato.utils.config_cli import config_from_args

    TaskModules.load(args)
    info = run_suite(config_from_args(args, SuiteConfig), log=lambda m: print(m, flush=True))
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
