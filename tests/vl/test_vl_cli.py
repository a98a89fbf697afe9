"""``gato chat`` (piped stdin), ``gato caption`` and ``gato vl-data`` on a random ``debug`` checkpoint."""

import io
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from gato.cli import main
from gato.model import GatoModel, get_preset
from gato.vl.samples import demo_samples, md_escape
from gato.vl.scenes import build_synthetic_vl, make_caption_examples

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def ckpt(tmp_path_factory, vl_tok):
    d = tmp_path_factory.mktemp("ckpt")
    torch.manual_seed(0)
    GatoModel(get_preset("debug")).save_pretrained(d)
    vl_tok.save(d)
    (d / "trainer_state.json").write_text(json.dumps({"train_config": {"seq_len": 128}}))
    return d


def _replies(out: str) -> list[str]:
    return [line for line in out.splitlines() if line.startswith("Gato: ")]


def test_chat_with_piped_stdin_replies_per_line_and_exits_on_eof(ckpt):
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src"), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "gato.cli", "chat", "--checkpoint", str(ckpt), "--max-tokens", "6", "--seed", "0"],
        input="hello there\n\nwhere is the red circle?\n",
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    assert len(_replies(proc.stdout)) == 2  # the empty line is skipped; EOF ends the session
    assert "User: " not in proc.stdout  # no interactive prompt when stdin is a pipe


def test_chat_quit_and_seeded_replies_repeat(ckpt, monkeypatch, capsys):
    def chat(text):
        monkeypatch.setattr(sys, "stdin", io.StringIO(text))
        assert main(["chat", "--checkpoint", str(ckpt), "--max-tokens", "5", "--seed", "7"]) == 0
        return _replies(capsys.readouterr().out)

    first = chat("hi\n/quit\nnever read\n")
    assert len(first) == 1
    assert chat("hi\n") == first
    with pytest.raises(ValueError, match=r"--max-tokens 128: must be in \[1, "):
        main(["chat", "--checkpoint", str(ckpt), "--max-tokens", "128"])


def test_caption_prints_one_line_per_image(ckpt, tmp_path, capsys):
    scene = tmp_path / "scene.png"
    Image.fromarray(make_caption_examples(1, "heldout")[0].image).save(scene)
    odd = tmp_path / "odd.png"  # not square, not a multiple of 16: fitted like the training data
    Image.fromarray(np.random.default_rng(0).integers(0, 255, (50, 83, 3), dtype=np.uint8)).save(odd)
    assert (
        main(["caption", "--checkpoint", str(ckpt), str(scene), str(odd), "--temperature", "0", "--max-tokens", "6"])
        == 0
    )
    lines = capsys.readouterr().out.strip().splitlines()
    assert [line.split("\t")[0] for line in lines] == [str(scene), str(odd)]
    assert all(len(line.split("\t")[1]) > 0 for line in lines)
    assert (
        main(
            [
                "caption",
                "--checkpoint",
                str(ckpt),
                str(scene),
                "--question",
                "what colour is the circle?",
                "--max-tokens",
                "3",
                "--seed",
                "1",
            ]
        )
        == 0
    )
    assert capsys.readouterr().out.startswith(f"{scene}\t")
    with pytest.raises(ValueError, match="missing.png: cannot read image"):
        main(["caption", "--checkpoint", str(ckpt), str(tmp_path / "missing.png")])


def test_vl_data_command_builds_scenes(tmp_path, capsys):
    assert main(["vl-data", "--out", str(tmp_path), "--parts", "scenes", "--n-train", "3", "--n-heldout", "2"]) == 0
    card = json.loads((tmp_path / "vision__captions-synthetic" / "card.json").read_text())
    assert card["examples"] == {"train": 3, "heldout": 2}


def test_demo_samples_sections(ckpt, tmp_path):
    build_synthetic_vl(tmp_path, n_train=2, n_heldout=3)
    out = demo_samples(ckpt, tmp_path, seed=0, n_captions=2, n_vqa=2)
    assert set(out) == {"captions", "vqa", "chat"}
    assert len(out["captions"]) == 2 and len(out["vqa"]) == 2 and len(out["chat"]) == 2
    assert all("reference:" in s for s in out["captions"] + out["vqa"])
    assert all(s.startswith("**User:**") and "**Gato:**" in s for s in out["chat"])
    assert demo_samples(ckpt, tmp_path, seed=0, n_captions=2, n_vqa=2) == out  # seeded: reproducible
    assert md_escape("a *b*\n|c|") == r"a \*b\* \|c\|"


def test_gato_eval_reports_vl_metrics(ckpt, tmp_path, capsys):
    build_synthetic_vl(tmp_path / "data", n_train=2, n_heldout=4)
    out = tmp_path / "eval"
    assert (
        main(
            [
                "eval",
                "--checkpoint",
                str(ckpt),
                "--tasks",
                "vision/*",
                "--episodes",
                "1",
                "--data",
                str(tmp_path / "data"),
                "--out",
                str(out),
            ]
        )
        == 0
    )
    info = json.loads((out / "eval_info.json").read_text())
    assert set(info["vl"]) == {"vision/captions-synthetic", "vision/vqa-synthetic"}
    assert 0.0 <= info["vl"]["vision/captions-synthetic"]["cider_d"] and info["vl"]["vision/vqa-synthetic"]["n"] == 4
    assert info["tasks"] == {} and "vision/vqa-synthetic" in capsys.readouterr().out
    with pytest.raises(ValueError, match="--data"):
        main(["eval", "--checkpoint", str(ckpt), "--tasks", "text/*", "--episodes", "1", "--out", str(out)])
