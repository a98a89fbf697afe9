"""``gato viz``: analysis figures of a checkpoint.

* ``gato viz attention --checkpoint DIR --task vision/captions-synthetic --data DATA --out attn.png``: first-layer
  attention per head over the image patches of consecutive timesteps (or image-text pairs), appendix H.
* ``gato viz embeddings --checkpoint DIR --data DATA/* --out tsne.png``: t-SNE of per-window mean embeddings at
  the middle layer, one colour per task (§5.7); the 2-D points are also written next to the PNG as JSON.
* ``gato viz training --run RUN --out loss.png``: the training loss overall and per domain from
  ``RUN/metrics.jsonl``; the last record is also printed.
"""

from __future__ import annotations

import argparse
import json
import sys
from dataclasses import dataclass
from pathlib import Path

from gato.utils.checks import require
from gato.utils.config_cli import add_config_arguments, config_from_args, option

NAME = "viz"
HELP = "analysis figures: layer-0 attention maps over image patches, t-SNE of per-task embeddings, loss curves"


_CHECKPOINT = "checkpoint dir (model.safetensors) or a training run dir"
_TOKENIZER = "SentencePiece model (default: the checkpoint's)"


@dataclass(frozen=True)
class AttentionConfig:
    """Options of ``gato viz attention``."""

    checkpoint: str = option(help=_CHECKPOINT)
    task: str = option(help="task id whose sequences contain image tokens")
    data: str = option(help="the task dir or its parent")
    out: str = option(help="PNG to write")
    sequence: int = option(0, "which episode / image-text sequence of the task")
    first: int = option(0, "first image-bearing timestep (unit) to show")
    timesteps: int = option(4, "consecutive timesteps (rows of the figure)")
    heads: tuple[int, ...] | None = option(None, "heads to show (default: all)")
    tokenizer: str | None = option(None, _TOKENIZER)


@dataclass(frozen=True)
class EmbeddingsConfig:
    """Options of ``gato viz embeddings``."""

    checkpoint: str = option(help=_CHECKPOINT)
    data: tuple[str, ...] = option(help="task dirs or parents of task dirs (any data format)")
    out: str = option(help="PNG to write (points go to the same name with .json)")
    windows: int = option(100, "distinct windows per task, at most (§5.7: 100 episodes)")
    window: int = option(128, "tokens per window (§5.7: 128)")
    layer: int | None = option(None, "blocks before the hidden state (default: n_layer // 2)")
    seed: int = option(0, "seed of the window sampling and of t-SNE")
    tokenizer: str | None = option(None, _TOKENIZER)


@dataclass(frozen=True)
class TrainingPlotConfig:
    """Options of ``gato viz training``."""

    run: str = option(help="run directory written by gato train --out")
    out: str = option(help="PNG to write")
    last: int = option(10, "also print each loss averaged over the last K records")
    until: int | None = option(None, "only records up to this step (to compare runs)")


ACTIONS = {
    "attention": (AttentionConfig, "first-layer attention over image patches per head (appendix H)"),
    "embeddings": (EmbeddingsConfig, "t-SNE of mean middle-layer embeddings per task (§5.7)"),
    "training": (TrainingPlotConfig, "training loss overall and per domain from RUN/metrics.jsonl"),
}
"""Sub-action -> (its options, its help)."""


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="viz_action", metavar="{attention,embeddings,training}", required=True)
    for action, (cls, help_text) in ACTIONS.items():
        add_config_arguments(sub.add_parser(action, help=help_text), cls)


def _load(cfg: AttentionConfig | EmbeddingsConfig):
    """The checkpoint of ``--checkpoint`` on the CPU, with ``--tokenizer`` or its own (None without text)."""
    from gato.inference.checkpoint import load_pretrained

    return load_pretrained(cfg.checkpoint, tokenizer=cfg.tokenizer)


