"""Train 20 steps, crash, resume to 40 == uninterrupted 40 (stochastic depth and dropout on, bf16)."""

import json

import pytest
import torch
from gato_synthetic import SyntheticSampler
from safetensors.torch import load_file

from gato.train import TrainConfig, latest_checkpoint, train
from gato.train import checkpoint as ckpt_io


class CrashingSampler(SyntheticSampler):
    def __init__(self, *a, crash_at: int, **kw):
        super().__init__(*a, **kw)
        self.crash_at = crash_at

    def next_batch(self):
        if self.step == self.crash_at:
            raise RuntimeError("simulated crash")
        return super().next_batch()


def _cfg(out, **kw):
    base = dict(preset="debug", steps=40, seq_len=64, batch_size=2, save_every=20, log_every=1, progress=False)
    base.update(dropout=0.1, stochastic_depth=0.1, precision="bf16")  # forced: auto picks fp32 on an AVX2 CPU
    return TrainConfig(out=str(out), **{**base, **kw})


def _sampler(cls=SyntheticSampler, **kw):
    return cls(seq_len=64, batch_size=2, seed=0, **kw)


def test_resume_after_crash_repeats_uninterrupted_run_exactly(tmp_path):
    full = train(_cfg(tmp_path / "a"), _sampler())
    assert [h["step"] for h in full] == list(range(1, 41))

    with pytest.raises(RuntimeError, match="simulated crash"):
        train(_cfg(tmp_path / "b"), _sampler(CrashingSampler, crash_at=25))
    assert latest_checkpoint(tmp_path / "b").name == "checkpoint-20"
    resumed = train(_cfg(tmp_path / "b", resume=True), _sampler())

    assert [h["step"] for h in resumed] == list(range(21, 41))
    assert [h["loss"] for h in resumed] == [h["loss"] for h in full[20:]]  # bit-identical
    a = load_file(str(tmp_path / "a" / "checkpoint-40" / "model.safetensors"))
    b = load_file(str(tmp_path / "b" / "checkpoint-40" / "model.safetensors"))
    assert all(torch.equal(a[k], b[k]) for k in a)
    # metrics.jsonl: records logged after the checkpoint by the crashed run are replaced, not duplicated
    steps = [json.loads(line)["step"] for line in (tmp_path / "b" / "metrics.jsonl").read_text().splitlines()]
    assert steps == list(range(1, 41))
    assert train(_cfg(tmp_path / "b", resume=True), _sampler()) == []  # already at --steps


def test_resume_without_saved_rng_state_differs(tmp_path, monkeypatch):
    """Guard against a vacuous exactness test: stochastic depth / dropout draws come from the saved RNG."""
    full = train(_cfg(tmp_path / "a", steps=24), _sampler())
    with pytest.raises(RuntimeError):
        train(_cfg(tmp_path / "b", steps=24), _sampler(CrashingSampler, crash_at=21))
    monkeypatch.setattr(ckpt_io, "set_rng_state", lambda state: None)
    resumed = train(_cfg(tmp_path / "b", steps=24, resume=True), _sampler())
    assert [h["loss"] for h in resumed] != [h["loss"] for h in full[20:]]


def test_max_minutes_stops_early_with_a_checkpoint_and_resume_continues(tmp_path):
    out = tmp_path / "t"
    hist = train(_cfg(out, steps=30, max_minutes=1e-6), _sampler())
    assert len(hist) == 1  # the deadline passes during the first step
    assert latest_checkpoint(out).name == "checkpoint-1"
    rest = train(_cfg(out, steps=3, resume=True), _sampler())
    assert [h["step"] for h in rest] == [2, 3]
    with pytest.raises(ValueError, match="--max-minutes -1: must be >= 0"):
        TrainConfig(out=str(out), preset="debug", max_minutes=-1).resolved()


def test_compiled_blocks_resume_repeats_the_uninterrupted_run_exactly(tmp_path):
    """gato.train.compiling: the warm-up draws no random numbers, and the compiled stochastic depth and dropout
    draw theirs from the checkpointed generator."""
    full = train(_cfg(tmp_path / "a", steps=30, save_every=10, compile=True), _sampler())
    with pytest.raises(RuntimeError, match="simulated crash"):
        train(_cfg(tmp_path / "b", steps=30, save_every=10, compile=True), _sampler(CrashingSampler, crash_at=15))
    resumed = train(_cfg(tmp_path / "b", steps=30, save_every=10, compile=True, resume=True), _sampler())
    assert [h["loss"] for h in resumed] == [h["loss"] for h in full[10:]]
