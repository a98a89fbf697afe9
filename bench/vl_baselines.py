"""Generalist vs specialists on text and captioning at the same token budget (paper §4.2 / §5.2's question:
does one model trained on everything lose to single-domain models?).

Three runs of ``gato.train.loop.train``, each ``--steps`` steps of ``--batch-size`` x ``--seq-len`` tokens
(identical token budgets; the mixture sampler spreads a generalist's tokens uniformly over domains, §2.3):

  (a) text specialist: the ``text`` task directories only;
  (b) captions specialist: the ``image-text`` captioning task directories only;
  (c) generalist: every data directory given (text, captions, VQA, control...), or ``--generalist RUN_DIR``
      to evaluate an existing run instead (its budget is then read from its ``trainer_state.json``).

Each is evaluated with :func:`gato.vl.evaluate.evaluate_vl` on the held-out splits (seeded subset of
``--max-examples`` windows / images): bits per byte of the text tasks and CIDEr-D of the greedy captions.
Ratios are generalist / specialist (bits/byte: > 1 means the generalist is worse; CIDEr-D: < 1 means worse;
none while the specialist's CIDEr-D is below 0.01, i.e. no signal).
Without ``--data`` a small offline set is built first (Python docs text, 2,000 synthetic scenes per vision
task, a 2,000-piece SentencePiece model; ~10 s). The defaults (``debug`` preset, 150 steps of 8 x 128 tokens)
are a smoke-scale budget that finishes in a few minutes on 2 CPU cores; their numbers say little about the
paper's scale.

    .venv/bin/python bench/vl_baselines.py [--data DIR ...] [--preset debug] [--steps 150] [--out runs/vl_bench]

The last stdout line is one JSON object with the figures and machine info.
"""

from __future__ import annotations

import argparse
import json
import shutil
import time
from pathlib import Path

import torch
from _machine import bench_precision, machine_info

from gato.data.store import find_task_dirs, read_card
from gato.train.config import TrainConfig
from gato.train.loop import train
from gato.vl.evaluate import evaluate_vl

MARKER = "vl_baseline_run.json"
MIN_CIDER = 0.01


def build_default_data(root: Path) -> Path:
    """A small offline text + vision set under ``root`` (skipped when its tokenizer already exists)."""
    from gato.vl.build import main as build

    if not (root / "tokenizer" / "tokenizer.model").is_file():
        build(
            [
                "--out",
                str(root),
                "--parts",
                "text,scenes,tokenizer",
                "--text-sources",
                "python-docs",
                "--n-train",
                "2000",
                "--n-heldout",
                "200",
                "--vocab-size",
                "2000",
            ]
        )
    return root


def classify(data: list[str]) -> dict[str, list[str]]:
    """Task directories by role: ``text`` (format text), ``captions`` (image-text captioning), ``all``."""
    out: dict[str, list[str]] = {"text": [], "captions": [], "all": []}
    for d in find_task_dirs(data):
        card = read_card(d)
        out["all"].append(str(d))
        if card.get("format") == "text":
            out["text"].append(str(d))
        elif card.get("format") == "image-text" and card.get("kind") == "captions":
            out["captions"].append(str(d))
    for role in ("text", "captions"):
        if not out[role]:
            raise SystemExit(f"no {role} task directories among {data}")
    return out


def train_run(name: str, dirs: list[str], args, out: Path) -> tuple[Path, float, dict]:
    run_dir = out / name
    if run_dir.exists():
        if not (run_dir / MARKER).is_file():
            raise SystemExit(f"{run_dir} exists and was not written by this bench; choose another --out")
        shutil.rmtree(run_dir)
    run_dir.mkdir(parents=True)
    (run_dir / MARKER).write_text(json.dumps({"data": dirs}))
    cfg = TrainConfig(
        out=str(run_dir),
        preset=args.preset,
        data=tuple(dirs),
        steps=args.steps,
        seed=args.seed,
        batch_size=args.batch_size,
        seq_len=args.seq_len,
        save_every=args.steps,
        log_every=args.steps,
        tokenizer=args.tokenizer,
        precision=args.precision,
        num_threads=args.threads,
        progress=False,
    )
    t0 = time.perf_counter()
    hist = train(cfg)
    r = cfg.resolved()
    budget = {
        "steps": r.steps,
        "batch_size": r.batch_size,
        "seq_len": r.seq_len,
        "tokens": r.steps * r.batch_size * r.seq_len,
    }
    return run_dir, time.perf_counter() - t0, {**budget, "final_loss": hist[-1]["loss"]}


def read_budget(run_dir: Path) -> dict:
    from gato.train.checkpoint import latest_checkpoint

    ckpt = latest_checkpoint(run_dir)
    if ckpt is None:
        raise SystemExit(f"--generalist {run_dir}: no complete checkpoint")
    state = json.loads((ckpt / "trainer_state.json").read_text())
    tc = state.get("train_config", {})
    b, L = tc.get("batch_size", 0), tc.get("seq_len", 0)
    return {
        "steps": state["step"],
        "batch_size": b,
        "seq_len": L,
        "tokens": state["step"] * b * L,
        "read_from": str(ckpt),
    }


