"""Every built-in domain's env, as its task builds it, passes Gymnasium's ``check_env`` (one task per domain).

Rendering is left out of the check (``skip_render_check``): its alternative modes include ``"human"``, which
opens a window (MuJoCo aborts the process without a display), and ``rgb_array`` depends on the machine's
OpenGL, not on the wrapper. The close check, which rebuilds the env from ``env.spec``, stays in.
"""

from __future__ import annotations

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from gato.data import registry

REPRESENTATIVE = {
    "atari": "atari/Breakout",
    "babyai": "babyai/BabyAI-GoToLocal-v0",
    "control": "control/Pendulum-v1",
    "dmc": "dmc/cartpole-balance",
    "dmc-pixels": "dmc-pixels/cartpole-balance",
    "metaworld": "metaworld/reach-v3",
    "mujoco": "mujoco/Hopper-v5",
    "sokoban": "sokoban/Sokoban-6x6-1box",
}


def test_every_domain_has_a_representative():
    assert sorted(REPRESENTATIVE) == sorted(registry.DOMAINS)


def _task(task_id: str):
    domain = task_id.split("/", 1)[0]
    try:
        return registry.get_task(task_id)
    except registry.DomainImportError as e:
        if isinstance(e.__cause__, ImportError):  # an optional dependency of the domain is not installed
            pytest.skip(f"domain {domain!r} cannot be imported here: {e.__cause__}")
        raise


@pytest.mark.parametrize("task_id", sorted(REPRESENTATIVE.values()))
def test_task_env_passes_gymnasium_check_env(task_id):
    env = _task(task_id).make_env()
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # advice (unbounded Box spaces, "env is wrapped") is not a failure
            check_env(env, skip_render_check=True)
    finally:
        env.close()


def test_babyai_env_is_rebuilt_from_its_spec():
    """``gymnasium.make(env.spec)`` rebuilds the wrapper with its constructor arguments (seed included)."""
    env = _task("babyai/BabyAI-GoToLocal-v0").make_env(seed=11)
    first, _ = env.reset()
    rebuilt = gym.make(env.spec)
    again, _ = rebuilt.reset()
    assert type(rebuilt).__name__ == "BabyAIEnv"
    assert env.spec.additional_wrappers[-1].kwargs == {"seed": 11}
    assert first["mission"] == again["mission"] and np.array_equal(first["image"], again["image"])
    with pytest.raises(ValueError, match="render_mode applies to a level id"):
        type(env)(gym.make("BabyAI-GoToLocal-v0"), render_mode="rgb_array")
