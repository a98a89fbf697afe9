"""The demo pipeline (what ``make demo`` runs): collect → train → resume → evaluate → report.

Every stage is the public CLI (``gato collect``, ``gato train``, ``gato eval``) called in-process, so the
demo exercises exactly what a user types. The time budget (``--minutes``) is split across stages. Training
runs on the clock (``--schedule time``): its cosine spans the training share of the budget, so it ends at the
learning-rate floor however fast this machine turns out to be; it stops half-way and resumes, so every demo run
also proves resumption.
"""

from __future__ import annotations

import json
import shutil
import time
from dataclasses import dataclass, field
from pathlib import Path

from gato.cli import main as gato
from gato.utils.config_cli import option
from gato.utils.precision import PRECISIONS
from gato.utils.seeds import EVAL_SEED_BASE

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


DEMO_BATCH_SIZE = 4
"""Sequences per training step. Half the preset's 8: on a 2-core AMD EPYC (fp32) the same 21.1 minutes trained 2,119
and 1,868 steps of 4 x 512 tokens (two seeds) against 945 of 8 x 512, at about the same tokens per second, and scored
IQM 23.1 and 15.8 against 5.7 (docs/results.md, *On an AMD EPYC (fp32), and the demo's batch size*)."""


DEMO_HISTORY = ("--history-steps", "control/*=0", "metaworld/*=0")
"""Where the demo's policy sees only the current observation (gato train and gato eval flags, the same in both):
Gymnasium control and Meta-World; BabyAI and Sokoban keep the episode's history. With ``tiny``'s ``summary_only`` a
512-token window holds ~100 Meta-World timesteps, and a model trained on them with their history could not act
without it (IQM 17.9, LunarLander -146.2), while training and deploying control and Meta-World on the current
observation alone, BabyAI and Sokoban with it, scored IQM 55.2 (BabyAI 71.9, control 78.4, Meta-World 44.9) against
47.5 and 39.8 with every task's history in both (two seeds) on the same data and steps (docs/results.md,
*Observation tokens read through the summary only*)."""
DEMO_CONTEXT = ("--prompt-tokens", "0", *DEMO_HISTORY)
"""What the demo's policy sees (gato eval flags): no prompt, and :data:`DEMO_HISTORY`. The paper's context (a
256-token prompt, then as much of the episode as fits) scored below it on earlier demo checkpoints
(docs/results.md, *What the policy sees*)."""


@dataclass
class DemoConfig:
    """Options of ``gato demo``."""

    out: str = option("demo", "output directory: data/, run/, eval/ and report.md")
    minutes: float = option(30.0, "wall-clock budget after install; stages are scaled to fit")
    preset: str = option("tiny", "model preset to train")
    tasks: tuple[str, ...] = option(
        DEFAULT_TASKS,
        "control tasks of the suite; text and captions are added by the vision-language stage (default: the "
        "built-in suite, gato.demo.pipeline.DEFAULT_TASKS)",
    )
    episodes: int = option(
        0, "expert episodes collected per task (0: scaled to the budget); BabyAI tasks get 10 times as many"
    )
    eval_episodes: int = option(0, "evaluation episodes per task (0: scaled to the budget)")
    text_sources: str = option(
        "shakespeare,python-docs,python-code", "text corpora of the vision-language stage (see gato.vl.corpus)"
    )
    batch_size: int = option(
        0,
        f"sequences per training step (gato train --batch-size; 0: {DEMO_BATCH_SIZE}, fewer than the preset's 8 "
        "because at the demo's budget the number of updates, not the tokens per update, decides)",
    )
    seed: int = option(0, "seed of collection, training and evaluation")
    precision: str = option(
        "auto",
        "precision of training and evaluation (their --precision): auto (default) is bf16 where the hardware runs "
        "it natively, else fp32",
        choices=PRECISIONS,
    )
    fresh: bool = option(False, "delete a previous demo directory first (otherwise collection and training resume)")
    timings: dict = field(default_factory=dict, metadata={"cli": False})
    """seconds per stage, filled by the run for the report"""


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


