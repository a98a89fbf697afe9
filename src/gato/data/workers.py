"""Collection workers: expert and random episodes in processes, with a per-episode wall-clock limit (§3.1).

Experts can hang where they cannot be interrupted from inside (BabyAI's bot loops inside ``replan()`` on
some ``UnlockToUnlock`` seeds), so every episode runs in a worker process started with ``spawn``; the
parent kills a worker whose episode exceeds :attr:`Task.episode_timeout_s`, records the failure and starts
a replacement. The episodes are those of evaluation: the loop and seeding rule of :mod:`gato.envs.rollout`
(:func:`~gato.envs.rollout.play_episode` with its transitions), in an :class:`~gato.envs.rollout.EnvGroup`,
scheduled by :class:`gato.utils.processes.Scheduler`. Workers receive task ids, not :class:`Task` objects
(their factories are closures), and rebuild tasks through :mod:`gato.data.registry` (extra providers travel
in ``GATO_TASK_PROVIDERS``). Preparing a task (importing its domain, building the env) has its own generous
limit.
"""

from __future__ import annotations

import os
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from gato.envs.rollout import EnvGroup, EpisodeRecord, play_episode
from gato.utils.processes import ProcessPool, Scheduler, init_worker, serve

STARTUP_TIMEOUT_S = 600.0


@dataclass(frozen=True)
class Job:
    policy: str  # "expert" | "random"
    index: int
    seed: int
    noise: float = 0.0  # expert only: probability of a random executed action (gato.envs.rollout.ActionNoise)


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


def to_episode(env, rec: EpisodeRecord, index: int):
    """The stored :class:`~gato.data.store.Episode` of a recorded episode: every observation (the final one
    too) and action, flattened by key and stacked along time."""
    from gato.data.spaces import flat_spaces
    from gato.data.store import Episode
    from gato.tokenizers.spec import flatten_dict

    obs_spaces, act_spaces = flat_spaces(env.observation_space), flat_spaces(env.action_space)
    flat_obs = [flatten_dict(o) for o in rec.observations]
    flat_act = [flatten_dict(a) for a in rec.actions]
    return Episode(
        observations={k: _stack([o[k] for o in flat_obs], s) for k, s in obs_spaces.items()},
        actions={k: _stack([a[k] for a in flat_act], s) for k, s in act_spaces.items()},
        rewards=np.asarray(rec.rewards, np.float64),
        terminated=rec.terminated,
        truncated=rec.truncated,
        index=index,
        seed=rec.seed,
        success=rec.success,
    )


def run_episode(task, env, job: Job):
    """One episode of ``job.policy`` on ``env`` from ``job.seed`` (:func:`~gato.envs.rollout.play_episode`,
    at most ``task.max_episode_steps`` steps); returns its :class:`~gato.data.store.Episode`."""
    return to_episode(env, play_episode(task, env, job.seed, job.policy, record=True, noise=job.noise), job.index)


class _CollectionGroup(EnvGroup):
    """An :class:`EnvGroup` that also answers ``("episode", slot, task_id, job)`` with :func:`run_episode`
    (the conversion to an ``Episode`` happens here, in the worker, not in the parent)."""

    def _episode(self, slot: int, task_id: str, job: Job):
        task, env, _ = self.env(slot, task_id)
        return run_episode(task, env, job)


def _worker_main(conn) -> None:
    init_worker()  # dies with the parent: a SIGKILLed ``gato collect`` leaves no orphan in a hanging expert
    # One env per worker, several workers per machine: a neural expert (gato.experts) runs batch-1 inference,
    # where extra intra-op threads only contend (measured: 300 Breakout steps 5.3 s on 1 thread, 39.6 s on 2
    # while another job ran). Set before anything imports torch; an explicit OMP_NUM_THREADS wins.
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    serve(conn, _CollectionGroup())


class TaskStartupError(RuntimeError):
    """A worker could not build the task (its domain import or env factory failed)."""


class WorkerPool:
    """``num_workers`` spawned worker processes, reused across tasks (a worker keeps its task's env)."""

    def __init__(self, num_workers: int = 1, start_method: str = "spawn"):
        if num_workers < 1:
            raise ValueError(f"num_workers must be >= 1, got {num_workers}")
        self.num_workers, self.start_method = num_workers, start_method
        self.scheduler: Scheduler | None = None  # its processes start with the first run()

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
        if self.scheduler is None:
            pool = ProcessPool(_worker_main, self.num_workers, start_method=self.start_method, name="gato-collect")
            self.scheduler = Scheduler(pool, STARTUP_TIMEOUT_S)
        try:
            self._loop(task, next_job, on_done, on_fail)
        except BaseException:  # startup error, interrupt: no worker may deliver a stale job to the next run
            self.close()
            raise

    def _loop(self, task, next_job, on_done, on_fail) -> None:
        sched, again = self.scheduler, deque()
        while True:
            exhausted = False
            for s in sched.free():
                job = again.popleft() if again else next_job()
                if job is None:
                    exhausted = True
                    break
                sched.start(s, job, (task.id, False), "episode", task.id, job, limit_s=task.episode_timeout_s)
            if exhausted and not sched.held:
                return
            for ev in sched.wait():
                if ev.phase == "prepare" and ev.status != "lost":
                    raise _startup_error(task, ev)
                if ev.status == "ok":
                    sched.release(ev.slot)
                    on_done(ev.job, ev.payload)
                elif ev.status == "lost":  # its worker was restarted for another slot's episode
                    again.append(ev.job)
                elif ev.status == "timeout":
                    on_fail(ev.job, "timeout", f"episode exceeded episode_timeout_s={task.episode_timeout_s}s", "")
                else:
                    on_fail(ev.job, ev.status, ev.message, ev.traceback)

    def close(self) -> None:
        if self.scheduler is not None:
            self.scheduler.pool.close()
        self.scheduler = None

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def _startup_error(task, ev) -> TaskStartupError:
    if ev.status == "timeout":
        return TaskStartupError(f"worker took over {STARTUP_TIMEOUT_S:.0f}s to build task {task.id!r}")
    if ev.status == "died":
        return TaskStartupError(f"{ev.message} while building task {task.id!r}")
    return TaskStartupError(f"worker could not build task {task.id!r}:\n{ev.traceback}")
