"""Tiny tasks for the fine-tuning tests (``GATO_TASK_PROVIDERS=gato_finetune_toy_tasks:toy_tasks``).

``ftoy/Pick-v0`` (the held-out task) and ``ftoy/Other-v0`` (pretraining): observe a noisy one-hot target
among 3, reward 1 for choosing it, 4 steps. :func:`write_dataset` stores episodes whose policy picks the target
with a per-episode probability, so returns vary (0..4) and the best episodes are the most expert ones.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from gato.data.store import Episode, EpisodeWriter, task_dir_name
from gato.envs.base import Task

PROVIDER = "gato_finetune_toy_tasks:toy_tasks"
LENGTH = 4
RANDOM_RETURN = LENGTH / 3


class PickEnv(gym.Env):
    def __init__(self, render_mode: str | None = None):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
        self.action_space = gym.spaces.Discrete(3)
        self.render_mode = render_mode
        self._t, self._target = 0, 0

    def _obs(self):
        obs = self.np_random.normal(0, 0.1, 3).astype(np.float32)
        obs[self._target] += 1.0
        return obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._t, self._target = 0, int(self.np_random.integers(3))
        return self._obs(), {}

    def step(self, action):
        reward = float(int(action) == self._target)
        self._t += 1
        self._target = int(self.np_random.integers(3))
        return self._obs(), reward, False, self._t >= LENGTH, {"success": reward == 1.0}


class PickExpert:
    def reset(self, env, obs, info) -> None:
        pass

    def act(self, obs):
        return int(np.argmax(obs))


def _make(seed: int | None = None, render_mode: str | None = None):
    return PickEnv(render_mode)


def toy_tasks() -> list[Task]:
    return [Task(f"ftoy/{n}-v0", _make, PickExpert, LENGTH, episode_timeout_s=10.0) for n in ("Pick", "Other")]


def write_dataset(root, task_id: str, episodes: int, seed: int = 0):
    """Store ``episodes`` episodes of ``task_id`` under ``root``; returns the task dir."""
    rng = np.random.default_rng(seed)
    env = PickEnv()
    d = root / task_dir_name(task_id)
    w = EpisodeWriter(
        d,
        task_id=task_id,
        domain="ftoy",
        observation_space=env.observation_space,
        action_space=env.action_space,
        shard_episodes=16,
    )
    w.card_extra = {"random": {"mean": RANDOM_RETURN, "episodes": 0}}
    for i in range(episodes):
        p_expert = rng.uniform()
        obs, _ = env.reset(seed=seed * 100_000 + i)
        o, a, r = [obs], [], []
        done = False
        while not done:
            act = int(np.argmax(obs)) if rng.uniform() < p_expert else int(rng.integers(3))
            obs, rew, term, trunc, _ = env.step(act)
            o.append(obs), a.append(act), r.append(rew)
            done = term or trunc
        w.add(Episode({"": np.asarray(o)}, {"": np.asarray(a, np.int64)}, np.asarray(r), False, True, i, i))
    w.flush()
    return d