TRAIN_SHARE = 0.75
"""Fraction of the budget left after collection that training takes; evaluation and the report get the rest
(a 30-minute demo on a 2-core AMX Xeon evaluated in 151 s, an eighth of what remained after collection)."""
REPORT_RESERVE_S = 20.0
"""Seconds of the budget kept for the stages after the evaluation (vision-language samples, the report): the
evaluation's deadline (``gato eval --max-minutes``) is what is left of the budget less this."""
MIN_EVAL_S = 60.0
"""The evaluation's deadline when the earlier stages left less than this: a demo past its budget still scores."""
BABYAI_EPISODE_FACTOR = 10
DEMO_KEEP_CHECKPOINTS = 10
"""Checkpoints the demo's run keeps (``gato train --keep-last``): a ``tiny`` checkpoint with its optimizer state is
77 MB, and a 30-minute demo on an AVX512-BF16 CPU saves ~115 of them (8.7 GB) at one per 100 steps; ten are what
averaging the last checkpoints took (docs/results.md)."""
DEMO_SEQ_LEN = 512
DEMO_ENTRIES = {"data", "run", "eval", "calibration", "report.md", "training_loss.png"}
"""What a demo directory holds (``calibration``: a timing run's directory, which older demos wrote): ``--fresh``
deletes a directory only when it holds nothing else."""


