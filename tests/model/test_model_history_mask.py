"""Training on a limited context (``history_mask``, the sampler's ``history_steps``): with 0 past timesteps an
action is predicted exactly as a deployment context holding its own timestep alone predicts it."""

import sys
from pathlib import Path

import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "data"))
from gato_data_toy_tasks import write_synthetic_task  # noqa: E402

from gato.data.sampler import MixtureSampler  # noqa: E402
from gato.model import GatoModel, get_preset  # noqa: E402
from gato.model.masks import history_mask, timestep_index  # noqa: E402
from gato.tokenizers.sequence import collate  # noqa: E402

# the CPU presets' additions that look at a timestep's tokens: the value term, the separator's summary
FEATURES = dict(stochastic_depth=0.0, value_embedding=True, timestep_summary=True, observation_lookup=False)


def test_timestep_index_starts_a_timestep_at_the_first_observation_after_an_action():
    #             obs obs sep act | obs sep act act | obs (a window cut mid-timestep keeps counting)
    act = torch.tensor([[0, 0, 0, 1, 0, 0, 1, 1, 0], [0] * 9]).bool()
    assert timestep_index(act).tolist() == [[0, 0, 0, 0, 1, 1, 1, 1, 2], [0] * 9]  # a text row is one timestep


def test_history_mask_keeps_the_last_n_timesteps_and_is_causal():
    act = torch.tensor([[0, 1, 0, 1, 0, 1, 0, 1]]).bool()  # four timesteps of two tokens
    step = timestep_index(act)[0]
    for n in (0, 1, 2, 8):
        m = history_mask(act, torch.tensor([n]))[0, 0]
        for q in range(8):
            for k in range(8):
                assert bool(m[q, k]) == (k <= q and int(step[q] - step[k]) <= n), (n, q, k)
    assert history_mask(act.expand(3, -1), torch.tensor([0, 1, 8])).shape == (3, 1, 8, 8)


@pytest.fixture(scope="module")
def root(tmp_path_factory):
    root = tmp_path_factory.mktemp("hist")
    write_synthetic_task(root, "a/cont", episodes=3, steps=30, seed=1)  # 6 tokens a timestep
    write_synthetic_task(root, "b/disc", episodes=3, steps=30, obs_dim=5, seed=2, discrete=True)
    return str(root)


@pytest.fixture(scope="module")
def sampler(root):
    return MixtureSampler([root], seq_len=96, batch_size=6, seed=0, pack=True, history_steps=["a/*=0"])


def test_the_sampler_gives_each_row_its_tasks_history(sampler, root):
    batch = sampler.batch(0)
    names = [sampler.tasks[p.task].task_id for p in sampler.plan_batch(0)]
    assert {"a/cont", "b/disc"} <= set(names)
    assert batch["history"].tolist() == [0 if n == "a/cont" else 96 for n in names]  # unmatched: the whole window
    plain = MixtureSampler([root], seq_len=96, batch_size=6, seed=0, pack=True)
    assert "history" not in plain.batch(0)  # no rules: the batches are the paper's, bit for bit
    assert all(torch.equal(v, batch[k]) for k, v in plain.batch(0).items())
    with pytest.raises(ValueError, match=r"--history-steps a/\*=x"):
        MixtureSampler([root], seq_len=96, batch_size=6, seed=0, history_steps=["a/*=x"])


def test_zero_history_trains_the_one_timestep_context_deployment_sees(sampler):
    torch.manual_seed(0)
    model = GatoModel(get_preset("debug", **FEATURES)).eval()
    plan = next(p for p in sampler.plan_batch(0) if sampler.tasks[p.task].task_id == "a/cont")
    seq = sampler.build(plan)
    batch = collate([seq], 96, train=False)
    batch["history"] = torch.tensor([0])
    with torch.no_grad():
        masked = model(batch, logits="all").logits[0]  # (T, V)
        causal = model({k: v for k, v in batch.items() if k != "history"}, logits="all").logits[0]
    step = timestep_index(batch["is_action"])[0].numpy()
    for k in (1, 4, int(step.max()) - 1):  # a timestep alone, from its first observation token to its action
        a, e = np.flatnonzero(step == k)[[0, -1]]
        alone = collate([seq[int(a) : int(e) + 1]], int(e - a + 1), train=False)
        with torch.no_grad():
            own = model(alone, logits="all").logits[0]
        torch.testing.assert_close(masked[a : e + 1], own, atol=2e-5, rtol=1e-4)
        assert not torch.allclose(causal[a : e + 1], own, atol=1e-3)  # the history did change them
    # an unlimited history is plain causal attention
    batch["history"] = torch.tensor([96])
    with torch.no_grad():
        torch.testing.assert_close(model(batch, logits="all").logits[0], causal, atol=2e-5, rtol=1e-4)
