"""The time-based schedule: a run cut by --max-minutes ends with its learning rate at the cosine's floor."""

import json

import pytest
from gato_synthetic import SyntheticSampler

from gato.train import TrainConfig, latest_checkpoint, train
from gato.train.optim import lr_at, lr_at_fraction


def _cfg(out, **kw):
    base = dict(
        preset="debug",
        steps=100_000,
        seq_len=32,
        batch_size=2,
        save_every=100_000,
        log_every=1,
        progress=False,
        lr=1e-3,
        warmup_steps=5,
    )
    return TrainConfig(out=str(out), **{**base, **kw})


def _lrs(run):
    return [json.loads(line)["lr"] for line in (run / "metrics.jsonl").read_text().splitlines() if line]


def test_time_schedule_reaches_the_floor_when_the_budget_ends(tmp_path):
    cfg = _cfg(tmp_path / "run", max_minutes=0.05)
    assert cfg.resolved().schedule == "time"  # the CPU presets' default under --max-minutes
    train(cfg, SyntheticSampler(seq_len=32, batch_size=2, seed=0))
    lrs = _lrs(tmp_path / "run")
    assert len(lrs) > 10
    assert max(lrs) == pytest.approx(1e-3, rel=0.05)  # warmed up to the peak
    assert lrs[-1] == pytest.approx(1e-4, rel=0.1)  # min_lr_ratio 0.1 of the peak at the end
    assert all(a >= b - 1e-12 for a, b in zip(lrs[lrs.index(max(lrs)) :], lrs[lrs.index(max(lrs)) + 1 :]))
    state = json.loads((latest_checkpoint(tmp_path / "run") / "trainer_state.json").read_text())
    assert state["train_seconds"] >= 3.0 and state["warmup_end_seconds"] is not None


def test_time_schedule_resume_continues_the_clock(tmp_path):
    run = tmp_path / "run"
    train(_cfg(run, max_minutes=0.04), SyntheticSampler(seq_len=32, batch_size=2, seed=0))
    first = _lrs(run)
    # the budget is spent: a resumed run with the same budget stops at once, at the floor
    train(_cfg(run, max_minutes=0.04, resume=True), SyntheticSampler(seq_len=32, batch_size=2, seed=0))
    again = _lrs(run)
    assert len(again) <= len(first) + 1 and again[-1] == pytest.approx(1e-4, rel=0.1)
    # a larger budget continues from the floor's neighbourhood, not from a fresh warm-up
    train(_cfg(run, max_minutes=0.08, resume=True), SyntheticSampler(seq_len=32, batch_size=2, seed=0))
    more = _lrs(run)[len(again) :]
    assert more and max(more) < 1e-3 * 0.9


def test_steps_schedule_is_the_default_without_a_time_limit_and_time_needs_one(tmp_path):
    assert _cfg(tmp_path).resolved().schedule == "steps"
    assert _cfg(tmp_path, preset="gato-79m", max_minutes=1).resolved().schedule == "steps"  # appendix D's
    with pytest.raises(ValueError, match="--schedule time needs --max-minutes"):
        _cfg(tmp_path, schedule="time").resolved()


def test_lr_at_fraction_is_the_step_cosine():
    kw = dict(max_lr=1e-3, warmup_steps=10, decay_steps=110, min_lr_ratio=0.1, constant=False)
    for step in (10, 35, 60, 110, 500):
        frac = (step - 10) / 100
        assert lr_at_fraction(frac, **kw) == pytest.approx(lr_at(step, **kw))
