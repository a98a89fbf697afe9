"""First-layer attention maps over image patches (paper §5.6, appendix H).

Appendix H: "we retrieved the cross-attention logits, a tensor with dimension (H, T, T) [...]. To render the
attention for a particular timestep, we took the sub-matrix that corresponds to that timestep. We then
applied a softmax over the rows of this matrix [...]. we excluded the diagonal by setting it to negative
infinity before softmax. To measure the importance of each patch, we averaged the attention weights over the
corresponding column [...] the mean was only considered over the sub-column below the diagonal."

:func:`layer0_logits` recomputes the first block's pre-softmax scores ``q k^T / sqrt(d_head)`` from the
model's own modules (``blocks[0].ln1`` then ``blocks[0].attn.qkv``, split as in
:class:`~gato.model.modeling_gato.CausalSelfAttention`); the model is not modified. At layer 0 the score of
tokens i and j depends only on those two tokens' embeddings and, with rotary positions (``config.rope``), on
their distance ``i - j``; a timestep's sub-matrix is therefore computed from that timestep's tokens alone.

:func:`patch_importance` is the sub-matrix rule: entries on and above the diagonal are set to -inf (the
causal mask plus the excluded diagonal), rows are softmax-normalized (the first row has no earlier token and
is all zero), and column ``j``'s importance is the mean of its entries in rows ``i > j``. The last token has
no row below it; its importance is NaN.

A *unit* is a timestep of agent data (tokens of equal ``timestep``) or, in vision-language data, an image
and the text that follows it up to the next image. Maps are drawn for the unit's first image (a contiguous
run of image tokens in raster order).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from gato.tokenizers.constants import KIND_IMAGE, PATCH_SIZE


def layer0_logits(model, batch: dict):
    """``(B, H, T, T)`` first-layer attention scores (before masking and softmax) of a collated batch."""
    import torch

    from gato.model.modeling_gato import apply_rotary, rotary_tables

    attn = model.blocks[0].attn
    with torch.no_grad():
        x = model.embed(batch)  # (B, T, D); dropout is off in eval mode
        h = model.blocks[0].ln1(x)
        b, t, _ = h.shape
        q, k, _ = attn.qkv(h).view(b, t, 3, attn.n_head, attn.head_dim).permute(2, 0, 3, 1, 4)  # (B, H, T, dh)
        if model.config.rope:  # as GatoModel.forward does for a batch without a cache
            rot = rotary_tables(torch.arange(t).expand(b, t), attn.head_dim, model.config.rope_base)
            q, k = apply_rotary(q, *rot), apply_rotary(k, *rot)
        return (q @ k.transpose(-1, -2)) / math.sqrt(attn.head_dim)  # (B, H, T, T)


def patch_importance(logits) -> np.ndarray:
    """Appendix H on a ``(H, n, n)`` (or ``(n, n)``) score sub-matrix: ``(H, n)`` (or ``(n,)``) column means
    below the diagonal of the row-softmax with the diagonal and everything above it excluded."""
    s = np.asarray(logits, np.float64)
    squeeze = s.ndim == 2
    if squeeze:
        s = s[None]
    if s.ndim != 3 or s.shape[1] != s.shape[2]:
        raise ValueError(f"expected an (H, n, n) or (n, n) score matrix, got shape {np.shape(logits)}")
    n = s.shape[-1]
    below = np.tril(np.ones((n, n), bool), k=-1)  # i > j
    masked = np.where(below, s, -np.inf)
    peak = np.max(masked, axis=-1, keepdims=True)
    e = np.where(below, np.exp(masked - np.where(np.isfinite(peak), peak, 0.0)), 0.0)
    z = e.sum(-1, keepdims=True)
    a = np.divide(e, z, out=np.zeros_like(e), where=z > 0)  # row 0 has no earlier token: all zero
    counts = below.sum(0)  # rows below each column: n - 1 - j
    with np.errstate(invalid="ignore", divide="ignore"):
        out = a.sum(-2) / counts
    out[..., counts == 0] = np.nan
    return out[0] if squeeze else out


def attention_units(seq) -> list[tuple[int, int]]:
    """``[(start, end)]`` of the units of ``seq`` (module docstring) that contain image tokens."""
    n = len(seq)
    if n == 0:
        return []
    ts, kind, pos = seq.timestep, seq.kind, seq.obs_pos
    agent = ts >= 0
    starts = [0]
    for i in range(1, n):
        new_timestep = agent[i] and (not agent[i - 1] or ts[i] != ts[i - 1])
        new_image = not agent[i] and kind[i] == KIND_IMAGE and (kind[i - 1] != KIND_IMAGE or pos[i] == 0)
        if new_timestep or new_image or agent[i] != agent[i - 1]:
            starts.append(i)
    bounds = list(zip(starts, starts[1:] + [n]))
    return [(a, b) for a, b in bounds if np.any(kind[a:b] == KIND_IMAGE)]


def first_image_run(kind: np.ndarray) -> tuple[int, int]:
    """``(start, end)`` offsets of the first contiguous run of image tokens."""
    img = np.flatnonzero(kind == KIND_IMAGE)
    if img.size == 0:
        raise ValueError("no image tokens")
    a = int(img[0])
    breaks = np.flatnonzero(np.diff(img) != 1)
    return a, int(img[breaks[0]] + 1) if breaks.size else int(img[-1] + 1)


@dataclass
class UnitMap:
    """Attention of one unit: its offsets in the sequence, the frame, and per-head ``(rows, cols)`` maps."""

    start: int
    end: int
    frame: np.ndarray  # (rows * 16, cols * 16, 3) uint8, the image as tokenized (padding included)
    maps: np.ndarray  # (H, rows, cols) patch importance
    grid: tuple[int, int]


def unit_map(model, seq, start: int, end: int) -> UnitMap:
    """Per-head patch importance of the first image of ``seq[start:end]``."""
    from gato.tokenizers.sequence import collate

    unit = seq[start:end]
    a, b = first_image_run(unit.kind)
    rows = len(np.unique(unit.patch_rows[a:b, 0]))
    if (b - a) % rows:
        raise ValueError(f"image of {b - a} patches does not fill a {rows}-row grid")
    cols = (b - a) // rows
    batch = collate([unit], len(unit), train=False)
    importance = patch_importance(layer0_logits(model, batch)[0].float().numpy())  # (H, n)
    maps = importance[:, a:b].reshape(-1, rows, cols)
    patches = unit.patches[unit.patch_index[a:b]]  # (P, 16, 16, 3)
    p = PATCH_SIZE
    frame = patches.reshape(rows, cols, p, p, 3).transpose(0, 2, 1, 3, 4).reshape(rows * p, cols * p, 3)
    return UnitMap(start, end, frame, maps, (rows, cols))


def sequence_maps(model, seq, *, units: int = 4, first_unit: int = 0) -> list[UnitMap]:
    """Maps of ``units`` consecutive image-bearing units of ``seq`` starting at ``first_unit`` (a time-lapse)."""
    found = attention_units(seq)
    if not found:
        raise ValueError("the sequence has no image tokens: attention maps need image observations")
    if not 0 <= first_unit < len(found):
        raise ValueError(f"first_unit={first_unit} outside [0, {len(found)}) image-bearing units")
    model.eval()
    return [unit_map(model, seq, a, b) for a, b in found[first_unit : first_unit + units]]


def plot_maps(maps: list[UnitMap], path, *, heads=None, title: str = "") -> None:
    """Rows: units (time); columns: the frame, then one overlay per head (each map scaled to its own range)."""
    from gato.utils.plotting import save, subplots

    n_head = maps[0].maps.shape[0]
    heads = list(range(n_head)) if heads is None else list(heads)
    bad = [h for h in heads if not 0 <= h < n_head]
    if bad:
        raise ValueError(f"heads {bad} outside [0, {n_head})")
    fig, axes = subplots(len(maps), len(heads) + 1, figsize=(1.9 * (len(heads) + 1), 1.9 * len(maps)), squeeze=False)
    for r, m in enumerate(maps):
        axes[r, 0].imshow(m.frame)
        axes[r, 0].set_ylabel(f"tokens {m.start}-{m.end}", fontsize=7)
        for c, h in enumerate(heads, start=1):
            g = np.nan_to_num(m.maps[h], nan=0.0)
            lo, hi = float(g.min()), float(g.max())
            g = (g - lo) / (hi - lo) if hi > lo else np.zeros_like(g)
            heat = np.kron(g, np.ones((PATCH_SIZE, PATCH_SIZE)))
            axes[r, c].imshow(m.frame)
            axes[r, c].imshow(heat, cmap="inferno", alpha=0.6, vmin=0, vmax=1)
            if r == 0:
                axes[r, c].set_title(f"head {h}", fontsize=8)
    for ax in axes.flat:
        ax.set_xticks([])
        ax.set_yticks([])
    fig.suptitle(title or "layer-0 attention over image patches (appendix H)", fontsize=9)
    save(fig, path, dpi=110)