def _attention(cfg: AttentionConfig) -> int:
    from gato.finetune.runner import source_task_dir
    from gato.viz.attention import plot_maps, sequence_maps
    from gato.viz.embeddings import load_tasks

    require([("--timesteps", cfg.timesteps, cfg.timesteps >= 1, ">= 1")])
    pre = _load(cfg)
    (task,) = load_tasks([source_task_dir(cfg.data, cfg.task)], pre.tokenizer)
    if not 0 <= cfg.sequence < len(task.sequences):
        raise ValueError(f"--sequence {cfg.sequence} outside [0, {len(task.sequences)}) sequences of {cfg.task}")
    try:
        maps = sequence_maps(pre.model, task.sequences[cfg.sequence], units=cfg.timesteps, first_unit=cfg.first)
    except ValueError as e:  # name the flag rather than the function's argument
        raise ValueError(str(e).replace("first_unit=", "--first ")) from e
    Path(cfg.out).parent.mkdir(parents=True, exist_ok=True)
    plot_maps(maps, cfg.out, heads=cfg.heads, title=f"{cfg.task}: layer-0 attention per head ({pre.path.name})")
    print(f"{len(maps)} timesteps x {maps[0].maps.shape[0]} heads, {maps[0].grid[0]}x{maps[0].grid[1]} patches")
    print(f"wrote {cfg.out}")
    return 0


def _embeddings(cfg: EmbeddingsConfig) -> int:
    from gato.viz.embeddings import load_tasks, plot_embeddings, project_2d, task_embeddings

    require(
        [
            ("--windows", cfg.windows, cfg.windows >= 1, ">= 1"),
            ("--window", cfg.window, cfg.window >= 2, ">= 2 tokens"),
        ]
    )
    pre = _load(cfg)
    ckpt, model = pre.path, pre.model
    if cfg.window > pre.seq_len:
        raise ValueError(f"--window {cfg.window}: must be <= {pre.seq_len}, the sequence length {ckpt} was trained on")
    tasks = load_tasks(cfg.data, pre.tokenizer)
    x, ids, doms = task_embeddings(model, tasks, windows=cfg.windows, window=cfg.window, layer=cfg.layer, seed=cfg.seed)
    pts = project_2d(x, seed=cfg.seed)
    out = Path(cfg.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    layer = cfg.layer or max(1, model.config.n_layer // 2)
    plot_embeddings(pts, ids, doms, out, title=f"t-SNE of layer-{layer} mean embeddings ({ckpt.name}, §5.7)")
    points = [{"task": t, "domain": d, "x": float(p[0]), "y": float(p[1])} for t, d, p in zip(ids, doms, pts)]
    out.with_suffix(".json").write_text(json.dumps({"layer": layer, "window": cfg.window, "points": points}) + "\n")
    print(f"{len(points)} windows of {len(set(ids.tolist()))} tasks; wrote {out} and {out.with_suffix('.json')}")
    return 0


def _training(cfg: TrainingPlotConfig) -> int:
    from gato.viz.training import DOMAIN_PREFIX, plot_training, read_metrics

    require([("--last", cfg.last, cfg.last >= 1, ">= 1")])
    metrics = read_metrics(cfg.run)
    if cfg.until is not None:
        metrics = [m for m in metrics if m["step"] <= cfg.until]
        if not metrics:
            raise ValueError(f"--until {cfg.until}: {cfg.run} has no record at or before that step")
    plot_training(metrics, cfg.out, title=f"{Path(cfg.run).name}: training loss per domain (§2.3 eq. 2)")

    def losses(recs):
        keys = ["loss"] + sorted({k for r in recs for k in r if k.startswith(DOMAIN_PREFIX)})
        means = {k: [r[k] for r in recs if r.get(k) is not None] for k in keys}
        per = "  ".join(
            f"{k[len(DOMAIN_PREFIX) :]} {sum(v) / len(v):.2f}" for k, v in means.items() if k != "loss" and v
        )
        return f"loss {sum(means['loss']) / len(means['loss']):.3f} ({per})"

    tail = metrics[-cfg.last :]
    print(f"{len(metrics)} records; step {metrics[-1]['step']}: {losses(metrics[-1:])}")
    print(f"mean of the last {len(tail)} records (steps {tail[0]['step']}-{tail[-1]['step']}): {losses(tail)}")
    print(f"wrote {cfg.out}")
    return 0


def run(args: argparse.Namespace) -> int:
    actions = {"attention": _attention, "embeddings": _embeddings, "training": _training}
    try:
        return actions[args.viz_action](config_from_args(args, ACTIONS[args.viz_action][0]))
    except ValueError as e:
        print(f"gato viz {args.viz_action}: error: {e}", file=sys.stderr)
        return 2
