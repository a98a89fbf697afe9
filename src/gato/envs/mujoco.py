"""Gymnasium MuJoCo v5 and DeepMind Control Suite tasks (paper §3.1, appendix F.4) as :class:`Task` s.

Three domains share this module:

* ``mujoco/<Env>-v5``: Gymnasium's MuJoCo v5 environments from state, actions rescaled to [-1, 1]
  (``RescaleAction``; a no-op where the native range already is [-1, 1]). The paper's continuous-action
  tokenization assumes [-1, 1] (appendix B), and the experts are trained in the rescaled space.
* ``dmc/<domain>-<task>``: DM Control Suite from state, the observation dict flattened in the suite's key
  order to one float32 vector; actions are the suite's own, [-1, 1] for every task used here.
* ``dmc-pixels/<domain>-<task>``: the same task, observed as one 64×64 RGB frame from camera 0 (4×4 = 16
  image patches per timestep after Gato's 16×16 patching). Rendering uses ``MUJOCO_GL=egl`` (set on import
  when unset) with shadows and multisampling off: 165 frames/s here, 5× the default.

The pixel tasks' expert is the *state* expert of the same task, reading the simulator state the env exposes
(``env.unwrapped.state``): a privileged teacher, as in imitation learning from pixels. The paper's pixel
data came from an MPO agent trained from pixels (appendix F.4); training that on 2 CPU cores is out of reach,
so only the observations, not the behaviour, differ between ``dmc`` and ``dmc-pixels``.
"""

from __future__ import annotations

import functools
import os
from typing import Any

import gymnasium as gym
import numpy as np

from gato.envs.base import Task

# dm_control picks its GL backend once, at its first import, and GLFW needs a display: choose headless EGL
# before anything here imports it (an explicit MUJOCO_GL, e.g. osmesa, is respected).
os.environ.setdefault("MUJOCO_GL", "egl")

MUJOCO_TASKS: dict[str, int] = {
    "InvertedPendulum-v5": 1000,
    "InvertedDoublePendulum-v5": 1000,
    "Reacher-v5": 50,
    "Hopper-v5": 1000,
    "HalfCheetah-v5": 1000,
}
"""Gymnasium MuJoCo envs registered, with their TimeLimit."""

DMC_TASKS: tuple[str, ...] = ("cartpole-balance", "cartpole-swingup", "point_mass-easy")
"""DM Control ``domain-task`` pairs registered from state; all also from pixels (:data:`DMC_PIXEL_TASKS`)."""

DMC_PIXEL_TASKS: tuple[str, ...] = ("cartpole-balance", "cartpole-swingup")

DMC_STEPS = 1000
"""Every suite task here lasts 1000 control steps (``time_limit`` / ``control_timestep``)."""

PIXELS = 64


