"""Golden losses and logits of the ``debug`` preset: fixed seed, synthetic data, fp32, one thread, stochastic
depth on.

The values were recorded on the project's 2-core Xeon (torch 2.13.0 CPU). A change in the model, the loss,
the optimizer, the schedule or the data path moves them; re-record only for an intended change.

The losses alone miss attention changes: 20 steps at loss ~10.4 are dominated by the 33,025-entry
vocabulary (turning rotary positions off moves them by ~1e-6 relative). So the test also pins the trained
model's logits of the true next token at a few in-window positions of a held-out batch, which move by ~1e-4
when attention changes; the second test checks that they do.
"""

import pytest
import torch
from gato_synthetic import SyntheticSampler

from gato.model.modeling_gato import GatoModel
from gato.train import TrainConfig, train

GOLDEN = [
    10.3918,
    10.420647,
    10.388097,
    10.401846,
    10.384363,
    10.396021,
    10.379412,
    10.413851,
    10.352056,
    10.351249,
    10.350065,
    10.355802,
    10.309821,
    10.290842,
    10.359921,
    10.310374,
    10.258905,
    10.26525,
    10.248225,
    10.121866,
]
POSITIONS = [8, 16, 24, 32]  # every row of the held-out batch is valid there (its shortest row has 37 tokens)
GOLDEN_LOGITS = [
    -0.056671,
    0.151934,
    0.449534,
    0.060403,
    0.146757,
    0.169122,
    0.20346,
    -0.061195,
    0.414642,
    -0.087858,
    0.027636,
    0.599368,
]  # (row, position) in row-major order
LOGIT_ATOL = 2e-5


def _train(tmp_path, **overrides) -> tuple[list[float], list[float]]:
    cfg = TrainConfig(
        out=str(tmp_path),
        preset="debug",
        steps=20,
        decay_steps=30,
        seq_len=64,
        batch_size=4,
        precision="fp32",
        log_every=10,
        save_every=20,
        progress=False,
        **overrides,
    )
    losses = [h["loss"] for h in train(cfg, SyntheticSampler(seq_len=64, batch_size=4, seed=0))]
    model = GatoModel.from_pretrained(tmp_path / "checkpoint-20").eval()
    batch = SyntheticSampler(seq_len=64, batch_size=3, seed=1, train=False).batch_at(0)
    assert int(batch["valid"].sum(1).min()) > POSITIONS[-1] + 1
    with torch.no_grad():
        logits = model(batch, logits="all").logits  # (B, T, V)
    tok = batch["tokens"]
    picked = [float(logits[r, p, tok[r, p + 1]]) for r in range(tok.shape[0]) for p in POSITIONS]
    return losses, picked


def test_debug_golden_losses_and_logits(tmp_path):
    losses, picked = _train(tmp_path)
    assert losses == pytest.approx(GOLDEN, rel=2e-5)
    assert sum(losses[-5:]) / 5 < sum(losses[:5]) / 5 - 0.05  # it learns
    assert picked == pytest.approx(GOLDEN_LOGITS, abs=LOGIT_ATOL)


def test_golden_logits_see_an_attention_change(tmp_path):
    _, picked = _train(tmp_path, no_rope=True)  # no order signal in attention (config.rope=False)
    assert picked != pytest.approx(GOLDEN_LOGITS, abs=LOGIT_ATOL)
