"""TokenSequence: a tokenized episode, document or image-text sequence, and batch collation (appendix B).

A sequence is a set of parallel per-token arrays (see ``docs/design.md``); slicing keeps them consistent so
random L-token windows (§2.3) keep their training-time positions. :func:`collate` pads windows to a fixed
length and builds the batch dict the model consumes.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np

from gato.tokenizers.constants import (
    KIND_CONTINUOUS,
    KIND_DISCRETE,
    KIND_IMAGE,
    PATCH_CHANNELS,
    PATCH_SIZE,
    SHARED_POSITION,
)
from gato.tokenizers.images import normalize_patches, select_positions

_PER_TOKEN = ("tokens", "kind", "is_action", "loss_mask", "obs_pos", "timestep", "patch_rows", "patch_cols")


@dataclass
class TokenSequence:
    tokens: np.ndarray  # (N,) int32
    kind: np.ndarray  # (N,) uint8
    is_action: np.ndarray  # (N,) bool
    loss_mask: np.ndarray  # (N,) bool
    obs_pos: np.ndarray  # (N,) int16
    timestep: np.ndarray  # (N,) int32
    patch_rows: np.ndarray  # (N, 2) int16
    patch_cols: np.ndarray  # (N, 2) int16
    patch_index: np.ndarray  # (N,) int32, -1 for non-image tokens
    patches: np.ndarray  # (P, 16, 16, 3) uint8

    def __len__(self) -> int:
        return int(self.tokens.shape[0])

    def __post_init__(self) -> None:
        n = self.tokens.shape[0]
        for f in (*_PER_TOKEN, "patch_index"):
            if getattr(self, f).shape[0] != n:
                raise ValueError(f"TokenSequence.{f} has length {getattr(self, f).shape[0]}, expected {n}")

    @classmethod
    def empty(cls) -> TokenSequence:
        return cls.from_tokens(np.zeros(0, np.int32), kind=0)

    @classmethod
    def from_tokens(
        cls, tokens: np.ndarray, *, kind: int, loss: bool = False, obs_pos=None, is_action: bool = False
    ) -> TokenSequence:
        """A run of id tokens of one modality (text, discrete, continuous or separator)."""
        n = len(tokens)
        pos = np.full(n, SHARED_POSITION, np.int16) if obs_pos is None else np.asarray(obs_pos, np.int16)
        return cls(
            tokens=np.asarray(tokens, np.int32),
            kind=np.full(n, kind, np.uint8),
            is_action=np.full(n, is_action, bool),
            loss_mask=np.full(n, loss, bool),
            obs_pos=pos,
            timestep=np.full(n, -1, np.int32),
            patch_rows=np.tile(np.array([0, 1], np.int16), (n, 1)),
            patch_cols=np.tile(np.array([0, 1], np.int16), (n, 1)),
            patch_index=np.full(n, -1, np.int32),
            patches=np.zeros((0, PATCH_SIZE, PATCH_SIZE, PATCH_CHANNELS), np.uint8),
        )

    def __getitem__(self, sl: slice) -> TokenSequence:
        if not isinstance(sl, slice) or sl.step not in (None, 1):
            raise TypeError("TokenSequence supports contiguous slices only")
        idx = self.patch_index[sl]
        used = idx[idx >= 0]
        if used.size:
            first = int(used.min())
            new_idx = np.where(idx >= 0, idx - first, -1).astype(np.int32)
            patches = self.patches[first : int(used.max()) + 1]
        else:
            new_idx, patches = idx.copy(), self.patches[:0]
        return TokenSequence(**{f: getattr(self, f)[sl] for f in _PER_TOKEN}, patch_index=new_idx, patches=patches)

    @staticmethod
    def concat(seqs: list[TokenSequence]) -> TokenSequence:
        """Concatenate sequences, re-basing patch indices."""
        seqs = [s for s in seqs if len(s)] or [TokenSequence.empty()]
        offsets = np.cumsum([0] + [s.patches.shape[0] for s in seqs[:-1]])
        idx = [np.where(s.patch_index >= 0, s.patch_index + o, -1) for s, o in zip(seqs, offsets)]
        return TokenSequence(
            **{f: np.concatenate([getattr(s, f) for s in seqs]) for f in _PER_TOKEN},
            patch_index=np.concatenate(idx).astype(np.int32),
            patches=np.concatenate([s.patches for s in seqs]),
        )

    def with_timestep_offset(self, offset: int) -> TokenSequence:
        ts = np.where(self.timestep >= 0, self.timestep + offset, -1).astype(np.int32)
        return TokenSequence(
            **{f.name: getattr(self, f.name) for f in fields(self) if f.name != "timestep"}, timestep=ts
        )


def summarized(kind, is_action):
    """Which tokens a ``config.summary_only`` model reads through their timestep's separator summary alone: the
    discrete and continuous observation tokens. ``kind`` and ``is_action`` are numpy arrays or torch tensors of
    one shape; the mask is of the same type."""
    return ((kind == KIND_DISCRETE) | (kind == KIND_CONTINUOUS)) & ~is_action


def trunk_mask(seq: TokenSequence) -> np.ndarray:
    """(N,) bool: the tokens of ``seq`` that a ``config.summary_only`` model's transformer sees (all but
    :func:`summarized`)."""
    return ~summarized(seq.kind, seq.is_action)


def trunk_tokens(seq: TokenSequence) -> int:
    """How many tokens of ``seq`` a ``config.summary_only`` model's transformer sees (:func:`trunk_mask`)."""
    return int(trunk_mask(seq).sum())


