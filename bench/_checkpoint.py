"""Shared set-up of the benches that diagnose a trained checkpoint (``action_vs_marginal``, ``expert_state_replay``,
``on_policy_agreement``), on the one checkpoint loader (:func:`gato.inference.checkpoint.load_pretrained`)."""

from __future__ import annotations

from pathlib import Path


def load_for_diagnosis(checkpoint: str, data: list[str], threads: int = 0):
    """Check that ``checkpoint`` and ``data`` exist (naming the missing one and how to make it), set torch's
    thread count if ``threads``, and return ``(checkpoint dir, model in eval mode, its text tokenizer or None when
    the checkpoint was trained on data without text)``. A bad checkpoint file ends the bench with its one line."""
    import torch

    from gato.inference.checkpoint import load_pretrained

    if threads:
        torch.set_num_threads(threads)
    for path in [checkpoint, *data]:
        if not Path(path).exists():
            raise SystemExit(f"{path} does not exist: run `make demo` first, or pass --checkpoint and --data")
    try:
        pre = load_pretrained(checkpoint)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(str(e)) from e
    return pre.path, pre.model, pre.tokenizer
