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
from pathlib import Path

from gato.utils.checks import require

NAME = "viz"
HELP = "analysis figures: layer-0 attention maps over image patches, t-SNE of per-task embeddings, loss curves"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    sub = parser.add_subparsers(dest="viz_action", metavar="{attention,embeddings,training}", required=True)
    a = sub.add_parser("attention", help="first-layer attention over image patches per head (appendix H)")
    a.add_argument("--checkpoint", required=True, help="checkpoint dir (model.safetensors) or a training run dir")
    a.add_argument("--task", required=True, help="task id whose sequences contain image tokens")
    a.add_argument("--data", required=True, help="the task dir or its parent")
    a.add_argument("--out", required=True, help="PNG to write")
    a.add_argument("--sequence", type=int, default=0, help="which episode / image-text sequence of the task")
    a.add_argument("--first", type=int, default=0, help="first image-bearing timestep (unit) to show")
    a.add_argument("--timesteps", type=int, default=4, help="consecutive timesteps (rows of the figure)")
    a.add_argument("--heads", type=int, nargs="+", default=None, help="heads to show (default: all)")
    a.add_argument("--tokenizer", default=None, help="SentencePiece model (default: the checkpoint's)")
    e = sub.add_parser("embeddings", help="t-SNE of mean middle-layer embeddings per task (§5.7)")
    e.add_argument("--checkpoint", required=True, help="checkpoint dir (model.safetensors) or a training run dir")
    e.add_argument("--data", nargs="+", required=True, help="task dirs or parents of task dirs (any data format)")
    e.add_argument("--out", required=True, help="PNG to write (points go to the same name with .json)")
    e.add_argument("--windows", type=int, default=100, help="distinct windows per task, at most (§5.7: 100 episodes)")
    e.add_argument("--window", type=int, default=128, help="tokens per window (§5.7: 128)")
    e.add_argument("--layer", type=int, default=None, help="blocks before the hidden state (default: n_layer // 2)")
    e.add_argument("--seed", type=int, default=0)
    e.add_argument("--tokenizer", default=None, help="SentencePiece model (default: the checkpoint's)")
    t = sub.add_parser("training", help="training loss overall and per domain from RUN/metrics.jsonl")
    t.add_argument("--run", required=True, help="run directory written by gato train --out")
    t.add_argument("--out", required=True, help="PNG to write")
    t.add_argument("--last", type=int, default=10, help="also print each loss averaged over the last K records")
    t.add_argument("--until", type=int, default=None, help="only records up to this step (to compare runs)")


def _load(args):
    """The checkpoint of ``--checkpoint`` on the CPU, with ``--tokenizer`` or its own (None without text)."""
    from gato.inference.checkpoint import load_pretrained

    return load_pretrained(args.checkpoint, tokenizer=args.tokenizer)


def _attention(args) -> int:
    from gato.finetune.runner import source_task_dir
    from gato.viz.attention import plot_maps, sequence_maps
    from gato.viz.embeddings import load_tasks

    require([("--timesteps", args.timesteps, args.timesteps >= 1, ">= 1")])
    pre = _load(args)
    (task,) = load_tasks([source_task_dir(args.data, args.task)], pre.tokenizer)
    if not 0 <= args.sequence < len(task.sequences):
        raise ValueError(f"--sequence {args.sequence} outside [0, {len(task.sequences)}) sequences of {args.task}")
    try:
        maps = sequence_maps(pre.model, task.sequences[args.sequence], units=args.timesteps, first_unit=args.first)
    except ValueError as e:  # name the flag rather than the function's argument
        raise ValueError(str(e).replace("first_unit=", "--first ")) from e
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    plot_maps(maps, args.out, heads=args.heads, title=f"{args.task}: layer-0 attention per head ({pre.path.name})")
    print(f"{len(maps)} timesteps x {maps[0].maps.shape[0]} heads, {maps[0].grid[0]}x{maps[0].grid[1]} patches")
    print(f"wrote {args.out}")
    return 0


def _embeddings(args) -> int:
    from gato.viz.embeddings import load_tasks, plot_embeddings, project_2d, task_embeddings

    require(
        [
            ("--windows", args.windows, args.windows >= 1, ">= 1"),
            ("--window", args.window, args.window >= 2, ">= 2 tokens"),
        ]
    )
    pre = _load(args)
    ckpt, model = pre.path, pre.model
    if args.window > pre.seq_len:
        raise ValueError(f"--window {args.window}: must be <= {pre.seq_len}, the sequence length {ckpt} was trained on")
    tasks = load_tasks(args.data, pre.tokenizer)
    x, ids, doms = task_embeddings(
        model, tasks, windows=args.windows, window=args.window, layer=args.layer, seed=args.seed
    )
    pts = project_2d(x, seed=args.seed)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    layer = args.layer or max(1, model.config.n_layer // 2)
    plot_embeddings(pts, ids, doms, out, title=f"t-SNE of layer-{layer} mean embeddings ({ckpt.name}, §5.7)")
    points = [{"task": t, "domain": d, "x": float(p[0]), "y": float(p[1])} for t, d, p in zip(ids, doms, pts)]
    out.with_suffix(".json").write_text(json.dumps({"layer": layer, "window": args.window, "points": points}) + "\n")
    print(f"{len(points)} windows of {len(set(ids.tolist()))} tasks; wrote {out} and {out.with_suffix('.json')}")
    return 0


def _training(args) -> int:
    from gato.viz.training import DOMAIN_PREFIX, plot_training, read_metrics

    require([("--last", args.last, args.last >= 1, ">= 1")])
    metrics = read_metrics(args.run)
    if args.until is not None:
        metrics = [m for m in metrics if m["step"] <= args.until]
        if not metrics:
            raise ValueError(f"--until {args.until}: {args.run} has no record at or before that step")
    plot_training(metrics, args.out, title=f"{Path(args.run).name}: training loss per domain (§2.3 eq. 2)")

    def losses(recs):
        keys = ["loss"] + sorted({k for r in recs for k in r if k.startswith(DOMAIN_PREFIX)})
        means = {k: [r[k] for r in recs if r.get(k) is not None] for k in keys}
        per = "  ".join(
            f"{k[len(DOMAIN_PREFIX) :]} {sum(v) / len(v):.2f}" for k, v in means.items() if k != "loss" and v
        )
        return f"loss {sum(means['loss']) / len(means['loss']):.3f} ({per})"

    tail = metrics[-args.last :]
    print(f"{len(metrics)} records; step {metrics[-1]['step']}: {losses(metrics[-1:])}")
    print(f"mean of the last {len(tail)} records (steps {tail[0]['step']}-{tail[-1]['step']}): {losses(tail)}")
    print(f"wrote {args.out}")
    return 0


def run(args: argparse.Namespace) -> int:
    actions = {"attention": _attention, "embeddings": _embeddings, "training": _training}
    try:
        return actions[args.viz_action](args)
    except ValueError as e:
        print(f"gato viz {args.viz_action}: error: {e}", file=sys.stderr)
        return 2
