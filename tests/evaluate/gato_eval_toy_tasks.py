"""Tiny tasks for the evaluation tests (``GATO_TASK_PROVIDERS=gato_eval_toy_tasks:toy_tasks``).

``toy/Match-v0``: observe a one-hot target among 3 (plus noise), reward 1 for choosing it, 6 steps,
``info["success"]`` when every step was right. ``toy/Hang-v0`` hangs forever inside ``step()`` on odd seeds;
``toy/Raise-v0`` raises inside ``step()`` on seeds divisible by 3. Both behave like Match otherwise.
``toy/TorchExpert-v0`` is Match whose expert runs a torch convolution per action (like a kept Atari expert).
"""

from __future__ import annotations

import time

import gymnasium as gym
import numpy as np

from gato.envs.base import Task

PROVIDER = "gato_eval_toy_tasks:toy_tasks"
LENGTH = 6


class MatchEnv(gym.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, fault: str = "none", render_mode: str | None = None):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (3,), np.float32)
        self.action_space = gym.spaces.Discrete(3)
        self.fault, self.render_mode = fault, render_mode
        self._seed, self._t, self._target, self._all = 0, 0, 0, True

    def _obs(self):
        obs = self.np_random.normal(0, 0.1, 3).astype(np.float32)
        obs[self._target] += 1.0
        return obs

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self._seed = -1 if seed is None else int(seed)
        self._t, self._all = 0, True
        self._target = int(self.np_random.integers(3))
        return self._obs(), {}

    def step(self, action):
        if self.fault == "hang" and self._seed % 2 == 1 and self._t == 2:
            while True:
                time.sleep(1.0)
        if self.fault == "raise" and self._seed % 3 == 0 and self._t == 1:
            raise RuntimeError(f"toy failure on seed {self._seed}")
        reward = float(int(action) == self._target)
        self._all = self._all and reward == 1.0
        self._t += 1
        self._target = int(self.np_random.integers(3))
        done = self._t >= LENGTH
        return self._obs(), reward, False, done, {"success": done and self._all}

    def render(self):
        img = np.zeros((32, 48, 3), np.uint8)
        img[:, 16 * self._target : 16 * (self._target + 1)] = 255
        return img


class MatchExpert:
    def reset(self, env, obs, info) -> None:
        pass

    def act(self, obs):
        return int(np.argmax(obs))


class TorchMatchExpert(MatchExpert):
    """Match's expert, after a convolution big enough for torch to use its OpenMP threads."""

    def act(self, obs):
        import torch

        with torch.no_grad():
            torch.nn.functional.conv2d(torch.ones(1, 4, 84, 84), torch.ones(32, 4, 8, 8), stride=4)
        return super().act(obs)


def _factory(fault: str):
    def make_env(seed: int | None = None, render_mode: str | None = None):
        env = MatchEnv(fault, render_mode)
        if seed is not None:
            env.reset(seed=seed)
            env.action_space.seed(seed)
        return env

    return make_env


def toy_tasks() -> list[Task]:
    tasks = [
        Task(f"toy/{name}-v0", _factory(fault), MatchExpert, LENGTH, episode_timeout_s=5.0, success_key="success")
        for name, fault in (("Match", "none"), ("Hang", "hang"), ("Raise", "raise"))
    ]
    tasks.append(Task("toy/TorchExpert-v0", _factory("none"), TorchMatchExpert, LENGTH, episode_timeout_s=20.0))
    return tasks
