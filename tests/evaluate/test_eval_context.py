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
