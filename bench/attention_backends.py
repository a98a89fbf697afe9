"""Which attention kernel trains fastest at the CPU presets' shapes: the backends of
``F.scaled_dot_product_attention`` (what ``modeling_gato.Attention`` calls, causal) against attention written
out as matmuls and a softmax, forward + backward, in one run.

The default shape is one layer of ``tiny`` in ``make demo``'s training step: 4 sequences x 4 heads x 512 tokens x
head dim 32. A layer's attention is a large share of that step on a 2-core CPU, so this bench says whether
swapping the kernel could buy training tokens.

    python bench/attention_backends.py [--batch 4 --heads 4 --seq-len 512 --head-dim 32] [--threads 2]
        [--precision auto|fp32|bf16] [--iters 30]

The last line is one JSON object: milliseconds per forward + backward for each kernel and each one's ratio to
the fastest.
"""

from __future__ import annotations

import argparse
import json
import time

import torch
import torch.nn.functional as F
from _machine import bench_precision, machine_info
from torch.nn.attention import SDPBackend, sdpa_kernel

KERNELS = ("sdpa_flash", "sdpa_math", "matmul_softmax")


def attention(kernel: str, q: torch.Tensor, k: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    """Causal attention (B, H, T, dh) -> (B, H, T, dh) by one of ``KERNELS``; all three compute the same."""
    if kernel == "matmul_softmax":
        t = q.shape[2]
        causal = torch.ones(t, t, dtype=torch.bool, device=q.device).tril()
        s = (q @ k.transpose(-1, -2)) * q.shape[-1] ** -0.5
        return s.masked_fill(~causal, float("-inf")).softmax(-1) @ v
    backend = {"sdpa_flash": SDPBackend.FLASH_ATTENTION, "sdpa_math": SDPBackend.MATH}[kernel]
    with sdpa_kernel(backend):
        return F.scaled_dot_product_attention(q, k, v, is_causal=True)


def _time(fn, iters: int) -> float:
    for _ in range(3):  # warm-up: kernel selection, allocator
        fn()
    t0 = time.perf_counter()
    for _ in range(iters):
        fn()
    return (time.perf_counter() - t0) / iters * 1000.0


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batch", type=int, default=4)
    ap.add_argument("--heads", type=int, default=4)
    ap.add_argument("--seq-len", type=int, default=512)
    ap.add_argument("--head-dim", type=int, default=32)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--iters", type=int, default=30)
    ap.add_argument("--precision", default="auto", choices=["auto", "fp32", "bf16"])
    args = ap.parse_args(argv)
    for name in ("batch", "heads", "seq_len", "head_dim", "threads", "iters"):
        if getattr(args, name) < 1:
            raise SystemExit(f"--{name.replace('_', '-')} {getattr(args, name)}: must be >= 1")
    torch.set_num_threads(args.threads)
    precision, _ = bench_precision(args.precision)
    dtype = torch.bfloat16 if precision == "bf16" else torch.float32
    shape = (args.batch, args.heads, args.seq_len, args.head_dim)
    torch.manual_seed(0)
    q, k, v = (torch.randn(shape, dtype=dtype, requires_grad=True) for _ in range(3))
    ms = {}
    for name in KERNELS:
        ms[name] = round(_time(lambda n=name: attention(n, q, k, v).sum().backward(), args.iters), 2)
        print(f"{name:>15}: {ms[name]:8.2f} ms per forward + backward", flush=True)
    best = min(ms, key=ms.get)
    out = {
        "bench": "attention_backends",
        "shape_bhtd": list(shape),
        "precision": precision,
        "ms_per_fwd_bwd": ms,
        "fastest": best,
        "ratio_to_fastest": {n: round(t / ms[best], 2) for n, t in ms.items()},
        "machine": machine_info(),
    }
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
