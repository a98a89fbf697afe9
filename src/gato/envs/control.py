"""Gymnasium classic-control and Box2D tasks (``control/...``) with an honest scripted expert for each.

Gato trains on expert trajectories from many control domains (paper §3.1, appendix F). This module
contributes seven small Gymnasium tasks whose experts are transparent controllers, not learned agents:
LQR (CartPole), energy pumping (Acrobot, both MountainCars), energy swing-up + LQR (Pendulum) and
Gymnasium's shipped heuristic (LunarLander). Each expert's docstring gives its measured quality; regenerate
the numbers with ``python -m gato.envs.control --episodes 50``.

Conventions shared with the rest of the project:

* Observations are float ``Box`` spaces (mu-law companded by the tokenizer, appendix B).
* Actions are ``Discrete`` or ``Box`` in [-1, 1]: Gato tokenizes continuous actions by clipping to [-1, 1]
  and binning (appendix B), so envs whose action box is wider (Pendulum, [-2, 2]) are wrapped with
  :class:`gymnasium.wrappers.RescaleAction` and their experts emit actions in [-1, 1].
* ``make_env(seed=s)`` seeds the env's RNG (through ``reset(seed=s)``) and its action space, so the
  sequence of following ``reset()`` calls and of ``action_space.sample()`` is reproducible.
"""

from __future__ import annotations

import argparse
import functools
import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium.envs.box2d.lunar_lander import heuristic as lunar_lander_heuristic

from gato.envs.base import Task
from gato.envs.rollout import play_episode

__all__ = [
    "AcrobotExpert",
    "CartPoleExpert",
    "LunarLanderExpert",
    "MountainCarContinuousExpert",
    "MountainCarExpert",
    "PendulumExpert",
    "control_tasks",
    "dlqr",
    "rollout",
]


def dlqr(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, iterations: int = 5000) -> np.ndarray:
    """Gain ``K`` of the infinite-horizon discrete LQR ``u = -K x`` for ``x' = A x + B u``, cost ``x'Qx + u'Ru``.

    Solves the discrete algebraic Riccati equation by fixed-point iteration (converges for stabilizable
    ``(A, B)``); raises ValueError when it does not converge.
    """
    p = q.astype(np.float64).copy()
    for _ in range(iterations):
        k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
        p_next = q + a.T @ p @ (a - b @ k)
        if np.allclose(p_next, p, rtol=1e-10, atol=1e-10):
            return k
        p = p_next
    raise ValueError(f"Riccati iteration did not converge in {iterations} iterations (is (A, B) stabilizable?)")


def _require_unit_box(env: gym.Env, expert: str) -> None:
    space = env.action_space
    if not (isinstance(space, gym.spaces.Box) and np.all(space.low == -1.0) and np.all(space.high == 1.0)):
        raise ValueError(f"{expert} expects an action Box in [-1, 1] (use the control/ task factory), got {space}")


class CartPoleExpert:
    """Bang-bang LQR for CartPole-v1 (Discrete(2): 0 pushes left, 1 pushes right with ``force_mag``).

    The cart-pole equations of ``CartPoleEnv`` are linearized about the upright pole (θ = 0) and Euler
    discretized with the env's ``tau``; the LQR gain (Q = diag(1, 1, 10, 1), R = 1, force in units of
    ``force_mag``) gives a desired force ``u = -K s`` and the expert pushes in its sign. Reads the physical
    constants from ``env.unwrapped`` in :meth:`reset`.

    Measured (50 episodes, ``python -m gato.envs.control``): 500.0 ± 0.0, every episode reaches the
    500-step time limit; random policy 26.5.
    """

    def __init__(self) -> None:
        self._gain: np.ndarray | None = None

    @staticmethod
    @functools.cache
    def _lqr_gain(gravity: float, masscart: float, masspole: float, length: float, force: float, tau: float):
        total = masscart + masspole
        # Linearized thetaacc = (g θ - F / M) / (l (4/3 - m / M)); xacc = F / M - m l thetaacc / M.
        denom = length * (4.0 / 3.0 - masspole / total)
        th_th, th_f = gravity / denom, -1.0 / (total * denom)
        x_th, x_f = -masspole * length * th_th / total, 1.0 / total - masspole * length * th_f / total
        a = np.eye(4) + tau * np.array([[0, 1, 0, 0], [0, 0, x_th, 0], [0, 0, 0, 1], [0, 0, th_th, 0]])
        b = tau * force * np.array([[0.0], [x_f], [0.0], [th_f]])
        return dlqr(a, b, np.diag([1.0, 1.0, 10.0, 1.0]), np.eye(1))[0]

    def reset(self, env: gym.Env, obs: Any, info: dict) -> None:
        e = env.unwrapped
        self._gain = self._lqr_gain(e.gravity, e.masscart, e.masspole, e.length, e.force_mag, e.tau)

    def act(self, obs: Any) -> int:
        if self._gain is None:
            raise ValueError("CartPoleExpert.act called before reset")
        return int(-(self._gain @ np.asarray(obs, dtype=np.float64)) > 0.0)