def summarize(res: dict, roles: dict[str, list[str]]) -> dict:
    """Mean held-out bits/byte over the text tasks and mean CIDEr-D over the captioning tasks."""
    ids = {role: [read_card(d)["task"] for d in roles[role]] for role in ("text", "captions")}
    out = {}
    if all(t in res for t in ids["text"]):
        out["bits_per_byte"] = sum(res[t]["bits_per_byte"] for t in ids["text"]) / len(ids["text"])
    if all(t in res for t in ids["captions"]):
        out["cider_d"] = sum(res[t]["cider_d"] for t in ids["captions"]) / len(ids["captions"])
        out["bleu4"] = sum(res[t]["bleu4"] for t in ids["captions"]) / len(ids["captions"])
    out["per_task"] = {t: {k: v for k, v in r.items() if k != "samples"} for t, r in res.items()}
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", nargs="+", default=None, help="data roots / task dirs (default: build a small set)")
    p.add_argument("--tokenizer", default=None, help="SentencePiece model (default: DATA/tokenizer/tokenizer.model)")
    p.add_argument("--out", default="runs/vl_bench", help="run directories and the default data go here")
    p.add_argument("--preset", default="debug", choices=("debug", "tiny", "small"))
    p.add_argument("--steps", type=int, default=150)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--seq-len", type=int, default=128)
    p.add_argument(
        "--precision",
        default="auto",
        choices=("auto", "fp32", "bf16"),
        help="training precision; auto: bf16 where the hardware runs it natively, else fp32",
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads (1 is fastest on shared cores)")
    p.add_argument("--max-examples", type=int, default=100, help="held-out windows / images per task")
    p.add_argument("--generalist", default=None, help="evaluate this existing run as the generalist")
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    args.precision, precision_why = bench_precision(args.precision, "auto")  # TrainConfig's --device auto
    torch.set_num_threads(args.threads)
    t_start = time.perf_counter()
    out = Path(args.out)
    data = args.data or [str(build_default_data(out / "data"))]
    if args.tokenizer is None:
        guess = [Path(d) / "tokenizer" / "tokenizer.model" for d in data]
        found = [g for g in guess if g.is_file()]
        if not found:
            raise SystemExit("no --tokenizer and no DATA/tokenizer/tokenizer.model")
        args.tokenizer = str(found[0])
    roles = classify(data)
    eval_dirs = roles["text"] + roles["captions"]
    runs: dict[str, dict] = {}
    plan = [("text_specialist", roles["text"]), ("captions_specialist", roles["captions"])]
    if args.generalist is None:
        plan.append(("generalist", roles["all"]))
    for name, dirs in plan:
        run_dir, train_s, budget = train_run(name, dirs, args, out)
        print(
            f"{name}: trained {budget['steps']} steps ({budget['tokens']:,} tokens) in {train_s:.1f}s, "
            f"final loss {budget['final_loss']:.3f}",
            flush=True,
        )
        runs[name] = {"run_dir": str(run_dir), "train_s": round(train_s, 1), "tasks": len(dirs), **budget}
    if args.generalist is not None:
        runs["generalist"] = {"run_dir": args.generalist, "train_s": None, **read_budget(Path(args.generalist))}
    for name, run in runs.items():
        t0 = time.perf_counter()
        dirs = {"text_specialist": roles["text"], "captions_specialist": roles["captions"]}.get(name, eval_dirs)
        res = evaluate_vl(
            run["run_dir"], dirs, max_examples=args.max_examples, seed=args.seed, tokenizer=args.tokenizer
        )
        run.update(summarize(res, roles), eval_s=round(time.perf_counter() - t0, 1))
    g, ts, cs = runs["generalist"], runs["text_specialist"], runs["captions_specialist"]
    # a CIDEr-D ratio is only meaningful once the specialist produces some matching n-grams
    ratios = {
        "bits_per_byte": g["bits_per_byte"] / ts["bits_per_byte"],
        "cider_d": g["cider_d"] / cs["cider_d"] if cs["cider_d"] >= MIN_CIDER else None,
    }
    print(f"\n{'model':22s} {'tokens':>10s} {'text bits/byte':>15s} {'CIDEr-D':>8s} {'BLEU-4':>7s}")
    for name, r in runs.items():
        bpb = f"{r['bits_per_byte']:.3f}" if "bits_per_byte" in r else "-"
        cid = f"{r['cider_d']:.3f}" if "cider_d" in r else "-"
        b4 = f"{r['bleu4']:.3f}" if "bleu4" in r else "-"
        print(f"{name:22s} {r['tokens']:>10,} {bpb:>15s} {cid:>8s} {b4:>7s}")
    cid_ratio = f"n/a (specialist CIDEr-D < {MIN_CIDER})" if ratios["cider_d"] is None else f"{ratios['cider_d']:.3f}"
    print(f"generalist / specialist: bits/byte {ratios['bits_per_byte']:.3f} (lower is better), CIDEr-D {cid_ratio}")
    same = len({r["tokens"] for r in runs.values()}) == 1
    if not same:
        print("warning: the runs' token budgets differ")
    summary = {
        "bench": "vl_baselines",
        "preset": args.preset,
        "same_token_budget": same,
        "ratios": ratios,
        "runs": runs,
        "max_examples": args.max_examples,
        "seed": args.seed,
        "data": data,
        "precision": args.precision,
        "precision_reason": precision_why,
        "total_s": round(time.perf_counter() - t_start, 1),
        "machine": machine_info(),
    }
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
