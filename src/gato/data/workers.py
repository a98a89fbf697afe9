"""Episode worker processes with a per-episode wall-clock limit (used by :mod:`gato.data.collect`).

Experts can hang where they cannot be interrupted from inside (BabyAI's bot loops inside ``replan()`` on
some ``UnlockToUnlock`` seeds), so every episode runs in a worker process started with ``spawn``; the
parent kills a worker whose episode exceeds :attr:`Task.episode_timeout_s`, records the failure and starts
a replacement. Workers receive task ids, not :class:`Task` objects (their factories are closures), and
rebuild tasks through :mod:`gato.data.registry` (extra providers travel in ``GATO_TASK_PROVIDERS``).
Preparing a task (importing its domain, building the env) has its own generous limit.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import wait

import numpy as np

from gato.utils.processes import init_worker, messages, start_worker, stop_worker

STARTUP_TIMEOUT_S = 600.0


@dataclass(frozen=True)
class Job:
    policy: str  # "expert" | "random"
    index: int
    seed: int


def _stack(values: list, space):
    from gato.data.spaces import leaf_dtype

    dtype = leaf_dtype(space)
    if dtype is None:
        return [str(v) for v in values]
    arr = np.asarray(values, dtype=dtype)
    shape = tuple(space.shape or ())
    if arr.shape[1:] != shape:
        raise ValueError(f"values of shape {arr.shape[1:]} do not match the space's shape {shape}")
    return arr


def run_episode(task, env, job: Job):
    """One episode of ``job.policy`` on ``env`` reset with ``job.seed``; returns a :class:`~gato.data.store.Episode`.

    Success is "``info[task.success_key]`` truthy at any step" (Meta-World keeps stepping after success).
    An episode that reaches ``task.max_episode_steps`` without ending is marked truncated.
    """
    from gato.data.spaces import flat_spaces
    from gato.data.store import Episode
    from gato.tokenizers.spec import flatten_dict

    obs, info = env.reset(seed=job.seed)
    expert = None
    if job.policy == "expert":
        if task.make_expert is None:
            raise ValueError(f"task {task.id!r} has no expert")
        expert = task.make_expert()
        expert.reset(env, obs, info)
    elif job.policy == "random":
        env.action_space.seed(job.seed)
    else:
        raise ValueError(f"unknown policy {job.policy!r}")
    observations, actions, rewards = [obs], [], []
    terminated = truncated = success = False
    for _ in range(task.max_episode_steps):
        action = expert.act(obs) if expert is not None else env.action_space.sample()
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        actions.append(action)
        rewards.append(float(reward))
        if task.success_key is not None and info.get(task.success_key):
            success = True
        if terminated or truncated:
            break
    else:
        truncated = True
    obs_spaces, act_spaces = flat_spaces(env.observation_space), flat_spaces(env.action_space)
    flat_obs = [flatten_dict(o) for o in observations]
    flat_act = [flatten_dict(a) for a in actions]
    return Episode(
        observations={k: _stack([o[k] for o in flat_obs], s) for k, s in obs_spaces.items()},
        actions={k: _stack([a[k] for a in flat_act], s) for k, s in act_spaces.items()},
        rewards=np.asarray(rewards, np.float64),
        terminated=bool(terminated),
        truncated=bool(truncated),
        index=job.index,
        seed=job.seed,
        success=success if task.success_key is not None else None,
    )


def _worker_main(conn) -> None:
    init_worker()  # dies with the parent: a SIGKILLed ``gato collect`` leaves no orphan in a hanging expert
    # One env per worker, several workers per machine: a neural expert (gato.experts) runs batch-1 inference,
    # where extra intra-op threads only contend (measured: 300 Breakout steps 5.3 s on 1 thread, 39.6 s on 2
    # while another job ran). Set before anything imports torch; an explicit OMP_NUM_THREADS wins.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    from gato.data.registry import get_task

    task = env = None
    for msg in messages(conn):
        if msg[0] == "task":
            try:
                if env is not None:
                    env.close()
                task = get_task(msg[1])
                env = task.make_env()
                conn.send(("ready",))
            except Exception:  # noqa: BLE001 - reported to the parent
                conn.send(("startup_error", traceback.format_exc()))
        elif msg[0] == "episode":
            try:
                conn.send(("done", run_episode(task, env, msg[1])))
            except Exception as e:  # noqa: BLE001 - recorded as a failed episode
                conn.send(("error", f"{type(e).__name__}: {e}", traceback.format_exc(limit=-8)))
                try:  # the env may be left in a broken state
                    env.close()
                    env = task.make_env()
                except Exception:  # noqa: BLE001 - next episode will report it
                    pass


class TaskStartupError(RuntimeError):
    """A worker could not build the task (its domain import or env factory failed)."""


class _Worker:
    def __init__(self, ctx):
        self.proc, self.conn = start_worker(ctx, _worker_main)
        self.task_id: str | None = None
        self.state = "new"  # new | starting | idle | busy
        self.job: Job | None = None
        self.deadline = float("inf")

    def kill(self) -> None:
        stop_worker(self.proc, self.conn)


class WorkerPool:
    """``num_workers`` spawned worker processes, reused across tasks."""

    def __init__(self, num_workers: int = 1, start_method: str = "spawn"):
        if num_workers < 1:
            raise ValueError(f"num_workers must be >= 1, got {num_workers}")
        self.ctx = mp.get_context(start_method)
        self.num_workers = num_workers
        self.workers: list[_Worker] = []  # started by the first run()

    def run(
        self,
        task,
        next_job: Callable[[], Job | None],
        on_done: Callable[[Job, object], None],
        on_fail: Callable[[Job, str, str, str], None],
    ) -> None:
        """Run jobs from ``next_job()`` (``None`` = no more for now) until none are left or in flight.

        ``on_done(job, episode)``; ``on_fail(job, kind, message, traceback)`` with kind ``timeout``,
        ``error`` or ``died``. Raises :class:`TaskStartupError` if a worker cannot build the task.
        """
        if not self.workers:
            self.workers = [_Worker(self.ctx) for _ in range(self.num_workers)]
        try:
            self._loop(task, next_job, on_done, on_fail)
        except BaseException:  # startup error, interrupt: no worker may deliver a stale job to the next run
            self.close()
            raise

    def _loop(self, task, next_job, on_done, on_fail) -> None:
        while True:
            now = time.monotonic()
            for w in self.workers:
                if w.task_id != task.id and w.state in ("new", "idle"):
                    w.conn.send(("task", task.id))
                    w.task_id, w.state, w.deadline = task.id, "starting", now + STARTUP_TIMEOUT_S
            no_more = False
            for w in self.workers:
                if w.state == "idle":
                    job = next_job()
                    if job is None:
                        no_more = True
                        break
                    w.conn.send(("episode", job))
                    w.job, w.state, w.deadline = job, "busy", now + task.episode_timeout_s
            active = [w for w in self.workers if w.state in ("starting", "busy")]
            if no_more and not any(w.state == "busy" for w in active):
                return
            ready = wait([w.conn for w in active], timeout=max(0.0, min(w.deadline for w in active) - now))
            for w in active:
                if w.conn in ready:
                    self._receive(w, on_done, on_fail)
                elif time.monotonic() > w.deadline:
                    if w.state == "starting":
                        raise TaskStartupError(f"worker took over {STARTUP_TIMEOUT_S:.0f}s to build task {task.id!r}")
                    job = w.job
                    self._replace(w)
                    on_fail(job, "timeout", f"episode exceeded episode_timeout_s={task.episode_timeout_s}s", "")

    def _receive(self, w: _Worker, on_done, on_fail) -> None:
        try:
            msg = w.conn.recv()
        except (EOFError, OSError):
            code = w.proc.exitcode
            job, state = w.job, w.state
            self._replace(w)
            if state == "starting":
                raise TaskStartupError(f"worker died (exit code {code}) while building task {w.task_id!r}") from None
            on_fail(job, "died", f"worker process died (exit code {code})", "")
            return
        if msg[0] == "ready":
            w.state = "idle"
        elif msg[0] == "startup_error":
            raise TaskStartupError(f"worker could not build task {w.task_id!r}:\n{msg[1]}")
        else:
            job, w.job, w.state = w.job, None, "idle"
            if msg[0] == "done":
                on_done(job, msg[1])
            else:
                on_fail(job, "error", msg[1], msg[2])

    def _replace(self, w: _Worker) -> None:
        w.kill()
        self.workers[self.workers.index(w)] = _Worker(self.ctx)

    def close(self) -> None:
        for w in self.workers:
            stop_worker(w.proc, w.conn, ("stop",) if w.state in ("new", "idle") else None)
        self.workers = []

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
