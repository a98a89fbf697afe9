"""Batched evaluation: many episodes of many tasks at once, one batched model forward per token (§4.1).

Environments live in worker processes (:class:`~gato.evaluate.workers.ProcessEnvPool`) or Ray actors
(:mod:`gato.evaluate.ray_backend`); the model stays in this process. Every round, each slot with a fresh
observation joins one :meth:`BatchedPolicy.step` (rows of different tasks share the forward; tasks with and
without parallel action sampling form two groups, one forward each), the actions go out to all workers,
and the replies are gathered. Episode ``i`` of a task uses seed ``seed + i`` whatever the batch size.

Isolation. A task's episode budget (``timeout_s``) bounds the wall-clock time its *environment* calls take
(reset and every step, measured from dispatch to reply); the model's forwards are not charged, so a slow
model does not fail healthy episodes. A slot whose call outlives the budget is recorded ``"timeout"``; its
worker is killed and restarted, and the other episodes that lived in that worker are re-run from scratch
(same seeds). An exception in ``reset``/``step`` is recorded ``"error"`` with its message, a dead worker
``"died"``; the other slots keep going.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from gato.evaluate.policy import BatchedPolicy, TaskContext
from gato.evaluate.workers import STARTUP_ALLOWANCE_S

REFERENCE_SEED_OFFSET = 1_000_000
"""Random/expert reference episodes use ``seed + REFERENCE_SEED_OFFSET + i``, apart from evaluation seeds."""


@dataclass
class EvalTask:
    """One task to evaluate: its deployment context and limits (from its :class:`~gato.envs.base.Task`)."""

    task_id: str
    context: TaskContext
    max_steps: int
    timeout_s: float = 60.0
    success_key: str | None = None
    parallel_actions: bool = False


@dataclass
class EpisodeResult:
    task_id: str
    index: int
    seed: int
    status: str  # ok | timeout | error | died
    episode_return: float | None = None
    length: int = 0
    success: bool | None = None
    terminated: bool = False
    truncated: bool = False
    error: str | None = None
    env_time_s: float = 0.0
    video: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass
class _Live:
    task: EvalTask
    index: int
    seed: int
    group: int
    render: bool
    dispatched: float = 0.0
    awaiting: bool = True
    phase: str = "prepare"  # prepare | reset | step
    obs: object = None
    env_time: float = 0.0
    steps: int = 0
    ret: float = 0.0
    success: bool | None = None
    frames: list = field(default_factory=list)

    def deadline(self) -> float:
        if self.phase == "prepare":
            return self.dispatched + STARTUP_ALLOWANCE_S
        return self.dispatched + self.task.timeout_s - self.env_time


def make_pool(backend: str, num_slots: int, envs_per_worker: int = 1, **kwargs):
    """An env pool with at least ``num_slots`` slots: ``backend`` is ``"process"`` or ``"ray"``."""
    workers = math.ceil(num_slots / envs_per_worker)
    if backend == "process":
        from gato.evaluate.workers import ProcessEnvPool

        return ProcessEnvPool(workers, envs_per_worker, **kwargs)
    if backend == "ray":
        from gato.evaluate.ray_backend import RayEnvPool

        return RayEnvPool(workers, envs_per_worker, **kwargs)
    raise ValueError(f"backend must be 'process' or 'ray', got {backend!r}")


Results = dict[str, list[EpisodeResult]]


def evaluate_policy(model, tasks: list[EvalTask], *, episodes: int, batch_size: int = 16, seed: int = 0,
                    temperature: float = 0.0, continuous_decode: str = "median", max_context: int = 1024,
                    overflow_keep: float = 0.5, precision="fp32",
                    backend: str = "process", envs_per_worker: int = 1, pool=None, video_episodes: int = 0,
                    video_dir: str | Path | None = None, on_episode: Callable[[EpisodeResult], None] | None = None,
                    done: dict[str, list[EpisodeResult]] | None = None) -> Results:  # fmt: skip
    """Run ``episodes`` episodes of every task with up to ``batch_size`` environments at once.

    Returns ``{task_id: [EpisodeResult sorted by index]}``. The first ``video_episodes`` episodes of each
    task are rendered (``rgb_array``) and written to ``video_dir/<task>__ep<i>.mp4``. ``done`` holds episodes
    finished earlier (a resumed run, :mod:`gato.evaluate.journal`): they are returned as they are, not run.
    """
    if episodes < 1 or batch_size < 1:
        raise ValueError(f"episodes={episodes} and batch_size={batch_size} must be >= 1")
    if not tasks:
        raise ValueError("no tasks to evaluate")
    if video_episodes and video_dir is None:
        raise ValueError("video_episodes > 0 needs video_dir")
    policy_kw = dict(temperature=temperature, continuous_decode=continuous_decode, max_context=max_context,
                     overflow_keep=overflow_keep, seed=seed,
                     precision=precision)  # fmt: skip
    run = _Evaluation(model, tasks, episodes, batch_size, seed, video_episodes, video_dir, on_episode, policy_kw,
                      done or {})  # fmt: skip
    if any(run.queues):  # a resumed run may have nothing left to run
        own_pool = pool is None
        run.pool = pool if pool is not None else make_pool(backend, len(run.live), envs_per_worker)
        try:
            run.run()
        finally:
            if own_pool:
                run.pool.close()
    return {k: sorted(v, key=lambda r: r.index) for k, v in run.results.items()}


class _Evaluation:
    """State of :func:`evaluate_policy`: slots, their live episodes, the per-group policies and queues."""

    def __init__(self, model, tasks, episodes, batch_size, seed, video_episodes, video_dir, on_episode, policy_kw,
                 done):  # fmt: skip
        groups = sorted({t.parallel_actions for t in tasks})  # no parallel sampling first
        share = [sum(1 for t in tasks if t.parallel_actions == g) / len(tasks) for g in groups]
        sizes = _split(batch_size, share)
        self.offsets = [sum(sizes[:i]) for i in range(len(sizes))]
        self.policies = [
            BatchedPolicy(
                model,
                {t.task_id: t.context for t in tasks if t.parallel_actions == g},
                batch_size=n,
                parallel_actions=g,
                **policy_kw,
            )  # fmt: skip
            for g, n in zip(groups, sizes)
        ]
        kept = _kept(done, [t.task_id for t in tasks], episodes)
        todo = [(t, i) for t in tasks for i in range(episodes) if (t.task_id, i) not in kept]
        self.queues = [deque((t, i) for t, i in todo if t.parallel_actions == g) for g in groups]
        self.slot_group = [g for g, n in enumerate(sizes) for _ in range(n)]
        self.live: list[_Live | None] = [None] * len(self.slot_group)
        self.built: list[tuple | None] = [None] * len(self.slot_group)  # (task, render) whose env the slot holds
        self.results: dict[str, list[EpisodeResult]] = {t.task_id: [] for t in tasks}
        for (tid, _), r in kept.items():
            self.results[tid].append(r)
        self.seed, self.video_episodes, self.video_dir, self.on_episode = seed, video_episodes, video_dir, on_episode
        self.pool = None

    def run(self) -> None:
        while any(self.queues) or any(e is not None for e in self.live):
            self._fill()
            while any(e is not None and e.awaiting for e in self.live):  # gather every reply of this round
                self._gather()
            for g in range(len(self.policies)):
                self._step(g)

    def _row(self, s: int) -> tuple[BatchedPolicy, int]:
        g = self.slot_group[s]
        return self.policies[g], s - self.offsets[g]

    def _fill(self) -> None:
        for s, ep in enumerate(self.live):
            g = self.slot_group[s]
            if ep is None and self.queues[g]:
                task, i = self.queues[g].popleft()
                ep = self.live[s] = _Live(task, i, self.seed + i, g, i < self.video_episodes)
                policy, row = self._row(s)
                policy.reset([row], task.task_id, seeds=[ep.seed])
                if self.built[s] == (task.task_id, ep.render):
                    self._send_reset(s)
                else:
                    ep.dispatched = time.monotonic()
                    self.pool.send(s, "prepare", task.task_id, ep.render)

    def _send_reset(self, s: int) -> None:
        ep = self.live[s]
        ep.phase, ep.awaiting, ep.dispatched = "reset", True, time.monotonic()
        self.pool.send(s, "reset", ep.task.task_id, ep.seed, ep.render)

    def _gather(self) -> None:
        waiting = [s for s, e in enumerate(self.live) if e is not None and e.awaiting]
        deadline = min(self.live[s].deadline() for s in waiting)
        for status, s, *rest in self.pool.poll(deadline - time.monotonic()):
            ep = self.live[s]
            if ep is None:  # re-queued with its dead worker already
                continue
            ep.awaiting = False
            if ep.phase != "prepare":
                ep.env_time += time.monotonic() - ep.dispatched
            if status == "lost":
                self._requeue(s)
            elif status != "ok":
                self._finish(s, status, rest[0])
                if status == "died":
                    self._lose_worker(self.pool.worker_of(s))
            elif ep.phase == "prepare":
                self.built[s] = (ep.task.task_id, ep.render)
                self._send_reset(s)
            elif ep.phase == "reset":
                ep.obs, frame = rest[0]
                ep.phase = "step"
                if frame is not None:
                    ep.frames.append(frame)
            else:
                obs, reward, terminated, truncated, success, frame = rest[0]
                ep.obs, ep.ret, ep.steps = obs, ep.ret + reward, ep.steps + 1
                if success is not None:
                    ep.success = bool(ep.success) or success
                if frame is not None:
                    ep.frames.append(frame)
                if terminated or truncated or ep.steps >= ep.task.max_steps:
                    self._finish(s, "ok", None, terminated, truncated or not terminated)
        now = time.monotonic()
        for s in waiting:
            ep = self.live[s]
            if ep is not None and ep.awaiting and now > ep.deadline():
                w = self.pool.worker_of(s)
                self.pool.restart(w)
                if ep.phase == "prepare":
                    msg = f"building the environment exceeded STARTUP_ALLOWANCE_S={STARTUP_ALLOWANCE_S}s"
                else:
                    msg = f"environment exceeded the episode budget timeout_s={ep.task.timeout_s}s"
                    ep.env_time = ep.task.timeout_s
                self._finish(s, "timeout", msg)
                self._lose_worker(w)

    def _lose_worker(self, w: int) -> None:
        """Worker ``w`` was restarted: its other episodes lost their envs and start over (same seeds)."""
        for s in range(len(self.live)):
            if self.pool.worker_of(s) == w:
                self.built[s] = None
                if self.live[s] is not None:
                    self._requeue(s)

    def _step(self, g: int) -> None:
        """One batched policy step for every slot of group ``g`` holding a fresh observation."""
        ready = {s: e for s, e in enumerate(self.live) if e is not None and e.group == g and not e.awaiting}
        if not ready:
            return
        actions = self.policies[g].step({s - self.offsets[g]: e.obs for s, e in ready.items()})
        now = time.monotonic()
        for s, ep in ready.items():
            ep.awaiting, ep.dispatched = True, now
            self.pool.send(s, "step", actions[s - self.offsets[g]], ep.render)

    def _release(self, s: int) -> _Live:
        ep, self.live[s] = self.live[s], None
        policy, row = self._row(s)
        policy.release([row])
        return ep

    def _requeue(self, s: int) -> None:
        ep = self._release(s)
        self.queues[ep.group].appendleft((ep.task, ep.index))

    def _finish(self, s: int, status: str, error: str | None = None, terminated=False, truncated=False) -> None:
        ep = self._release(s)
        if status != "ok":
            self.built[s] = None
        res = EpisodeResult(ep.task.task_id, ep.index, ep.seed, status, ep.ret if status == "ok" else None, ep.steps,
                            ep.success, terminated, truncated, error, round(ep.env_time, 6))  # fmt: skip
        if ep.render and ep.frames and status == "ok":
            from gato.evaluate.video import write_video

            name = f"{ep.task.task_id.replace('/', '__')}__ep{ep.index:03d}.mp4"
            res.video = str(write_video(Path(self.video_dir) / name, ep.frames))
        self.results[ep.task.task_id].append(res)
        if self.on_episode is not None:
            self.on_episode(res)


def _kept(done: dict[str, list[EpisodeResult]], task_ids: list[str], episodes: int) -> dict[tuple, EpisodeResult]:
    """``{(task, index): result}`` of the ``done`` episodes a resumed run keeps: ``ok``, of these tasks, index in
    ``range(episodes)``, the first one of each index."""
    kept: dict[tuple, EpisodeResult] = {}
    for tid in task_ids:
        for r in done.get(tid, []):
            if r.status == "ok" and 0 <= r.index < episodes:
                kept.setdefault((tid, r.index), r)
    return kept


def run_rollouts(task_ids: list[str], policy: str, *, episodes: int, seed: int = 0, num_envs: int = 4,
                 timeout_s: float | None = None, backend: str = "process", pool=None,
                 max_steps: int | None = None, on_episode: Callable[[EpisodeResult], None] | None = None,
                 done: dict[str, list[EpisodeResult]] | None = None) -> Results:  # fmt: skip
    """Reference episodes of the tasks' ``"random"`` policy or ``"expert"`` (seeds ``seed + 10**6 + i``),
    whole episodes inside the workers, with the same timeouts and isolation as :func:`evaluate_policy`;
    ``max_steps`` caps every episode (None: each task's ``max_episode_steps``). ``on_episode`` sees each
    episode as it ends; ``done`` holds episodes already run (a resumed run's journal), returned as they are."""
    from gato.data.registry import get_task

    have = _kept(done or {}, task_ids, episodes)
    results: dict[str, list[EpisodeResult]] = {tid: [] for tid in task_ids}
    for (tid, _), r in have.items():
        results[tid].append(r)
    items = deque((tid, i) for tid in task_ids for i in range(episodes) if (tid, i) not in have)
    if not items:
        return {k: sorted(v, key=lambda r: r.index) for k, v in results.items()}
    budgets = {tid: timeout_s if timeout_s is not None else get_task(tid).episode_timeout_s for tid in task_ids}
    own_pool = pool is None
    pool = pool if pool is not None else make_pool(backend, min(num_envs, len(items)))
    live: dict[int, list] = {}  # slot -> [task, index, phase, deadline]
    built: dict[int, str] = {}

    def send(s: int, tid: str, i: int) -> None:
        if built.get(s) == tid:
            live[s] = [tid, i, "rollout", time.monotonic() + budgets[tid]]
            pool.send(s, "rollout", tid, seed + REFERENCE_SEED_OFFSET + i, policy, max_steps)
        else:
            live[s] = [tid, i, "prepare", time.monotonic() + STARTUP_ALLOWANCE_S]
            pool.send(s, "prepare", tid, False)

    def record(tid, i, status, error=None, outcome=None) -> None:
        res = EpisodeResult(tid, i, seed + REFERENCE_SEED_OFFSET + i, status, error=error)
        if outcome is not None:
            res.episode_return, res.length, res.success, res.terminated, res.truncated = outcome
        results[tid].append(res)
        if on_episode is not None:
            on_episode(res)

    try:
        while items or live:
            for s in range(pool.num_slots):
                if s not in live and items:
                    send(s, *items.popleft())
            for status, s, *rest in pool.poll(min(v[3] for v in live.values()) - time.monotonic()):
                tid, i, phase, _ = live.pop(s)
                if status == "lost":
                    built.pop(s, None)
                    items.appendleft((tid, i))
                elif status != "ok":
                    built.pop(s, None)
                    record(tid, i, status, rest[0])
                elif phase == "prepare":
                    built[s] = tid
                    send(s, tid, i)
                else:
                    record(tid, i, "ok", outcome=rest[0])
            now = time.monotonic()
            for s, (tid, _, phase, deadline) in list(live.items()):
                if s in live and now > deadline:
                    for lost in pool.restart(pool.worker_of(s)):
                        ltid, li, _, _ = live.pop(lost)
                        built.pop(lost, None)
                        if lost != s:
                            items.appendleft((ltid, li))
                        elif phase == "prepare":
                            record(ltid, li, "timeout", f"building the env exceeded {STARTUP_ALLOWANCE_S}s")
                        else:
                            record(ltid, li, "timeout", f"{policy} episode exceeded timeout_s={budgets[tid]}s")
    finally:
        if own_pool:
            pool.close()
    return {k: sorted(v, key=lambda r: r.index) for k, v in results.items()}


def _split(total: int, fractions: list[float]) -> list[int]:
    """``total`` slots split by ``fractions`` (each group gets at least one when ``total`` allows)."""
    if len(fractions) == 1:
        return [total]
    if total < len(fractions):
        raise ValueError(f"batch_size={total} is smaller than the {len(fractions)} policy groups")
    first = min(max(1, round(total * fractions[0])), total - 1)
    return [first, total - first]
