"""Appendix H attention maps: the sub-matrix rule on hand values, layer-0 scores equal the model's, CLI PNG."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from gato.viz.attention import attention_units, layer0_logits, patch_importance


def test_patch_importance_on_a_hand_built_matrix():
    big = 1e6  # entries on and above the diagonal must be ignored, however large
    s = np.array([[big, big, big], [0.0, big, big], [math.log(3.0), 0.0, big]])
    # row-softmax below the diagonal: row 1 -> [1, -, -], row 2 -> [3/4, 1/4, -]; row 0 has no earlier token
    got = patch_importance(s)
    np.testing.assert_allclose(got[:2], [(1.0 + 0.75) / 2, 0.25])
    assert np.isnan(got[2])  # the last token has no row below it
    two_heads = patch_importance(np.stack([s, np.zeros((3, 3))]))
    np.testing.assert_allclose(two_heads[1, :2], [(1.0 + 0.5) / 2, 0.5])
    with pytest.raises(ValueError, match=r"\(H, n, n\)"):
        patch_importance(np.zeros((2, 3)))


def test_layer0_logits_reproduce_the_models_first_attention(viz_checkpoint, vl_data):
    from gato.model import GatoModel
    from gato.tokenizers.sequence import collate
    from gato.tokenizers.text import TextTokenizer
    from gato.viz.embeddings import load_tasks

    model = GatoModel.from_pretrained(viz_checkpoint).eval()
    (task,) = load_tasks([vl_data / "vision__captions-synthetic"], TextTokenizer.load(viz_checkpoint))
    seq = task.sequences[0][:60]
    batch = collate([seq], 60, train=False)
    logits = layer0_logits(model, batch)  # (1, H, T, T)
    captured = {}
    attn = model.blocks[0].attn
    handle = attn.register_forward_hook(lambda m, i, o: captured.update(x=i[0], y=o))
    with torch.no_grad():
        model(batch, logits="none")
    handle.remove()
    b, t, _ = captured["x"].shape
    v = attn.qkv(captured["x"]).view(b, t, 3, attn.n_head, attn.head_dim).permute(2, 0, 3, 1, 4)[2]
    causal = torch.ones(t, t, dtype=torch.bool).tril()
    weights = torch.softmax(logits.masked_fill(~causal, float("-inf")), dim=-1)
    y = attn.proj((weights @ v).transpose(1, 2).reshape(b, t, -1))
    torch.testing.assert_close(y, captured["y"], atol=1e-5, rtol=1e-4)


def test_units_split_vision_pairs_at_images(viz_checkpoint, vl_data):
    from gato.tokenizers.constants import KIND_IMAGE
    from gato.tokenizers.text import TextTokenizer
    from gato.viz.embeddings import load_tasks

    (task,) = load_tasks([vl_data / "vision__captions-synthetic"], TextTokenizer.load(viz_checkpoint))
    seq = task.sequences[0]
    units = attention_units(seq)
    assert len(units) == 5  # five (image, caption) pairs per sequence (§3.2)
    for a, b in units:
        assert seq.kind[a] == KIND_IMAGE and seq.obs_pos[a] == 0 and (seq.kind[a:b] == KIND_IMAGE).sum() == 16
    assert [a for a, _ in units] == task.starts[0].tolist()


def test_viz_attention_cli_writes_a_png(viz_checkpoint, vl_data, tmp_path, capsys):
    from gato.cli import main

    out = tmp_path / "attn.png"
    args = [
        "viz",
        "attention",
        "--checkpoint",
        str(viz_checkpoint),
        "--task",
        "vision/captions-synthetic",
        "--data",
        str(vl_data),
        "--out",
        str(out),
        "--timesteps",
        "3",
    ]
    assert main(args) == 0
    assert out.stat().st_size > 10_000 and "3 timesteps x 2 heads, 4x4 patches" in capsys.readouterr().out
    args[args.index("--task") + 1] = "vision/nothing"
    assert main(args) == 2 and "no task dir" in capsys.readouterr().err


def test_agent_timesteps_with_images_give_per_timestep_maps(viz_checkpoint):
    import gymnasium as gym

    from gato.model import GatoModel
    from gato.tokenizers import TimestepSpec
    from gato.viz.attention import sequence_maps

    spec = TimestepSpec(
        gym.spaces.Dict({"cam": gym.spaces.Box(0, 255, (32, 48, 3), np.uint8), "q": gym.spaces.Box(-1, 1, (2,))}),
        gym.spaces.Discrete(3),
    )
    rng = np.random.default_rng(0)
    cam = rng.integers(0, 256, (5, 32, 48, 3)).astype(np.uint8)
    seq = spec.tokenize_episode({"cam": cam, "q": rng.uniform(-1, 1, (5, 2)).astype(np.float32)}, np.arange(5) % 3)
    units = attention_units(seq)
    assert [int(seq.timestep[a]) for a, _ in units] == [0, 1, 2, 3, 4]
    model = GatoModel.from_pretrained(viz_checkpoint)
    maps = sequence_maps(model, seq, units=2, first_unit=1)
    assert [m.grid for m in maps] == [(2, 3), (2, 3)] and maps[0].maps.shape == (2, 2, 3)
    np.testing.assert_array_equal(maps[0].frame, cam[1])  # the frame is rebuilt from the unit's patches
    assert np.all(np.isfinite(maps[0].maps)) and np.all(maps[0].maps >= 0)
