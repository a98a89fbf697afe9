import json
import random
import shutil

import numpy as np
import pytest
import torch
from gato_synthetic import SyntheticSampler

from gato.model import GatoModel, get_preset
from gato.tokenizers.text import TextTokenizer
from gato.train import TrainConfig, latest_checkpoint, load_checkpoint, save_checkpoint, train
from gato.train import checkpoint as ckpt_io
from gato.train.distributed import DistInfo
from gato.train.optim import build_optimizer


def _cfg(out, **kw):
    base = dict(preset="debug", steps=6, seq_len=48, batch_size=2, save_every=3, log_every=1, progress=False)
    return TrainConfig(out=str(out), **{**base, **kw})


def _sampler(**kw):
    return SyntheticSampler(seq_len=48, batch_size=2, seed=0, **kw)


def _model_and_opt(steps=2):
    torch.manual_seed(0)
    model = GatoModel(get_preset("debug"))
    opt = build_optimizer(model, finetune=False, lr=1e-3, weight_decay=0.1)
    batch = _sampler().batch_at(0)
    for _ in range(steps):
        model(batch).loss.backward()
        opt.step()
        opt.zero_grad()
    return model, opt


def _save(run_dir, step, model, opt):
    return save_checkpoint(
        run_dir, step, model, opt, DistInfo(), config=model.config, trainer_state={}, sampler_state={"step": step}
    )


def test_optimizer_and_model_state_round_trip_exactly(tmp_path):
    model, opt = _model_and_opt()
    path = _save(tmp_path, 2, model, opt)
    assert {p.name for p in path.iterdir()} == {
        "config.json",
        "model.safetensors",
        "optimizer.safetensors",
        "trainer_state.json",
        "rank_0.json",
    }  # tensors in safetensors, everything else JSON: nothing to unpickle
    fresh = GatoModel(get_preset("debug"))
    fresh_opt = build_optimizer(fresh, finetune=False, lr=1e-3, weight_decay=0.1)
    state, rank_state = load_checkpoint(path, fresh, fresh_opt, DistInfo())
    assert state["step"] == 2 and rank_state["sampler"] == {"step": 2}
    for (n, p), q in zip(model.named_parameters(), fresh.parameters()):
        assert torch.equal(p, q), n
        s, t = opt.state[p], fresh_opt.state[q]
        assert s.keys() == t.keys() and all(torch.equal(s[k], t[k]) for k in s)
    assert [g["weight_decay"] for g in fresh_opt.param_groups] == [0.1, 0.0]
    assert fresh_opt.param_groups[0]["betas"] == (0.9, 0.95)


def test_rng_state_round_trip():
    ckpt_io.set_rng_state(json.loads(json.dumps(ckpt_io.rng_state())))  # survives JSON
    state = json.loads(json.dumps(ckpt_io.rng_state()))
    a = (torch.rand(3), np.random.rand(3), random.random())
    ckpt_io.set_rng_state(state)
    b = (torch.rand(3), np.random.rand(3), random.random())
    assert torch.equal(a[0], b[0]) and np.array_equal(a[1], b[1]) and a[2] == b[2]


def test_crash_mid_write_leaves_previous_checkpoint_loadable(tmp_path, monkeypatch):
    model, opt = _model_and_opt()
    _save(tmp_path, 2, model, opt)

    def boom(*a, **kw):
        raise OSError("disk full")

    monkeypatch.setattr(ckpt_io, "_flatten_optimizer", boom)  # dies after model.safetensors is written
    with pytest.raises(OSError, match="disk full"):
        _save(tmp_path, 3, model, opt)
    assert (tmp_path / "latest").read_text().strip() == "checkpoint-2"
    assert not (tmp_path / "checkpoint-3").exists()
    assert latest_checkpoint(tmp_path).name == "checkpoint-2"
    fresh = GatoModel(get_preset("debug"))
    fresh_opt = build_optimizer(fresh, finetune=False, lr=1e-3, weight_decay=0.1)
    load_checkpoint(latest_checkpoint(tmp_path), fresh, fresh_opt, DistInfo())
    monkeypatch.undo()
    _save(tmp_path, 3, model, opt)  # a later save replaces the stale temporary directory
    assert latest_checkpoint(tmp_path).name == "checkpoint-3"
    assert not list(tmp_path.glob(".tmp-*"))


