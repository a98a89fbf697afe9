import gymnasium as gym
import numpy as np
import pytest

from gato.evaluate.context import stack_observations, timestep_units, tokenize_observations
from gato.tokenizers.spec import TimestepSpec

SPEC = TimestepSpec(
    gym.spaces.Dict({"grid": gym.spaces.Box(0, 10, (2, 2), np.uint8), "x": gym.spaces.Box(-1, 1, (3,))}),
    gym.spaces.Discrete(3),
)


def _obs(rng, n):
    return [{"grid": rng.integers(0, 11, (2, 2)).astype(np.uint8), "x": rng.normal(size=3)} for _ in range(n)]


@pytest.mark.parametrize("timesteps", [None, [7, 7, 0, 3]])
def test_tokenize_observations_gives_each_environment_its_own_timestep(timesteps):
    obs = _obs(np.random.default_rng(0), 4)
    got = tokenize_observations(SPEC, obs, timesteps=timesteps)
    ref = timestep_units(SPEC.tokenize_episode(stack_observations(SPEC, obs), None))
    assert len(got) == len(ref) == 4
    for i, (g, r) in enumerate(zip(got, ref)):
        assert np.array_equal(g.tokens, r.tokens) and np.array_equal(g.obs_pos, r.obs_pos)
        assert (g.timestep == (i if timesteps is None else timesteps[i])).all()
    alone = tokenize_observations(SPEC, obs[2:3], timesteps=[0])[0]  # a row's tokens do not depend on the batch
    assert np.array_equal(alone.tokens, got[2].tokens)
    assert tokenize_observations(SPEC, []) == []


def test_action_sequences_equal_one_action_sequence_per_row():
    from gato.evaluate.context import action_sequence, action_sequences

    spec = TimestepSpec(
        gym.spaces.Box(-1, 1, (2,)), gym.spaces.Dict({"a": gym.spaces.Box(-1, 1, (2,)), "b": gym.spaces.Discrete(3)})
    )
    lo, _ = spec.action_token_ranges()
    ids = np.stack([lo, lo + 1, lo + 2])  # (3, 3)
    got = action_sequences(spec, ids, [4, 0, 9])
    for row, t, g in zip(ids, [4, 0, 9], got, strict=True):
        ref = action_sequence(spec, row, timestep=t)
        for f in ("tokens", "kind", "is_action", "loss_mask", "obs_pos", "timestep", "patch_index"):
            assert np.array_equal(getattr(g, f), getattr(ref, f)), f
    with pytest.raises(ValueError, match="2 action tokens for an action of 3"):
        action_sequences(spec, ids[:, :2], [0, 0, 0])
