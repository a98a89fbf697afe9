"""``--live-vocab``: a new run's output covers the text ids its tokenizer has; resume and --init-from keep it."""

import json
from types import SimpleNamespace

import pytest
from gato_synthetic import SyntheticSampler

from gato.train import TrainConfig, latest_checkpoint, train
from gato.train.config import PRESET_DEFAULTS


def _run(out, tokenizer_size=None, **kw):
    sampler = SyntheticSampler(seq_len=64, batch_size=2, seed=0)
    sampler.text_tokenizer = SimpleNamespace(vocab_size=tokenizer_size, save=lambda d: None) if tokenizer_size else None
    base = dict(preset="debug", steps=3, seq_len=64, batch_size=2, save_every=3, log_every=1, progress=False)
    train(TrainConfig(out=str(out), **{**base, **kw}), sampler)
    return json.loads((latest_checkpoint(out) / "config.json").read_text())["text_vocab_size"]


def test_live_vocab_sizes_the_output_by_the_tokenizer_and_keeps_it_through_resume(tmp_path):
    assert PRESET_DEFAULTS["tiny"]["live_vocab"] and PRESET_DEFAULTS["small"]["live_vocab"]
    assert not PRESET_DEFAULTS["debug"]["live_vocab"] and not PRESET_DEFAULTS["gato-79m"]["live_vocab"]
    assert _run(tmp_path / "debug") == 0  # the debug preset (golden losses) and the paper presets: all ids
    assert _run(tmp_path / "none", live_vocab=True) == 1024  # no tokenizer: the discrete values' ids only
    assert _run(tmp_path / "small", 200, live_vocab=True) == 1024
    assert _run(tmp_path / "tok", 3000, live_vocab=True) == 3000
    assert _run(tmp_path / "big", 32000, live_vocab=True) == 0  # the paper's tokenizer fills the range
    # a resumed run keeps its checkpoint's size whatever the tokenizer now
    assert _run(tmp_path / "tok", 5000, live_vocab=True, steps=5, resume=True) == 3000
    # --init-from widens to a larger tokenizer (every embedding row exists) and never narrows
    tok, lit = str(latest_checkpoint(tmp_path / "tok")), str(latest_checkpoint(tmp_path / "debug"))
    assert _run(tmp_path / "wide", 6000, live_vocab=True, init_from=tok) == 6000
    assert _run(tmp_path / "keep", 2000, live_vocab=True, init_from=tok) == 3000
    assert _run(tmp_path / "lit", 2000, init_from=lit) == 0  # a literal checkpoint stays literal


def test_no_live_vocab_is_the_literal_reading_on_a_cpu_preset(tmp_path):
    cfg = TrainConfig(out=str(tmp_path), preset="tiny", live_vocab=False).resolved()
    assert cfg.live_vocab is False
    assert TrainConfig(out=str(tmp_path), preset="tiny").resolved().live_vocab is True
    from gato.cli import build_parser
    from gato.train.config import from_args

    args = "train --preset tiny --data d --out o --no-live-vocab".split()
    assert from_args(build_parser().parse_args(args)).resolved().live_vocab is False
    with pytest.raises(SystemExit):  # the flag is negatable, not a value
        build_parser().parse_args("train --preset tiny --data d --out o --live-vocab yes".split())
