"""Gato's input embedding f(.; theta_e) of §2.2 (appendix C.2-C.3) and the additions beyond it.

Every addition is one ``GatoConfig`` flag away from the paper's reading and documented, with its measurement, in
``docs/design.md``: the value term of continuous tokens (``value_embedding``, ``value_octaves``), the lookup-free
continuous observation (``observation_lookup``), the per-timestep summary at the separator
(``timestep_summary``) and the modality row (``kind_embedding``).
"""

from __future__ import annotations

import math

import torch
import torch.nn as nn
import torch.nn.functional as F

from gato.model.configuration_gato import GatoConfig
from gato.tokenizers.constants import (
    CONTINUOUS_BINS,
    CONTINUOUS_OFFSET,
    KIND_CONTINUOUS,
    KIND_DISCRETE,
    KIND_NAMES,
    PATCH_CHANNELS,
    PATCH_SIZE,
    SEPARATOR_ID,
)
from gato.tokenizers.sequence import summarized

SUMMARY_VALUES = 16
"""Discrete values per local position that ``timestep_summary`` tells apart (a value ``v`` shares row ``v % 16``;
BabyAI's and Sokoban's grid values are all below it)."""
_EMBED_KEYS = ("tokens", "obs_pos", "is_image", "patches", "patch_row", "patch_col")


def _groups(channels: int) -> int:
    """GroupNorm groups: 32 as in appendix C.2, reduced to a divisor of ``channels`` when needed."""
    return math.gcd(32, channels)


class PatchEmbedding(nn.Module):
    """Image patch (3, 16, 16) -> D with one pre-activation ResNet v2 block (appendix C.2, figure 16).

    stem conv (kernel = stride = ``patch_stem``) -> [GroupNorm -> GELU -> conv3x3 -> GroupNorm -> GELU ->
    conv3x3] + identity -> GroupNorm -> GELU -> flatten -> linear to D. GroupNorm (32 groups) and GELU replace
    the original block's BatchNorm and ReLU, as in the paper.
    """

    def __init__(self, config: GatoConfig):
        super().__init__()
        c, g = config.patch_channels, _groups(config.patch_channels)
        grid = PATCH_SIZE // config.patch_stem
        self.stem = nn.Conv2d(PATCH_CHANNELS, c, kernel_size=config.patch_stem, stride=config.patch_stem)
        self.norm1, self.conv1 = nn.GroupNorm(g, c), nn.Conv2d(c, c, 3, padding=1)
        self.norm2, self.conv2 = nn.GroupNorm(g, c), nn.Conv2d(c, c, 3, padding=1)
        self.norm_out = nn.GroupNorm(g, c)
        self.proj = nn.Linear(c * grid * grid, config.d_model)

    def forward(self, patches: torch.Tensor) -> torch.Tensor:
        x = self.stem(patches)  # (P, C, g, g)
        h = self.conv1(F.gelu(self.norm1(x)))
        h = self.conv2(F.gelu(self.norm2(h)))
        x = F.gelu(self.norm_out(x + h))  # (P, C, g, g)
        return self.proj(x.flatten(1))  # (P, D)