def test_latest_pointer_to_incomplete_dir_falls_back(tmp_path):
    model, opt = _model_and_opt(1)
    _save(tmp_path, 1, model, opt)
    (tmp_path / "checkpoint-9").mkdir()  # no trainer_state.json: incomplete
    (tmp_path / "latest").write_text("checkpoint-9\n")
    assert latest_checkpoint(tmp_path).name == "checkpoint-1"


def test_checkpoint_dir_alone_loads_model_and_tokenizer(tmp_path):
    rng = random.Random(0)
    vocab = "agent moves left right up down picks the red green blue box door key ball opens goes to".split()
    tok = TextTokenizer.train([" ".join(rng.choices(vocab, k=12)) for _ in range(400)], vocab_size=40)
    train(_cfg(tmp_path / "run", steps=3, keep_last=1), _sampler(text_tokenizer=tok))
    ckpt = latest_checkpoint(tmp_path / "run")
    moved = tmp_path / "moved"
    shutil.copytree(ckpt, moved)
    model = GatoModel.from_pretrained(moved)
    assert model.config.name == "debug"
    assert TextTokenizer.load(moved).encode("the agent").tolist() == tok.encode("the agent").tolist()
    assert [p.name for p in (tmp_path / "run").glob("checkpoint-*")] == ["checkpoint-3"]  # keep_last=1


def test_existing_run_needs_resume_flag(tmp_path):
    train(_cfg(tmp_path, steps=3), _sampler())
    with pytest.raises(ValueError, match="--resume"):
        train(_cfg(tmp_path, steps=6), _sampler())


def test_finetune_from_pretrained_uses_appendix_e_setup(tmp_path):
    train(_cfg(tmp_path / "pre", steps=3), _sampler())
    with pytest.raises(ValueError, match="--init-from"):
        _cfg(tmp_path / "ft", finetune=True).resolved()
    ft = _cfg(tmp_path / "ft", steps=3, finetune=True, init_from=str(tmp_path / "pre" / "checkpoint-3"), preset=None)
    train(ft, _sampler())
    config = json.loads((tmp_path / "ft" / "checkpoint-3" / "config.json").read_text())
    assert config["dropout"] == 0.1 and config["stochastic_depth"] == 0.0
    lrs = [json.loads(line)["lr"] for line in (tmp_path / "ft" / "metrics.jsonl").read_text().splitlines()]
    assert lrs == [1e-5] * 3
    from safetensors import safe_open

    with safe_open(str(tmp_path / "ft" / "checkpoint-3" / "optimizer.safetensors"), "pt") as f:
        groups = json.loads(f.metadata()["param_groups"])
    assert len(groups) == 1 and groups[0]["weight_decay"] == 0 and not groups[0]["decoupled_weight_decay"]  # Adam


def test_zero_action_inputs_flag_is_saved_in_config(tmp_path):
    train(_cfg(tmp_path, steps=3, zero_action_inputs=True), _sampler())
    c = GatoModel.from_pretrained(tmp_path / "checkpoint-3").config
    assert c.zero_action_inputs and c.zero_continuous_actions  # appendix G's reading unless asked otherwise
    train(_cfg(tmp_path / "d", steps=2, zero_action_inputs=True, zero_continuous_actions=False), _sampler())
    assert not GatoModel.from_pretrained(tmp_path / "d" / "checkpoint-2").config.zero_continuous_actions


