"""Model-size scaling curves (paper §5.1, figure 8): every preset trained on the same data for the same tokens.

For each preset, ``steps = tokens // (batch_size * seq_len)``; the run is an ordinary ``gato train`` run
(:func:`gato.train.train`, pretraining recipe of appendix D at the preset's defaults) in ``OUT/<preset>``,
checkpointed ``eval_points`` times. Recorded per preset: the training loss against tokens processed (the
trainer's ``metrics.jsonl``) and, for each checkpoint, the expert-normalized score on the evaluation tasks
(:class:`gato.finetune.evaluation.TaskEvaluator`, the same episode seeds for every checkpoint:
``EVAL_SEED_BASE + seed + i``, apart from the collection seeds, :mod:`gato.utils.seeds`), "first
mean-aggregated within each separate control domain, and then mean-aggregated across all domains" (§5.1).

All presets share one sequence length (prompts and contexts must match across the curves); batch sizes may
differ, which changes steps, not tokens. Runs resume: re-running continues each preset's run directory.

Several GPUs: launch the same command with ``torchrun --nproc-per-node 8 -m gato.cli scaling ...``. Every
rank trains (data parallel through the trainer, FSDP for the paper presets); the process group is created
once for all presets, and after the last preset rank 0 alone evaluates the checkpoints.
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, replace
from pathlib import Path

from gato.utils.config_cli import option
from gato.utils.precision import PRECISIONS, precision_line, resolve_precision
from gato.utils.seeds import EVAL_SEED_BASE

SCALING_FILE = "scaling.json"
SCALING_PNG = "scaling.png"


@dataclass
class ScalingConfig:
    presets: list[str] = option(help="model presets, e.g. tiny small (or gato-79m gato-364m gato-1.18b)")
    tokens: int = option(help="training tokens per preset (steps = tokens / (batch x seq_len))")
    data: list[str] = option(help="dataset dirs for the training sampler (as gato train --data)")
    out: str = option(help="output dir: one run dir per preset, scaling.json, scaling.png")
    batch_size: int | None = option(None, "global batch in sequences (default: each preset's)")
    seq_len: int | None = option(None, "sequence length, shared by all presets (default: the presets')")
    eval_points: int = option(4, "checkpoints evaluated per preset (evenly spaced)")
    eval_tasks: list[str] = option(
        help="agent task ids / globs to score (default: every agent task in --data)", factory=list, nargs="*"
    )
    eval_episodes: int = option(5, "rollouts per task per checkpoint")
    eval_batch: int = option(16, "environments stepped at once")
    seed: int = option(
        0,
        f"training seed; evaluation episode i uses env seed {EVAL_SEED_BASE} + SEED + i (apart from the "
        "collection seeds)",
    )
    device: str = option(
        "auto", "torch device: auto (CUDA when available), cpu or cuda", choices=("auto", "cpu", "cuda")
    )
    precision: str = option(
        "auto",
        "auto (default): bf16 where the device runs it natively (CUDA, a CPU with AMX or AVX512-BF16), else fp32",
        choices=PRECISIONS,
    )
    tokenizer: str | None = option(None, "SentencePiece model for text data (default: trained by the sampler)")
    num_threads: int = option(0, "torch CPU threads per process (0: PyTorch's default)")
    progress: bool = option(True, "tqdm progress bars", negatable=True)


def plan(cfg: ScalingConfig) -> dict[str, dict]:
    """``{preset: {batch_size, seq_len, steps, tokens_per_step, save_every}}``; validates the request."""
    from gato.train.config import PRESET_DEFAULTS

    if not cfg.presets:
        raise ValueError("no presets given")
    if len(set(cfg.presets)) != len(cfg.presets):
        raise ValueError(f"presets must be distinct (one run dir each), got {cfg.presets}")
    unknown = [p for p in cfg.presets if p not in PRESET_DEFAULTS]
    if unknown:
        raise ValueError(f"unknown preset(s) {unknown}; valid presets: {', '.join(PRESET_DEFAULTS)}")
    if cfg.tokens < 1 or cfg.eval_points < 1 or cfg.eval_episodes < 1:
        raise ValueError(
            f"tokens={cfg.tokens}, eval_points={cfg.eval_points}, eval_episodes={cfg.eval_episodes} must be >= 1"
        )
    for key in ("batch_size", "seq_len"):  # None: the preset's; 0 is not "default" but a mistake
        if getattr(cfg, key) is not None and getattr(cfg, key) < 1:
            raise ValueError(f"--{key.replace('_', '-')} {getattr(cfg, key)}: must be >= 1 (omit it for the preset's)")
    from gato.utils.checks import require
    from gato.utils.precision import PRECISIONS

    require([("--precision", cfg.precision, cfg.precision in PRECISIONS, "'auto', 'bf16' or 'fp32'")])
    if cfg.eval_batch < 1 or cfg.num_threads < 0:
        raise ValueError(f"--eval-batch {cfg.eval_batch} must be >= 1 and --num-threads {cfg.num_threads} >= 0")
    out = {}
    for p in cfg.presets:
        b = cfg.batch_size or PRESET_DEFAULTS[p]["batch_size"]
        length = cfg.seq_len or PRESET_DEFAULTS[p]["seq_len"]
        steps = cfg.tokens // (b * length)
        if steps < 1:
            raise ValueError(f"preset {p}: --tokens {cfg.tokens} is less than one step of {b} x {length} tokens")
        out[p] = {
            "batch_size": b,
            "seq_len": length,
            "steps": steps,
            "tokens_per_step": b * length,
            "save_every": max(1, steps // cfg.eval_points),
        }
    lengths = {v["seq_len"] for v in out.values()}
    if len(lengths) > 1:
        raise ValueError(f"presets resolve to different sequence lengths {sorted(lengths)}: pass --seq-len")
    return out


def eval_task_dirs(data, patterns) -> dict[str, Path]:
    """``{task: dir}`` of the agent tasks in ``data`` matching ``patterns`` (all agent tasks when empty)."""
    import fnmatch

    from gato.data.store import find_task_dirs, read_card

    found = {}
    for d in find_task_dirs(data):
        card = read_card(d)
        if card.get("format", "episodes") == "episodes":
            found[card["task"]] = d
    if not patterns:
        return found
    out = {}
    for pat in patterns:
        hits = {t: d for t, d in found.items() if fnmatch.fnmatchcase(t, pat)}
        if not hits:
            raise ValueError(f"evaluation task pattern {pat!r} matches no agent task in the data: {sorted(found)}")
        out.update(hits)
    return dict(sorted(out.items()))


def loss_curve(run_dir, tokens_per_step: int) -> list[dict]:
    from gato.train.metrics import METRICS_FILE

    path = Path(run_dir) / METRICS_FILE
    rows = [json.loads(line) for line in path.read_text().splitlines() if line] if path.is_file() else []
    return [{"step": r["step"], "tokens": r["step"] * tokens_per_step, "loss": r["loss"]} for r in rows]


def run_scaling(cfg: ScalingConfig, log=print) -> dict | None:
    """Train every preset, evaluate its checkpoints, write ``scaling.json`` and ``scaling.png`` (rank 0).
    Returns the summary on rank 0, None on other ranks."""
    import torch

    from gato.train import TrainConfig, train
    from gato.train.checkpoint import checkpoint_step
    from gato.train.distributed import cleanup, init_distributed

    runs = plan(cfg)
    out = Path(cfg.out)
    tasks = eval_task_dirs(cfg.data, cfg.eval_tasks)
    from gato.data.registry import get_task

    for t in tasks:  # fail before training, not after it
        get_task(t)
    info = init_distributed(cfg.device)  # one process group for every preset's run
    precision, why = resolve_precision(cfg.precision, info.device)
    if info.is_main:
        log(f"gato scaling: {precision_line(precision, why)}")
    cfg = replace(cfg, precision=precision)  # scaling.json and every preset's trainer_state hold the resolved value
    eval_seed = EVAL_SEED_BASE + cfg.seed  # apart from the seeds the data was collected with (gato.utils.seeds)
    try:
        for p, r in runs.items():
            tcfg = TrainConfig(
                out=str(out / p),
                preset=p,
                data=tuple(cfg.data),
                steps=r["steps"],
                resume=True,
                seed=cfg.seed,
                batch_size=r["batch_size"],
                seq_len=r["seq_len"],
                save_every=r["save_every"],
                log_every=max(1, min(50, r["steps"] // 20)),
                tokenizer=cfg.tokenizer,
                precision=cfg.precision,
                device=cfg.device,
                num_threads=cfg.num_threads,
                progress=cfg.progress,
            )
            if info.is_main:
                total = r["steps"] * r["tokens_per_step"]
                log(f"scaling: {p}: {r['steps']} steps x {r['tokens_per_step']} tokens = {total:,} tokens")
            train(tcfg)
    finally:
        cleanup(info)
    if not info.is_main:
        return None
    from gato.finetune.evaluation import TaskEvaluator
    from gato.model import GatoModel
    from gato.tokenizers.text import MODEL_FILE, TextTokenizer

    device = "cuda" if cfg.device == "cuda" or (cfg.device == "auto" and torch.cuda.is_available()) else "cpu"
    summary = {"config": asdict(cfg), "eval_tasks": sorted(tasks), "eval_seed": eval_seed, "presets": {}}
    evaluator = None
    try:
        for p, r in runs.items():
            run_dir = out / p
            ckpts = sorted((c for c in run_dir.glob("checkpoint-*") if checkpoint_step(c)), key=checkpoint_step)
            entry = {**r, "loss": loss_curve(run_dir, r["tokens_per_step"]), "evals": []}
            for c in ckpts:
                model = GatoModel.from_pretrained(c, map_location=device)
                entry.setdefault("params", model.num_parameters())
                entry.setdefault("trunk_params", model.num_parameters(trunk_only=True))
                if not tasks:
                    break
                if evaluator is None:
                    tok = cfg.tokenizer or (c if (c / MODEL_FILE).is_file() else None)
                    tokenizer = TextTokenizer.load(tok) if tok else None
                    evaluator = TaskEvaluator(
                        tasks,
                        episodes=cfg.eval_episodes,
                        batch=cfg.eval_batch,
                        seed=eval_seed,
                        max_context=r["seq_len"],
                        text_tokenizer=tokenizer,
                        log=log,
                    )
                ev = evaluator.evaluate(model, seed=eval_seed)
                step = checkpoint_step(c)
                entry["evals"].append(
                    {
                        "step": step,
                        "tokens": step * r["tokens_per_step"],
                        "score": ev["score"],
                        "domains": ev["domains"],
                        "mean_return": ev["mean_return"],
                        "tasks": {
                            t: {k: v[k] for k in ("mean_return", "normalized_score", "success_rate", "episodes")}
                            for t, v in ev["tasks"].items()
                        },
                    }
                )
                s = "n/a" if ev["score"] is None else f"{ev['score']:.1f}"
                log(f"scaling: {p} step {step}: score {s}, mean return {ev['mean_return']}")
            summary["presets"][p] = entry
    finally:
        if evaluator is not None:
            evaluator.close()
    out.mkdir(parents=True, exist_ok=True)
    (out / SCALING_FILE).write_text(json.dumps(summary, indent=1) + "\n")
    summary["plot"] = str(plot_scaling(summary, out / SCALING_PNG))
    return summary


def plot_scaling(summary: dict, path) -> Path:
    """Two panels against tokens processed: training loss, and the aggregate normalized score (figure 8)."""
    from gato.utils.plotting import save, subplots

    fig, (ax_l, ax_s) = subplots(1, 2, figsize=(10, 4))
    use_score = any(e["score"] is not None for v in summary["presets"].values() for e in v["evals"])
    key = "score" if use_score else "mean_return"
    for p, v in summary["presets"].items():
        label = f"{p} ({v['params'] / 1e6:.1f}M)" if "params" in v else p
        if v["loss"]:
            ax_l.plot([x["tokens"] for x in v["loss"]], [x["loss"] for x in v["loss"]], label=label)
        pts = [(e["tokens"], e[key]) for e in v["evals"] if e[key] is not None]
        if pts:
            ax_s.plot(*zip(*pts), marker="o", label=label)
    ax_l.set_xlabel("tokens processed")
    ax_l.set_ylabel("training loss (nats / target token)")
    ax_s.set_xlabel("tokens processed")
    ax_s.set_ylabel(
        "mean normalized score (%, domains averaged)" if use_score else "mean return (no reference returns)"
    )
    for ax in (ax_l, ax_s):
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    return save(fig, path)