class GatoEmbedding(nn.Module):
    """Token embedding f(.; theta_e) of §2.2.

    Text, discrete, continuous and separator ids share one lookup table (tied with the output layer); image
    patches go through :class:`PatchEmbedding` plus learned row and column encodings (128 each); every token
    gets the local observation position encoding (512 + 1 shared entry, appendix C.3). There is no global
    position embedding.
    """

    def __init__(self, config: GatoConfig):
        super().__init__()
        d = config.d_model
        self.wte = nn.Embedding(config.vocab_size, d)
        self.obs_pos = nn.Embedding(config.max_obs_positions + 1, d)
        self.patch_row = nn.Embedding(config.position_bins, d)
        self.patch_col = nn.Embedding(config.position_bins, d)
        self.patch = PatchEmbedding(config)
        self.drop = nn.Dropout(config.dropout)
        self.zero_action_inputs = config.zero_action_inputs
        self.zero_continuous_actions = config.zero_continuous_actions
        self.observation_lookup = config.observation_lookup
        # beyond the paper, each off by default (docs/design.md): a continuous token's value direction per
        # local position, and a modality row per token kind
        self.n_value = 1 + 2 * config.value_octaves  # value features per continuous token
        n_pos = config.max_obs_positions + 1
        self.value_dir = nn.Embedding(n_pos, d * self.n_value) if config.value_embedding else None
        self.kind_emb = nn.Embedding(len(KIND_NAMES), d) if config.kind_embedding else None
        self.step_dir = self.step_grid = None
        if config.timestep_summary:
            self.step_dir = nn.Embedding(n_pos, d)
            self.step_grid = nn.Embedding(n_pos * SUMMARY_VALUES, d)

    def forward(self, batch: dict, summary: torch.Tensor | None = None) -> torch.Tensor:
        """(B, T, D) embeddings of ``batch``; ``summary`` (N_sep, D), from :meth:`summary_only`, is added at the
        batch's separators (in row-major order) in place of the one this computes."""
        missing = [k for k in _EMBED_KEYS if k not in batch]
        if missing:
            raise ValueError(f"batch is missing keys {missing}; it has {sorted(batch)}")
        is_image = batch["is_image"]  # (B, T) bool
        patches = batch["patches"]  # (P, 3, 16, 16)
        n_img = int(is_image.sum())
        if patches.shape[0] != n_img:
            raise ValueError(f"batch['patches'] holds {patches.shape[0]} patches but is_image marks {n_img} tokens")
        x = self.wte(batch["tokens"])  # (B, T, D)
        if not self.observation_lookup:  # continuous observations: the value term only (config docstring)
            if "is_action" not in batch:
                raise ValueError("observation_lookup=False needs batch['is_action']")
            obs = is_continuous(batch["tokens"]) & ~batch["is_action"]
            x = x.masked_fill(obs.unsqueeze(-1), 0.0)
        # With gradients the patch path runs also for P = 0, so every parameter is in the graph (DDP needs that);
        # without them an empty path adds nothing, so deployment forwards skip its convolutions and norms
        if n_img or torch.is_grad_enabled():
            img = self.patch(patches.to(x.dtype))  # (P, D)
            img = img + self.patch_row(batch["patch_row"][is_image]) + self.patch_col(batch["patch_col"][is_image])
            x = x.masked_scatter(is_image.unsqueeze(-1), img.to(x.dtype))  # row-major (b, t) order
        x = x + self.obs_pos(batch["obs_pos"])
        if self.value_dir is not None or self.step_dir is not None:
            c = continuous_value(batch["tokens"])  # (B, T), 0 for every non-continuous token
        if self.value_dir is not None:
            phi = value_features(c, self.n_value).to(x.dtype)  # (B, T, F)
            w = self.value_dir(batch["obs_pos"]).unflatten(-1, (self.n_value, -1))  # (B, T, F, D)
            x = x + (phi.unsqueeze(-1) * w).sum(-2)
        if summary is not None:
            sep_b, sep_t = (batch["tokens"] == SEPARATOR_ID).nonzero(as_tuple=True)
            x = x.index_put((sep_b, sep_t), summary.to(x.dtype), accumulate=True)
        elif self.step_dir is not None:
            missing = [k for k in ("is_action", "kind") if k not in batch]
            if missing:
                raise ValueError(f"timestep_summary needs batch{missing}")
            tok, obs, pos = batch["tokens"], ~batch["is_action"], batch["obs_pos"]
            v = (c * obs).unsqueeze(-1) * self.step_dir(pos)  # (B, T, D): continuous observations only
            grid = (batch["kind"] == KIND_DISCRETE) & obs  # (B, T): a joint (position, value) row per cell
            v = v + self.step_grid(pos * SUMMARY_VALUES + tok % SUMMARY_VALUES) * grid.unsqueeze(-1)
            x = x + timestep_sums(v.to(x.dtype), tok == SEPARATOR_ID)
        if self.kind_emb is not None:
            if "kind" not in batch:
                raise ValueError("kind_embedding needs batch['kind']")
            x = x + self.kind_emb(batch["kind"])
        if self.zero_action_inputs:
            if "is_action" not in batch:
                raise ValueError("zero_action_inputs needs batch['is_action']")
            zeroed = batch["is_action"]  # (B, T)
            if not self.zero_continuous_actions:  # discrete actions only (config docstring)
                zeroed = zeroed & ~is_continuous(batch["tokens"])
            x = x.masked_fill(zeroed.unsqueeze(-1), 0.0)  # appendix G
        return self.drop(x)  # (B, T, D)

    def summary_only(self, batch: dict, right: bool) -> tuple[torch.Tensor, dict, torch.Tensor]:
        """``config.summary_only``: embeddings (B, T', D) of the batch without its discrete and continuous
        observation tokens (and its ``valid=False`` slots), whose values reach the model only through their
        timestep's separator summary; the batch's per-token entries compacted alike (:func:`drop_observations`);
        and each slot's column in ``batch`` (B, T'). Equal to :meth:`forward`'s embeddings at the kept columns,
        but the observation tokens cost only their summary terms."""
        missing = [k for k in ("is_action", "kind") if k not in batch]
        if missing or self.step_dir is None:
            raise ValueError(f"summary_only needs timestep_summary and batch{missing or ''}")
        tok, kind, pos, valid = batch["tokens"], batch["kind"], batch["obs_pos"], batch.get("valid")
        obs = summarized(kind, batch["is_action"])  # (B, T)
        if valid is not None:
            obs = obs & valid
        if not bool(obs.any()):  # nothing to drop (a policy's one-token action forwards, text): the plain path
            source = torch.arange(tok.shape[1], device=tok.device).expand(tok.shape[0], -1)
            return self.forward(batch), batch, source
        is_sep = (tok == SEPARATOR_ID) & valid if valid is not None else tok == SEPARATOR_ID
        seg = is_sep.long().cumsum(1) - is_sep.long()  # (B, T) separators before each token: its timestep
        sep_b, sep_t = is_sep.nonzero(as_tuple=True)  # row-major, as the compacted batch holds them
        slot = torch.full((tok.shape[0], tok.shape[1] + 1), -1, dtype=torch.long, device=tok.device)
        slot[sep_b, seg[sep_b, sep_t]] = torch.arange(sep_b.numel(), device=tok.device)  # (b, timestep) -> separator
        d = self.step_dir.weight.shape[1]
        summary = self.step_dir.weight.new_zeros(sep_b.numel() + 1, d)  # last row: observations after the last '|'
        for k in (KIND_CONTINUOUS, KIND_DISCRETE):
            ob, ot = (obs & (kind == k)).nonzero(as_tuple=True)
            at = slot[ob, seg[ob, ot]]  # (N,) the separator each observation token is summed into, -1 for none
            at = torch.where(at < 0, sep_b.numel(), at)  # none: the discarded last row
            p, t = pos[ob, ot], tok[ob, ot]
            if k == KIND_CONTINUOUS:
                v = continuous_value(t).unsqueeze(-1) * self.step_dir(p)  # (N, D)
            else:
                v = self.step_grid(p * SUMMARY_VALUES + t % SUMMARY_VALUES)  # (N, D)
            summary = summary.index_add(0, at, v)
        keep = ~obs & valid if valid is not None else ~obs
        compact, source, filled = drop_observations(batch, keep, right)
        x = self.forward(compact, summary=summary[:-1])  # (B, T', D)
        return x * filled.unsqueeze(-1).to(x.dtype), compact, source


