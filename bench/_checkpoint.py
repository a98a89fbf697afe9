"""Shared set-up of the benches that diagnose a trained checkpoint (``action_vs_marginal``, ``expert_state_replay``)."""

from __future__ import annotations

from pathlib import Path


def load_for_diagnosis(checkpoint: str, data: list[str], threads: int = 0):
    """Check that ``checkpoint`` and ``data`` exist (naming the missing one and how to make it), set torch's
    thread count if ``threads``, and return ``(checkpoint dir, model in eval mode, its text tokenizer or None when
    the checkpoint was trained on data without text)``."""
    import torch

    from gato.model.modeling_gato import GatoModel
    from gato.tokenizers.text import TextTokenizer
    from gato.train.checkpoint import latest_checkpoint

    if threads:
        torch.set_num_threads(threads)
    for path in [checkpoint, *data]:
        if not Path(path).exists():
            raise SystemExit(f"{path} does not exist: run `make demo` first, or pass --checkpoint and --data")
    ckpt = latest_checkpoint(checkpoint) or Path(checkpoint)
    tok = ckpt / "tokenizer.model"
    return ckpt, GatoModel.from_pretrained(ckpt).eval(), TextTokenizer.load(tok) if tok.is_file() else None
