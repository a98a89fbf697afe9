"""The additions beyond the paper's embedding and loss: value embedding, modality embedding, histogram loss."""

import json

import pytest
import torch
import torch.nn.functional as F
from gato_synthetic import SyntheticSampler

from gato.model import GatoConfig, GatoModel, get_preset
from gato.model.modeling_gato import SUMMARY_VALUES, continuous_value
from gato.tokenizers.constants import CONTINUOUS_BINS, CONTINUOUS_OFFSET, KIND_CONTINUOUS, KIND_DISCRETE


def _model(**kw) -> GatoModel:
    torch.manual_seed(0)
    return GatoModel(get_preset("debug", stochastic_depth=0.0, **kw)).eval()


def _batch(seed=0, b=3, t=64, train=True):
    return SyntheticSampler(seq_len=t, batch_size=b, seed=seed, train=train).batch_at(0)


def test_continuous_value_is_the_bin_centre_and_zero_elsewhere():
    tok = torch.tensor([[0, 5, CONTINUOUS_OFFSET, CONTINUOUS_OFFSET + 511, CONTINUOUS_OFFSET + 1023, 33024]])
    v = continuous_value(tok)
    step = 2.0 / CONTINUOUS_BINS
    torch.testing.assert_close(v, torch.tensor([[0.0, 0.0, -1 + step / 2, -step / 2, 1 - step / 2, 0.0]]))


def test_value_embedding_changes_only_continuous_tokens_embeddings():
    batch = _batch()
    plain, valued = _model(), _model(value_embedding=True)
    missing = valued.load_state_dict(plain.state_dict(), strict=False).missing_keys
    assert missing == ["embed.value_dir.weight"]  # the only new parameters
    valued.embed.value_dir.weight.data.normal_()  # a non-trivial value term
    with torch.no_grad():
        a, b = plain.embed(batch), valued.embed(batch)
    cont = batch["kind"] == KIND_CONTINUOUS
    assert cont.any() and (~cont).any()
    torch.testing.assert_close(a[~cont], b[~cont])
    assert (a[cont] - b[cont]).abs().amax(-1).min() > 0  # every continuous token moved
    # its value term is linear in the bin centre, per local observation position
    expect = continuous_value(batch["tokens"])[cont].unsqueeze(-1) * valued.embed.value_dir(batch["obs_pos"][cont])
    torch.testing.assert_close(b[cont] - a[cont], expect)


def test_kind_embedding_separates_text_from_discrete_values_with_the_same_id():
    model = _model(kind_embedding=True)
    batch = {k: v[:1, :2].clone() for k, v in _batch().items() if k not in ("patches", "domain")}
    batch["tokens"][:] = 3
    batch["obs_pos"][:] = 0
    batch["is_image"][:] = False
    batch["is_action"][:] = False
    batch["kind"] = torch.tensor([[0, 2]])  # text id 3, discrete value 3
    batch["patches"] = torch.zeros(0, 3, 16, 16)
    with torch.no_grad():
        x = model.embed(batch)
    assert not torch.allclose(x[0, 0], x[0, 1])
    with pytest.raises(ValueError, match="kind"):
        model.embed({k: v for k, v in batch.items() if k != "kind"})


@pytest.mark.parametrize(
    "kw",
    [
        dict(value_embedding=True),
        dict(kind_embedding=True, value_embedding=True, value_output=True),
        dict(value_embedding=True, observation_lookup=False),
        dict(value_embedding=True, continuous_output_sigma=0.1),
        dict(value_embedding=True, continuous_output_sigma=0.1, text_vocab_size=1500),  # text ids < 300 here
    ],
)
def test_kv_cache_equals_recompute_with_the_additions(kw):
    from test_model_kv_cache import columns

    model = _model(**kw, n_layer=3)
    batch = _batch(train=False, t=48)
    t = batch["tokens"].shape[1]
    with torch.no_grad():
        full = model(batch, logits="all").logits
        cache = model.new_cache(batch_size=3, max_len=t)
        pre = model(columns(batch, 0, 20), cache=cache, logits="all").logits
        torch.testing.assert_close(pre, full[:, :20], atol=1e-5, rtol=1e-5)
        for i in range(20, t):
            step = model(columns(batch, i, i + 1), cache=cache, logits="last").logits
            torch.testing.assert_close(step, full[:, i], atol=1e-5, rtol=1e-5)


