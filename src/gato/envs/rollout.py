"""The episode loop and the seeding rule that collection (§3.1), evaluation (§4.1) and the experts share.

**Seeding rule.** An episode is named by one integer, its seed ``s`` (which stream ``s`` comes from, and why
the streams never meet, is :mod:`gato.utils.seeds`). :func:`reset_episode` is the only place an episode's
env is seeded: ``env.reset(seed=s)``, then ``env.action_space.seed(s)``, before any policy sees the first
observation, whatever the policy (expert, random, the model). Everything the env draws and every random
action is then a function of ``s`` alone, not of the worker, slot, batch or earlier episodes an episode
shares an env with, so collection and evaluation are reproducible and resumable seed by seed. A policy's
own randomness is seeded by its owner (``BatchedPolicy.reset(seeds=...)``, ``KeptExpert(seed=...)``, or an
expert drawing from ``env.np_random``).

**Episode loop.** :func:`play_episodes` plays episodes in lockstep, one policy call per step for all those
still running (an expert's evaluation batches its network that way); :func:`play_episode` is one episode of
it: collection (with its transitions), reference rollouts (§4.1). :class:`EpisodeRecord` books each step
(return, length, success, the step cap, truncation at the cap); the batched model evaluation, whose envs
step in workers and whose actions come from one batched forward in the parent, books its steps with it too.
Success is ``info[task.success_key]`` truthy at any step (Meta-World keeps stepping after success).

**Worker side.** :class:`EnvGroup` holds the envs of a worker's slots and answers the messages of
:mod:`gato.evaluate.workers` and :mod:`gato.data.workers` (whose scheduler is
:class:`gato.utils.processes.Scheduler`). This module imports neither torch nor the data store.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


def reset_episode(env, seed: int) -> tuple[Any, dict]:
    """Start the episode of seed ``seed`` on ``env`` (the module's seeding rule); returns ``(obs, info)``."""
    seed = int(seed)
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    return obs, info


def step_success(task, info: dict) -> bool | None:
    """Whether this step's ``info`` reports success; None for a task without a ``success_key``."""
    return None if task.success_key is None else bool(info.get(task.success_key))


@dataclass
class EpisodeRecord:
    """One episode's outcome so far. ``observations`` (the first one, then one per step), ``actions`` and
    ``rewards`` are lists when the transitions are recorded (collection), else None."""

    seed: int
    max_steps: int
    episode_return: float = 0.0
    length: int = 0
    success: bool | None = None
    terminated: bool = False
    truncated: bool = False
    done: bool = False
    observations: list | None = None
    actions: list | None = None
    rewards: list | None = None

    def __post_init__(self) -> None:
        if self.max_steps <= 0:  # no step allowed: over before it starts, cut short by the cap
            self.done = self.truncated = True

    def add(self, action, obs, reward, terminated: bool, truncated: bool, success: bool | None = None) -> bool:
        """Book one step; returns whether the episode is over: the env ended it, or it reached ``max_steps``
        (an episode cut there without terminating counts as truncated). ``success`` None: not tracked."""
        self.length += 1
        self.episode_return += float(reward)
        if success is not None:
            self.success = bool(self.success) or bool(success)
        if self.observations is not None:
            self.observations.append(obs)
            self.actions.append(action)
            self.rewards.append(float(reward))
        self.terminated, self.truncated = bool(terminated), bool(truncated)
        if terminated or truncated or self.length >= self.max_steps:
            self.done = True
            self.truncated = self.truncated or not self.terminated
        return self.done


class BatchExpert(Protocol):
    """A policy acting for many episodes per call (``KeptExpert``): ``slot`` is the episode's position."""

    def reset(self, env, obs, info: dict, slot: int = 0) -> None: ...

    def act_batch(self, observations: list, slots: list[int]) -> list: ...


def step_cap(task, max_steps: int | None = None) -> int:
    """Steps an episode may take: ``task.max_episode_steps``, lowered to ``max_steps`` when given."""
    return task.max_episode_steps if max_steps is None else min(task.max_episode_steps, int(max_steps))


def play_episodes(
    task,
    envs: Sequence,
    seeds: Sequence[int],
    policy: str | BatchExpert = "expert",
    *,
    max_steps: int | None = None,
    record: bool = False,
    on_end: Callable[[int, EpisodeRecord], None] | None = None,
    noise: float = 0.0,
) -> list[EpisodeRecord]:
    """Play episode ``seeds[i]`` on ``envs[i]`` for every ``i``, in lockstep, at most :func:`step_cap` steps.

    ``policy``: ``"expert"`` (a fresh ``task.make_expert()`` per episode, re-armed after the reset),
    ``"random"`` (each env's seeded ``action_space.sample()``) or a :class:`BatchExpert`, called once per step
    for the episodes still running. ``record`` keeps the transitions; ``on_end(i, record)`` sees each episode
    end. Each episode's actions depend on its own seed only, so the records do not depend on ``len(envs)``.

    ``noise`` (``"expert"`` only; see :class:`ActionNoise`): the probability that a step executes a random
    action instead of the expert's, while the record keeps the expert's action as the step's label.
    """
    if isinstance(policy, str) and policy not in ("expert", "random"):
        raise ValueError(f"policy must be 'expert', 'random' or a batch expert, got {policy!r}")
    if noise and policy != "expert":
        raise ValueError(f"noise={noise} needs policy 'expert' (it perturbs an expert's actions), got {policy!r}")
    if policy == "expert" and task.make_expert is None:
        raise ValueError(f"task {task.id!r} has no expert")
    cap, n = step_cap(task, max_steps), len(envs)
    obs, experts, records, noisy = [None] * n, [None] * n, [], [None] * n
    for i, (env, seed) in enumerate(zip(envs, seeds, strict=True)):
        obs[i], info = reset_episode(env, seed)
        if policy == "expert":
            experts[i] = task.make_expert()
            experts[i].reset(env, obs[i], info)
            noisy[i] = ActionNoise(noise, seed, env) if noise else None
        elif not isinstance(policy, str):
            policy.reset(env, obs[i], info, slot=i)
        tracked = None if task.success_key is None else False
        lists = ([obs[i]], [], []) if record else (None, None, None)
        records.append(
            EpisodeRecord(int(seed), cap, success=tracked, observations=lists[0], actions=lists[1], rewards=lists[2])
        )
    alive = [i for i in range(n) if not records[i].done]
    while alive:
        if policy == "random":
            actions = [envs[i].action_space.sample() for i in alive]
        elif policy == "expert":
            actions = [experts[i].act(obs[i]) for i in alive]
        else:
            actions = policy.act_batch([obs[i] for i in alive], alive)
        still = []
        for i, action in zip(alive, actions):
            executed = action
            if noisy[i] is not None:
                if getattr(experts[i], "stuck", False):  # no label from here on: the episode ends before this step
                    records[i].done = records[i].truncated = True
                    if on_end is not None and records[i].length:  # a zero-step one is reported below
                        on_end(i, records[i])
                    continue
                executed = noisy[i].perturb(action, experts[i])
            obs[i], reward, terminated, truncated, info = envs[i].step(executed)
            if not records[i].add(action, obs[i], reward, terminated, truncated, step_success(task, info)):
                still.append(i)
            elif on_end is not None:
                on_end(i, records[i])
        alive = still
    if on_end is not None:
        for i in range(n):
            if records[i].length == 0:  # a zero-step cap
                on_end(i, records[i])
    return records


def play_episode(
    task,
    env,
    seed: int,
    policy: str | BatchExpert = "expert",
    max_steps: int | None = None,
    record: bool = False,
    noise: float = 0.0,
) -> EpisodeRecord:
    """One episode of ``policy`` on ``env`` (see :func:`play_episodes`)."""
    return play_episodes(task, [env], [seed], policy, max_steps=max_steps, record=record, noise=noise)[0]


class ActionNoise:
    """Noise injection into an expert's demonstrations (DART, Laskey et al., CoRL 2017).

    A cloned policy drifts off the expert's states after its first mistakes and has never seen how to come
    back; an episode whose executed actions are perturbed visits such states, and its labels are still the
    expert's actions there, i.e. the corrections. With probability ``p`` a step executes
    ``env.action_space.sample()`` (the env's seeded draw) instead of the expert's action; the coin of episode
    ``seed`` is its own generator, so an episode depends on its seed alone. An expert whose plan depends on
    what was executed is told through its optional ``executed(action)`` (the BabyAI bot replans from it;
    Sokoban's planner replans on any grid it did not predict). An expert with a true ``stuck`` attribute has
    no label for the state (a random push made the level unsolvable): the episode ends there, truncated.
    """

    STREAM = 0x6E6F6973  # separates the coin's generator from every other use of the episode seed

    def __init__(self, p: float, seed: int, env):
        if not 0.0 <= p < 1.0:
            raise ValueError(f"noise={p} must be in [0, 1): the probability that a step's action is random")
        self.p, self.env = float(p), env
        self.rng = np.random.default_rng([int(seed), self.STREAM])

    def perturb(self, action, expert):
        """The action to execute for the expert's ``action``; tells the expert when it is not its own."""
        if self.rng.random() >= self.p:
            return action
        executed = self.env.action_space.sample()
        if hasattr(expert, "executed") and not np.array_equal(executed, action):
            expert.executed(executed)
        return executed


class EnvGroup:
    """The envs of one worker, keyed by local slot; :meth:`handle` answers one message at a time:

    * ``("prepare", slot, task_id, render)`` -> ``setup_s``: import the task's domain and build the slot's env
      (once per ``(task, render)``; again after an error). Schedulers do not charge it to any episode;
    * ``("reset", slot, task_id, seed, render)`` -> ``(obs, frame)``: :func:`reset_episode`;
    * ``("step", slot, action, render)`` -> ``(obs, reward, terminated, truncated, success, frame)``;
    * ``("rollout", slot, task_id, seed, policy, max_steps)`` -> :class:`EpisodeRecord`: one whole
      :func:`play_episode` of ``"random"`` or ``"expert"`` (reference returns, §4.1).

    Replies are ``("ok", slot, payload)`` or ``("error", slot, "Type: message", traceback)``; an error drops
    the slot's env (it may be broken). A subclass adds message ``op`` with a method ``_op(slot, *args)``.
    Workers receive task ids, not :class:`Task` objects (their factories are closures), and rebuild tasks
    through :mod:`gato.data.registry` (extra providers travel in ``GATO_TASK_PROVIDERS``).
    """

    def __init__(self):
        self.envs: dict[int, tuple[tuple[str, bool], object, object]] = {}  # slot -> ((task, render), task, env)

    def env(self, slot: int, task_id: str, render: bool = False):
        """``(task, env, seconds spent building it)`` of a slot, built on first use."""
        from gato.data.registry import get_task

        key = (task_id, bool(render))
        if slot in self.envs and self.envs[slot][0] == key:
            return self.envs[slot][1], self.envs[slot][2], 0.0
        self.drop(slot)
        start = time.perf_counter()
        task = get_task(task_id)
        env = task.make_env(render_mode="rgb_array") if render else task.make_env()
        self.envs[slot] = (key, task, env)
        return task, env, time.perf_counter() - start

    def drop(self, slot: int) -> None:
        if slot in self.envs:
            try:
                self.envs.pop(slot)[2].close()
            except Exception:  # noqa: BLE001 - a broken env may fail to close; it is discarded anyway
                pass

    def handle(self, msg: tuple) -> tuple:
        op, slot = msg[0], msg[1]
        try:
            method = getattr(self, f"_{op}", None)
            if method is None:
                raise ValueError(f"unknown message {op!r}")
            return ("ok", slot, method(slot, *msg[2:]))
        except Exception as e:  # noqa: BLE001 - reported to the parent as this episode's failure
            self.drop(slot)
            return ("error", slot, f"{type(e).__name__}: {e}", traceback.format_exc(limit=-8))

    def _prepare(self, slot: int, task_id: str, render: bool) -> float:
        return self.env(slot, task_id, render)[2]

    def _reset(self, slot: int, task_id: str, seed: int, render: bool):
        _, env, _ = self.env(slot, task_id, render)
        obs, _ = reset_episode(env, seed)
        return obs, env.render() if render else None

    def _step(self, slot: int, action, render: bool):
        if slot not in self.envs:
            raise RuntimeError(f"slot {slot} stepped before reset")
        _, task, env = self.envs[slot]
        obs, reward, terminated, truncated, info = env.step(action)
        frame = env.render() if render else None
        return obs, float(reward), bool(terminated), bool(truncated), step_success(task, info), frame

    def _rollout(self, slot: int, task_id: str, seed: int, policy: str, max_steps: int | None) -> EpisodeRecord:
        if policy not in ("random", "expert"):
            raise ValueError(f"rollout policy must be 'random' or 'expert', got {policy!r}")
        task, env, _ = self.env(slot, task_id)
        return play_episode(task, env, seed, policy, max_steps)

    def close(self) -> None:
        for slot in list(self.envs):
            self.drop(slot)
