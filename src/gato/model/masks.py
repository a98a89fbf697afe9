"""Attention masks of training rows (the model's no-cache forward): a context limited to the last N timesteps,
the training twin of ``gato eval --history-steps`` (``docs/design.md``, "The same context in training")."""

from __future__ import annotations

import torch


def timestep_index(is_action: torch.Tensor) -> torch.Tensor:
    """(B, T) index of each token's timestep in its row: a timestep starts at a non-action token that follows an
    action token (§2.1: observation tokens, the separator, then the action's tokens). Rows without actions (text,
    images) are one timestep."""
    starts = ~is_action[:, 1:] & is_action[:, :-1]  # (B, T-1)
    return torch.cat([starts.new_zeros(starts.shape[0], 1, dtype=torch.long), starts.long().cumsum(1)], 1)


def history_mask(is_action: torch.Tensor, history: torch.Tensor) -> torch.Tensor:
    """(B, 1, T, T) attention mask (True: attend) of training rows whose context keeps at most ``history[b]``
    (B,) past timesteps: causal, and a token of timestep k sees only timesteps k - history[b] .. k. The training
    twin of ``gato eval --history-steps``: with 0, an action is predicted from its own timestep alone, as a
    deployment context that holds the current observation only does. Every query sees itself, so no row is
    empty."""
    step = timestep_index(is_action)  # (B, T)
    t = step.shape[1]
    first = step - history.to(step.device)[:, None]  # (B, T): the oldest timestep each query may see
    causal = torch.ones(t, t, dtype=torch.bool, device=step.device).tril()
    return (causal & (step[:, None, :] >= first[:, :, None])).unsqueeze(1)  # no (B, T, T) integer tensor