def test_configs_without_the_new_fields_load_with_them_off(tmp_path):
    model = _model()
    model.save_pretrained(tmp_path)
    cfg = json.loads((tmp_path / "config.json").read_text())
    for k in ("value_embedding", "kind_embedding", "continuous_label_sigma", "continuous_output_sigma"):
        cfg.pop(k)
    (tmp_path / "config.json").write_text(json.dumps(cfg))
    loaded = GatoModel.from_pretrained(tmp_path)
    c = loaded.config
    assert not c.value_embedding and not c.kind_embedding and c.continuous_label_sigma == 0.0
    assert c.continuous_output_sigma == 0.0 and loaded.gauss_out is None
    batch = _batch(1)
    with torch.no_grad():
        torch.testing.assert_close(loaded(batch).loss, model(batch).loss)


def _continuous_action_batch(model_seed=0):
    batch = _batch(2)
    sel = batch["loss_mask"][:, 1:]
    tgt = batch["tokens"][:, 1:][sel]
    act = batch["is_action"][:, 1:][sel]
    cont = act & (tgt >= CONTINUOUS_OFFSET) & (tgt < CONTINUOUS_OFFSET + CONTINUOUS_BINS)
    assert cont.any() and (~cont).any(), "the synthetic batch must hold continuous actions and other targets"
    return batch, cont


def test_histogram_loss_changes_only_continuous_action_targets_and_tends_to_one_hot():
    batch, cont = _continuous_action_batch()
    plain = _model()  # the label only changes the loss: same weights, no new parameters
    soft = _model(continuous_label_sigma=8.0)
    sharp = _model(continuous_label_sigma=0.05)
    with torch.no_grad():
        a, b, c = plain(batch).token_loss, soft(batch).token_loss, sharp(batch).token_loss
    torch.testing.assert_close(a[~cont], b[~cont])
    assert (a[cont] - b[cont]).abs().min() > 1e-4
    torch.testing.assert_close(a, c, atol=1e-4, rtol=1e-4)  # a narrow Gaussian is the one-hot target


def test_histogram_loss_prefers_a_prediction_near_the_logged_bin():
    from gato.model.modeling_gato import _histogram_loss

    v = 33025
    near, far = torch.full((1, v), -30.0), torch.full((1, v), -30.0)
    near[0, CONTINUOUS_OFFSET + 503] = 0.0  # 3 bins off the target 500
    far[0, CONTINUOUS_OFFSET + 900] = 0.0
    target = torch.tensor([500])
    assert _histogram_loss(near, target, 8.0) < _histogram_loss(far, target, 8.0)
    ce = F.cross_entropy(near, target + CONTINUOUS_OFFSET)
    assert _histogram_loss(near, target, 8.0) < ce  # one-hot CE gives no credit for being 3 bins off


def test_label_sigma_out_of_range_is_refused():
    with pytest.raises(ValueError, match="continuous_label_sigma"):
        GatoConfig(continuous_label_sigma=-1.0)


def test_value_output_changes_only_continuous_logits_and_vocab_range_slices_agree():
    plain, valued = _model(), _model(value_output=True)
    valued.load_state_dict(plain.state_dict(), strict=False)
    batch = _batch(train=False)
    lo, hi = CONTINUOUS_OFFSET, CONTINUOUS_OFFSET + CONTINUOUS_BINS
    with torch.no_grad():
        a, b = plain(batch, logits="all").logits, valued(batch, logits="all").logits
        torch.testing.assert_close(a[..., :lo], b[..., :lo])
        torch.testing.assert_close(a[..., hi:], b[..., hi:])
        assert (a[..., lo:hi] - b[..., lo:hi]).abs().max() > 1e-4
        last = valued(batch, logits="last", vocab_range=(lo + 10, lo + 50)).logits
        torch.testing.assert_close(last, b[:, -1, lo + 10 : lo + 50], atol=1e-5, rtol=1e-5)


