"""Training throughput of Gato's target-only output layer vs a plain decoder computing full logits.

Both models have the ``tiny`` preset's shape (blocks, width, heads, GEGLU FFN, tied 33,025-entry output) and
run fwd + bwd on CPU under ``--precision`` (default auto: bf16 autocast where the CPU runs bf16 natively, AMX or
AVX512-BF16, else fp32) on the same synthetic mixed batches: half control episodes (a 39-d
continuous observation with 4-d continuous actions, and a BabyAI-like 7x7x3 grid with one discrete action),
half text documents. Gato projects only the positions whose next token is a loss target (§2.3) to the
vocabulary; the plain decoder projects every position and takes the cross-entropy over all of them.

    .venv/bin/python bench/train_throughput.py [--preset tiny] [--batch-size 8] [--seq-len 1024] [--seconds 50]

``--live-vocab N`` (default 8,000) also times Gato whose output leaves out the text ids past a tokenizer of
``N`` pieces (``config.text_vocab_size``, what ``gato train --live-vocab`` sets); the batches' text is drawn
from those ``N`` pieces for every model, so the three see the same tokens.

Tokens/s use the median step time; steps of the two models alternate so that load from other processes
on a shared machine affects both alike. The last stdout line is one JSON object with the figures and
machine info.

MFU (model FLOPs utilization) is the trunk's FLOPs per second divided by the best matmul rate in that
precision measured in the same run (``_machine.matmul_peak_gflops``). Trunk FLOPs per token, fwd + bwd, follow the PaLM
appendix B count: ``6 N + 12 L H Q T`` with N the transformer blocks' parameters (embeddings, patch stem
and output projection excluded), L layers, H heads of size Q, T the sequence length.
"""

from __future__ import annotations

import argparse
import json
import time

import gymnasium as gym
import numpy as np
import torch
import torch.nn as nn
import torch.nn.functional as F
from _machine import bench_precision, machine_info, matmul_peak_gflops

from gato.model import GatoModel, get_preset
from gato.model.modeling_gato import Block
from gato.tokenizers import TimestepSpec, TokenSequence, collate
from gato.tokenizers.constants import KIND_TEXT

CONTROL = TimestepSpec(gym.spaces.Box(-np.inf, np.inf, (39,), np.float32), gym.spaces.Box(-1, 1, (4,), np.float32))
GRID = TimestepSpec(
    gym.spaces.Dict({"image": gym.spaces.Box(0, 10, (7, 7, 3), np.uint8), "direction": gym.spaces.Discrete(4)}),
    gym.spaces.Discrete(7),
)


def make_batch(rng: np.random.Generator, batch_size: int, seq_len: int, text_ids: int = 32000) -> dict:
    """Mixed rows; text pieces drawn from ``[0, text_ids)`` (a tokenizer of that size)."""
    seqs = []
    for row in range(batch_size):
        kind = row % 4  # rows: continuous control, text, grid control, text
        if kind == 0:
            t = seq_len // 44 + 1
            obs = rng.normal(size=(t, 39)).astype(np.float32)
            seq = CONTROL.tokenize_episode(obs, np.tanh(obs[:, :4]))
        elif kind == 2:
            t = seq_len // 152 + 1
            grid = {"image": rng.integers(0, 11, (t, 7, 7, 3)).astype(np.uint8), "direction": rng.integers(0, 4, t)}
            seq = GRID.tokenize_episode(grid, rng.integers(0, 7, t))
        else:
            seq = TokenSequence.from_tokens(rng.integers(0, text_ids, seq_len), kind=KIND_TEXT, loss=True)
        seqs.append(seq[:seq_len])
    return collate(seqs, seq_len, train=True, rng=rng)