def test_metrics_jsonl_and_tensorboard(tmp_path):
    train(_cfg(tmp_path, steps=4, log_every=2, batch_size=3), SyntheticSampler(seq_len=48, batch_size=3, seed=0))
    records = [json.loads(line) for line in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["step"] for r in records] == [2, 4]
    for r in records:
        assert {"step", "loss", "tokens_per_s", "lr", "mfu", "loss/text", "loss/action", "grad_norm"} <= r.keys()
        assert {"loss/domain/control/discrete", "loss/domain/control/image", "loss/domain/text"} <= r.keys()
    assert list((tmp_path / "tensorboard").glob("events.out.tfevents.*"))


def test_model_options_are_saved_in_config_and_unset_ones_keep_the_preset(tmp_path):
    train(_cfg(tmp_path / "a", steps=2, value_embedding=True, kind_embedding=True, label_sigma=4.0), _sampler())
    c = GatoModel.from_pretrained(tmp_path / "a" / "checkpoint-2").config
    assert c.value_embedding and c.kind_embedding and c.continuous_label_sigma == 4.0
    train(_cfg(tmp_path / "b", steps=2), _sampler())
    c = GatoModel.from_pretrained(tmp_path / "b" / "checkpoint-2").config
    p = get_preset("debug")
    assert (c.value_embedding, c.kind_embedding, c.zero_action_inputs) == (
        p.value_embedding,
        p.kind_embedding,
        p.zero_action_inputs,
    )


def test_model_option_flags_parse_both_ways():
    import argparse

    from gato.train.config import add_arguments, from_args

    ap = argparse.ArgumentParser()
    add_arguments(ap)
    on = from_args(
        ap.parse_args(
            [
                "--out",
                "r",
                "--value-embedding",
                "--no-zero-action-inputs",
                "--no-zero-continuous-actions",
                "--label-sigma",
                "8",
                "--no-obs-text-targets",
                "--schedule",
                "time",
                "--max-minutes",
                "1",
            ]
        )
    )
    assert on.value_embedding is True and on.zero_action_inputs is False and on.label_sigma == 8.0
    assert on.zero_continuous_actions is False
    assert on.obs_text_targets is False and on.schedule == "time"
    unset = from_args(ap.parse_args(["--out", "r"]))
    assert unset.value_embedding is None and unset.zero_action_inputs is None and unset.obs_text_targets is None
    with pytest.raises(ValueError, match="--label-sigma"):
        TrainConfig(out="r", preset="debug", label_sigma=-1.0).resolved()
    # packing: the preset decides unless --pack / --no-pack says otherwise
    from gato.train.config import PRESET_DEFAULTS

    for preset, d in PRESET_DEFAULTS.items():
        assert TrainConfig(out="r", preset=preset).resolved().pack is d["pack"]
    assert from_args(ap.parse_args(["--out", "r", "--pack"])).pack is True
    assert TrainConfig(out="r", preset="tiny", pack=not PRESET_DEFAULTS["tiny"]["pack"]).resolved().pack is (
        not PRESET_DEFAULTS["tiny"]["pack"]
    )


@pytest.mark.slow
def test_compiled_training_checkpoints_load_into_the_eager_model(tmp_path):
    """--compile compiles the blocks in place: the checkpoint's names and weights are the eager model's."""
    train(_cfg(tmp_path / "c", steps=3, compile=True, stochastic_depth=0.0), _sampler())
    train(_cfg(tmp_path / "e", steps=3, stochastic_depth=0.0), _sampler())
    compiled = GatoModel.from_pretrained(tmp_path / "c" / "checkpoint-3").eval()
    eager = GatoModel.from_pretrained(tmp_path / "e" / "checkpoint-3").eval()
    batch = _sampler().batch_at(9)
    with torch.no_grad():
        torch.testing.assert_close(compiled(batch).loss, eager(batch).loss, atol=2e-3, rtol=2e-3)