class DMCEnv(gym.Env):
    """A DM Control Suite task as a Gymnasium env, from state (flat float32 vector) or from 64×64 pixels.

    Reward is the suite's per-step reward in [0, 1]; episodes truncate after 1000 steps (the suite's own
    limit, reported as ``truncated``), so returns lie in [0, 1000]. ``state`` always holds the flat state
    observation of the current step, also for the pixel variant (the privileged expert reads it).
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 50}

    def __init__(self, name: str, pixels: bool = False, seed: int | None = None, render_mode: str | None = None):
        from dm_control import suite

        domain, task = name.split("-", 1)
        if (domain, task) not in suite.ALL_TASKS:
            raise ValueError(f"name={name!r} is not a DM Control suite task 'domain-task'")
        self.name, self.pixels, self.render_mode = name, pixels, render_mode
        self._env = suite.load(domain, task, task_kwargs={"random": seed})
        if pixels:  # 5x faster software rendering (see module docstring)
            self._env.physics.model.vis.quality.shadowsize = 0
            self._env.physics.model.vis.quality.offsamples = 0
        spec = self._env.action_spec()
        self.action_space = gym.spaces.Box(spec.minimum.astype(np.float32), spec.maximum.astype(np.float32))
        dim = sum(int(np.prod(v.shape)) for v in self._env.observation_spec().values())
        self.state_space = gym.spaces.Box(-np.inf, np.inf, (dim,), np.float32)
        self.observation_space = gym.spaces.Box(0, 255, (PIXELS, PIXELS, 3), np.uint8) if pixels else self.state_space
        self.state = np.zeros(dim, np.float32)

    def _flat(self, obs: dict) -> np.ndarray:
        return np.concatenate([np.asarray(v, np.float32).ravel() for v in obs.values()])

    def _observe(self, ts) -> np.ndarray:
        self.state = self._flat(ts.observation)
        return self.render() if self.pixels else self.state.copy()

    def reset(self, *, seed: int | None = None, options: dict | None = None) -> tuple[np.ndarray, dict]:
        super().reset(seed=seed)
        if seed is not None:  # same draws as suite.load(task_kwargs={"random": seed}), without recompiling
            self._env.task._random = np.random.RandomState(int(seed))
        return self._observe(self._env.reset()), {}

    def step(self, action: Any) -> tuple[np.ndarray, float, bool, bool, dict]:
        a = np.clip(np.asarray(action, np.float64).reshape(self.action_space.shape), -1.0, 1.0)
        ts = self._env.step(a)
        obs = self._observe(ts)
        # A suite episode that ends with discount 1 hit its time limit (truncation); discount 0 is a real end.
        last = bool(ts.last())
        terminated = last and float(ts.discount) == 0.0
        return obs, float(ts.reward or 0.0), terminated, last and not terminated, {}

    def render(self) -> np.ndarray:
        return self._env.physics.render(PIXELS, PIXELS, camera_id=0)

    def close(self) -> None:
        self._env.close() if hasattr(self._env, "close") else None


def make_mujoco_env(gym_id: str, seed: int | None = None, render_mode: str | None = None) -> gym.Env:
    env = gym.make(gym_id, render_mode=render_mode)
    env = gym.wrappers.RescaleAction(env, min_action=np.float32(-1.0), max_action=np.float32(1.0))
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def make_dmc_env(name: str, pixels: bool = False, seed: int | None = None, render_mode: str | None = None) -> gym.Env:
    env: gym.Env = DMCEnv(name, pixels=pixels, seed=seed, render_mode=render_mode)
    env = gym.wrappers.TimeLimit(env, DMC_STEPS)
    if seed is not None:
        env.reset(seed=seed)
        env.action_space.seed(seed)
    return env


def _task(tid: str, make_env, steps: int, expert_of: str, tags: tuple[str, ...]) -> Task:
    from gato.experts.policy import kept_expert_factory

    privileged = expert_of != tid  # a pixel task acted by its state task's expert
    factory = kept_expert_factory(expert_of, privileged=privileged)
    if factory is None:
        note = f"no kept expert: gato experts train {expert_of}"
    else:
        note = f"privileged state expert of {expert_of}" if privileged else "PPO expert trained here (gato experts)"
    return Task(
        id=tid,
        make_env=make_env,
        make_expert=factory,
        max_episode_steps=steps,
        episode_timeout_s=600.0,
        notes=note,
        tags=tags,
    )


def mujoco_tasks() -> list[Task]:
    return [
        _task(f"mujoco/{g}", functools.partial(make_mujoco_env, g), steps, f"mujoco/{g}", ("mujoco", "continuous"))
        for g, steps in MUJOCO_TASKS.items()
    ]


def dmc_tasks() -> list[Task]:
    return [
        _task(f"dmc/{n}", functools.partial(make_dmc_env, n), DMC_STEPS, f"dmc/{n}", ("dmc", "continuous"))
        for n in DMC_TASKS
    ]


def dmc_pixel_tasks() -> list[Task]:
    return [
        _task(f"dmc-pixels/{n}", functools.partial(make_dmc_env, n, True), DMC_STEPS, f"dmc/{n}", ("dmc", "image"))
        for n in DMC_PIXEL_TASKS
    ]