class AcrobotExpert:
    """Energy pumping for Acrobot-v1 (Discrete(3): torque -1, 0, +1 on the second, actuated joint).

    The acrobot's mechanical energy changes at rate ``dE/dt = τ · θ̇₂`` (passivity of the actuated joint),
    so ``τ = sign(θ̇₂)`` injects energy as fast as the unit torque allows until the tip swings above the
    bar. Obs index 5 is θ̇₂.

    Measured (50 episodes): -85.0 ± 28.4 (range -210 to -64; every episode reaches the goal height);
    random policy -500.0 (never reaches it).
    """

    def reset(self, env: gym.Env, obs: Any, info: dict) -> None:
        pass

    def act(self, obs: Any) -> int:
        return 2 if obs[5] > 0.0 else 0


class MountainCarExpert:
    """Energy pumping for MountainCar-v0 (Discrete(3): 0 push left, 1 no push, 2 push right).

    Pushing in the direction of the velocity (right when at rest) always adds mechanical energy, so the car
    rocks back and forth with growing amplitude until it climbs the right hill.

    Measured (50 episodes): -119.7 ± 3.4; random policy -200.0 (never reaches the goal).
    """

    def reset(self, env: gym.Env, obs: Any, info: dict) -> None:
        pass

    def act(self, obs: Any) -> int:
        return 2 if obs[1] >= 0.0 else 0


class MountainCarContinuousExpert:
    """Energy pumping for MountainCarContinuous-v0 (action Box [-1, 1], the native range).

    Full thrust ``a = sign(velocity)`` (right when at rest), as in :class:`MountainCarExpert`. The
    reward's action penalty (0.1·a² per step) costs ≈0.1 per step on the way to the +100 goal bonus.

    Measured (50 episodes): 89.4 ± 0.1; random policy -33.3.
    """

    def reset(self, env: gym.Env, obs: Any, info: dict) -> None:
        _require_unit_box(env, type(self).__name__)

    def act(self, obs: Any) -> np.ndarray:
        return np.array([1.0 if obs[1] >= 0.0 else -1.0], dtype=np.float32)


class PendulumExpert:
    """Energy swing-up plus LQR balance for Pendulum-v1, acting in [-1, 1] (the task rescales to ±max_torque).

    With θ = 0 upright, ``PendulumEnv`` integrates ``θ̈ = 3g/(2l) sin θ + 3/(m l²) u``. Far from the top the
    expert regulates the energy ``E = ½ θ̇² + 3g/(2l) cos θ`` to its upright value ``3g/(2l)`` with
    ``u = k (E* - E) θ̇`` (since ``dE/dt = 3/(m l²) u θ̇``), saturated at ``max_torque``; once
    ``cos θ > 0.9`` it switches to the discrete LQR of the env's semi-implicit Euler step linearized at the
    top, with the reward's own weights Q = diag(1, 0.1), R = 0.001. Reads the constants from
    ``env.unwrapped`` and requires the [-1, 1] action box of the ``control/Pendulum-v1`` factory.

    Measured (50 episodes): -144.5 ± 86.3 (range -348 to -0.002; the swing-up from the initial angle is
    most of the cost); random policy -1200.7.
    """

    ENERGY_GAIN = 1.0
    BALANCE_COS = 0.9

    def __init__(self) -> None:
        self._params: tuple[float, float, np.ndarray] | None = None

    @staticmethod
    @functools.cache
    def _lqr_gain(g: float, m: float, length: float, dt: float) -> np.ndarray:
        alpha, beta = 3.0 * g / (2.0 * length), 3.0 / (m * length**2)
        # thdot' = thdot + dt (alpha θ + beta u); θ' = θ + dt thdot'
        a = np.array([[1.0 + alpha * dt * dt, dt], [alpha * dt, 1.0]])
        b = np.array([[beta * dt * dt], [beta * dt]])
        return dlqr(a, b, np.diag([1.0, 0.1]), np.array([[0.001]]))[0]

    def reset(self, env: gym.Env, obs: Any, info: dict) -> None:
        _require_unit_box(env, type(self).__name__)
        e = env.unwrapped
        alpha, beta = 3.0 * e.g / (2.0 * e.l), 3.0 / (e.m * e.l**2)
        self._params = (alpha, beta, e.max_torque, self._lqr_gain(e.g, e.m, e.l, e.dt))

    def act(self, obs: Any) -> np.ndarray:
        if self._params is None:
            raise ValueError("PendulumExpert.act called before reset")
        alpha, beta, max_torque, gain = self._params
        cos_th, sin_th, thdot = (float(v) for v in obs)
        if cos_th > self.BALANCE_COS:
            u = -float(gain @ np.array([np.arctan2(sin_th, cos_th), thdot]))
        else:
            energy_gap = alpha - (0.5 * thdot**2 + alpha * cos_th)
            u = self.ENERGY_GAIN * energy_gap * (thdot if abs(thdot) > 1e-6 else 1.0) / beta
        return np.array([np.clip(u / max_torque, -1.0, 1.0)], dtype=np.float32)


