"""``gato train --compile``: each transformer block compiled in place with ``torch.compile``, or eager on failure.

Training batches have one shape (``batch_size x seq_len``), so every block compiles once (``dynamic=False``).
The compilation is paid up front, on a dummy forward and backward of that shape, for two reasons: the training
clock (``--schedule time``) then measures training only, and a machine where compilation cannot run (no C++
compiler, an unsupported backend) is found before the first real step, warned about, and trained eager. The
dummy pass runs under ``torch.random.fork_rng`` and its gradients are dropped, so a compiled run draws the same
random numbers as an eager one and a resumed run repeats the uninterrupted one.
"""

from __future__ import annotations

import time
import warnings

import torch

from gato.model.masks import history_mask
from gato.model.modeling_gato import GatoModel, rotary_tables


def compile_blocks(model: GatoModel, batch_size: int, seq_len: int, autocast, masked: bool = False) -> float | None:
    """Compile ``model``'s blocks in place and warm them up on a (batch_size, seq_len) dummy batch under
    ``autocast`` (a context manager), with an attention mask where the batches bring one (``masked``: the
    sampler's ``history_steps``), so no step compiles again. Returns the seconds the compilation took, or
    ``None`` (with a warning and every block eager again) if it failed."""
    cfg, device = model.config, next(model.parameters()).device
    blocks = list(model.blocks)
    t0, was_training = time.perf_counter(), model.training
    try:
        for block in blocks:
            block.compile(dynamic=False)
        with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
            x = torch.zeros(batch_size, seq_len, cfg.d_model, device=device, requires_grad=True)  # (B, T, D)
            rot = None
            if cfg.rope:
                pos = torch.arange(seq_len, device=device).expand(batch_size, seq_len)
                rot = rotary_tables(pos, cfg.head_dim, cfg.rope_base)
            mask = None
            if masked:  # what the model builds for a real batch: one timestep a row, every row unlimited
                no_action = torch.zeros(batch_size, seq_len, dtype=torch.bool, device=device)
                mask = history_mask(no_action, torch.full((batch_size,), seq_len, device=device))  # (B, 1, T, T)
            model.train()
            with autocast:
                h = x
                for i, block in enumerate(blocks):
                    h = block(h, None, i, mask, rot)
            h.float().sum().backward()
    except Exception as e:  # noqa: BLE001 - any backend failure means: train eager
        for block in blocks:
            block._compiled_call_impl = None  # what nn.Module.compile set: calls go to forward again
        torch._dynamo.reset()
        first = (str(e).strip().splitlines() or [type(e).__name__])[0][:300]
        warnings.warn(f"--compile: compilation failed ({type(e).__name__}: {first}); training eager", stacklevel=2)
        return None
    finally:
        model.train(was_training)
        for p in model.parameters():
            p.grad = None
    return time.perf_counter() - t0