def window_size(summary_only: bool):
    """The function that counts a sequence's tokens as a model's window does: :func:`trunk_tokens` for a
    ``config.summary_only`` model, ``len`` otherwise."""
    return trunk_tokens if summary_only else len


def collate(seqs: list[TokenSequence], seq_len: int, *, train: bool, rng: np.random.Generator | None = None) -> dict:
    """Pad (at the end) or reject sequences into a batch dict of torch tensors (``docs/design.md``).

    Sequences longer than ``seq_len`` are an error: windowing is the sampler's job. Patch positions are
    sampled from their intervals when ``train`` and set to the interval mean otherwise (appendix C.3).
    """
    if not seqs:
        raise ValueError("collate: empty list of sequences")
    for i, s in enumerate(seqs):
        if len(s) > seq_len:
            raise ValueError(f"collate: sequence {i} has {len(s)} tokens > seq_len={seq_len}")
    return fill_batch(seqs, seq_len, [0] * len(seqs), train=train, rng=rng)


def fill_batch(
    seqs: list,
    seq_len: int,
    starts: list[int],
    *,
    train: bool,
    rng: np.random.Generator | None = None,
    pad_kind: int = 0,
) -> dict:
    """The batch dict of :func:`collate` with row ``i``'s tokens at columns ``[starts[i], starts[i] + len)``
    and padding everywhere else: id 0 of kind ``pad_kind``, no loss, the shared position. ``seqs[i]`` is a
    :class:`TokenSequence`, a list of them (written one after another, as their concatenation) or None (an empty
    row). Rows are written in place, so deployment batches build neither padding nor concatenated sequences."""
    import torch

    b = len(seqs)
    tokens = np.zeros((b, seq_len), np.int64)
    kind = np.full((b, seq_len), pad_kind, np.int64)
    is_action = np.zeros((b, seq_len), bool)
    loss_mask = np.zeros((b, seq_len), bool)
    valid = np.zeros((b, seq_len), bool)
    obs_pos = np.full((b, seq_len), SHARED_POSITION, np.int64)
    rows = np.zeros((b, seq_len, 2), np.int64)
    cols = np.zeros((b, seq_len, 2), np.int64)
    rows[..., 1] = cols[..., 1] = 1
    patches = []
    for i, (row, a) in enumerate(zip(seqs, starts)):
        for s in () if row is None else (row,) if isinstance(row, TokenSequence) else row:
            if not len(s):
                continue
            e = a + len(s)
            tokens[i, a:e], kind[i, a:e], is_action[i, a:e] = s.tokens, s.kind, s.is_action
            loss_mask[i, a:e], obs_pos[i, a:e], valid[i, a:e] = s.loss_mask, s.obs_pos, True
            rows[i, a:e], cols[i, a:e] = s.patch_rows, s.patch_cols
            img = s.patch_index[s.patch_index >= 0]
            if img.size:
                patches.append(s.patches[img])
            a = e
    is_image = kind == KIND_IMAGE
    if patches or train:  # training draws positions for every batch, so its rng stream is independent of images
        rng = rng if rng is not None else np.random.default_rng()
        pr = np.where(is_image, select_positions(rows, train=train, rng=rng), 0)
        pc = np.where(is_image, select_positions(cols, train=train, rng=rng), 0)
    else:
        pr = pc = np.zeros((b, seq_len), np.int64)
    if patches:
        pix = normalize_patches(np.concatenate(patches)).transpose(0, 3, 1, 2)  # (P, C, 16, 16)
    else:
        pix = np.zeros((0, PATCH_CHANNELS, PATCH_SIZE, PATCH_SIZE), np.float32)
    return {
        "tokens": torch.from_numpy(tokens),
        "loss_mask": torch.from_numpy(loss_mask),
        "kind": torch.from_numpy(kind),
        "is_action": torch.from_numpy(is_action),
        "obs_pos": torch.from_numpy(obs_pos),
        "is_image": torch.from_numpy(is_image),
        "patches": torch.from_numpy(np.ascontiguousarray(pix)),
        "patch_row": torch.from_numpy(pr),
        "patch_col": torch.from_numpy(pc),
        "valid": torch.from_numpy(valid),
    }
