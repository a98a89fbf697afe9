"""``gato finetune`` end to end on toy data: subset, segmented fine-tuning, evaluations, score, plot."""

from __future__ import annotations

import json

import pytest
import torch
from safetensors.torch import load_file

from gato.cli import main
from gato.finetune.smoothing import moving_average
from gato.utils.precision import resolve_precision
from gato.utils.seeds import EVAL_SEED_BASE

ARGS = [
    "--task",
    "ftoy/Pick-v0",
    "--episodes",
    "3",
    "--steps",
    "4",
    "--eval-every",
    "2",
    "--eval-episodes",
    "2",
    "--batch-size",
    "2",
    "--seq-len",
    "64",
    "--seed",
    "1",
]


def _weights(d):
    return load_file(str(d / "model.safetensors"))


def test_finetune_pretrained_and_scratch_then_plot(toy_provider, toy_data, pretrained, tmp_path, capsys):
    out = tmp_path / "pre"
    assert main(["finetune", "--checkpoint", str(pretrained), "--data", str(toy_data), "--out", str(out), *ARGS]) == 0
    r = json.loads((out / "finetune_results.json").read_text())
    assert r["init"] == "pretrained" and r["protocol"]["heldout_verified"] is True
    assert r["train"]["lr"] == 1e-5 and r["train"]["optimizer"].startswith("Adam")
    assert len(r["subset"]["episode_indices"]) == 3 and r["score_key"] == "normalized_score"
    assert [e["step"] for e in r["evals"]] == [2, 4]
    assert [e["seed"] for e in r["evals"]] == [EVAL_SEED_BASE, EVAL_SEED_BASE + 2]  # apart from collection's seeds
    precision, why = resolve_precision("auto", "auto")
    assert capsys.readouterr().out.splitlines()[0] == f"gato finetune: precision: {precision} ({why})"
    assert all(e["episodes"] == 2 for e in r["evals"])
    assert r["final_score"] == pytest.approx(moving_average([e["score"] for e in r["evals"]]).max())
    ckpt = out / "train" / "checkpoint-4"
    state = json.loads((ckpt / "trainer_state.json").read_text())["train_config"]
    assert state["finetune"] and state["dropout"] == 0.1 and state["init_from"] == str(pretrained)
    assert state["precision"] == r["train"]["precision"] == r["config"]["precision"] == precision  # resolved once
    tuned, base = _weights(ckpt), _weights(pretrained)
    moved = max((tuned[k].float() - base[k].float()).abs().max().item() for k in base)
    assert 0 < moved < 1e-3  # four Adam steps at lr 1e-5

    # the segmented run (2 + 2 steps, resumed) is the uninterrupted 4-step run
    from gato.data.sampler import MixtureSampler
    from gato.train import TrainConfig, train

    ref = tmp_path / "ref"
    sub = out / "data" / "ftoy__Pick-v0"
    cfg = TrainConfig(
        out=str(ref),
        preset="debug",
        data=(str(sub),),
        steps=4,
        seed=1,
        batch_size=2,
        seq_len=64,
        init_from=str(pretrained),
        finetune=True,
        progress=False,
    )
    train(cfg, sampler=MixtureSampler([str(sub)], seq_len=64, batch_size=2, seed=1))
    uninterrupted = _weights(ref / "checkpoint-4")
    assert all(torch.equal(uninterrupted[k], tuned[k]) for k in tuned)

    scratch = tmp_path / "scr"
    assert (
        main(
            [
                "finetune",
                "--checkpoint",
                str(pretrained),
                "--data",
                str(toy_data),
                "--out",
                str(scratch),
                "--from-scratch",
                *ARGS,
            ]
        )
        == 0
    )
    s = json.loads((scratch / "finetune_results.json").read_text())
    assert s["init"] == "scratch" and s["train"]["lr"] == 1e-3  # the debug preset's pretraining lr
    assert s["subset"]["episode_indices"] == r["subset"]["episode_indices"]  # same cascade seed, same demos
    far = max(
        (_weights(scratch / "train" / "checkpoint-4")[k].float() - base[k].float()).abs().max().item() for k in base
    )
    assert far > 1e-2  # a fresh random init, not the pretrained weights

    png = tmp_path / "fewshot.png"
    assert main(["finetune", "plot", str(out), str(scratch / "finetune_results.json"), "--out", str(png)]) == 0
    assert png.stat().st_size > 10_000 and "ftoy/Pick-v0 scratch: N=3" in capsys.readouterr().out


def test_finetune_refuses_a_task_the_checkpoint_was_pretrained_on(toy_provider, toy_data, pretrained, tmp_path, capsys):
    args = [
        "finetune",
        "--checkpoint",
        str(pretrained),
        "--data",
        str(toy_data),
        "--out",
        str(tmp_path / "o"),
        "--task",
        "ftoy/Other-v0",
        "--episodes",
        "1",
    ]
    assert main(args) == 2
    assert "was pretrained on 'ftoy/Other-v0'" in capsys.readouterr().err
    assert main(["finetune", "--task", "ftoy/Pick-v0"]) == 2
    assert "--checkpoint, --data, --episodes, --out" in capsys.readouterr().err


def test_heldout_dirs_command(toy_data, capsys):
    assert main(["finetune", "heldout-dirs", "--data", str(toy_data), "--heldout", "ftoy/Pick-v0"]) == 0
    assert capsys.readouterr().out.split() == [str(toy_data / "ftoy__Other-v0")]
