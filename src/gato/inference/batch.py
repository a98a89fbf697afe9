"""Model batches of deployment (paper §2.4): a left-padded prefill of whole contexts, then one new token per row.

Left padding puts every row's newest token in the last column, so ``logits='last'`` reads all rows at once;
padding slots are marked ``valid=False`` and the KV cache never lets a later token attend to them. Control
rollouts (:mod:`gato.evaluate.policy`, action tokens) and text generation (:mod:`gato.vl.generate`, text
tokens) build their batches here.
"""

from __future__ import annotations

import numpy as np
import torch

from gato.tokenizers import constants as C
from gato.tokenizers.sequence import TokenSequence, fill_batch


def padding(n: int) -> TokenSequence:
    """``n`` separator-kind filler tokens (never attended to: their ``valid`` is False)."""
    return TokenSequence.from_tokens(np.zeros(n, np.int32), kind=C.KIND_SEPARATOR)


def left_padded_batch(chunks: list, *, targets: list[int] | None = None) -> dict:
    """Batch dict of ``chunks`` (per row a :class:`TokenSequence`, a list of them read as their concatenation,
    or None = nothing) left-padded to the longest, with ``valid``.

    ``targets[b]``: mark the last ``targets[b]`` tokens of row ``b`` as loss targets, so the model's
    ``logits='targets'`` returns the logits that predict them (parallel action sampling); every other
    ``loss_mask`` is cleared."""
    lengths = [0 if c is None else len(c) if isinstance(c, TokenSequence) else sum(map(len, c)) for c in chunks]
    t = max(max(lengths), 1)
    batch = fill_batch(chunks, t, [t - n for n in lengths], train=False, pad_kind=C.KIND_SEPARATOR)
    valid = batch["valid"]
    if targets is not None:
        mask = torch.zeros_like(valid)
        for b, k in enumerate(targets):
            if k:
                mask[b, t - k :] = True
        batch["loss_mask"] = mask
    return batch


def token_batch(tokens: torch.Tensor, valid: torch.Tensor, kinds: torch.Tensor, *, is_action: bool = True) -> dict:
    """Batch dict of one token per row on ``tokens``' device: the autoregressive step after the first
    sampled token. Such a token has no observation position (``SHARED_POSITION``, appendix C.3) and no
    patch; ``is_action`` False for generated text."""
    b, dev = tokens.shape[0], tokens.device
    z = torch.zeros(b, 1, dtype=torch.long, device=dev)
    return {
        "tokens": tokens.reshape(b, 1).long(),
        "kind": kinds.reshape(b, 1).long().to(dev),
        "is_action": torch.full((b, 1), is_action, dtype=torch.bool, device=dev),
        "obs_pos": torch.full((b, 1), C.SHARED_POSITION, dtype=torch.long, device=dev),
        "is_image": torch.zeros(b, 1, dtype=torch.bool, device=dev),
        "patches": torch.zeros(0, C.PATCH_CHANNELS, C.PATCH_SIZE, C.PATCH_SIZE, device=dev),
        "patch_row": z,
        "patch_col": z,
        "valid": valid.reshape(b, 1).to(dev),
    }