def drop_observations(batch: dict, keep: torch.Tensor, right: bool) -> tuple[dict, torch.Tensor, torch.Tensor]:
    """The batch with only the columns ``keep`` (B, T) marks, each row's kept tokens in order, every per-token
    entry (a tensor whose first two dimensions are (B, T)) gathered alike; the columns of each slot (B, T'); and
    whether a slot holds a token (B, T'). Rows are re-padded to the longest one: at the end for training batches,
    or with ``right`` (KV-cached chunks, left-padded so the newest token is last) at the start; padding is marked
    ``valid=False`` and is never a target."""
    b, t = keep.shape
    n = keep.sum(1)  # (B,)
    t2 = max(int(n.max()), 1)
    order = torch.sort(keep.to(torch.uint8) if right else (~keep).to(torch.uint8), dim=1, stable=True).indices
    source = order[:, t - t2 :] if right else order[:, :t2]  # (B, T') column of each slot, in order
    at = torch.arange(t2, device=keep.device)[None, :]
    filled = at >= (t2 - n)[:, None] if right else at < n[:, None]  # (B, T')
    out = dict(batch)
    for k, v in batch.items():
        if isinstance(v, torch.Tensor) and v.dim() >= 2 and v.shape[:2] == (b, t):
            idx = source.view(b, t2, *([1] * (v.dim() - 2))).expand(b, t2, *v.shape[2:])
            out[k] = v.gather(1, idx)
    if "loss_mask" in out:
        out["loss_mask"] = out["loss_mask"] & filled
    if "valid" in out or right:
        out["valid"] = filled
    # a padding slot's token must not be mistaken for a separator, nor an image patch
    out["tokens"] = out["tokens"].masked_fill(~filled, 0)
    if "is_image" in out:
        out["is_image"] = out["is_image"] & filled
    return out, source, filled


