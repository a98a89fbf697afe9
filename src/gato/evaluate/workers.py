"""Environment groups stepped outside the model's process, with isolation and timeouts.

An :class:`EnvGroup` holds the environments of a few evaluation slots and answers one message at a time:

* ``("prepare", slot, task_id, render)`` -> ``setup_s``: import the task's domain and build the slot's env
  (once per ``(task, render)``; again after an error). Its time is not charged to any episode;
* ``("reset", slot, task_id, seed, render)`` -> ``(obs, frame)``: ``env.reset(seed=seed)`` (the action space is
  seeded too);
* ``("step", slot, action, render)`` -> ``(obs, reward, terminated, truncated, success, frame)``;
* ``("rollout", slot, task_id, seed, policy, max_steps)`` -> ``(return, length, success, terminated, truncated)``:
  one whole episode of the task's ``"random"`` policy or ``"expert"`` (reference returns, §4.1), capped at
  ``max_steps`` (None: the task's ``max_episode_steps``).

Success is ``info[task.success_key]`` truthy at any step (Meta-World keeps stepping after success).
Replies are ``("ok", slot, payload)`` or ``("error", slot, "Type: message", traceback)``.

:class:`ProcessEnvPool` runs each group in its own process (``multiprocessing`` pipes; see
:mod:`gato.evaluate.ray_backend` for Ray actors). The parent never blocks on one environment: it waits on all
pipes with a deadline, kills a worker whose environment exceeds its episode budget, and starts a new one.
Workers receive task ids, not :class:`Task` objects, and rebuild tasks through :mod:`gato.data.registry`
(extra providers travel in ``GATO_TASK_PROVIDERS``). This module does not import torch.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
import time
import traceback
from multiprocessing.connection import wait

from gato.utils.processes import init_worker, messages, start_worker, stop_worker

STARTUP_ALLOWANCE_S = 300.0
"""Limit on a ``prepare`` message: worker start-up (a Ray actor, a spawned process), the domain import and
the env build. Episodes are charged only for ``reset``/``step``/``rollout``."""


class EnvGroup:
    """The environments of one worker, keyed by local slot."""

    def __init__(self):
        self.envs: dict[int, tuple[tuple[str, bool], object, object]] = {}  # slot -> ((task, render), task, env)

    def _env(self, slot: int, task_id: str, render: bool):
        """``(task, env, seconds spent building it)`` of a slot, built on first use."""
        from gato.data.registry import get_task

        key = (task_id, bool(render))
        if slot in self.envs and self.envs[slot][0] == key:
            return self.envs[slot][1], self.envs[slot][2], 0.0
        self.drop(slot)
        start = time.perf_counter()
        task = get_task(task_id)
        env = task.make_env(render_mode="rgb_array" if render else None)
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
            if op == "prepare":
                _, _, task_id, render = msg
                return ("ok", slot, self._env(slot, task_id, render)[2])
            if op == "reset":
                _, _, task_id, seed, render = msg
                task, env, _ = self._env(slot, task_id, render)
                obs, _ = env.reset(seed=int(seed))
                env.action_space.seed(int(seed))
                return ("ok", slot, (obs, env.render() if render else None))
            if op == "step":
                _, _, action, render = msg
                if slot not in self.envs:
                    raise RuntimeError(f"slot {slot} stepped before reset")
                _, task, env = self.envs[slot]
                obs, reward, terminated, truncated, info = env.step(action)
                success = bool(info.get(task.success_key)) if task.success_key else None
                frame = env.render() if render else None
                return ("ok", slot, (obs, float(reward), bool(terminated), bool(truncated), success, frame))
            if op == "rollout":
                _, _, task_id, seed, policy, max_steps = msg
                task, env, _ = self._env(slot, task_id, False)
                return ("ok", slot, rollout(task, env, int(seed), policy, max_steps))
            raise ValueError(f"unknown message {op!r}")
        except Exception as e:  # noqa: BLE001 - reported to the parent as this episode's failure
            self.drop(slot)
            return ("error", slot, f"{type(e).__name__}: {e}", traceback.format_exc(limit=-6))

    def close(self) -> None:
        for slot in list(self.envs):
            self.drop(slot)


def rollout(
    task, env, seed: int, policy: str, max_steps: int | None = None
) -> tuple[float, int, bool | None, bool, bool]:
    """One episode of ``"random"`` (seeded action-space samples) or ``"expert"`` on ``env``, at most
    ``max_steps`` steps (never more than ``task.max_episode_steps``)."""
    obs, info = env.reset(seed=seed)
    env.action_space.seed(seed)
    expert = None
    if policy == "expert":
        if task.make_expert is None:
            raise ValueError(f"task {task.id!r} has no expert")
        expert = task.make_expert()
        expert.reset(env, obs, info)
    elif policy != "random":
        raise ValueError(f"rollout policy must be 'random' or 'expert', got {policy!r}")
    cap = task.max_episode_steps if max_steps is None else min(task.max_episode_steps, int(max_steps))
    total, success, terminated, truncated, steps = 0.0, False, False, False, 0
    while steps < cap and not (terminated or truncated):
        action = expert.act(obs) if expert is not None else env.action_space.sample()
        obs, reward, terminated, truncated, info = env.step(action)
        total, steps = total + float(reward), steps + 1
        success = success or bool(task.success_key and info.get(task.success_key))
    truncated = truncated or not terminated
    return total, steps, (success if task.success_key else None), bool(terminated), bool(truncated)


def _worker_main(conn) -> None:
    init_worker()  # dies with the parent: an evaluation killed with SIGKILL leaves no orphan stuck in an env
    torch = sys.modules.get("torch")
    if torch is not None:
        # Forked from a parent whose OpenMP pool is running (it loaded and ran the model): the child's first
        # parallel region would wait forever for threads that fork did not copy (e.g. a kept Atari expert's
        # conv in a reference rollout). One thread runs torch ops inline, without that pool.
        torch.set_num_threads(1)
    group = EnvGroup()
    for msg in messages(conn):
        conn.send(group.handle(msg))
    group.close()


class ProcessEnvPool:
    """``num_workers`` processes of ``envs_per_worker`` slots each; global slot ``s`` lives in worker
    ``s // envs_per_worker``. Messages to one worker are answered in order."""

    def __init__(self, num_workers: int, envs_per_worker: int = 1, *, start_method: str | None = None):
        if num_workers < 1 or envs_per_worker < 1:
            raise ValueError(f"num_workers={num_workers} and envs_per_worker={envs_per_worker} must be >= 1")
        methods = mp.get_all_start_methods()
        self.ctx = mp.get_context(start_method or ("fork" if "fork" in methods else "spawn"))
        self.group_size = envs_per_worker
        self.num_slots = num_workers * envs_per_worker
        self.procs: list = [None] * num_workers
        self.conns: list = [None] * num_workers
        self.inflight: list[list[int]] = [[] for _ in range(num_workers)]  # local slots awaiting a reply
        for w in range(num_workers):
            self._start(w)

    def _start(self, w: int) -> None:
        proc, parent = start_worker(self.ctx, _worker_main, name=f"gato-eval-env-{w}")
        self.procs[w], self.conns[w], self.inflight[w] = proc, parent, []

    def worker_of(self, slot: int) -> int:
        return slot // self.group_size

    def send(self, slot: int, op: str, *args) -> None:
        w, local = divmod(slot, self.group_size)
        self.conns[w].send((op, local, *args))
        self.inflight[w].append(local)

    def poll(self, timeout: float) -> list[tuple]:
        """Replies ready within ``timeout`` s: ``(status, slot, ...)`` with status ``ok``, ``error``,
        ``died`` (the slot whose message the worker was handling when it exited; it is restarted) or
        ``lost`` (a later message queued on that worker, never handled: re-run it)."""
        busy = [w for w in range(len(self.conns)) if self.inflight[w]]
        if not busy:
            return []
        ready = wait([self.conns[w] for w in busy], timeout=max(0.0, timeout))
        out = []
        for w in busy:
            if self.conns[w] not in ready:
                continue
            try:
                while self.inflight[w] and self.conns[w].poll():
                    status, local, *rest = self.conns[w].recv()
                    self.inflight[w].remove(local)
                    out.append((status, w * self.group_size + local, *rest))
            except (EOFError, OSError):
                self.procs[w].join(1)
                code = self.procs[w].exitcode
                lost = self.restart(w)
                if lost:  # the worker was handling its first in-flight message when it died
                    out.append(("died", lost[0], f"worker process died (exit code {code})"))
                    out += [("lost", slot) for slot in lost[1:]]
        return out

    def restart(self, w: int) -> list[int]:
        """Kill worker ``w`` and start a new one; returns the global slots that were in flight on it."""
        lost = [w * self.group_size + s for s in self.inflight[w]]
        stop_worker(self.procs[w], self.conns[w])
        self._start(w)
        return lost

    def close(self) -> None:
        for w, (proc, conn) in enumerate(zip(self.procs, self.conns)):
            stop_worker(proc, conn, None if self.inflight[w] else ("stop", -1))
        self.procs, self.conns = [], []

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
