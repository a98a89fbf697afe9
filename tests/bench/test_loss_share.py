"""``bench/loss_share.py``: each domain's share of the loss under eq. 2 and under ``loss_per_sequence``."""

import sys
from pathlib import Path

import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "bench"))
from loss_share import shares  # noqa: E402


class TwoDomains:
    """Batches of 4 rows: rows 0-2 domain 'a' with 10 targets each, row 3 domain 'b' with 90."""

    domains = ["a", "b"]

    def next_batch(self):
        mask = torch.zeros(4, 101, dtype=torch.bool)
        mask[:3, 1:11] = True
        mask[3, 1:91] = True
        mask[:, 0] = True  # position 0 is never a target of eq. 2 (nothing predicts it)
        return {"loss_mask": mask, "domain": torch.tensor([0, 0, 0, 1])}


def test_shares_follow_targets_under_eq2_and_sequences_per_sequence():
    out = shares(TwoDomains(), batches=3)
    assert out["a"]["sequences"] == 9 and out["b"]["sequences"] == 3
    assert out["a"]["targets_per_sequence"] == 10.0 and out["b"]["targets_per_sequence"] == 90.0
    assert out["a"]["share_per_target"] == pytest.approx(0.25) and out["b"]["share_per_target"] == pytest.approx(0.75)
    assert out["a"]["share_per_sequence"] == pytest.approx(0.75)
    assert sum(r["share_per_sequence"] for r in out.values()) == pytest.approx(1.0)