class PlainDecoder(nn.Module):
    """The same trunk as Gato (token embedding, pre-norm GEGLU blocks, tied output), full logits."""

    def __init__(self, config):
        super().__init__()
        self.wte = nn.Embedding(config.vocab_size, config.d_model)
        nn.init.normal_(self.wte.weight, 0.0, 0.02)
        self.blocks = nn.ModuleList([Block(config) for _ in range(config.n_layer)])
        self.ln_f = nn.LayerNorm(config.d_model)

    def forward(self, batch: dict) -> torch.Tensor:
        x = self.wte(batch["tokens"])  # (B, T, D)
        for block in self.blocks:
            x = block(x)
        logits = F.linear(self.ln_f(x), self.wte.weight)  # (B, T, V)
        targets = batch["tokens"][:, 1:]
        return F.cross_entropy(logits[:, :-1].flatten(0, 1).float(), targets.flatten())


def measure(fns: dict, batches, seconds: float, min_rounds: int = 3) -> dict[str, list[float]]:
    """Per-step seconds of each function, interleaved round by round (one step of each per round, after a
    warm-up step each) so that load from other processes on a shared machine hits both alike."""
    for fn in fns.values():
        fn(batches[0])
    times: dict[str, list[float]] = {name: [] for name in fns}
    start, rounds = time.perf_counter(), 0
    while rounds < min_rounds or time.perf_counter() - start < seconds:
        batch = batches[(rounds + 1) % len(batches)]
        for name, fn in fns.items():
            t0 = time.perf_counter()
            fn(batch)
            times[name].append(time.perf_counter() - t0)
        rounds += 1
    return times


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--preset", default="tiny")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--seq-len", type=int, default=1024)
    p.add_argument("--seconds", type=float, default=50.0, help="timed seconds, both models interleaved")
    p.add_argument("--threads", type=int, default=0, help="torch threads (0: default)")
    p.add_argument("--precision", default="auto", choices=("auto", "bf16", "fp32"))
    p.add_argument(
        "--compile", action="store_true", help="also time Gato with its blocks compiled (gato train --compile)"
    )
    p.add_argument(
        "--live-vocab",
        type=int,
        default=8000,
        help="also time Gato whose output covers this many text ids (config.text_vocab_size, gato train "
        "--live-vocab with a tokenizer of that size; the demo's has 8,000); the batches' text is drawn from "
        "that many pieces; 0: skip",
    )
    args = p.parse_args()
    precision, precision_why = bench_precision(args.precision, "cpu")
    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    text_ids = args.live_vocab or 32000
    batches = [make_batch(rng, args.batch_size, args.seq_len, text_ids) for _ in range(4)]
    config = get_preset(args.preset, stochastic_depth=0.0)
    gato, plain = GatoModel(config).train(), PlainDecoder(config).train()

    def step(model, loss_of):
        def run(batch):
            with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
                loss = loss_of(model, batch)
            loss.backward()
            model.zero_grad(set_to_none=True)

        return run

    runs = {"gato": step(gato, lambda m, b: m(b).loss), "plain": step(plain, lambda m, b: m(b))}
    if args.live_vocab:  # the same weights, the output narrowed to the tokenizer's text ids
        live = GatoModel(config.replace(text_vocab_size=args.live_vocab)).train()
        live.load_state_dict(gato.state_dict())
        runs["gato_live_vocab"] = step(live, lambda m, b: m(b).loss)
    compile_s = None
    if args.compile:
        import copy

        compiled = copy.deepcopy(gato)
        for block in compiled.blocks:
            block.compile(dynamic=False)
        runs["gato_compiled"] = step(compiled, lambda m, b: m(b).loss)
        t0 = time.perf_counter()
        runs["gato_compiled"](batches[0])  # the compilation, outside the timed steps
        compile_s = time.perf_counter() - t0
        if args.live_vocab:  # both: what gato train --compile runs on a CPU preset
            live_compiled = copy.deepcopy(live)
            for block in live_compiled.blocks:
                block.compile(dynamic=False)
            runs["gato_live_vocab_compiled"] = step(live_compiled, lambda m, b: m(b).loss)
            runs["gato_live_vocab_compiled"](batches[0])
    times = measure(runs, batches, args.seconds)
    gato_s, plain_s = float(np.median(times["gato"])), float(np.median(times["plain"]))
    tokens = args.batch_size * args.seq_len
    trunk_params = sum(p.numel() for p in gato.blocks.parameters())
    flops_per_token = 6 * trunk_params + 12 * config.n_layer * config.n_head * config.head_dim * args.seq_len
    peak = matmul_peak_gflops("bfloat16" if precision == "bf16" else "float32")
    mfu = flops_per_token * tokens / gato_s / (peak * 1e9)
    target_frac = float(np.mean([b["loss_mask"][:, 1:].float().mean() for b in batches]))
    result = {
        "bench": "train_throughput",
        "preset": args.preset,
        "params": gato.num_parameters(),
        "batch_size": args.batch_size,
        "seq_len": args.seq_len,
        "precision": precision,
        "precision_reason": precision_why,
        "target_fraction": round(target_frac, 4),
        "gato_tokens_per_s": round(tokens / gato_s, 1),
        "plain_full_logits_tokens_per_s": round(tokens / plain_s, 1),
        "speedup": round(plain_s / gato_s, 3),
        "trunk_params": trunk_params,
        "trunk_flops_per_token": flops_per_token,
        f"{precision}_matmul_peak_gflops": round(peak, 1),
        "mfu": round(mfu, 4),
        "timed_steps": len(times["gato"]),
    }

    def rate(run: str, ratio: str) -> dict:  # tokens/s of a timed run and its speedup over eager gato
        run_s = float(np.median(times[run]))
        return {f"{run}_tokens_per_s": round(tokens / run_s, 1), ratio: round(gato_s / run_s, 3)}

    if args.live_vocab:
        result["live_vocab_text_ids"] = args.live_vocab
        result.update(rate("gato_live_vocab", "live_vocab_speedup"))
    if args.compile:
        result.update(rate("gato_compiled", "compile_speedup"))
        result["compile_seconds"] = round(compile_s, 1)
        if args.live_vocab:
            result.update(rate("gato_live_vocab_compiled", "live_vocab_compiled_speedup"))
    result |= {
        "step_seconds": {k: [round(x, 3) for x in v] for k, v in times.items()},
        "machine": machine_info(),
    }
    print(
        f"{args.preset} fwd+bwd {precision}, batch {args.batch_size} x {args.seq_len}, {target_frac:.0%} targets: "
        f"gato (target-only logits) {result['gato_tokens_per_s']:.0f} tok/s, plain full-logits decoder "
        f"{result['plain_full_logits_tokens_per_s']:.0f} tok/s, ratio {result['speedup']:.2f}x"
    )
    print(
        f"MFU {mfu:.1%}: trunk {flops_per_token * tokens / gato_s / 1e9:.1f} GFLOP/s against a measured {precision} "
        f"matmul peak of {peak:.0f} GFLOP/s"
    )
    if args.live_vocab:
        print(
            f"output over {args.live_vocab:,} text ids (config.text_vocab_size): "
            f"{result['gato_live_vocab_tokens_per_s']:.0f} tok/s, {result['live_vocab_speedup']:.2f}x all 32,000"
        )
    if args.compile:
        print(
            f"compiled blocks: {result['gato_compiled_tokens_per_s']:.0f} tok/s, "
            f"{result['compile_speedup']:.2f}x eager "
            f"(compilation {compile_s:.0f} s, once per process)"
        )
        if args.live_vocab:
            print(
                f"compiled blocks and {args.live_vocab:,} text ids: "
                f"{result['gato_live_vocab_compiled_tokens_per_s']:.0f} tok/s, "
                f"{result['live_vocab_compiled_speedup']:.2f}x eager over all 32,000"
            )
    print(json.dumps(result))


if __name__ == "__main__":
    main()