def validate(cfg: DemoConfig) -> None:
    """Every setting checked before the first stage, so that a typo fails in seconds, not after collection."""
    from gato.data.registry import resolve_patterns
    from gato.train.config import PRESET_DEFAULTS
    from gato.utils.checks import require
    from gato.utils.precision import PRECISIONS
    from gato.vl.corpus import parse_sources

    require(
        [
            ("--minutes", cfg.minutes, cfg.minutes > 0, "> 0"),
            ("--preset", cfg.preset, cfg.preset in PRESET_DEFAULTS, f"one of {', '.join(PRESET_DEFAULTS)}"),
            ("--episodes", cfg.episodes, cfg.episodes >= 0, ">= 0 (0: scaled to the budget)"),
            ("--eval-episodes", cfg.eval_episodes, cfg.eval_episodes >= 0, ">= 0 (0: scaled to the budget)"),
            ("--batch-size", cfg.batch_size, cfg.batch_size >= 0, f">= 0 (0: {DEMO_BATCH_SIZE})"),
            ("--precision", cfg.precision, cfg.precision in PRECISIONS, "'auto', 'bf16' or 'fp32'"),
        ]
    )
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
    from gato.utils.precision import precision_line, resolve_precision

    validate(cfg)
    # resolved once, for the devices of the stages: gato train's --device auto and gato eval's --device cpu
    train_prec, train_why = resolve_precision(cfg.precision, "auto")
    eval_prec, eval_why = resolve_precision(cfg.precision, "cpu")
    if (train_prec, train_why) == (eval_prec, eval_why):
        print(f"demo: {precision_line(train_prec, train_why)}", flush=True)
    else:
        print(
            f"demo: training {precision_line(train_prec, train_why)}; evaluation {precision_line(eval_prec, eval_why)}",
            flush=True,
        )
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
        # BabyAI's bot is cheap (hundreds of episodes/s) and its grids need many states to generalize from, so its
        # tasks get BABYAI_EPISODE_FACTOR times the episodes of the others
        many = [t for t in cfg.tasks if t.startswith("babyai/")]
        for tasks, n in ((many, episodes * BABYAI_EPISODE_FACTOR), ([t for t in cfg.tasks if t not in many], episodes)):
            if tasks:
                argv = ["collect", *tasks, "--episodes", str(n), "--out", str(data), "--workers", "2"]
                argv += ["--random-episodes", str(max(3, episodes // 2)), "--seed", str(cfg.seed)]
                _check(gato(argv), "collection")
    with Stage(cfg, "vision-language data"):
        from gato.vl.build import main as vl_build

        n = max(50, int(2000 * scale))
        argv = ["--out", str(data), "--n-train", str(n), "--n-heldout", str(max(20, n // 10)), "--seed", str(cfg.seed)]
        argv += ["--text-sources", cfg.text_sources, "--vocab-size", "4000" if scale < 0.5 else "8000"]
        _check(vl_build(argv), "vision-language data")
    tokenizer = data / "tokenizer" / "tokenizer.model"
    # 512-token windows hold three BabyAI timesteps (~157 tokens each) and cost less attention than 1024; text and
    # vision weigh half a control domain, since the demo's scores are the control tasks'. Action inputs are zeroed
    # (appendix G): with ~100 steps' worth of batches per task the model otherwise learns to repeat its previous
    # action (the demo's LunarLander fired its main engine on 97% of its own states; alone, 1 minute of training:
    # -1.1 normalized with action inputs, 57.9 without; docs/results.md). Half the windows start in an episode's
    # first 64 timesteps (gato train --early-windows): a Meta-World arm reaches its goal in ~30-60 of 500 steps, which
    # uniform starts give a tenth of the windows (reach 6.0 -> 37.8 alone, -1.3 -> 33.3 in the demo; docs/results.md)
    common = [
        "--preset",
        cfg.preset,
        "--data",
        str(data),
        "--seed",
        str(cfg.seed),
        "--tokenizer",
        str(tokenizer),
        "--log-every",
        "5",
        "--num-threads",
        "2",
        "--precision",
        cfg.precision,
        "--seq-len",
        str(DEMO_SEQ_LEN),
        "--batch-size",
        str(cfg.batch_size or DEMO_BATCH_SIZE),
        "--domain-weights",
        "text=0.5",
        "vision=0.5",
        "--zero-action-inputs",
        "--early-windows",
        "0.5",
        *DEMO_HISTORY,
    ]

    train_s = max(30.0, TRAIN_SHARE * (budget_s - (time.perf_counter() - t_start)))
    # The time schedule (gato train --schedule time) spans the cosine over the training minutes, so the run
    # ends at its learning-rate floor whatever this machine's step time turns out to be; nothing is planned
    # from a timed sample. The first call stops half-way and the second resumes it (the clock continues), so
    # every demo also proves resumption, and a demo run again after a crash continues towards the same end.
    timed = [
        "--out",
        str(run),
        "--steps",
        str(10**7),
        "--schedule",
        "time",
        "--max-minutes",
        f"{train_s / 60:.3f}",
        "--save-every",
        "100",
        "--keep-last",
        str(DEMO_KEEP_CHECKPOINTS),
        "--resume",
    ]
    with Stage(cfg, "train (first half)"):
        argv = ["train", *common, *timed, "--stop-after-minutes", f"{train_s / 120:.3f}"]
        _check(gato(argv), "training")
    with Stage(cfg, "train (resumed, second half)"):
        _check(gato(["train", *common, *timed]), "resumed training")
    # one batched forward per step across tasks: rows of different tasks share the model call
    batch = min(32, len(cfg.tasks) * eval_episodes)
    # the rest of the budget: on a slow host the evaluation runs fewer episodes instead of overrunning --minutes
    eval_s = max(MIN_EVAL_S, budget_s - (time.perf_counter() - t_start) - REPORT_RESERVE_S)
    with Stage(cfg, "evaluate"):
        print(f"demo: evaluation deadline {eval_s / 60:.2f} min (the rest of --minutes {cfg.minutes:g})", flush=True)
        # a rerun evaluates the checkpoint it just trained: an earlier run's episode journal is of other weights
        # (gato eval would refuse it), and this evaluation takes minutes, so there is nothing worth resuming
        shutil.rmtree(ev, ignore_errors=True)
        # seeds EVAL_SEED_BASE + seed + i, apart from collection's seed + i (gato.utils.seeds)
        _check(
            gato(
                [
                    "eval",
                    "--checkpoint",
                    str(run),
                    "--tasks",
                    *cfg.tasks,
                    "--episodes",
                    str(eval_episodes),
                    "--data",
                    str(data),
                    "--out",
                    str(ev),
                    "--batch",
                    str(batch),
                    "--envs-per-worker",
                    "4",
                    "--seed",
                    str(EVAL_SEED_BASE + cfg.seed),
                    "--precision",
                    cfg.precision,
                    "--max-minutes",
                    f"{eval_s / 60:.3f}",
                    *DEMO_CONTEXT,
                ]
            ),
            "evaluation",
        )
    with Stage(cfg, "vision-language samples"):
        from gato.vl.samples import demo_samples

        samples = demo_samples(run, data, seed=cfg.seed)
    from gato.demo.report import write_report

    metrics = _metrics(run)
    report = write_report(out, cfg, train_minutes=train_s / 60, metrics=metrics, samples=samples)
    total = time.perf_counter() - t_start
    print(f"\ndemo finished in {total / 60:.1f} min; report: {report}", flush=True)
    return report
