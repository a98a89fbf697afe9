"""The demo pipeline (what ``make demo`` runs): collect → train → resume → evaluate → report.

Every stage is the public CLI (``gato collect``, ``gato train``, ``gato eval``) called in-process, so the
demo exercises exactly what a user types. The time budget (``--minutes``) is split across stages; the
number of training steps is *measured*, not assumed: the preset's learning-rate warm-up steps are timed on this
machine, and the step count that fits the training share of the budget follows from them. Training then
resumes twice (two halves), so every demo run also proves resumption.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from gato.cli import main as gato

DEFAULT_TASKS = (
    "babyai/BabyAI-GoToRedBallGrey-v0",
    "babyai/BabyAI-GoToRedBall-v0",
    "babyai/BabyAI-GoToLocal-v0",
    "metaworld/reach-v3",
    "metaworld/button-press-topdown-v3",
    "metaworld/drawer-close-v3",
    "control/CartPole-v1",
    "control/MountainCar-v0",
    "control/LunarLander-v3",
    "sokoban/Sokoban-6x6-1box",
    "sokoban/Sokoban-7x7-2box",
)


@dataclass
class DemoConfig:
    out: str = "demo"
    """output directory: data/, run/, eval/ and report.md"""
    minutes: float = 30.0
    """wall-clock budget after install; stages are scaled to fit"""
    preset: str = "tiny"
    """model preset to train"""
    tasks: tuple[str, ...] = DEFAULT_TASKS
    """control tasks of the suite (text and captions are added by the vision-language stage)"""
    episodes: int = 0
    """expert episodes collected per task (0: scaled to the budget)"""
    eval_episodes: int = 0
    """evaluation episodes per task (0: scaled to the budget)"""
    text_sources: str = "shakespeare,python-docs,python-code"
    """text corpora of the vision-language stage (see gato.vl.corpus)"""
    seed: int = 0
    """seed of collection, training and evaluation"""
    fresh: bool = False
    """delete a previous demo directory first (otherwise collection and training resume)"""
    timings: dict = field(default_factory=dict)


class Stage:
    """Context manager that prints a banner and records the wall time of one stage."""

    def __init__(self, cfg: DemoConfig, name: str):
        self.cfg, self.name = cfg, name

    def __enter__(self):
        print(f"\n=== demo: {self.name} ===", flush=True)
        self.t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        self.cfg.timings[self.name] = round(time.perf_counter() - self.t0, 1)
        print(f"=== demo: {self.name} done in {self.cfg.timings[self.name]:.0f} s ===", flush=True)
        return False


def _check(rc: int, what: str) -> None:
    if rc:
        raise SystemExit(f"demo: {what} failed with exit code {rc}")


def _metrics(run_dir: Path) -> list[dict]:
    path = run_dir / "metrics.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()] if path.exists() else []


DEMO_ENTRIES = {"data", "run", "eval", "calibration", "report.md", "training_loss.png"}
"""What a demo directory holds (``calibration``: written by demos before session 9): ``--fresh`` deletes a
directory only when it holds nothing else."""


def mean_step_seconds(rows: list[dict], tokens_per_step: int, *, skip: int = 1) -> float:
    """Mean seconds per step of a run's logged rows, skipping ``skip`` rows (the first holds one-off start-up).

    Each row's ``tokens_per_s`` covers the steps since the previous row, so each row gives one window's step
    duration (tokens / rate); their mean, not the median rate, because the budget pays for slow steps too.
    """
    rows = rows[skip:] or rows
    if not rows:
        raise ValueError("the timed warm-up logged no steps")
    return sum(tokens_per_step / max(r["tokens_per_s"], 1e-9) for r in rows) / len(rows)


def validate(cfg: DemoConfig) -> None:
    """Every setting checked before the first stage, so that a typo fails in seconds, not after collection."""
    from gato.data.registry import resolve_patterns
    from gato.train.config import PRESET_DEFAULTS
    from gato.utils.checks import require
    from gato.vl.corpus import parse_sources

    require([
        ("--minutes", cfg.minutes, cfg.minutes > 0, "> 0"),
        ("--preset", cfg.preset, cfg.preset in PRESET_DEFAULTS, f"one of {', '.join(PRESET_DEFAULTS)}"),
        ("--episodes", cfg.episodes, cfg.episodes >= 0, ">= 0 (0: scaled to the budget)"),
        ("--eval-episodes", cfg.eval_episodes, cfg.eval_episodes >= 0, ">= 0 (0: scaled to the budget)"),
    ])  # fmt: skip
    parse_sources(cfg.text_sources)
    resolve_patterns(list(cfg.tasks))  # names a pattern that matches no task
    out = Path(cfg.out)
    if cfg.fresh and out.exists():
        other = sorted(p.name for p in out.iterdir() if p.name not in DEMO_ENTRIES) if out.is_dir() else [out.name]
        if other:
            raise ValueError(
                f"--fresh would delete {out}, which holds more than a demo ({', '.join(other[:5])}): "
                "remove it yourself or choose another --out"
            )


def run_demo(cfg: DemoConfig) -> Path:
    validate(cfg)
    out = Path(cfg.out)
    if cfg.fresh and out.exists():
        shutil.rmtree(out)
    out.mkdir(parents=True, exist_ok=True)
    budget_s = cfg.minutes * 60.0
    scale = max(cfg.minutes / 30.0, 0.02)
    episodes = cfg.episodes or max(3, int(40 * scale))
    eval_episodes = cfg.eval_episodes or max(2, int(10 * scale))
    data, run, ev = out / "data", out / "run", out / "eval"
    t_start = time.perf_counter()

    with Stage(cfg, "collect"):
        argv = ["collect", *cfg.tasks, "--episodes", str(episodes), "--out", str(data), "--workers", "2"]
        argv += ["--random-episodes", str(max(3, episodes // 2)), "--seed", str(cfg.seed)]
        _check(gato(argv), "collection")
    with Stage(cfg, "vision-language data"):
        from gato.vl.build import main as vl_build

        n = max(50, int(2000 * scale))
        argv = ["--out", str(data), "--n-train", str(n), "--n-heldout", str(max(20, n // 10)), "--seed", str(cfg.seed)]
        argv += ["--text-sources", cfg.text_sources, "--vocab-size", "4000" if scale < 0.5 else "8000"]
        _check(vl_build(argv), "vision-language data")
    tokenizer = data / "tokenizer" / "tokenizer.model"
    common = ["--preset", cfg.preset, "--data", str(data), "--seed", str(cfg.seed), "--tokenizer", str(tokenizer),
              "--log-every", "5", "--num-threads", "2"]  # fmt: skip

    from gato.train.config import PRESET_DEFAULTS

    d = PRESET_DEFAULTS[cfg.preset]
    train_s = max(30.0, 0.6 * (budget_s - (time.perf_counter() - t_start)))
    # The warm-up steps are timed to plan the rest: their learning rate does not depend on the step count still
    # to be chosen (linear ramp, optim.lr_at), so the run equals one planned from the start, and no calibration
    # steps are thrown away. Single steps took 0.9-9.3 s in one 12-step calibration, so a short separate
    # calibration misjudged the rate by +-35% (session 9); ~100 steps average that out. Every call resumes, so a
    # demo run again after a crash continues its training towards the same plan.
    with Stage(cfg, "train (warm-up, timed)"):
        argv = ["train", *common, "--out", str(run), "--steps", str(d["warmup_steps"]), "--max-minutes",
                f"{train_s / 180.0:.3f}", "--save-every", str(d["warmup_steps"]), "--resume"]  # fmt: skip
        _check(gato(argv), "warm-up training")
    warm_rows = [r for r in _metrics(run) if r["step"] <= d["warmup_steps"]]
    warm_done = warm_rows[-1]["step"] if warm_rows else 0  # below warmup_steps if --max-minutes cut it
    step_s = mean_step_seconds(warm_rows, d["batch_size"] * d["seq_len"])
    left_s = max(train_s - cfg.timings["train (warm-up, timed)"], 10 * step_s)
    steps = warm_done + max(10, int(left_s / step_s))
    print(f"demo: {step_s:.2f} s/step over {warm_done} warm-up steps; training to step {steps} (~{left_s / 60:.1f} "
          "more min)", flush=True)  # fmt: skip
    # --max-minutes guards the budget when later steps turn out slower than the warm-up's
    half = ["--decay-steps", str(steps), "--max-minutes", f"{left_s / 120.0:.3f}", "--resume"]
    with Stage(cfg, "train (resumed, first half)"):
        mid = (warm_done + steps) // 2
        argv = ["train", *common, "--out", str(run), "--steps", str(mid), "--save-every", str(max(1, mid))]
        _check(gato([*argv, *half]), "training")
    with Stage(cfg, "train (resumed, second half)"):
        argv = ["train", *common, "--out", str(run), "--steps", str(steps), "--save-every", str(max(1, steps // 4))]
        _check(gato([*argv, *half]), "resumed training")
    # one batched forward per step across tasks: rows of different tasks share the model call
    batch = min(32, len(cfg.tasks) * eval_episodes)
    with Stage(cfg, "evaluate"):
        # a rerun evaluates the checkpoint it just trained: an earlier run's episode journal is of other weights
        # (gato eval would refuse it), and this evaluation takes minutes, so there is nothing worth resuming
        shutil.rmtree(ev, ignore_errors=True)
        _check(gato(["eval", "--checkpoint", str(run), "--tasks", *cfg.tasks, "--episodes", str(eval_episodes),
                     "--data", str(data), "--out", str(ev), "--batch", str(batch), "--envs-per-worker", "4",
                     "--seed", str(cfg.seed + 10_000)]), "evaluation")  # fmt: skip
    with Stage(cfg, "vision-language samples"):
        from gato.vl.samples import demo_samples

        samples = demo_samples(run, data, seed=cfg.seed)
    from gato.demo.report import write_report

    metrics = _metrics(run)
    report = write_report(out, cfg, steps=steps, step_s=step_s, metrics=metrics, samples=samples)
    total = time.perf_counter() - t_start
    print(f"\ndemo finished in {total / 60:.1f} min; report: {report}", flush=True)
    return report
