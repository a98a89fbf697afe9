"""The one checkpoint loader (:mod:`gato.inference.checkpoint`): what it returns for checkpoints with and without
text, run directories, and one named line for every file it cannot read, from the API, the console and the
benches."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
import torch

from gato.cli import main
from gato.inference.checkpoint import DEFAULT_MAX_CONTEXT, Pretrained, load_pretrained, resolve_checkpoint
from gato.model import GatoModel, get_preset

BENCH = Path(__file__).resolve().parents[2] / "bench"

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def save_checkpoint(d: Path, *, seq_len: int | None = None, text: bool = False) -> Path:
    """A random debug model in ``d``; ``seq_len`` writes a trainer state, ``text`` a small tokenizer."""
    torch.manual_seed(0)
    GatoModel(get_preset("debug")).save_pretrained(d)
    if seq_len is not None:
        (d / "trainer_state.json").write_text(json.dumps({"step": 3, "train_config": {"seq_len": seq_len}}))
    if text:
        from gato.tokenizers.text import TextTokenizer

        lines = [
            f"the {c} {s} is on the {p}"
            for c in ("red", "blue", "green")
            for s in ("ball", "box", "key")
            for p in ("left", "right", "top")
        ]
        TextTokenizer.train(lines, vocab_size=40, exact=False).save(d)
    return d


@pytest.fixture(scope="module")
def text_free(tmp_path_factory) -> Path:
    return save_checkpoint(tmp_path_factory.mktemp("ckpt"))


def test_text_free_checkpoint_has_no_tokenizer_and_the_paper_context(text_free):
    pre = load_pretrained(text_free)
    assert isinstance(pre, Pretrained) and pre.path == text_free
    assert pre.tokenizer is None
    assert pre.seq_len == DEFAULT_MAX_CONTEXT == 1024
    assert pre.config == get_preset("debug") and not pre.model.training


def test_run_directory_resolves_to_its_latest_checkpoint_with_its_tokenizer_and_seq_len(tmp_path):
    ckpt = save_checkpoint(tmp_path / "run" / "checkpoint-3", seq_len=128, text=True)
    pre = load_pretrained(tmp_path / "run")
    assert pre.path == ckpt and pre.seq_len == 128
    assert pre.tokenizer is not None and pre.tokenizer.decode(pre.tokenizer.encode("the red ball")) == "the red ball"
    bare = save_checkpoint(tmp_path / "bare")  # --tokenizer: a directory holding one, or a loaded tokenizer
    assert load_pretrained(bare, tokenizer=ckpt).tokenizer.vocab_size == pre.tokenizer.vocab_size
    assert load_pretrained(bare, tokenizer=pre.tokenizer).tokenizer is pre.tokenizer


def test_missing_checkpoint_and_tokenizer_are_named(tmp_path, text_free):
    with pytest.raises(FileNotFoundError, match="--checkpoint .*nope: no model.safetensors"):
        resolve_checkpoint(tmp_path / "nope")
    with pytest.raises(FileNotFoundError, match="--tokenizer .*nope: no SentencePiece model"):
        load_pretrained(text_free, tokenizer=tmp_path / "nope")


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for f in src.iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def truncated_weights(d: Path) -> Path:
    w = d / "model.safetensors"
    w.write_bytes(w.read_bytes()[: w.stat().st_size // 2])
    return w


def broken_config(d: Path) -> Path:
    c = d / "config.json"
    c.write_text(c.read_text()[:-10])  # cut inside the JSON object
    return c


def overwrite(name: str, data: bytes):
    """A spoiler that replaces the checkpoint's file ``name`` by ``data`` and returns its path."""

    def spoil(d: Path) -> Path:
        (d / name).write_bytes(data)
        return d / name

    return spoil


BAD_FILES = {
    "truncated-weights": (truncated_weights, "not a readable safetensors file"),
    "not-safetensors": (overwrite("model.safetensors", b"not safetensors"), "not a readable safetensors file"),
    "cut-config": (broken_config, "not a readable Gato config"),
    "unknown-config-key": (overwrite("config.json", b'{"n_layers": 2}'), "unknown GatoConfig keys"),
    "cut-trainer-state": (overwrite("trainer_state.json", b"{"), "not a readable trainer state"),
    "bad-tokenizer": (overwrite("tokenizer.model", b"garbage"), "not a readable SentencePiece model"),
}


@pytest.mark.parametrize("spoil, what", BAD_FILES.values(), ids=BAD_FILES)
def test_a_bad_file_raises_one_line_naming_it(text_free, tmp_path, spoil, what):
    bad = spoil(_copy(text_free, tmp_path / "ckpt"))
    with pytest.raises(ValueError) as info:
        load_pretrained(tmp_path / "ckpt")
    msg = str(info.value)
    assert msg.startswith(f"{bad}: ") and what in msg and "\n" not in msg


@pytest.mark.parametrize("spoil", [truncated_weights, broken_config], ids=["weights", "config"])
def test_the_console_prints_a_bad_file_as_one_line(text_free, tmp_path, monkeypatch, capsys, spoil):
    bad = spoil(_copy(text_free, tmp_path / "ckpt"))
    argv = [
        "gato",
        "eval",
        "--checkpoint",
        str(tmp_path / "ckpt"),
        "--tasks",
        "control/CartPole-v1",
        "--out",
        str(tmp_path / "o"),
    ]
    monkeypatch.setattr(sys, "argv", argv)
    monkeypatch.delenv("GATO_TRACEBACK", raising=False)
    assert main() == 2
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith(f"gato eval: error: {bad}: ") and "Traceback" not in "\n".join(err)
    assert len(err) == 2  # the error, then the hint that GATO_TRACEBACK=1 shows where it was raised


def test_finetune_refuses_a_bad_checkpoint_before_writing_its_out(text_free, tmp_path):
    from gato.finetune.runner import FinetuneConfig, run_finetune

    truncated_weights(_copy(text_free, tmp_path / "ckpt"))
    cfg = FinetuneConfig(
        checkpoint=str(tmp_path / "ckpt"),
        task="control/CartPole-v1",
        data=str(tmp_path),
        episodes=1,
        out=str(tmp_path / "out"),
        device="cpu",
    )
    with pytest.raises(ValueError, match="model.safetensors: not a readable safetensors file"):
        run_finetune(cfg, log=lambda *_: None)
    assert not (tmp_path / "out").exists()


def test_text_generation_needs_a_tokenizer(text_free):
    from gato.vl.generate import load_generator

    with pytest.raises(FileNotFoundError, match="has no tokenizer.model: pass a tokenizer"):
        load_generator(text_free)


def test_bench_loader_takes_text_free_checkpoints_and_names_bad_files(text_free, tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(BENCH))
    from _checkpoint import load_for_diagnosis

    ckpt, model, tok = load_for_diagnosis(str(text_free), [str(text_free)])
    assert ckpt == text_free and tok is None and not model.training
    bad = truncated_weights(_copy(text_free, tmp_path / "ckpt"))
    with pytest.raises(SystemExit, match="not a readable safetensors file") as info:
        load_for_diagnosis(str(tmp_path / "ckpt"), [])
    assert str(info.value).startswith(str(bad))
    with pytest.raises(SystemExit, match="does not exist: run `make demo` first"):
        load_for_diagnosis(str(tmp_path / "nope"), [])
