"""Action-token sampling restricted to each action dimension's valid id range (paper §2.4).

At deployment Gato samples an action "autoregressively one token at a time"; a token that decodes to no
action (a text id for a continuous dimension, a discrete value >= n) would be meaningless, so each token is
drawn from its dimension's range ``[lo, hi)`` of :meth:`gato.tokenizers.spec.TimestepSpec.action_token_ranges`.
The logits are first gathered into a window of width ``max(hi - lo)`` starting at ``lo``; window entries at or
beyond ``hi`` (and NaNs) are set to ``-inf``, then greedy decoding takes the argmax and sampling at temperature
``T`` adds Gumbel noise (``argmax(l / T + G)`` samples ``softmax(l / T)`` exactly). The returned id is ``lo`` plus
a window index below ``hi - lo``, so it lies in range by construction, even when every logit is ``-inf``.
Nothing is sampled from the whole vocabulary and clipped afterwards.

Greedy decoding of a *continuous* dimension (``decode`` on the rows ``continuous`` marks) may use another point
of the distribution over its 1024 ordered bins than the mode. The paper samples; at temperature 0 the mode of a
distribution that piles mass on the saturated bins ±1 and spreads the rest thinly over neighbouring bins picks
a saturated torque even when most of the mass lies elsewhere (measured on Pendulum in ``docs/design.md``).
``"median"`` takes the first bin whose cumulative probability reaches 1/2 (a point of the distribution that a
bimodal ±1 splits on the side holding more mass), ``"mean"`` the bin nearest the expected bin index.
"""

from __future__ import annotations

import torch

from gato.utils.decoding import DECODES


def _window(logits: torch.Tensor, lo: torch.Tensor, hi: torch.Tensor) -> torch.Tensor:
    """(..., V) logits -> (..., W) logits of ids ``lo + arange(W)``, ``-inf`` where the id is ``>= hi``."""
    v = logits.shape[-1]
    width = hi - lo
    bad = (width <= 0) | (lo < 0) | (hi > v)
    if bool(bad.any()):
        i = int(bad.reshape(-1).nonzero()[0])
        raise ValueError(
            f"invalid action token range: need 0 <= lo < hi <= {v}; got lo={int(lo.reshape(-1)[i])}, "
            f"hi={int(hi.reshape(-1)[i])}"
        )
    w = int(width.max())
    offs = torch.arange(w, device=logits.device)
    ids = (lo[..., None] + offs).clamp_max(v - 1)  # (..., W)
    win = logits.gather(-1, ids).float()
    win = torch.nan_to_num(win, nan=float("-inf"))
    return win.masked_fill(offs >= width[..., None], float("-inf"))


def sample_restricted(
    logits: torch.Tensor,
    lo,
    hi,
    *,
    temperature: float = 0.0,
    generators: list[torch.Generator | None] | None = None,
    decode: str = "mode",
    continuous=None,
) -> torch.Tensor:
    """Sample one id per row of ``logits`` (B, V) or (B, A, V) inside ``[lo, hi)``.

    ``lo``/``hi``: ints or integer tensors broadcastable to ``logits.shape[:-1]``. ``temperature == 0`` is
    greedy (ties go to the lowest id). ``generators``: one ``torch.Generator`` (or None: the global RNG) per
    batch row, so a row's samples do not depend on which other rows share the batch. ``decode`` (one of
    :data:`DECODES`, greedy only) applies to the rows where ``continuous`` (bools broadcastable like ``lo``) is
    True; other rows take the argmax. Returns int64 ids of shape ``logits.shape[:-1]``.
    """
    if temperature < 0:
        raise ValueError(f"temperature must be >= 0, got {temperature}")
    if decode not in DECODES:
        raise ValueError(f"decode={decode!r} must be one of {DECODES}")
    lead = logits.shape[:-1]
    lo_t = torch.as_tensor(lo, dtype=torch.long, device=logits.device).expand(lead)
    hi_t = torch.as_tensor(hi, dtype=torch.long, device=logits.device).expand(lead)
    win = _window(logits, lo_t, hi_t)  # (..., W)
    if temperature > 0:
        u = _uniform(win.shape, hi_t - lo_t, generators)
        u = u.to(win.device).clamp_min(torch.finfo(torch.float32).tiny)
        win = win / temperature - torch.log(-torch.log(u))  # Gumbel-max
    idx = win.argmax(-1)
    if temperature == 0 and decode != "mode" and continuous is not None:
        mask = torch.as_tensor(continuous, dtype=torch.bool, device=logits.device).expand(lead)
        if bool(mask.any()):
            idx = torch.where(mask, _point(win, decode).clamp_max(hi_t - lo_t - 1), idx)
    return lo_t + idx


def _point(win: torch.Tensor, decode: str) -> torch.Tensor:
    """The window index of the median or the mean of ``softmax(win)``."""
    p = torch.softmax(win, -1)
    if decode == "median":
        return (p.cumsum(-1) < 0.5).sum(-1)
    offs = torch.arange(win.shape[-1], device=win.device, dtype=p.dtype)
    return (p * offs).sum(-1).round().long()


def _uniform(shape: torch.Size, widths: torch.Tensor, generators: list[torch.Generator | None] | None) -> torch.Tensor:
    """U[0, 1) of ``shape`` (..., W). With ``generators``, row ``b`` (first dim) draws from ``generators[b]``
    exactly ``widths`` numbers per window, its own dimensions' range sizes in order, and the entries past them
    (``-inf`` logits) are 1/2: the draws, and the generator's state after them, do not depend on how wide another
    row's range is (a discrete row batched beside 1024 continuous bins draws what it draws alone)."""
    if generators is None:
        return torch.rand(shape)
    if len(generators) != shape[0]:
        raise ValueError(f"{len(generators)} generators for {shape[0]} rows")
    out = torch.full(shape, 0.5)
    flat, n = out.view(shape[0], -1, shape[-1]), widths.reshape(shape[0], -1).tolist()
    for b, g in enumerate(generators):
        for a, w in enumerate(n[b]):
            flat[b, a, :w] = torch.rand(w, generator=g)
    return out