def test_gaussian_output_replaces_only_the_continuous_logits_by_a_gaussian_over_bins():
    plain, gauss = _model(), _model(continuous_output_sigma=0.1)
    assert gauss.load_state_dict(plain.state_dict(), strict=False).missing_keys == ["gauss_out.weight"]
    gauss.gauss_out.weight.data.normal_(0.0, 1.0)
    batch = _batch(train=False)
    lo, hi = CONTINUOUS_OFFSET, CONTINUOUS_OFFSET + CONTINUOUS_BINS
    hidden = []
    gauss.ln_f.register_forward_hook(lambda mod, inp, out: hidden.append(out))
    with torch.no_grad():
        a, b = plain(batch, logits="all").logits, gauss(batch, logits="all").logits
        torch.testing.assert_close(a[..., :lo], b[..., :lo].to(a.dtype))
        torch.testing.assert_close(a[..., hi:], b[..., hi:].to(a.dtype))
        # each position's bins hold (c mu - c^2 / 2) / sigma^2: a parabola in the centre c peaking at mu
        c = continuous_value(torch.arange(lo, hi))
        cont = b[..., lo:hi]
        mu = hidden[0] @ gauss.gauss_out.weight[0]  # (B, T): the learned read-out of the hidden state
        torch.testing.assert_close(cont, (mu.unsqueeze(-1) * c - 0.5 * c * c) / 0.01, atol=1e-3, rtol=1e-4)
        # the softmax over the bins peaks at the bin holding mu (clamped into [-1, 1])
        peak = continuous_value(cont.argmax(-1) + lo)
        assert (peak - mu.clamp(-1, 1)).abs().max() <= 2.0 / CONTINUOUS_BINS
        last = gauss(batch, logits="last", vocab_range=(lo - 5, lo + 50)).logits
        torch.testing.assert_close(last, b[:, -1, lo - 5 : lo + 50], atol=1e-4, rtol=1e-5)
    with pytest.raises(ValueError, match="continuous_output_sigma"):
        get_preset("debug", continuous_output_sigma=-0.1)
    with pytest.raises(ValueError, match="choose one"):
        get_preset("debug", continuous_output_sigma=0.1, value_output=True)


def test_gaussian_output_loss_pulls_its_centre_towards_the_logged_value():
    model = _model(continuous_output_sigma=0.1)
    batch, cont = _continuous_action_batch()
    out = model(batch)
    grad = torch.autograd.grad(out.loss, model.gauss_out.weight)[0]
    assert grad.abs().sum() > 0  # the continuous action targets train the centre's read-out
    opt = torch.optim.Adam(model.parameters(), lr=3e-3)
    losses = []
    for _ in range(30):
        out = model(batch)
        opt.zero_grad()
        out.loss.backward()
        opt.step()
        losses.append(out.token_loss[cont].mean().item())
    assert losses[-1] < 0.5 * losses[0]  # the continuous actions' cross-entropy falls


def test_no_observation_lookup_drops_only_continuous_observation_rows():
    batch = _batch()
    with_rows, without = _model(value_embedding=True), _model(value_embedding=True, observation_lookup=False)
    without.load_state_dict(with_rows.state_dict())  # same parameters: only the embedding's use differs
    with torch.no_grad():
        a, b = with_rows.embed(batch), without.embed(batch)
    obs = (batch["kind"] == KIND_CONTINUOUS) & ~batch["is_action"]
    assert obs.any() and (batch["is_action"] & (batch["kind"] == KIND_CONTINUOUS)).any()
    torch.testing.assert_close(a[~obs], b[~obs])  # actions, text, discrete, images, separators unchanged
    torch.testing.assert_close(a[obs] - b[obs], with_rows.embed.wte(batch["tokens"][obs]))
    # a continuous observation's embedding no longer depends on its bin's row
    without.embed.wte.weight.data[CONTINUOUS_OFFSET : CONTINUOUS_OFFSET + CONTINUOUS_BINS].normal_()
    with torch.no_grad():
        torch.testing.assert_close(without.embed(batch)[obs], b[obs])
    with pytest.raises(ValueError, match="observation_lookup=False needs value_embedding"):
        get_preset("debug", observation_lookup=False)
    # a config.json without the field loads with the lookup (the paper's embedding)
    d = get_preset("debug").to_dict()
    del d["observation_lookup"]
    assert GatoConfig.from_dict(d).observation_lookup is True


