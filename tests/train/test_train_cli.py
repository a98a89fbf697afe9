import argparse
from dataclasses import fields

import pytest

from gato.cli import build_parser, main
from gato.train.config import TrainConfig, add_arguments, from_args


def test_every_config_field_is_a_flag_with_help():
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    actions = {a.dest: a for a in parser._actions}
    for f in fields(TrainConfig):
        assert f.name in actions and actions[f.name].help, f.name


def test_cli_parses_into_typed_config():
    args = build_parser().parse_args(
        "train --preset tiny --data d1 d2 --out runs/x --steps 7 --resume --seed 3 --batch-size 4 --seq-len 256 "
        "--lr 3e-4 --save-every 2 --log-every 1 --tokenizer tok.model --init-from ck --finetune "
        "--zero-action-inputs --no-progress".split()
    )
    cfg = from_args(args)
    assert cfg.data == ("d1", "d2") and cfg.steps == 7 and cfg.resume and cfg.seed == 3
    assert (cfg.batch_size, cfg.seq_len, cfg.lr, cfg.save_every, cfg.log_every) == (4, 256, 3e-4, 2, 1)
    assert cfg.tokenizer == "tok.model" and cfg.init_from == "ck" and cfg.finetune and cfg.zero_action_inputs
    assert not cfg.progress and cfg.precision == "auto"


def test_unknown_preset_is_a_clear_error(tmp_path, capsys):
    assert main(["train", "--preset", "gato-huge", "--out", str(tmp_path), "--data", "x"]) == 2
    err = capsys.readouterr().err
    assert "gato-huge" in err and "debug, tiny, small, gato-79m, gato-364m, gato-1.18b" in err


def test_missing_out_is_rejected():
    with pytest.raises(SystemExit):
        build_parser().parse_args(["train", "--preset", "debug"])


def test_domain_weights_flag_reaches_the_sampler(monkeypatch):
    import gato.data.sampler as sampler_mod
    from gato.train.distributed import DistInfo
    from gato.train.loop import build_sampler

    cfg = from_args(
        build_parser().parse_args(
            "train --preset debug --data d --out o --domain-weights babyai=3 metaworld=2.5 atari=0".split()
        )
    )
    assert cfg.domain_weights == ("babyai=3", "metaworld=2.5", "atari=0")
    assert cfg.domain_weight_map() == {"babyai": 3.0, "metaworld": 2.5, "atari": 0.0}
    assert cfg.to_dict()["domain_weights"] == ["babyai=3", "metaworld=2.5", "atari=0"]
    seen = {}
    monkeypatch.setattr(sampler_mod, "MixtureSampler", lambda dirs, **kw: seen.update(kw))
    build_sampler(cfg.resolved(), DistInfo())
    assert seen["domain_weights"] == {"babyai": 3.0, "metaworld": 2.5, "atari": 0.0}
    build_sampler(TrainConfig(out="o", preset="debug", data=("d",)).resolved(), DistInfo())
    assert seen["domain_weights"] is None  # uniform over domains


@pytest.mark.parametrize("item", ["babyai", "=2", "babyai=-1", "babyai=x", "babyai=inf", "babyai=nan"])
def test_bad_domain_weights_name_the_item(item):
    with pytest.raises(ValueError, match="is not DOMAIN=W"):
        TrainConfig(out="o", preset="debug", data=("d",), domain_weights=(item,)).resolved()


def test_a_domain_weighted_twice_is_rejected():
    with pytest.raises(ValueError, match="given twice"):
        TrainConfig(out="o", preset="debug", data=("d",), domain_weights=("a=1", "a=2")).resolved()


@pytest.mark.parametrize(
    "field, value, message",
    [
        ("batch_size", 0, "--batch-size 0: must be >= 1"),  # not silently the preset's 4
        ("seq_len", 0, "--seq-len 0: must be >= 2 tokens"),
        ("decay_steps", 0, "--decay-steps 0: must be >= 1"),
        ("warmup_steps", -1, "--warmup-steps -1: must be >= 0"),
        ("min_lr_ratio", 2.0, r"--min-lr-ratio 2.0: must be in \[0, 1\]"),
        ("keep_last", -1, "--keep-last -1: must be >= 0"),
        ("grad_clip", -1.0, "--grad-clip -1.0: must be >= 0"),
        ("weight_decay", -0.1, "--weight-decay -0.1: must be >= 0"),
        ("beta2", 1.0, r"--beta2 1.0: must be in \[0, 1\)"),
        ("lr", float("nan"), "--lr nan: must be > 0"),
        ("num_threads", -1, r"--num-threads -1: must be >= 0 \(0: PyTorch's default\)"),
    ],
)
def test_bad_training_numbers_are_refused(field, value, message):
    with pytest.raises(ValueError, match=message):
        TrainConfig(out="o", preset="debug", data=("d",), **{field: value}).resolved()