class LunarLanderExpert:
    """Gymnasium's shipped ``lunar_lander.heuristic`` (a PD controller on angle and hover height).

    Works for both the discrete (Discrete(4)) and the ``continuous=True`` (Box [-1, 1]², the native range)
    variants; the heuristic reads ``env.unwrapped.continuous`` to pick its output.

    Measured (50 episodes): discrete 264.6 ± 41.3 (none crashed; all ≥ 84), continuous 284.5 ± 17.0
    (all ≥ 248); random policy -204.7 and -193.3.
    """

    def __init__(self) -> None:
        self._env: gym.Env | None = None

    def reset(self, env: gym.Env, obs: Any, info: dict) -> None:
        self._env = env

    def act(self, obs: Any) -> Any:
        if self._env is None:
            raise ValueError("LunarLanderExpert.act called before reset")
        a = lunar_lander_heuristic(self._env, obs)
        return np.asarray(a, dtype=np.float32) if self._env.unwrapped.continuous else int(a)


def _factory(gym_id: str, rescale: bool = False, **kwargs: Any):
    """Env factory ``make_env(seed=None, render_mode=None)`` for one Gymnasium id (see module docstring)."""

    def make_env(seed: int | None = None, render_mode: str | None = None) -> gym.Env:
        env = gym.make(gym_id, render_mode=render_mode, **kwargs)
        if rescale:
            env = gym.wrappers.RescaleAction(env, min_action=np.float32(-1.0), max_action=np.float32(1.0))
        if seed is not None:
            env.reset(seed=seed)
            env.action_space.seed(seed)
        return env

    make_env.__qualname__ = make_env.__name__ = f"make_{gym_id.replace('-', '_')}"
    return make_env


# (task name, gym id, expert, time limit, rescale action to [-1, 1], gym.make kwargs)
_SPECS: list[tuple[str, str, type, int, bool, dict]] = [
    ("CartPole-v1", "CartPole-v1", CartPoleExpert, 500, False, {}),
    ("Acrobot-v1", "Acrobot-v1", AcrobotExpert, 500, False, {}),
    ("MountainCar-v0", "MountainCar-v0", MountainCarExpert, 200, False, {}),
    ("MountainCarContinuous-v0", "MountainCarContinuous-v0", MountainCarContinuousExpert, 999, False, {}),
    ("Pendulum-v1", "Pendulum-v1", PendulumExpert, 200, True, {}),
    ("LunarLander-v3", "LunarLander-v3", LunarLanderExpert, 1000, False, {}),
    ("LunarLanderContinuous-v3", "LunarLander-v3", LunarLanderExpert, 1000, False, {"continuous": True}),
]


def control_tasks() -> list[Task]:
    """The seven ``control/...`` tasks; ``max_episode_steps`` is each env's own TimeLimit."""
    return [
        Task(
            id=f"control/{name}",
            make_env=_factory(gym_id, rescale, **kwargs),
            make_expert=expert,
            max_episode_steps=limit,
            success_key=None,
            notes=(expert.__doc__ or "").strip().splitlines()[0],
            tags=("control",),
        )
        for name, gym_id, expert, limit, rescale, kwargs in _SPECS
    ]


def rollout(task: Task, seed: int, episodes: int, policy: str = "expert") -> tuple[np.ndarray, int]:
    """Returns of ``episodes`` episodes of ``policy`` ("expert" or "random") on seeds ``seed + i``
    (:func:`gato.envs.rollout.play_episode`'s seeding rule), and the total number of steps taken."""
    if policy not in ("expert", "random"):
        raise ValueError(f"policy must be 'expert' or 'random', got {policy!r}")
    env = task.make_env(seed=seed)
    try:
        records = [play_episode(task, env, seed + i, policy) for i in range(episodes)]
    finally:
        env.close()
    return np.asarray([r.episode_return for r in records]), sum(r.length for r in records)


def _main() -> None:
    parser = argparse.ArgumentParser(description="Measure expert and random returns on the control/ tasks.")
    parser.add_argument("--episodes", type=int, default=50)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args()
    print(f"{'task':34s} {'expert return':>18s} {'random return':>18s} {'expert+env steps/s':>19s}")
    for task in control_tasks():
        start = time.perf_counter()
        expert, steps = rollout(task, args.seed, args.episodes, "expert")
        rate = steps / (time.perf_counter() - start)
        rand, _ = rollout(task, args.seed, args.episodes, "random")
        print(
            f"{task.id:34s} {expert.mean():9.1f} ± {expert.std():6.1f} {rand.mean():9.1f} ± {rand.std():6.1f}"
            f" {rate:19.0f}"
        )


if __name__ == "__main__":
    _main()
