"""The deployed policy without a KV cache (paper §2.4): every action token's logits come from one forward over
the row's whole window, as in training. It is the reference the cached :class:`~gato.evaluate.policy.GatoPolicy`
must match (the tests compare logits and actions) and the baseline of ``bench/action_latency.py``.

Everything but the forwards is the cached policy's own: tokenization, window cuts at overflow, sampling with
each row's generator and decoding, so the two differ only in how the logits are computed.
"""

from __future__ import annotations

import torch

from gato.evaluate.context import action_sequence, split_targets
from gato.evaluate.policy import GatoPolicy
from gato.tokenizers.sequence import TokenSequence, collate


class RecomputePolicy(GatoPolicy):
    """:class:`GatoPolicy` that recomputes each row's whole window for every action token (no cache)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self.cache = None

    def _prefill(self, rows, obs) -> None:
        self._trim(rows, obs)  # the same windows as the cached policy; nothing to prefill

    def _append_observations(self, rows, obs) -> torch.Tensor:
        return self._recompute(rows, {r: TokenSequence.concat([self.window(r), obs[r]]) for r in rows})

    def _append_action_token(self, rows, obs, tokens, j) -> torch.Tensor:
        windows = {}
        for r in rows:
            act = action_sequence(self.tasks[self.rows[r].task].spec, tokens[r, : j + 1].numpy())
            windows[r] = TokenSequence.concat([self.window(r), obs[r], act])
        return self._recompute(rows, windows)

    def _recompute(self, rows, windows: dict[int, TokenSequence]) -> torch.Tensor:
        """Logits (B, V), or (B, A, V) with parallel sampling, from one forward over each row's whole window
        (rows of equal window length share a forward)."""
        v = self.vocab_hi - self.vocab_lo
        n_act = {r: self.tasks[self.rows[r].task].n_act for r in rows}
        width = max(n_act.values())
        out = torch.zeros(self.batch_size, width, v) if self.parallel else torch.zeros(self.batch_size, v)
        by_len: dict[int, list[int]] = {}
        for r in rows:
            by_len.setdefault(len(windows[r]), []).append(r)
        for n, group in by_len.items():
            batch = collate([windows[r] for r in group], n, train=False)
            if self.parallel:  # the logits predicting the window's last A tokens (the placeholders)
                batch["loss_mask"] = torch.zeros_like(batch["valid"])
                for i, r in enumerate(group):
                    batch["loss_mask"][i, n - n_act[r] :] = True
                res = self._forward(batch, logits="targets")
                out[group] = split_targets(res, range(len(group)), [n_act[r] for r in group], width, len(group))
            else:
                out[group] = self._forward(batch, logits="last")
        return out
