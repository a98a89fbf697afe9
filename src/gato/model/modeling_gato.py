"""The Gato model: embedding (§2.2, appendix C.2-C.3), decoder-only transformer (appendix C.1) and the
masked next-token loss (§2.3, eq. 2).

Read top to bottom: patch embedding -> input embedding -> attention -> GEGLU FFN -> block -> model.
Shapes: B batch, T tokens, D width, H heads, dh head size, P image patches, N loss targets, V vocabulary.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.nn as nn
import torch.nn.functional as F

from gato.model.configuration_gato import CONFIG_FILE, GatoConfig
from gato.model.embedding import (  # noqa: F401 (re-exported: the model's public helpers)
    SUMMARY_VALUES,
    GatoEmbedding,
    PatchEmbedding,
    continuous_value,
    drop_observations,
    is_continuous,
    timestep_sums,
    value_features,
)
from gato.model.kv_cache import KVCache
from gato.model.masks import history_mask
from gato.tokenizers.constants import CONTINUOUS_BINS, CONTINUOUS_OFFSET, TEXT_VOCAB

WEIGHTS_FILE = "model.safetensors"


class CausalSelfAttention(nn.Module):
    """Multi-head causal attention, ``d_model -> n_head * head_dim`` projections, optional KV cache."""

    def __init__(self, config: GatoConfig):
        super().__init__()
        self.n_head, self.head_dim = config.n_head, config.head_dim
        inner = config.n_head * config.head_dim
        self.qkv = nn.Linear(config.d_model, 3 * inner)
        self.proj = nn.Linear(inner, config.d_model)
        self.dropout = config.dropout
        self.resid_drop = nn.Dropout(config.dropout)

    def forward(self, x, cache: KVCache | None = None, layer: int = 0, mask: torch.Tensor | None = None, rot=None):
        b, t, _ = x.shape
        q, k, v = self.qkv(x).view(b, t, 3, self.n_head, self.head_dim).permute(2, 0, 3, 1, 4)  # 3 x (B, H, t, dh)
        if rot is not None:
            q, k = apply_rotary(q, *rot), apply_rotary(k, *rot)
        if cache is not None:
            k, v = cache.update(layer, k, v)  # (B, H, S, dh), S = cached + t
        causal = mask is None and k.shape[2] == t and t > 1
        p = self.dropout if self.training else 0.0
        y = F.scaled_dot_product_attention(q, k, v, attn_mask=mask, dropout_p=p, is_causal=causal)  # (B, H, t, dh)
        y = y.transpose(1, 2).reshape(b, t, self.n_head * self.head_dim)
        return self.resid_drop(self.proj(y))  # (B, t, D)


class GEGLU(nn.Module):
    """Feed-forward ``W_out (GELU(x W) * x V)`` (Shazeer 2020; table C.1)."""

    def __init__(self, config: GatoConfig):
        super().__init__()
        self.fc = nn.Linear(config.d_model, 2 * config.d_ff)
        self.proj = nn.Linear(config.d_ff, config.d_model)
        self.drop = nn.Dropout(config.dropout)

    def forward(self, x):
        gate, value = self.fc(x).chunk(2, dim=-1)  # 2 x (B, T, F)
        return self.drop(self.proj(F.gelu(gate) * value))  # (B, T, D)


def rotary_tables(pos: torch.Tensor, head_dim: int, base: float) -> tuple[torch.Tensor, torch.Tensor]:
    """cos/sin (B, 1, T, head_dim/2) of RoPE for integer positions ``pos`` (B, T), in float32."""
    inv = base ** (-torch.arange(0, head_dim // 2, device=pos.device, dtype=torch.float32) / (head_dim // 2))
    ang = pos.to(torch.float32)[:, None, :, None] * inv  # (B, 1, T, dh/2)
    return ang.cos(), ang.sin()


def apply_rotary(x: torch.Tensor, cos: torch.Tensor, sin: torch.Tensor) -> torch.Tensor:
    """Rotate (B, H, T, dh) queries or keys by their positions (halves pairing), computed in float32."""
    h = x.shape[-1] // 2
    x1, x2 = x[..., :h].float(), x[..., h : 2 * h].float()
    out = torch.cat([x1 * cos - x2 * sin, x2 * cos + x1 * sin], dim=-1)
    return out.to(x.dtype) if x.shape[-1] == 2 * h else torch.cat([out.to(x.dtype), x[..., 2 * h :]], dim=-1)


def drop_path(x: torch.Tensor, p: float, training: bool) -> torch.Tensor:
    """Stochastic depth (Huang et al. 2016): drop the whole residual branch per sample with probability p.

    Survivors are scaled by 1/(1-p) so evaluation needs no rescaling. Draws from the torch global RNG, which
    checkpoints save, so resumed runs repeat the same draws.
    """
    if p == 0.0 or not training:
        return x
    keep = torch.empty(x.shape[0], 1, 1, device=x.device).bernoulli_(1.0 - p)  # (B, 1, 1)
    return x * keep.to(x.dtype) / (1.0 - p)


class Block(nn.Module):
    """Pre-norm transformer block: x + attn(LN(x)), then x + GEGLU(LN(x)), each with stochastic depth."""

    def __init__(self, config: GatoConfig):
        super().__init__()
        self.ln1 = nn.LayerNorm(config.d_model, eps=config.layer_norm_eps)
        self.attn = CausalSelfAttention(config)
        self.ln2 = nn.LayerNorm(config.d_model, eps=config.layer_norm_eps)
        self.mlp = GEGLU(config)
        self.p_skip = config.stochastic_depth

    def forward(self, x, cache=None, layer=0, mask=None, rot=None):
        x = x + drop_path(self.attn(self.ln1(x), cache, layer, mask, rot), self.p_skip, self.training)
        return x + drop_path(self.mlp(self.ln2(x)), self.p_skip, self.training)  # (B, T, D)


@dataclass
class GatoOutput:
    """``logits``: (N, V) at target positions (``logits='targets'``), (B, T, V) (``'all'``), (B, V)
    (``'last'``) or None; column ``i`` is id ``i`` (``-inf`` for ids the output leaves out,
    ``config.text_vocab_size``). Loss fields are set when the batch has ``loss_mask`` and logits are
    'targets'/'all'. ``target_index``: (N, 2) (b, t) of each target token; ``token_loss``: its detached
    cross-entropy. ``loss_sum / num_targets`` is the mean cross-entropy per target (eq. 2); ``loss`` is
    ``weighted_loss_sum / loss_weight``, the training objective, which equals it unless
    ``config.loss_per_sequence``."""

    loss: torch.Tensor | None = None
    loss_sum: torch.Tensor | None = None
    num_targets: int = 0
    weighted_loss_sum: torch.Tensor | None = None  # the training objective's numerator (config.loss_per_sequence)
    loss_weight: float = 0.0  # its denominator: num_targets, or the number of sequences with a target
    token_loss: torch.Tensor | None = None
    target_index: torch.Tensor | None = None
    trunk_tokens: int = 0  # tokens a row the transformer saw (the batch's width but with config.summary_only)
    _logits: torch.Tensor | None = None
    _expand: object = None  # the loss's compact logits are widened to id columns only when someone reads them

    @property
    def logits(self) -> torch.Tensor | None:
        if self._expand is not None:
            self._logits, self._expand = self._expand(self._logits), None
        return self._logits

    @logits.setter
    def logits(self, value: torch.Tensor | None) -> None:
        self._logits, self._expand = value, None


def _histogram_loss(logits: torch.Tensor, bins: torch.Tensor, sigma: float, at: int = CONTINUOUS_OFFSET):
    """Cross-entropy (N,) of full-vocabulary ``logits`` (N, V), the continuous bins in columns ``[at, at+1024)``,
    against a Gaussian over the bins centred on ``bins`` (N,) with std ``sigma`` bins, integrated over each bin
    and renormalized (HL-Gauss)."""
    edges = torch.arange(CONTINUOUS_BINS + 1, device=logits.device, dtype=torch.float32)  # (K+1,)
    cdf = torch.special.ndtr((edges[None, :] - (bins[:, None].float() + 0.5)) / sigma)  # (N, K+1)
    q = cdf[:, 1:] - cdf[:, :-1]  # (N, K)
    q = q / q.sum(-1, keepdim=True)
    logp = F.log_softmax(logits, dim=-1)[:, at : at + CONTINUOUS_BINS]  # (N, K)
    return -(q * logp).sum(-1)


class GatoModel(nn.Module):
    """Gato: embedding, ``n_layer`` pre-norm blocks, final LayerNorm, output tied to the input table."""

    def __init__(self, config: GatoConfig):
        super().__init__()
        self.config = config
        self.embed = GatoEmbedding(config)
        self.blocks = nn.ModuleList([Block(config) for _ in range(config.n_layer)])
        self.ln_f = nn.LayerNorm(config.d_model, eps=config.layer_norm_eps)
        self.value_out = nn.Linear(2, config.d_model, bias=False) if config.value_output else None  # (c, c^2) -> D
        # continuous_output_sigma: the centre mu = h . u of a fixed-width Gaussian over the continuous bins
        self.gauss_out = nn.Linear(config.d_model, 1, bias=False) if config.continuous_output_sigma > 0 else None
        self.apply(self._init_weights)
        for name, p in self.named_parameters():  # GPT-2 scaled init of residual projections
            if name.endswith(("attn.proj.weight", "mlp.proj.weight")):
                nn.init.normal_(p, 0.0, config.init_std / math.sqrt(2 * config.n_layer))

    def _init_weights(self, module: nn.Module) -> None:
        if isinstance(module, nn.Linear | nn.Embedding):
            nn.init.normal_(module.weight, 0.0, self.config.init_std)
            if getattr(module, "bias", None) is not None:
                nn.init.zeros_(module.bias)

    # ---- forward -------------------------------------------------------------------------------------
    def forward(
        self,
        batch: dict,
        cache: KVCache | None = None,
        logits: str = "targets",
        vocab_range: tuple[int, int] | None = None,
    ) -> GatoOutput:
        """Run on a batch dict (``docs/design.md``).

        Without a cache attention is plain causal (training batches pad only at the end, so ``valid`` is
        not needed), or :func:`history_mask`'s where the batch has ``history`` (B,). With ``cache`` the batch
        is the next chunk of tokens (prefill or one token) of the cached window; its keys/values are appended
        and ``batch['valid']`` (if present) marks which chunk slots later tokens may attend to. ``logits``:
        'targets' (only where the next token is a loss target, §2.3), 'all', 'last' or 'none'.
        ``vocab_range=(a, b)`` projects onto ids ``[a, b)`` only (column ``i`` is id ``a + i``; no loss): a
        policy sampling actions needs only the action ids.
        """
        if logits not in ("targets", "all", "last", "none"):
            raise ValueError(f"logits must be 'targets', 'all', 'last' or 'none', got {logits!r}")
        if self.config.summary_only:  # observation values reach the trunk only through the separators' summaries
            x, batch, source = self.embed.summary_only(batch, right=cache is not None)  # (B, T', D), T' <= T
        else:
            x = self.embed(batch)  # (B, T, D)
        b, t, _ = x.shape
        mask = None
        if cache is None and "history" in batch:  # training rows of a limited context (sampler history_steps)
            mask = history_mask(batch["is_action"], batch["history"])  # (B, 1, T, T)
        if cache is not None:
            if cache.active_rows != b:
                raise ValueError(f"cache has {cache.active_rows} rows in use (KVCache.use_rows) != batch size {b}")
            mask = cache.begin(t, batch.get("valid"))
        rot = None
        if self.config.rope:
            # a row's token index in its window: arange for training batches (padded at the end), and the
            # count of tokens the cache holds for the row before each chunk token otherwise
            pos = cache.positions if cache is not None else torch.arange(t, device=x.device).expand(b, t)
            rot = rotary_tables(pos, self.config.head_dim, self.config.rope_base)
        for i, block in enumerate(self.blocks):
            x = block(x, cache, i, mask, rot)
        if cache is not None:
            cache.commit(t)
        h = self.ln_f(x)  # (B, T, D)
        w = self.output_weight()  # (V, D), tied to the input lookup
        out = GatoOutput(trunk_tokens=t)
        a, b = vocab_range if vocab_range is not None else (0, w.shape[0])
        if vocab_range is not None:
            if not 0 <= a < b <= w.shape[0]:
                raise ValueError(f"vocab_range={vocab_range} must satisfy 0 <= a < b <= vocab_size={w.shape[0]}")
            if logits == "targets":
                if "loss_mask" not in batch:
                    raise ValueError("logits='targets' needs batch['loss_mask']")
                out.logits = self.project(h[:, :-1][batch["loss_mask"][:, 1:]], w, a, b)  # (N, b - a)
                return out
        if logits == "all":
            out.logits = self.project(h, w, a, b)  # (B, T, V)
        elif logits == "last":
            out.logits = self.project(h[:, -1], w, a, b)  # (B, V)
        if logits in ("targets", "all") and "loss_mask" in batch and vocab_range is None:
            self._loss(h, w, batch, out, full=logits == "all")
            if self.config.summary_only:  # targets are named by their column in the batch as given
                b_i, t_i = out.target_index.unbind(1)
                out.target_index = torch.stack([b_i, source[b_i, t_i]], 1)
        elif logits == "targets":
            raise ValueError("logits='targets' needs batch['loss_mask']")
        return out

    def project(
        self, h: torch.Tensor, w: torch.Tensor, a: int = 0, b: int | None = None, *, compact: bool = False
    ) -> torch.Tensor:
        """Logits (..., b - a) of ids ``[a, b)`` from hidden states ``h`` (..., D) and the output layer ``w``.
        Ids the output leaves out (``[config.text_vocab_size, 32000)``) are ``-inf``, or with ``compact`` absent:
        the columns are then the ids kept, in order (:meth:`compact_ids` maps ids to them)."""
        b = w.shape[0] if b is None else b
        n = self.config.text_vocab_size or TEXT_VOCAB
        lo, hi = max(a, n), min(b, TEXT_VOCAB)  # the left-out ids inside [a, b)
        if lo >= hi:
            return self._project(h, w, a, b)
        parts = [self._project(h, w, r0, r1) for r0, r1 in ((a, lo), (hi, b)) if r0 < r1]
        if not compact:
            parts.insert(1 if a < lo else 0, h.new_full((*h.shape[:-1], hi - lo), -torch.inf))
        if len(parts) == 1:
            return parts[0]
        dtype = torch.float32 if any(p.dtype == torch.float32 for p in parts) else parts[0].dtype
        return torch.cat([p.to(dtype) for p in parts], -1)

    def compact_ids(self, ids: torch.Tensor) -> torch.Tensor:
        """Columns of ``ids`` in :meth:`project`'s ``compact`` logits over the whole vocabulary; an id the output
        leaves out is refused (a text piece of a tokenizer larger than ``config.text_vocab_size``)."""
        n = self.config.text_vocab_size
        if not n or n >= TEXT_VOCAB:
            return ids
        dead = (ids >= n) & (ids < TEXT_VOCAB)
        if bool(dead.any()):
            raise ValueError(
                f"target id {int(ids[dead][0])} is a text id the model's output leaves out "
                f"(config.text_vocab_size={n}): the text tokenizer is larger than the one the model was trained with"
            )
        return torch.where(ids >= TEXT_VOCAB, ids - (TEXT_VOCAB - n), ids)

    def expand_compact(self, logits: torch.Tensor) -> torch.Tensor:
        """:meth:`project`'s ``compact`` logits over the whole vocabulary widened to id columns (``-inf`` for the
        ids left out)."""
        n = self.config.text_vocab_size
        dead = logits.new_full((*logits.shape[:-1], TEXT_VOCAB - n), -torch.inf)
        return torch.cat([logits[..., :n], dead, logits[..., n:]], -1)

    def _project(self, h: torch.Tensor, w: torch.Tensor, a: int, b: int) -> torch.Tensor:
        """Logits of ids ``[a, b)``, every one of them kept.

        With ``config.continuous_output_sigma`` (σ) the continuous bins' logits are not their rows' but
        ``(c mu - c^2 / 2) / σ^2`` with ``c`` the bin's centre and ``mu = h . u`` (learned ``u``): the log of a
        Gaussian of std σ centred at ``mu``, less a constant. Cross-entropy over the bins then pulls ``mu``
        towards the logged value as a regression would, where 1024 free rows each learn alone. Computed in
        float32: bf16 cannot resolve neighbouring bins' logits of magnitude ~1/σ^2."""
        lo, hi = max(a, CONTINUOUS_OFFSET), min(b, CONTINUOUS_OFFSET + CONTINUOUS_BINS)
        if self.gauss_out is None or lo >= hi:
            return F.linear(h, w[a:b])
        inv_var = 1.0 / self.config.continuous_output_sigma**2
        mu = (h.float() * self.gauss_out.weight[0].float()).sum(-1, keepdim=True)  # (..., 1), float32
        c = continuous_value(torch.arange(lo, hi, device=h.device))  # (K,)
        parts = [(mu * c - 0.5 * c * c) * inv_var]  # (..., K); the tied rows of these bins go unused
        if a < lo:
            parts.insert(0, F.linear(h, w[a:lo]).float())
        if hi < b:
            parts.append(F.linear(h, w[hi:b]).float())
        return torch.cat(parts, -1) if len(parts) > 1 else parts[0]

    def _loss(self, h, w, batch, out: GatoOutput, full: bool) -> None:
        """Eq. 2 of §2.3: cross-entropy of tokens[t+1] from position t where loss_mask[t+1], averaged over
        targets. Only the selected hidden states are projected to the vocabulary unless ``full``."""
        sel = batch["loss_mask"][:, 1:]  # (B, T-1): the next token is a target
        idx = sel.nonzero()  # (N, 2) (b, t) of the predicting position
        targets = batch["tokens"][:, 1:][sel]  # (N,)
        cont_at = CONTINUOUS_OFFSET  # the continuous bins' first column
        if full:
            logits = out.logits[:, :-1][sel]  # (N, V)
            columns = targets
        else:  # the ids the output leaves out cost nothing: their exp is 0 in the softmax
            logits = self.project(h[:, :-1][sel], w, compact=True)  # (N, V'), V' <= V
            columns = self.compact_ids(targets)
            out.logits = logits
            if logits.shape[-1] != w.shape[0]:
                cont_at -= w.shape[0] - logits.shape[-1]
                out._expand = self.expand_compact
        token_loss = F.cross_entropy(logits.float(), columns, reduction="none")  # (N,)
        sigma = self.config.continuous_label_sigma
        if sigma > 0 and "is_action" in batch:
            cont = (targets >= CONTINUOUS_OFFSET) & (targets < CONTINUOUS_OFFSET + CONTINUOUS_BINS)
            soft = batch["is_action"][:, 1:][sel] & cont
            if soft.any():
                token_loss = token_loss.clone()
                bins = targets[soft] - CONTINUOUS_OFFSET
                token_loss[soft] = _histogram_loss(logits[soft].float(), bins, sigma, cont_at)
        n = targets.numel()
        out.loss_sum = token_loss.sum()
        out.num_targets = n
        if self.config.loss_per_sequence and n:  # each sequence's targets share one unit of weight
            per_seq = torch.bincount(idx[:, 0], minlength=sel.shape[0])  # (B,) targets per sequence
            out.weighted_loss_sum = (token_loss / per_seq[idx[:, 0]].to(token_loss.dtype)).sum()
            out.loss_weight = float((per_seq > 0).sum())
        else:
            out.weighted_loss_sum, out.loss_weight = out.loss_sum, float(n)
        out.loss = out.weighted_loss_sum / max(out.loss_weight, 1.0)
        out.token_loss = token_loss.detach()
        out.target_index = idx + torch.tensor([0, 1], device=idx.device)  # (b, t+1): the target's position

    def output_weight(self) -> torch.Tensor:
        """The output layer (V, D): the input lookup table (tied, §2.2), plus with ``config.value_output`` the
        term ``c u + c^2 v`` on each continuous bin's row (``c`` its centre value, ``u, v`` learned): a hidden
        state ``h`` then adds ``(h.u) c + (h.v) c^2`` to the bins' logits, a parabola in the value whose peak
        ``-(h.u) / 2(h.v)`` the model places linearly (the log of a Gaussian over bins is such a parabola)."""
        w = self.embed.wte.weight  # (V, D)
        if self.value_out is None:
            return w
        lo, hi = CONTINUOUS_OFFSET, CONTINUOUS_OFFSET + CONTINUOUS_BINS
        c = continuous_value(torch.arange(lo, hi, device=w.device))  # (K,)
        rows = self.value_out(torch.stack([c, c * c], dim=-1)).to(w.dtype)  # (K, D)
        return torch.cat([w[:lo], w[lo:hi] + rows, w[hi:]])

    # ---- inference helpers ---------------------------------------------------------------------------
    def new_cache(self, batch_size: int, max_len: int, *, dtype=None, device=None) -> KVCache:
        """An empty :class:`KVCache` for this model (default: parameter dtype and device)."""
        p = self.embed.wte.weight
        c = self.config
        return KVCache(
            c.n_layer, batch_size, c.n_head, c.head_dim, max_len, dtype=dtype or p.dtype, device=device or p.device
        )

    # ---- bookkeeping ---------------------------------------------------------------------------------
    def num_parameters(self, trunk_only: bool = False) -> int:
        """Parameters, the tied embedding counted once; ``trunk_only``: transformer blocks only."""
        mods = self.blocks if trunk_only else self
        return sum(p.numel() for p in mods.parameters())

    def flops_per_step(self, batch_tokens: int, seq_len: int, num_targets: int) -> float:
        """Training FLOPs (fwd + bwd) of one step: 6 * trunk params * tokens, attention 12 * L * H * dh * T
        per token (PaLM appendix B), and the output layer at the ``num_targets`` projected positions.
        The embedding lookups and the patch ResNet are not counted."""
        c = self.config
        trunk = 6 * self.num_parameters(trunk_only=True) * batch_tokens
        attn = 12 * c.n_layer * c.n_head * c.head_dim * seq_len * batch_tokens
        head = 6 * c.d_model * c.vocab_size * num_targets
        return float(trunk + attn + head)

    def save_pretrained(self, directory: str | Path) -> None:
        """Write ``config.json`` and ``model.safetensors`` into ``directory``."""
        from safetensors.torch import save_file

        d = Path(directory)
        d.mkdir(parents=True, exist_ok=True)
        self.config.save(d)
        save_file({k: v.detach().cpu().contiguous() for k, v in self.state_dict().items()}, str(d / WEIGHTS_FILE))

    @classmethod
    def from_pretrained(cls, directory: str | Path, *, map_location: str = "cpu", **config_overrides) -> GatoModel:
        """Load a model saved by :meth:`save_pretrained` (or a training checkpoint directory); ``config_overrides``
        replace non-architectural fields such as ``dropout``. An unreadable file raises a one-line ``ValueError``
        that names it, which the console prints as it is."""
        from safetensors import SafetensorError
        from safetensors.torch import load_file

        d = Path(directory)
        if not (d / WEIGHTS_FILE).is_file():
            raise FileNotFoundError(f"no {WEIGHTS_FILE} in {d}")
        try:
            config = GatoConfig.load(d)
        except (TypeError, ValueError) as e:  # not JSON (a json.JSONDecodeError is a ValueError), unknown keys
            raise ValueError(f"{d / CONFIG_FILE}: not a readable Gato config: {e}") from e
        model = cls(config.replace(**config_overrides) if config_overrides else config)
        try:
            model.load_state_dict(load_file(str(d / WEIGHTS_FILE), device=map_location))
        except SafetensorError as e:  # truncated, or not a safetensors file at all
            raise ValueError(f"{d / WEIGHTS_FILE}: not a readable safetensors file: {e}") from e
        return model.to(map_location)
