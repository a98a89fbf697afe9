"""``config.summary_only``: observation tokens leave the sequence after the timestep summary has read them."""

import pytest
import torch
from gato_synthetic import SyntheticSampler

from gato.model import GatoConfig, GatoModel, get_preset
from gato.model.modeling_gato import drop_observations
from gato.tokenizers.constants import KIND_CONTINUOUS, KIND_DISCRETE, SEPARATOR_ID

FLAGS = dict(value_embedding=True, observation_lookup=False, timestep_summary=True, stochastic_depth=0.0)


def _model(**kw) -> GatoModel:
    torch.manual_seed(0)
    model = GatoModel(get_preset("debug", **FLAGS, **kw)).eval()
    model.embed.step_dir.weight.data.normal_()
    model.embed.step_grid.weight.data.normal_()
    return model


def _batch(seed=0, b=3, t=96, train=False):
    return SyntheticSampler(seq_len=t, batch_size=b, seed=seed, train=train).batch_at(0)


def _observations(batch):
    return ((batch["kind"] == KIND_DISCRETE) | (batch["kind"] == KIND_CONTINUOUS)) & ~batch["is_action"]


def test_observation_tokens_leave_the_sequence_in_order_and_targets_stay():
    batch = _batch()
    obs = _observations(batch)
    assert obs.any() and (~obs).any()
    keep = ~obs & batch["valid"]  # padding leaves as well
    out, source, filled = drop_observations(batch, keep, right=False)
    for r in range(batch["tokens"].shape[0]):
        n = int(keep[r].sum())
        assert torch.equal(out["tokens"][r, :n], batch["tokens"][r, keep[r]])  # the kept tokens, in order
        assert torch.equal(source[r, :n], keep[r].nonzero().flatten())
        assert not out["loss_mask"][r, n:].any() and not filled[r, n:].any()  # padding at the end, never a target
    assert int(out["loss_mask"].sum()) == int(batch["loss_mask"].sum())  # no target is an observation token
    # a left-padded chunk (KV cache) keeps the newest token in the last column
    out, _, _ = drop_observations(batch, keep, right=True)
    for r in range(batch["tokens"].shape[0]):
        n = int(keep[r].sum())
        assert torch.equal(out["tokens"][r, -n:], batch["tokens"][r, keep[r]])
        assert not out["valid"][r, :-n].any() and out["valid"][r, -n:].all()


def test_summary_only_embeddings_are_the_full_embeddings_at_the_kept_columns():
    # the fast path sums only the observation tokens' summary terms, then embeds the kept tokens: the same
    # vectors as embedding every token (timestep_summary) and dropping the observations afterwards
    batch = _batch()
    model = _model(summary_only=True)
    with torch.no_grad():
        x, out, source = model.embed.summary_only(batch, right=False)
        full = model.embed(batch)  # the same weights, every token embedded
    keep = ~_observations(batch) & batch["valid"]
    for r in range(batch["tokens"].shape[0]):
        n = int(keep[r].sum())
        torch.testing.assert_close(x[r, :n], full[r, keep[r]], atol=1e-5, rtol=1e-5)
        assert not x[r, n:].any()


def test_summary_only_logits_read_observations_only_through_the_summary():
    batch = _batch()
    model = _model(summary_only=True)
    full = _model()
    with torch.no_grad():
        a = model(batch).logits
        n_targets = full(batch).num_targets
        # a continuous observation's own value term (per local position; actions sit at the shared one) no longer
        # reaches the logits
        model.embed.value_dir.weight.data[: model.config.max_obs_positions].normal_()
        b = model(batch).logits
        torch.testing.assert_close(a, b)
        # its value still does, through the separator
        model.embed.step_dir.weight.data.normal_()
        model.embed.step_grid.weight.data.normal_()
        assert not torch.allclose(a, model(batch).logits)
        out = model(batch)
        assert out.num_targets == n_targets
        # targets are named by their column in the batch as given, as without summary_only
        b_i, t_i = out.target_index.unbind(1)
        assert batch["loss_mask"][b_i, t_i].all()
        torch.testing.assert_close(out.target_index, full(batch).target_index)
    # every separator stays (it carries its timestep's observation)
    out, _, _ = drop_observations(batch, ~_observations(batch) & batch["valid"], right=False)
    assert int((out["tokens"] == SEPARATOR_ID).sum()) == int((batch["tokens"] == SEPARATOR_ID).sum())


def test_summary_only_kv_cache_equals_recompute_in_whole_timestep_chunks():
    from test_model_kv_cache import columns

    model = _model(summary_only=True, n_layer=3)
    full_batch = _batch()
    r = int((full_batch["tokens"] == SEPARATOR_ID).sum(1).argmax())
    batch = {k: v[r : r + 1] for k, v in full_batch.items() if k not in ("patches", "domain")}
    before = int(full_batch["is_image"][:r].sum())
    batch["patches"] = full_batch["patches"][before : before + int(batch["is_image"].sum())]
    cuts = (batch["tokens"][0] == SEPARATOR_ID).nonzero().flatten().add(1).tolist()
    assert len(cuts) > 2
    with torch.no_grad():
        full = model(batch, logits="last").logits
        cache = model.new_cache(batch_size=1, max_len=batch["tokens"].shape[1])
        start, lasts = 0, []
        for end in cuts:
            lasts.append(model(columns(batch, start, end), cache=cache, logits="last").logits)
            start = end
        prefix = {k: (v[:, : cuts[-1]] if v.dim() == 2 else v) for k, v in batch.items()}
        prefix["patches"] = batch["patches"][: int(prefix["is_image"].sum())]
        torch.testing.assert_close(lasts[-1], model(prefix, logits="last").logits, atol=1e-5, rtol=1e-5)
        assert cache.length < cuts[-1]  # the cache holds only the kept tokens
    assert full.shape == lasts[-1].shape


def test_summary_only_needs_the_summary_and_old_configs_load_without_it():
    with pytest.raises(ValueError, match="summary_only=True needs timestep_summary"):
        GatoConfig(summary_only=True)
    d = get_preset("debug").to_dict()
    del d["summary_only"]
    assert GatoConfig.from_dict(d).summary_only is False