def test_a_preset_that_contradicts_init_from_is_refused(tmp_path, capsys):
    from gato.cli import main
    from gato.model import GatoModel, get_preset

    GatoModel(get_preset("debug")).save_pretrained(tmp_path / "ck")
    args = ["train", "--init-from", str(tmp_path / "ck"), "--data", str(tmp_path), "--out", str(tmp_path / "r")]
    assert main([*args, "--preset", "tiny"]) == 2
    assert "--preset tiny conflicts with --init-from" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_auto_precision_is_resolved_once_printed_first_and_recorded(tmp_path, capsys, monkeypatch):
    import json

    from gato_synthetic import SyntheticSampler

    import gato.utils.precision as precision_mod
    from gato.train import train

    monkeypatch.setattr(precision_mod, "read_cpu_info", lambda: ("AMD EPYC", frozenset({"avx2"})))
    cfg = TrainConfig(
        out=str(tmp_path),
        preset="debug",
        steps=1,
        seq_len=32,
        batch_size=2,
        device="cpu",
        save_every=1,
        log_every=1,
        progress=False,
    )
    assert cfg.precision == "auto"
    train(cfg, SyntheticSampler(seq_len=32, batch_size=2, seed=0))
    first = capsys.readouterr().out.splitlines()[0]
    assert first == "gato train: precision: fp32 (auto: CPU 'AMD EPYC' has no AMX or AVX512-BF16)"
    state = json.loads((tmp_path / "checkpoint-1" / "trainer_state.json").read_text())
    assert state["train_config"]["precision"] == "fp32"  # the resolved value, never "auto"


def test_history_steps_flag_reaches_the_sampler_and_bad_rules_are_refused(monkeypatch):
    import gato.data.sampler as sampler_mod
    from gato.train.distributed import DistInfo
    from gato.train.loop import build_sampler

    argv = "train --preset debug --data d --out o --history-steps babyai/*=0 control/*=2".split()
    cfg = from_args(build_parser().parse_args(argv))
    assert cfg.to_dict()["history_steps"] == ["babyai/*=0", "control/*=2"]
    seen = {}
    monkeypatch.setattr(sampler_mod, "MixtureSampler", lambda dirs, **kw: seen.update(kw))
    build_sampler(cfg.resolved(), DistInfo())
    assert seen["history_steps"] == ["babyai/*=0", "control/*=2"]
    build_sampler(TrainConfig(out="o", preset="debug", data=("d",)).resolved(), DistInfo())
    assert seen["history_steps"] == []  # unlimited: the paper's context
    for bad in ("babyai/*=x", "babyai/*=-1", ""):
        with pytest.raises(ValueError, match="--history-steps"):
            TrainConfig(out="o", preset="debug", data=("d",), history_steps=(bad,)).resolved()


def test_summary_only_flag_reaches_the_model_and_the_sampler(monkeypatch, tmp_path):
    import gato.data.sampler as sampler_mod
    from gato.model import get_preset
    from gato.train.distributed import DistInfo
    from gato.train.loop import _model_config, build_sampler

    argv = "train --preset tiny --data d --out o --summary-only".split()
    cfg = from_args(build_parser().parse_args(argv)).resolved()
    assert cfg.summary_only is True
    mc = _model_config(get_preset("tiny"), cfg)
    assert mc.summary_only and mc.timestep_summary
    seen = {}
    monkeypatch.setattr(sampler_mod, "MixtureSampler", lambda dirs, **kw: seen.update(kw))
    build_sampler(cfg, DistInfo(), summary_only=mc.summary_only)
    assert seen["summary_only"] is True
    # the summary carries the dropped tokens, so one without the other is refused by name
    off = from_args(build_parser().parse_args(argv + ["--no-timestep-summary"])).resolved()
    with pytest.raises(ValueError, match="summary_only=True needs timestep_summary"):
        _model_config(get_preset("tiny"), off)
