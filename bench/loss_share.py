"""Each domain's share of the training loss: eq. 2's per-target weighting against ``config.loss_per_sequence``.

    .venv/bin/python bench/loss_share.py [--data demo/data] [--weights text=0.5 vision=0.5]

Batches are drawn by the project's ``MixtureSampler`` as ``gato train`` draws them for ``tiny`` (packed windows,
observation text not a target, the given domain weights; default: the demo's). Eq. 2 sums the cross-entropy over
every target, so a domain's share of the gradient is its share of the *targets*; with ``loss_per_sequence`` every
sequence weighs one, so it is the domain's share of the *sequences*, which the domain weights set. No model is
run. The last stdout line is one JSON object with the figures and the machine.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np
from _machine import machine_info

from gato.data.sampler import MixtureSampler
from gato.tokenizers.text import TextTokenizer


def shares(sampler: MixtureSampler, batches: int) -> dict[str, dict]:
    """Per domain: sequences, targets, targets per sequence, and the two loss shares, over ``batches``."""
    seqs = np.zeros(len(sampler.domains))
    targets = np.zeros(len(sampler.domains))
    for _ in range(batches):
        b = sampler.next_batch()
        per_row = b["loss_mask"][:, 1:].sum(1).numpy()  # targets of each sequence (tokens[t + 1] of eq. 2)
        for d, n in zip(b["domain"].tolist(), per_row):
            seqs[d] += 1
            targets[d] += n
    return {
        name: {
            "sequences": int(seqs[i]),
            "targets_per_sequence": round(float(targets[i] / max(seqs[i], 1)), 1),
            "share_per_target": round(float(targets[i] / targets.sum()), 4),
            "share_per_sequence": round(float(seqs[i] / seqs.sum()), 4),
        }
        for i, name in enumerate(sampler.domains)
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--data", default="demo/data", help="a folder of task directories with tokenizer/ (make demo's)")
    p.add_argument("--weights", nargs="*", default=["text=0.5", "vision=0.5"], help="DOMAIN=W (gato train's)")
    p.add_argument("--seq-len", type=int, default=512, help="window length (the demo's)")
    p.add_argument("--batches", type=int, default=200, help="batches of 8 drawn")
    args = p.parse_args()
    weights = {k: float(v) for k, v in (w.split("=", 1) for w in args.weights)}
    tok = TextTokenizer.load(Path(args.data) / "tokenizer")
    sampler = MixtureSampler(
        [args.data],
        seq_len=args.seq_len,
        batch_size=8,
        seed=0,
        text_tokenizer=tok,
        train=True,
        pack=True,
        obs_text_targets=False,
        domain_weights=weights,
    )
    rows = shares(sampler, args.batches)
    print(f"{'domain':10s} {'targets/seq':>11s} {'loss share, eq. 2':>18s} {'loss share, per sequence':>25s}")
    for d, r in rows.items():
        print(
            f"{d:10s} {r['targets_per_sequence']:11.1f} {100 * r['share_per_target']:17.1f}% "
            f"{100 * r['share_per_sequence']:24.1f}%"
        )
    out = {"bench": "loss_share", "seq_len": args.seq_len, "weights": weights, "batches": args.batches}
    print(json.dumps(out | {"domains": rows, "machine": machine_info()}))


if __name__ == "__main__":
    main()
