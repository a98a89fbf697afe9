"""Where a training step's time goes: ``tiny``'s fwd + bwd + AdamW on batches of ONE domain at a time, and on
the mixture, with the output over all 32,000 text ids and over the tokenizer's (``config.text_vocab_size``).

    .venv/bin/python bench/step_by_domain.py [--data demo/data]        # make demo's data and tokenizer

Every batch is drawn by the project's ``MixtureSampler`` (packed windows, the demo's text and vision weights for
the mixture); both models start from the same weights. The step time follows the number of loss targets (each
pays for the output layer and the softmax over the vocabulary), which is what leaving out the ids no tokenizer
piece has saves. The last stdout line is one JSON object with the figures and the machine.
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


def time_steps(model, sampler, steps: int, precision: str) -> tuple[float, float]:
    """Median seconds of ``steps`` training steps (after 2 warm-up steps) and the mean targets per batch."""
    opt = build_optimizer(model, finetune=False, lr=1e-4, weight_decay=0.1)
    times, targets = [], []
    for i in range(steps + 2):
        batch = sampler.next_batch()
        t0 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
            out = model(batch)
        opt.zero_grad(set_to_none=True)
        out.loss.backward()
        opt.step()
        if i >= 2:
            times.append(time.perf_counter() - t0)
            targets.append(out.num_targets)
    return sorted(times)[len(times) // 2], sum(targets) / len(targets)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="demo/data", help="a folder of task directories with tokenizer/ (make demo's)")
    p.add_argument("--seq-len", type=int, default=512)
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--steps", type=int, default=10, help="timed steps per domain and model")
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--precision", default="auto", choices=("auto", "bf16", "fp32"))
    args = p.parse_args()
    precision, why = bench_precision(args.precision, "cpu")
    torch.set_num_threads(args.threads)
    tok = TextTokenizer.load(Path(args.data) / "tokenizer")
    kw = dict(seq_len=args.seq_len, batch_size=args.batch_size, seed=0, text_tokenizer=tok, train=True, pack=True)
    domains = MixtureSampler([args.data], **kw).domains
    mixes = {d: {x: float(x == d) for x in domains} for d in domains}
    mixes["mixture"] = {x: (0.5 if x in ("text", "vision") else 1.0) for x in domains}  # the demo's weights
    torch.manual_seed(0)
    full = GatoModel(get_preset("tiny", zero_action_inputs=True)).train()
    live = GatoModel(full.config.replace(text_vocab_size=max(1024, tok.vocab_size))).train()
    live.load_state_dict(full.state_dict())
    rows = {}
    for name, weights in mixes.items():
        row = {}
        for label, model in (("all_text_ids", full), ("tokenizer_text_ids", live)):
            s, n = time_steps(model, MixtureSampler([args.data], domain_weights=weights, **kw), args.steps, precision)
            row[f"{label}_step_s"], row["targets"] = round(s, 3), round(n, 1)
        row["speedup"] = round(row["all_text_ids_step_s"] / row["tokenizer_text_ids_step_s"], 2)
        rows[name] = row
        print(
            f"{name:10s} {row['targets']:7.1f} targets/batch: all 32,000 text ids {row['all_text_ids_step_s']:.3f} s, "
            f"the tokenizer's {tok.vocab_size:,} {row['tokenizer_text_ids_step_s']:.3f} s ({row['speedup']:.2f}x)",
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
                "domains": rows,
                "machine": machine_info(),
            }
        )
    )


if __name__ == "__main__":
    main()