def test_value_octaves_add_fourier_features_to_continuous_tokens_only():
    from gato.model.modeling_gato import value_features

    c = torch.tensor([[0.0, 0.25, -0.5]])
    phi = value_features(c, 5)  # c, sin(pi c), cos(pi c) - 1, sin(2 pi c), cos(2 pi c) - 1
    assert phi.shape == (1, 3, 5)
    torch.testing.assert_close(phi[0, 0], torch.zeros(5))  # non-continuous tokens (c = 0) get no value term
    torch.testing.assert_close(phi[0, 1, 3], torch.tensor(1.0))  # sin(pi / 2)
    batch = _batch()
    linear, fourier = _model(value_embedding=True), _model(value_embedding=True, value_octaves=2)
    assert fourier.embed.value_dir.weight.shape[1] == 5 * linear.embed.value_dir.weight.shape[1]
    state = linear.state_dict()
    state["embed.value_dir.weight"] = torch.cat(
        [state["embed.value_dir.weight"]] + [torch.zeros_like(state["embed.value_dir.weight"])] * 4, 1
    )
    fourier.load_state_dict(state)
    with torch.no_grad():
        torch.testing.assert_close(fourier.embed(batch), linear.embed(batch))  # zero Fourier rows: the linear term
        fourier.embed.value_dir.weight.normal_()
        a, b = linear.embed(batch), fourier.embed(batch)
    cont = batch["kind"] == KIND_CONTINUOUS
    torch.testing.assert_close(a[~cont], b[~cont])
    assert (a[cont] - b[cont]).abs().amax(-1).min() > 0
    with pytest.raises(ValueError, match="value_octaves"):
        GatoConfig(value_octaves=-1)
    d = get_preset("debug").to_dict()
    del d["value_octaves"]
    assert GatoConfig.from_dict(d).value_octaves == 0


def test_timestep_summary_adds_the_timestep_values_to_separators_only():
    from gato.tokenizers.constants import SEPARATOR_ID

    batch = _batch()
    plain, summed = _model(value_embedding=True), _model(value_embedding=True, timestep_summary=True)
    summed.load_state_dict(plain.state_dict(), strict=False)
    summed.embed.step_dir.weight.data.normal_()
    with torch.no_grad():
        a, b = plain.embed(batch), summed.embed(batch)
    tok = batch["tokens"]
    sep = tok == SEPARATOR_ID
    assert sep.sum() > 2
    torch.testing.assert_close(a[~sep], b[~sep])
    summed.embed.step_grid.weight.data.normal_()
    with torch.no_grad():
        b = summed.embed(batch)
    obs = ~batch["is_action"]
    cont, disc = obs & (batch["kind"] == KIND_CONTINUOUS), obs & (batch["kind"] == KIND_DISCRETE)
    assert cont.any() and disc.any()
    pos = batch["obs_pos"]
    for r in range(tok.shape[0]):
        start = 0
        for t in sep[r].nonzero().flatten().tolist():
            expect = torch.zeros(a.shape[-1])
            for i in range(start, t):
                if cont[r, i]:
                    expect += continuous_value(tok[r, i]) * summed.embed.step_dir.weight[pos[r, i]]
                elif disc[r, i]:
                    expect += summed.embed.step_grid.weight[pos[r, i] * SUMMARY_VALUES + tok[r, i] % SUMMARY_VALUES]
            torch.testing.assert_close(b[r, t] - a[r, t], expect, atol=1e-4, rtol=1e-4)
            start = t + 1


def test_timestep_summary_kv_cache_equals_recompute_in_whole_timestep_chunks():
    from test_model_kv_cache import columns

    from gato.tokenizers.constants import SEPARATOR_ID

    model = _model(value_embedding=True, observation_lookup=False, timestep_summary=True, n_layer=3)
    model.embed.step_dir.weight.data.normal_()
    model.embed.step_grid.weight.data.normal_()
    full_batch = _batch(train=False, t=96)
    r = int((full_batch["tokens"] == SEPARATOR_ID).sum(1).argmax())  # the row with the most timesteps
    batch = {k: v[r : r + 1] for k, v in full_batch.items() if k not in ("patches", "domain")}
    before = int(full_batch["is_image"][:r].sum())
    batch["patches"] = full_batch["patches"][before : before + int(batch["is_image"].sum())]
    cuts = (batch["tokens"][0] == SEPARATOR_ID).nonzero().flatten().add(1).tolist()  # a chunk ends after a '|'
    assert len(cuts) > 2
    with torch.no_grad():
        full = model(batch, logits="all").logits
        cache = model.new_cache(batch_size=1, max_len=batch["tokens"].shape[1])
        start = 0
        for end in cuts:
            out = model(columns(batch, start, end), cache=cache, logits="all").logits
            torch.testing.assert_close(out, full[:, start:end], atol=1e-5, rtol=1e-5)
            start = end
