"""Optimizers and learning-rate schedules (paper appendix D pretraining, appendix E fine-tuning).

Pretraining: AdamW (beta 0.9 / 0.95, eps 1e-8, weight decay 0.1), linear warm-up from 1e-7 to the maximum
learning rate, then cosine decay to a tenth of it. Weight decay applies to linear / convolution weights and
the shared token embedding, never to norms, biases or the position tables.
Fine-tuning: Adam with the same betas and epsilon at a constant learning rate (1e-5).
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn

WARMUP_START_LR = 1e-7
_NO_DECAY_MODULES = ("embed.obs_pos.", "embed.patch_row.", "embed.patch_col.", "embed.value_dir.", "embed.kind_emb.")


def param_groups(model: nn.Module, weight_decay: float) -> list[dict]:
    """Two groups: decayed matrices (ndim >= 2, not position tables) and everything else."""
    decay, no_decay = [], []
    for name, p in model.named_parameters():
        if not p.requires_grad:
            continue
        clean = name.replace("module.", "").replace("_orig_mod.", "")
        if p.ndim >= 2 and not clean.startswith(_NO_DECAY_MODULES):
            decay.append(p)
        else:
            no_decay.append(p)
    return [
        {"params": decay, "weight_decay": weight_decay},
        {"params": no_decay, "weight_decay": 0.0},
    ]


def build_optimizer(
    model: nn.Module,
    *,
    finetune: bool,
    lr: float,
    weight_decay: float,
    betas=(0.9, 0.95),
    eps: float = 1e-8,
) -> torch.optim.Optimizer:
    """AdamW for pretraining (appendix D), plain Adam for fine-tuning (appendix E). Where every parameter is a
    plain tensor on CPU or CUDA (not FSDP's sharded DTensors) they run fused: one kernel over every parameter
    instead of a loop of small ops per tensor (the same update up to rounding)."""
    kw = {"fused": True} if _fusable(model) else {}
    if finetune:
        return torch.optim.Adam(model.parameters(), lr=lr, betas=betas, eps=eps, **kw)
    return torch.optim.AdamW(param_groups(model, weight_decay), lr=lr, betas=betas, eps=eps, **kw)


def lr_at(
    step: int, *, max_lr: float, warmup_steps: int, decay_steps: int, min_lr_ratio: float, constant: bool
) -> float:
    """Learning rate of the update taken at 0-based ``step``.

    Warm-up: linear from 1e-7 (step 0) to ``max_lr`` (step ``warmup_steps``); then cosine from ``max_lr`` to
    ``max_lr * min_lr_ratio`` at ``decay_steps``, constant afterwards. ``constant``: ``max_lr`` always.
    """
    if constant:
        return max_lr
    if step < warmup_steps:
        return warmup_lr(step / warmup_steps, max_lr)
    span = max(decay_steps - warmup_steps, 1)
    progress = min((step - warmup_steps) / span, 1.0)
    floor = max_lr * min_lr_ratio
    return floor + 0.5 * (max_lr - floor) * (1.0 + math.cos(math.pi * progress))


def warmup_lr(ramp: float, max_lr: float) -> float:
    """The linear warm-up from 1e-7 to ``max_lr`` at ``ramp`` in [0, 1] (steps, or the time schedule's time)."""
    return WARMUP_START_LR + (max_lr - WARMUP_START_LR) * ramp


def lr_at_fraction(fraction: float, *, max_lr: float, min_lr_ratio: float, constant: bool, **_unused) -> float:
    """The cosine of :func:`lr_at` after warm-up, at ``fraction`` in [0, 1] of the decay (clamped): the
    time-based schedule passes the fraction of the training-time budget spent since warm-up ended."""
    if constant:
        return max_lr
    floor = max_lr * min_lr_ratio
    return floor + 0.5 * (max_lr - floor) * (1.0 + math.cos(math.pi * min(max(fraction, 0.0), 1.0)))


def set_lr(optimizer: torch.optim.Optimizer, lr: float) -> None:
    for group in optimizer.param_groups:
        group["lr"] = lr


def _fusable(model: nn.Module) -> bool:
    from torch.distributed.tensor import DTensor

    return all(p.device.type in ("cpu", "cuda") and not isinstance(p, DTensor) for p in model.parameters())
