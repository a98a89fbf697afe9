"""``gato experts``: train, list and measure the RL experts of Atari, MuJoCo and DM Control (:mod:`gato.experts`)."""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass

from gato.utils.config_cli import add_config_arguments, config_from_args, option

NAME = "experts"
HELP = "train (resumable, on a wall-clock budget), list or evaluate RL experts for atari/mujoco/dmc tasks"


@dataclass(frozen=True)
class ExpertTrainConfig:
    """Options of ``gato experts train``."""

    task: str = option(
        help="task id, e.g. atari/Breakout or mujoco/Hopper-v5 (see `gato experts list --all`)", positional=True
    )
    budget_minutes: float | None = option(
        None, "total training wall time, counting earlier runs in --out (default: the task's recipe)"
    )
    out: str = option("runs/experts", "run folder; holds the resumable checkpoint")
    no_keep: bool = option(False, "do not copy the result into gato/assets/experts")
    seed: int = option(0, "seed of the training envs and of the learner")
    eval_episodes: int = option(20, "episodes for the card's expert and random returns")
    threads: int | None = option(None, "torch threads (default: torch's choice)")

    def validate(self) -> None:
        from gato.utils.checks import require

        require(
            [
                (
                    "--threads",
                    self.threads,
                    self.threads is None or self.threads >= 1,
                    ">= 1 (omit it for torch's choice)",
                ),
                ("--eval-episodes", self.eval_episodes, self.eval_episodes >= 1, ">= 1"),
                (
                    "--budget-minutes",
                    self.budget_minutes,
                    self.budget_minutes is None or self.budget_minutes > 0,
                    "> 0",
                ),
            ]
        )


@dataclass(frozen=True)
class ExpertListConfig:
    """Options of ``gato experts list``."""

    all: bool = option(False, "also list trainable tasks without a kept expert")
    json: bool = option(False, "print one JSON list instead of a table")
    markdown: bool = option(False, "a Markdown table (the README's is this output)")


@dataclass(frozen=True)
class ExpertEvalConfig:
    """Options of ``gato experts eval``."""

    task: str = option(help="task id of a kept expert (see `gato experts list`)", positional=True)
    episodes: int = option(20, "episodes of the expert and of the random policy")
    seed: int = option(10_000, "episode i of the expert and of random is reset with seed+i")


ACTIONS = {
    "train": (ExpertTrainConfig, "train or resume TASK's expert; writes policy.safetensors + card.json"),
    "list": (ExpertListConfig, "kept experts with their measured returns and training cost"),
    "eval": (ExpertEvalConfig, "re-measure a kept expert against random"),
}
"""Sub-action -> (its options, its help)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="experts_command", metavar="ACTION", required=True)
    for action, (cls, help_text) in ACTIONS.items():
        add_config_arguments(sub.add_parser(action, help=help_text), cls)


def _rows(include_missing: bool) -> list[dict]:
    from gato.experts.policy import CARD, KEPT_DIR
    from gato.experts.zoo import expert_specs

    rows = []
    for task, spec in expert_specs().items():
        card_path = KEPT_DIR / task / CARD
        if card_path.is_file():
            c = json.loads(card_path.read_text())
            rows.append(
                {
                    "task": task,
                    "kept": True,
                    "algorithm": c["spec"]["algorithm"],
                    "env_steps": c["env_steps"],
                    "train_minutes": round(c["train_wall_s"] / 60, 1),
                    "expert_return": c.get("expert_return_mean"),
                    "expert_std": c.get("expert_return_std"),
                    "random_return": c.get("random_return_mean"),
                    "random_std": c.get("random_return_std"),
                    "threads": c.get("train_threads"),
                    "eval_episodes": c.get("eval_episodes"),
                }
            )
        elif include_missing:
            rows.append(
                {
                    "task": task,
                    "kept": False,
                    "algorithm": spec.algorithm,
                    "env_steps": None,
                    "train_minutes": None,
                    "expert_return": None,
                    "random_return": None,
                    "eval_episodes": None,
                }
            )
    return rows


def run(args: argparse.Namespace) -> int:
    cfg = config_from_args(args, ACTIONS[args.experts_command][0])
    if args.experts_command == "list":
        rows = _rows(cfg.all)
        if cfg.json:
            print(json.dumps(rows, indent=1))
            return 0
        if cfg.markdown:
            print(
                "| task | algorithm | env steps | training (min, threads) | expert return | random return | episodes |"
            )
            print("|---|---|---|---|---|---|---|")
            for r in rows:
                if not r["kept"]:
                    print(f"| {r['task']} | {r['algorithm']} | – | not trained | – | – | – |")
                    continue
                print(
                    f"| {r['task']} | {r['algorithm']} | {r['env_steps']:,} | {r['train_minutes']:.1f}, {r['threads']} "
                    f"| {r['expert_return']:.1f} ± {r['expert_std']:.1f} | {r['random_return']:.1f} ± "
                    f"{r['random_std']:.1f} | {r['eval_episodes']} |"
                )
            return 0
        print(f"{'task':34s} {'algo':5s} {'env steps':>10s} {'train min':>9s} {'expert':>10s} {'random':>10s}")
        for r in rows:

            def f(v, fmt):
                return "-" if v is None else format(v, fmt)

            print(
                f"{r['task']:34s} {r['algorithm']:5s} {f(r['env_steps'], 'd'):>10s} {f(r['train_minutes'], '.1f'):>9s} "
                f"{f(r['expert_return'], '.1f'):>10s} {f(r['random_return'], '.1f'):>10s}"
            )
        print(f"{sum(r['kept'] for r in rows)} kept experts", file=sys.stderr)
        return 0
    if args.experts_command == "train":
        cfg.validate()
        if cfg.threads is not None:
            import torch

            torch.set_num_threads(cfg.threads)
        from gato.experts.train import train_expert

        card = train_expert(
            cfg.task,
            cfg.budget_minutes,
            out=cfg.out,
            keep=not cfg.no_keep,
            seed=cfg.seed,
            eval_episodes=cfg.eval_episodes,
        )
        print(
            f"{cfg.task}: {card['env_steps']} env steps in {card['train_wall_s'] / 60:.1f} min; return "
            f"{card['expert_return_mean']:.1f} ± {card['expert_return_std']:.1f} "
            f"(random {card['random_return_mean']:.1f} ± {card['random_return_std']:.1f}) "
            f"over {card['eval_episodes']} episodes"
        )
        return 0
    from gato.experts.evaluate import evaluate_returns
    from gato.experts.policy import KEPT_DIR

    if not (KEPT_DIR / cfg.task / "card.json").is_file():
        print(
            f"error: no kept expert for {cfg.task!r}; train one with `gato experts train {cfg.task}`", file=sys.stderr
        )
        return 1
    print(json.dumps(evaluate_returns(cfg.task, KEPT_DIR / cfg.task, cfg.episodes, cfg.seed)))
    return 0
