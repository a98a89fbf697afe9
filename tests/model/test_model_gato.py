import math

import pytest
import torch
import torch.nn.functional as F
from gato_synthetic import SyntheticSampler

from gato.model import PRESETS, GatoConfig, GatoModel, get_preset
from gato.model.modeling_gato import drop_path


def _model(**kw) -> GatoModel:
    torch.manual_seed(0)
    return GatoModel(get_preset("debug", stochastic_depth=0.0, **kw)).eval()


def _batch(seed=0, b=3, t=64):
    return SyntheticSampler(seq_len=t, batch_size=b, seed=seed).batch_at(0)


def test_masked_loss_equals_brute_force_reference():
    model, batch = _model(), _batch()
    with torch.no_grad():
        out = model(batch)
        full = model(batch, logits="all")
    total, n = 0.0, 0
    for b in range(batch["tokens"].shape[0]):
        for t in range(batch["tokens"].shape[1] - 1):
            if batch["loss_mask"][b, t + 1]:
                total -= F.log_softmax(full.logits[b, t].double(), -1)[batch["tokens"][b, t + 1]].item()
                n += 1
    assert n == out.num_targets > 0
    assert out.loss.item() == pytest.approx(total / n, rel=1e-5)
    assert full.loss.item() == pytest.approx(total / n, rel=1e-5)
    assert out.loss_sum.item() == pytest.approx(total, rel=1e-5)


def test_target_only_logits_equal_full_logits_at_target_positions():
    model, batch = _model(), _batch(1)
    with torch.no_grad():
        out = model(batch)
        full = model(batch, logits="all")
    sel = batch["loss_mask"][:, 1:]
    assert out.logits.shape == (int(sel.sum()), model.config.vocab_size)
    torch.testing.assert_close(out.logits, full.logits[:, :-1][sel], atol=1e-5, rtol=1e-5)
    b, t = out.target_index.unbind(1)
    assert batch["loss_mask"][b, t].all()  # target_index points at the predicted token


def test_loss_gradients_match_full_logits_path():
    model, batch = _model(), _batch(2)
    model(batch).loss.backward()
    g_targets = model.embed.wte.weight.grad.clone()
    model.zero_grad()
    model(batch, logits="all").loss.backward()
    torch.testing.assert_close(g_targets, model.embed.wte.weight.grad, atol=1e-6, rtol=1e-4)


def test_image_tokens_scattered_in_row_major_order():
    model, batch = _model(), _batch(3)
    assert batch["is_image"].sum() > 0
    with torch.no_grad():
        x = model.embed(batch)
        e = model.embed
        img = e.patch(batch["patches"])
        m = batch["is_image"]
        want = (
            img
            + e.patch_row(batch["patch_row"][m])
            + e.patch_col(batch["patch_col"][m])
            + e.obs_pos(batch["obs_pos"][m])
        )
        torch.testing.assert_close(x[m], want)
        other = e.wte(batch["tokens"][~m]) + e.obs_pos(batch["obs_pos"][~m])
        torch.testing.assert_close(x[~m], other)


def test_batch_without_images_keeps_the_patch_path_in_the_graph_only_with_gradients():
    model = _model().train()
    batch = {k: v for k, v in _batch(1).items()}
    m = batch["is_image"]
    batch["tokens"] = batch["tokens"].masked_fill(m, 7)  # the image tokens become text: no patches
    batch.update(is_image=torch.zeros_like(m), patches=batch["patches"][:0])
    model(batch).loss.backward()  # DDP needs every parameter in the graph, the idle patch path included
    assert all(p.grad is not None for p in model.embed.patch.parameters())
    model.eval()
    with torch.no_grad():  # inference skips the empty patch path: same embedding
        torch.testing.assert_close(model.embed(batch), torch.enable_grad()(model.embed)(batch).detach())


def test_patch_count_mismatch_and_missing_keys_raise():
    model, batch = _model(), _batch()
    bad = dict(batch, patches=batch["patches"][1:])
    with pytest.raises(ValueError, match="patches"):
        model(bad)
    with pytest.raises(ValueError, match="obs_pos"):
        model({k: v for k, v in batch.items() if k != "obs_pos"})
    with pytest.raises(ValueError, match="logits"):
        model(batch, logits="some")


def test_causal_no_leak_from_future_tokens():
    model, batch = _model(), _batch(4, b=2)
    tokens = batch["tokens"].clone()
    late = torch.zeros_like(batch["is_image"])
    late[:, 40:] = True
    tokens[late & ~batch["is_image"]] = 7  # change every later id token (images keep their pixels)
    with torch.no_grad():
        a = model(batch, logits="all").logits
        b = model(dict(batch, tokens=tokens), logits="all").logits
    torch.testing.assert_close(a[:, :40], b[:, :40], atol=1e-5, rtol=1e-5)
    assert not torch.allclose(a[:, 40:], b[:, 40:])


def test_zero_action_inputs_hides_action_values():
    model, batch = _model(zero_action_inputs=True), _batch(5)
    act = batch["is_action"]
    assert act.any()
    with torch.no_grad():
        x = model.embed(batch)
        assert (x[act] == 0).all() and (x[~act] != 0).any(dim=-1).all()
        other = dict(batch, tokens=torch.where(act, 32000 + (batch["tokens"] * 7) % 1024, batch["tokens"]))
        a, b = model(batch, logits="all").logits, model(other, logits="all").logits
    torch.testing.assert_close(a, b)  # every output is independent of the action tokens' values
    with pytest.raises(ValueError, match="is_action"):
        model({k: v for k, v in batch.items() if k != "is_action"})


