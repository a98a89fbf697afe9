"""Where a training step's time goes: ``tiny``'s fwd + bwd + AdamW on batches of ONE domain at a time, and on
the mixture, with the output over all 32,000 text ids and over the tokenizer's (``config.text_vocab_size``).

    .venv/bin/python bench/step_by_domain.py [--data demo/data]        # make demo's data and tokenizer

Every batch is drawn by the project's ``MixtureSampler`` (packed windows, the demo's text and vision weights for
the mixture); both models start from the same weights. The step time follows the number of loss targets (each
pays for the output layer and the softmax over the vocabulary), which is what leaving out the ids no tokenizer
piece has saves. ``--compile`` adds the tokenizer-ids model with its blocks compiled
(:func:`gato.train.compiling.compile_blocks`, what ``gato train`` runs on ``tiny`` and ``small``);
``--summary-only`` adds it with ``config.summary_only`` (eager, its windows measured in the tokens its
transformer sees), reported with its own targets a batch and its targets per second against the tokenizer-ids
model's. The models' steps alternate. The last stdout line is one JSON object with the figures and the machine.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import torch
from _machine import bench_precision, machine_info

from gato.data.sampler import MixtureSampler
from gato.model import GatoModel, get_preset
from gato.tokenizers.text import TextTokenizer
from gato.train.optim import build_optimizer


def time_steps(models: dict, make_sampler, steps: int, precision: str) -> dict[str, tuple[float, float]]:
    """Per model: median seconds of ``steps`` training steps (after 2 warm-up steps) and the mean targets per
    batch. Each model draws the same batches from its own sampler (``make_sampler(summary_only)``: windows
    measured in the tokens the model's trunk sees); the models' steps alternate, so a shared
    machine's load hits them alike."""
    runs = {
        k: (m, build_optimizer(m, finetune=False, lr=1e-4, weight_decay=0.1), make_sampler(m.config.summary_only))
        for k, m in models.items()
    }
    times: dict[str, list[float]] = {k: [] for k in models}
    targets: dict[str, list[int]] = {k: [] for k in models}
    for i in range(steps + 2):
        for k, (model, opt, sampler) in runs.items():
            batch = sampler.next_batch()
            t0 = time.perf_counter()
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
                out = model(batch)
            opt.zero_grad(set_to_none=True)
            out.loss.backward()
            opt.step()
            if i >= 2:
                times[k].append(time.perf_counter() - t0)
                targets[k].append(out.num_targets)
    return {k: (sorted(times[k])[len(times[k]) // 2], sum(targets[k]) / len(targets[k])) for k in models}


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="demo/data", help="a folder of task directories with tokenizer/ (make demo's)")
    p.add_argument("--seq-len", type=int, default=512)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--steps", type=int, default=10, help="timed steps per domain and model")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--precision", default="auto", choices=("auto", "bf16", "fp32"))
    p.add_argument(
        "--compile",
        action="store_true",
        help="also time the tokenizer-ids model with its blocks compiled (what gato train runs on tiny now)",
    )
    p.add_argument(
        "--summary-only",
        action="store_true",
        help="also time the tokenizer-ids model with config.summary_only (observation tokens read through the "
        "timestep summary only; its windows hold seq-len tokens of the rest, so more targets a batch)",
    )
    args = p.parse_args()
    precision, why = bench_precision(args.precision, "cpu")
    torch.set_num_threads(args.threads)
    tok = TextTokenizer.load(Path(args.data) / "tokenizer")
    kw = dict(seq_len=args.seq_len, batch_size=args.batch_size, seed=0, text_tokenizer=tok, train=True, pack=True)
    domains = MixtureSampler([args.data], **kw).domains
    mixes = {d: {x: float(x == d) for x in domains} for d in domains}
    mixes["mixture"] = {x: (0.5 if x in ("text", "vision") else 1.0) for x in domains}  # the demo's weights
    torch.manual_seed(0)
    full = GatoModel(get_preset("tiny", zero_action_inputs=True, summary_only=False)).train()
    live = GatoModel(full.config.replace(text_vocab_size=max(1024, tok.vocab_size))).train()
    live.load_state_dict(full.state_dict())
    models = {"all_text_ids": full, "tokenizer_text_ids": live}
    compile_s = None
    if args.compile:
        import copy

        from gato.train.compiling import compile_blocks

        autocast = torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16")
        models["compiled"] = copy.deepcopy(live)
        compile_s = compile_blocks(models["compiled"], args.batch_size, args.seq_len, autocast)
        if compile_s is None:
            raise SystemExit("step_by_domain: --compile: compilation failed on this machine (see the warning)")
    if args.summary_only:
        models["summary_only"] = GatoModel(live.config.replace(summary_only=True)).train()
        models["summary_only"].load_state_dict(live.state_dict())
    rows = {}
    for name, weights in mixes.items():
        row = {}
        timed = time_steps(
            models,
            lambda so, w=weights: MixtureSampler([args.data], domain_weights=w, summary_only=so, **kw),
            args.steps,
            precision,
        )
        for label, (s, n) in timed.items():
            row[f"{label}_step_s"] = round(s, 3)
            row["summary_only_targets" if label == "summary_only" else "targets"] = round(n, 1)
        row["speedup"] = round(row["all_text_ids_step_s"] / row["tokenizer_text_ids_step_s"], 2)
        if args.compile:
            row["compile_speedup"] = round(row["tokenizer_text_ids_step_s"] / row["compiled_step_s"], 2)
        if args.summary_only:  # targets per second against the same model's plain windows
            so, plain = (
                row["summary_only_targets"] / row["summary_only_step_s"],
                row["targets"] / row["tokenizer_text_ids_step_s"],
            )
            row["summary_only_targets_per_s_ratio"] = round(so / plain, 2)
        rows[name] = row
        print(
            f"{name:10s} {row['targets']:7.1f} targets/batch: all 32,000 text ids {row['all_text_ids_step_s']:.3f} s, "
            f"the tokenizer's {tok.vocab_size:,} {row['tokenizer_text_ids_step_s']:.3f} s ({row['speedup']:.2f}x)"
            + (f", compiled {row['compiled_step_s']:.3f} s ({row['compile_speedup']:.2f}x)" if args.compile else "")
            + (
                f", summary-only {row['summary_only_step_s']:.3f} s with {row['summary_only_targets']:.1f} targets "
                f"({row['summary_only_targets_per_s_ratio']:.2f}x the targets/s)"
                if args.summary_only
                else ""
            ),
            flush=True,
        )
    print(
        json.dumps(
            {
                "bench": "step_by_domain",
                "preset": "tiny",
                "batch_size": args.batch_size,
                "seq_len": args.seq_len,
                "precision": precision,
                "precision_reason": why,
                "tokenizer_vocab_size": tok.vocab_size,
                "timed_steps": args.steps,
                "compile_s": compile_s,
                "domains": rows,
                "machine": machine_info(),
            }
        )
    )


if __name__ == "__main__":
    main()
