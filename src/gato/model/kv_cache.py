"""Preallocated key/value cache for deployment (paper §2.4).

Gato adds only local position embeddings (appendix C.3); attention's order signal is rotary (``config.rope``):
a token's position is its index in its row's window, counted here as the row's held valid tokens before it.
So keys and values do not depend on which cache column they sit in, and prefilling a window and then
appending tokens one forward at a time gives the same logits as recomputing the whole window.

All rows of the batch share one length. Rows that need fewer tokens in a chunk (e.g. BabyAI missions of
different lengths) pass ``valid=False`` for the surplus slots: those keys are never attended to by later
tokens (nor counted as positions), so each row behaves as if its padding were absent. Because a key's
rotation was fixed when it was computed, the column it sits in does not matter either: :meth:`write_row`
replaces one row's tokens (a row whose window was cut) and :meth:`compact` packs every row's valid keys to
the right, without touching the other rows' values.

Rows in use. Forwards take part with rows ``[0, active_rows)`` only (:meth:`use_rows`; default all): a
batched policy keeps the rows with an episode at the front (:meth:`move_row`), so an idle row costs no
compute. Rows past ``active_rows`` get invalid slots for the columns such a forward appends.
"""

from __future__ import annotations

import torch


class KVCache:
    """Keys and values of every layer for ``(batch_size, max_len)`` tokens.

    ``k``/``v``: (n_layer, B, n_head, max_len, head_dim); ``key_valid``: (B, max_len) bool.
    Filled by ``GatoModel.forward(batch, cache=cache)``; ``length`` is the number of tokens held.
    """

    def __init__(
        self,
        n_layer: int,
        batch_size: int,
        n_head: int,
        head_dim: int,
        max_len: int,
        *,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
    ):
        if batch_size <= 0 or max_len <= 0:
            raise ValueError(f"KVCache needs batch_size > 0 and max_len > 0, got {batch_size}, {max_len}")
        shape = (n_layer, batch_size, n_head, max_len, head_dim)
        self.k = torch.zeros(shape, dtype=dtype, device=device)
        self.v = torch.zeros(shape, dtype=dtype, device=device)
        self.key_valid = torch.ones(batch_size, max_len, dtype=torch.bool, device=device)
        self.length = 0
        self._start = 0  # length before the chunk being written
        self._padded = False  # some held key is invalid: attention needs an explicit mask
        # RoPE: a chunk token's position is its row's count of held valid tokens before it
        self.positions = torch.zeros(batch_size, 0, dtype=torch.long, device=device)
        self.active_rows = batch_size  # forwards take part with rows [0, active_rows)

    @property
    def batch_size(self) -> int:
        return self.k.shape[1]

    @property
    def max_len(self) -> int:
        return self.k.shape[3]

    def use_rows(self, n: int) -> None:
        """Later forwards take part with rows ``[0, n)`` only (their batch has ``n`` rows)."""
        if not 1 <= n <= self.batch_size:
            raise ValueError(f"KVCache.use_rows({n}) outside [1, {self.batch_size}]")
        self.active_rows = n

    @property
    def remaining(self) -> int:
        return self.max_len - self.length

    # ---- used by the model ---------------------------------------------------------------------------
    def begin(self, t: int, valid: torch.Tensor | None) -> torch.Tensor | None:
        """Reserve ``t`` slots for a new chunk; returns the boolean attention mask (B, 1, t, S) or None
        when plain causal attention (or, for one token, no mask) is exact."""
        if t <= 0:
            raise ValueError(f"KVCache: chunk of {t} tokens")
        if self.length + t > self.max_len:
            raise ValueError(
                f"KVCache holds {self.length} of {self.max_len} tokens; appending {t} overflows "
                "(truncate() or reset() first)"
            )
        start, end = self.length, self.length + t
        n = self.active_rows
        base = self.key_valid[:n, :start].sum(1)  # (n,)
        steps = torch.ones(n, t, dtype=torch.long, device=self.k.device) if valid is None else valid
        self.positions = base[:, None] + steps.long().cumsum(1) - 1  # (n, t); padding slots: never attended
        if valid is None:
            self.key_valid[:n, start:end] = True
        else:
            if valid.shape != (n, t):
                raise ValueError(f"KVCache: valid has shape {tuple(valid.shape)}, expected {(n, t)}")
            self.key_valid[:n, start:end] = valid.to(torch.bool)
            self._padded = self._padded or not bool(valid.all())
        if n < self.batch_size:  # rows not in use hold nothing in these columns
            self.key_valid[n:, start:end] = False
            self._padded = True
        self._start = start
        if not self._padded and (start == 0 or t == 1):
            return None  # causal (start == 0) or attend-to-all (one new token)
        q_pos = torch.arange(start, end, device=self.k.device)[:, None]  # (t, 1)
        k_pos = torch.arange(end, device=self.k.device)[None, :]  # (1, S)
        causal = k_pos <= q_pos  # (t, S)
        mask = causal[None] & self.key_valid[:n, None, :end]  # (n, t, S)
        mask = mask | (k_pos == q_pos)[None]  # a token always sees itself: no all-masked rows
        return mask[:, None]  # (n, 1, t, S)

    def update(self, layer: int, k: torch.Tensor, v: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Write the chunk's (B, H, t, dh) keys/values of ``layer``; return all keys/values so far."""
        start, end, n = self._start, self._start + k.shape[2], self.active_rows
        self.k[layer, :n, :, start:end] = k.to(self.k.dtype)
        self.v[layer, :n, :, start:end] = v.to(self.v.dtype)
        return self.k[layer, :n, :, :end].to(k.dtype), self.v[layer, :n, :, :end].to(v.dtype)

    def commit(self, t: int) -> None:
        self.length = self._start + t

    # ---- helpers for policies ------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget every token."""
        self.length = self._start = 0
        self.key_valid.fill_(True)
        self._padded = False

    def truncate(self, length: int) -> None:
        """Keep the first ``length`` tokens (e.g. roll back speculative tokens). Exact."""
        if not 0 <= length <= self.length:
            raise ValueError(f"KVCache.truncate({length}) outside [0, {self.length}]")
        self.length = self._start = length
        self.key_valid[:, length:] = True
        self._padded = bool((~self.key_valid[:, :length]).any())

    def reset_rows(self, rows: torch.Tensor) -> None:
        """Hide all held tokens of the rows in ``rows`` (bool (B,) or indices) from later tokens, so those
        rows start afresh (e.g. a new episode in batched evaluation) while the others keep their context."""
        self.key_valid[rows, : self.length] = False
        self._padded = self._padded or self.length > 0

    def rows_keys(self, r: int) -> tuple[torch.Tensor, torch.Tensor]:
        """Row ``r``'s valid keys/values in order, each (n_layer, n_head, n, head_dim)."""
        idx = self.key_valid[r, : self.length].nonzero().squeeze(1)
        return self.k[:, r, :, idx], self.v[:, r, :, idx]

    def write_row(self, r: int, k: torch.Tensor, v: torch.Tensor) -> None:
        """Replace all of row ``r``'s tokens with ``k``/``v`` (n_layer, n_head, n, head_dim), placed in the last
        ``n`` held slots; the held length grows (as invalid slots for every other row) when ``n`` exceeds it.
        Exact: a key's rotation is fixed when computed, so only which keys a row holds (in order) matters."""
        n = k.shape[2]
        if n > self.max_len:
            raise ValueError(f"KVCache.write_row: {n} tokens exceed max_len={self.max_len}")
        grew = n > self.length
        if grew:
            self.key_valid[:, self.length : n] = False
            self.length = self._start = n
        start = self.length - n
        self.k[:, r, :, start : self.length] = k.to(self.k.dtype)
        self.v[:, r, :, start : self.length] = v.to(self.v.dtype)
        self.key_valid[r, :start] = False
        self.key_valid[r, start : self.length] = True
        self._padded = self._padded or start > 0 or (grew and self.batch_size > 1)

    def move_row(self, src: int, dst: int) -> None:
        """Row ``dst`` takes row ``src``'s tokens (its keys and which slots are valid); ``src`` is left empty.
        Exact: keys depend on a row's own tokens, not on the row's index."""
        if src == dst:
            return
        n = self.length
        self.k[:, dst, :, :n] = self.k[:, src, :, :n]
        self.v[:, dst, :, :n] = self.v[:, src, :, :n]
        self.key_valid[dst, :n] = self.key_valid[src, :n]
        self.key_valid[src, :n] = False
        self._padded = self._padded or n > 0

    def compact(self) -> None:
        """Pack every row's valid keys/values into the last slots, so the held length becomes the largest
        row's token count (padding slots left by rows with shorter chunks are freed). Exact."""
        if self.length == 0:
            return
        counts = self.key_valid[:, : self.length].sum(1)
        new_len = int(counts.max())
        rows = [self.rows_keys(r) for r in range(self.batch_size)]  # copies, read before any write
        self.key_valid[:, :] = True
        self.length = self._start = new_len
        for r, (k, v) in enumerate(rows):
            n = k.shape[2]
            self.k[:, r, :, new_len - n : new_len] = k
            self.v[:, r, :, new_len - n : new_len] = v
            self.key_valid[r, : new_len - n] = False
        self._padded = not bool(self.key_valid[:, :new_len].all())