def test_stochastic_depth_drops_whole_samples_and_is_off_in_eval():
    torch.manual_seed(0)
    x = torch.ones(64, 3, 4)
    y = drop_path(x, 0.5, training=True)
    per_sample = y.flatten(1)
    assert set(per_sample.unique().tolist()) <= {0.0, 2.0}
    assert ((per_sample == 0).all(1) | (per_sample == 2).all(1)).all()
    assert 10 < int((per_sample[:, 0] == 0).sum()) < 54
    assert torch.equal(drop_path(x, 0.5, training=False), x)
    model = GatoModel(get_preset("debug", stochastic_depth=0.5)).eval()
    batch = _batch()
    with torch.no_grad():
        assert torch.equal(model(batch).loss, model(batch).loss)


def test_paper_presets_follow_table_c1():
    table = {
        "gato-79m": (8, 24, 768, 3072, 32),
        "gato-364m": (12, 12, 1536, 6144, 128),
        "gato-1.18b": (24, 16, 2048, 8192, 128),
    }
    for name, want in table.items():
        c = get_preset(name)
        assert (c.n_layer, c.n_head, c.d_model, c.d_ff, c.head_dim) == want
    with torch.device("meta"):
        m = GatoModel(get_preset("gato-79m"))
    assert m.blocks[0].attn.qkv.weight.shape == (3 * 24 * 32, 768)
    assert m.blocks[0].mlp.fc.weight.shape == (2 * 3072, 768)


def test_preset_parameter_counts():
    counts = {}
    for name in PRESETS:
        with torch.device("meta"):
            counts[name] = GatoModel(get_preset(name)).num_parameters()
    assert counts == {  # the table in configuration_gato's docstring
        "debug": 1_139_456,
        "tiny": 6_651_168,  # 65,664 the value embedding (513 x 128), 1,116,288 the timestep summary, 128 the Gaussian
        "small": 24_038_336,
        "gato-79m": 103_433_088,
        "gato-364m": 508_658_304,
        "gato-1.18b": 1_685_161_088,
    }


def test_unknown_preset_lists_valid_names():
    with pytest.raises(ValueError, match="debug, tiny, small, gato-79m"):
        get_preset("gato-huge")
    with pytest.raises(ValueError, match="unknown GatoConfig"):
        GatoConfig.from_dict({"n_layer": 2, "bogus": 1})
    with pytest.raises(ValueError, match="stochastic_depth"):
        GatoConfig(stochastic_depth=1.5)


def test_groupnorm_guard_for_channels_not_divisible_by_32():
    model = GatoModel(get_preset("debug", patch_channels=48)).eval()
    assert model.embed.patch.norm1.num_groups == math.gcd(32, 48)
    with torch.no_grad():
        assert torch.isfinite(model(_batch()).loss)


def test_from_pretrained_round_trip(tmp_path):
    model, batch = _model(), _batch(6)
    model.save_pretrained(tmp_path)
    loaded = GatoModel.from_pretrained(tmp_path).eval()
    assert loaded.config == model.config
    with torch.no_grad():
        torch.testing.assert_close(loaded(batch).logits, model(batch).logits, atol=0, rtol=0)
    tuned = GatoModel.from_pretrained(tmp_path, dropout=0.1)
    assert tuned.config.dropout == 0.1
    with pytest.raises(FileNotFoundError):
        GatoModel.from_pretrained(tmp_path / "nope")


def test_bf16_autocast_loss_close_to_fp32():
    model, batch = _model(), _batch(7)
    with torch.no_grad():
        ref = model(batch).loss
        with torch.autocast("cpu", dtype=torch.bfloat16):
            low = model(batch).loss
    assert low.dtype == torch.float32
    assert abs(low.item() - ref.item()) < 0.05


def test_zero_continuous_actions_false_zeroes_discrete_action_inputs_only():
    from gato.model.embedding import is_continuous

    batch = _batch(5)
    act, cont = batch["is_action"], is_continuous(batch["tokens"])
    discrete = act & ~cont
    assert (act & cont).any() and discrete.any()
    kept = _model(zero_action_inputs=True, zero_continuous_actions=False)
    plain = _model()  # the same weights: _model seeds before building
    with torch.no_grad():
        x, y = kept.embed(batch), plain.embed(batch)
        assert (x[discrete] == 0).all() and (x[act & cont] != 0).any(dim=-1).all()
        torch.testing.assert_close(x[~discrete], y[~discrete])  # continuous actions keep their embeddings
        other = dict(batch, tokens=torch.where(discrete, (batch["tokens"] * 7 + 1) % 1024, batch["tokens"]))
        torch.testing.assert_close(kept(batch, logits="all").logits, kept(other, logits="all").logits)
        moved = dict(batch, tokens=torch.where(act & cont, 32000 + (batch["tokens"] * 7) % 1024, batch["tokens"]))
        assert not torch.allclose(kept(batch, logits="all").logits, kept(moved, logits="all").logits)