def is_continuous(tokens: torch.Tensor) -> torch.Tensor:
    """Whether each id is a continuous value's bin, ``[CONTINUOUS_OFFSET, CONTINUOUS_OFFSET + CONTINUOUS_BINS)``."""
    return (tokens >= CONTINUOUS_OFFSET) & (tokens < CONTINUOUS_OFFSET + CONTINUOUS_BINS)


def timestep_sums(v: torch.Tensor, is_sep: torch.Tensor) -> torch.Tensor:
    """At each separator, the sum of ``v`` (B, T, D) over the tokens since the previous separator (exclusive)
    of its row; zero elsewhere. A segment sum (no prefix-sum differences), so a chunk that holds whole timesteps
    gives the same result whatever precedes it (KV cache = recompute)."""
    b, t, d = v.shape
    seg = is_sep.long().cumsum(1) - is_sep.long()  # (B, T) separators before each token: its timestep, < T
    sums = torch.zeros_like(v).scatter_add_(1, seg.unsqueeze(-1).expand(b, t, d), v)  # (B, T, D) per segment
    return torch.gather(sums, 1, seg.unsqueeze(-1).expand(b, t, d)) * is_sep.unsqueeze(-1).to(v.dtype)


def value_features(c: torch.Tensor, n: int) -> torch.Tensor:
    """(..., n) features of values ``c``: ``c``, then ``sin(2^j pi c), cos(2^j pi c)`` for ``j < (n - 1) / 2``.
    Zero wherever ``c`` is (non-continuous tokens get no value term)."""
    feats = [c]
    for j in range((n - 1) // 2):
        a = (2.0**j * math.pi) * c
        feats += [torch.sin(a), torch.cos(a) - 1.0]  # cos - 1: zero at c = 0 like the others
    return torch.stack(feats, -1)


def continuous_value(tokens: torch.Tensor) -> torch.Tensor:
    """Bin centre in [-1, 1] of each continuous token (appendix B's uniform bins), 0 for every other id."""
    b = tokens - CONTINUOUS_OFFSET
    is_cont = is_continuous(tokens)
    centre = -1.0 + (b.clamp(0, CONTINUOUS_BINS - 1).float() + 0.5) * (2.0 / CONTINUOUS_BINS)
    return torch.where(is_cont, centre, torch.zeros_like(centre))  # (B, T) float32
