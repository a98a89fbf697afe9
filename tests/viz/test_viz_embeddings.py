"""§5.7 embeddings: the hook reads the hidden state after n_layer // 2 blocks; the CLI writes PNG + points."""

from __future__ import annotations

import json
from collections import Counter

import numpy as np
import torch

from gato.viz.embeddings import middle_layer, project_2d, window_embeddings


def test_window_embeddings_are_the_mean_middle_hidden_state(viz_checkpoint, vl_data):
    from gato.model import GatoModel
    from gato.tokenizers.sequence import collate
    from gato.tokenizers.text import TextTokenizer
    from gato.viz.embeddings import load_tasks

    model = GatoModel.from_pretrained(viz_checkpoint).eval()
    (task,) = load_tasks([vl_data / "vision__vqa-synthetic"], TextTokenizer.load(viz_checkpoint))
    windows = [task.sequences[0][:40], task.sequences[1][:25]]  # different lengths: padding must not count
    got = window_embeddings(model, windows)
    assert middle_layer(model.config.n_layer) == 1 and got.shape == (2, model.config.d_model)
    for w, g in zip(windows, got):
        with torch.no_grad():
            h = model.embed(collate([w], len(w), train=False))
            h = model.blocks[0](h)
        np.testing.assert_allclose(g, h[0].mean(0).numpy(), atol=1e-5)


def test_project_2d_shapes():
    x = np.random.default_rng(0).normal(size=(12, 70))
    assert project_2d(x).shape == (12, 2)


def test_viz_embeddings_cli(viz_checkpoint, vl_data, tmp_path, capsys, monkeypatch):
    from pathlib import Path

    from gato.cli import main
    from gato.data.store import load_episodes

    monkeypatch.syspath_prepend(str(Path(__file__).resolve().parents[1] / "finetune"))
    from gato_finetune_toy_tasks import write_dataset

    write_dataset(tmp_path / "agent", "ftoy/Pick-v0", 6)
    out = tmp_path / "tsne.png"
    args = [
        "viz",
        "embeddings",
        "--checkpoint",
        str(viz_checkpoint),
        "--data",
        str(vl_data),
        str(tmp_path / "agent"),
        "--out",
        str(out),
        "--windows",
        "6",
        "--window",
        "32",
    ]
    assert main(args) == 0
    pts = json.loads(out.with_suffix(".json").read_text())
    counts = Counter(p["task"] for p in pts["points"])
    kept = len(load_episodes(tmp_path / "agent" / "ftoy__Pick-v0").episodes)  # §3.1-filtered episodes
    assert counts == {"vision/captions-synthetic": 6, "vision/vqa-synthetic": 6, "ftoy/Pick-v0": kept}
    assert pts["layer"] == 1 and 0 < kept < 6  # short episodes: one distinct window each
    assert out.stat().st_size > 10_000 and f"{12 + kept} windows of 3 tasks" in capsys.readouterr().out


def test_sample_windows_are_distinct_and_respect_starts(viz_checkpoint, vl_data):
    from gato.tokenizers.text import TextTokenizer
    from gato.viz.embeddings import load_tasks, sample_windows

    (task,) = load_tasks([vl_data / "vision__captions-synthetic"], TextTokenizer.load(viz_checkpoint))
    rng = np.random.default_rng(0)
    ws = sample_windows(task, 1000, 32, rng)
    allowed = sum(int((np.asarray(st) <= len(s) - 32).sum()) for s, st in zip(task.sequences, task.starts))
    assert len(ws) == allowed  # every distinct (sequence, pair-boundary start), once each
    keys = {(w.patches.tobytes(), w.tokens.tobytes()) for w in ws}
    assert len(keys) == len(ws) and all(len(w) == 32 and w.obs_pos[0] == 0 for w in ws)
    assert len(sample_windows(task, 3, 32, rng)) == 3
