"""Batched evaluation: many episodes of many tasks at once, one batched model forward per token (§4.1).

Environments live in worker processes (:class:`~gato.evaluate.workers.ProcessEnvPool`) or Ray actors
(:mod:`gato.evaluate.ray_backend`); the model stays in this process. Every round, each slot with a fresh
observation joins one :meth:`BatchedPolicy.step` of its task's group (rows of different tasks share the forward),
the actions go out to all workers, and the replies are gathered. Tasks are grouped by whether they sample
actions in parallel and by the length of their steps (:func:`group_key`): a forward is left-padded to its
longest row, so BabyAI's ~150-token steps in their own forward spare a CartPole row the padding. Every slot
serves every group (one queue), and a group's forward takes only the rows it holds (:meth:`KVCache.use_rows`).
Episode ``i`` of a task uses seed ``seed + i`` whatever the batch size, and its env is seeded from it by the one
rule of :mod:`gato.envs.rollout`; each step is booked by that module's :class:`~gato.envs.rollout.EpisodeRecord`,
as in collection and in the reference rollouts.

Isolation. Episodes are scheduled by :class:`gato.utils.processes.Scheduler`, the one collection uses too.
A task's episode budget (``timeout_s``) bounds the wall-clock time its *environment* calls take (reset and
every step, measured from dispatch to reply); the model's forwards are not charged, so a slow model does
not fail healthy episodes. A slot whose call outlives the budget is recorded ``"timeout"``; its worker is
killed and restarted, and the other episodes that lived in that worker are re-run from scratch (same
seeds). An exception in ``reset``/``step`` is recorded ``"error"`` with its message, a dead worker
``"died"``; the other slots keep going.

Deadline. With a ``deadline`` (a :func:`time.monotonic` time) episodes start round by round (episode ``i`` of
every task before episode ``i + 1`` of any; without one, task by task), so a run it stops leaves every task
about the same number of finished episodes (a slot may take its env's task one round early, which saves
rebuilding the env). The deadline is checked between rounds, once every reply of the round is in: then no
episode starts, the running ones are dropped unscored (a partial episode's return is not an episode's return),
and each task keeps its episodes below the first it did not finish. A step call under way at the deadline is
waited for, up to its task's ``timeout_s``.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

from gato.envs.rollout import EpisodeRecord
from gato.evaluate.policy import BatchedPolicy, TaskContext
from gato.evaluate.workers import STARTUP_ALLOWANCE_S
from gato.utils.processes import Event, Scheduler

_clock = time.monotonic  # the deadline's clock (a test steps it round by round)

LONG_STEP_TOKENS = 96
"""Tasks whose observation takes at least this many tokens a step (BabyAI: 147 and the mission; Meta-World 39,
Sokoban 36-49) step in forwards of their own (:func:`group_key`)."""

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
    """An episode on a slot: its record, its latest observation and its rendered frames."""

    task: EvalTask
    index: int
    seed: int
    group: int
    render: bool
    record: EpisodeRecord
    obs: object = None
    started: bool = False  # reset answered: ``obs`` is the episode's
    frames: list = field(default_factory=list)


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


def evaluate_policy(
    model,
    tasks: list[EvalTask],
    *,
    episodes: int,
    batch_size: int = 16,
    seed: int = 0,
    temperature: float = 0.0,
    continuous_decode: str = "median",
    max_context: int = 1024,
    overflow_keep: float = 0.5,
    precision="fp32",
    backend: str = "process",
    envs_per_worker: int = 1,
    pool=None,
    video_episodes: int = 0,
    video_dir: str | Path | None = None,
    on_episode: Callable[[EpisodeResult], None] | None = None,
    done: dict[str, list[EpisodeResult]] | None = None,
    deadline: float | None = None,
) -> Results:
    """Run ``episodes`` episodes of every task with up to ``batch_size`` environments at once.

    Returns ``{task_id: [EpisodeResult sorted by index]}``. The first ``video_episodes`` episodes of each
    task are rendered (``rgb_array``) and written to ``video_dir/<task>__ep<i>.mp4``. ``done`` holds episodes
    finished earlier (a resumed run, :mod:`gato.evaluate.journal`): they are returned as they are, not run.
    ``deadline`` (a :func:`time.monotonic` time) stops the run early: a task's list then holds fewer than
    ``episodes`` results, and no result stands for the episodes that were not run or were cut.
    """
    if episodes < 1 or batch_size < 1:
        raise ValueError(f"episodes={episodes} and batch_size={batch_size} must be >= 1")
    if not tasks:
        raise ValueError("no tasks to evaluate")
    if video_episodes and video_dir is None:
        raise ValueError("video_episodes > 0 needs video_dir")
    policy_kw = dict(
        temperature=temperature,
        continuous_decode=continuous_decode,
        max_context=max_context,
        overflow_keep=overflow_keep,
        seed=seed,
        precision=precision,
    )
    run = _Evaluation(
        model, tasks, episodes, batch_size, seed, video_episodes, video_dir, on_episode, policy_kw, done or {}, deadline
    )
    if run.queue:  # a resumed run may have nothing left to run
        own_pool = pool is None
        run.pool = pool if pool is not None else make_pool(backend, len(run.live), envs_per_worker)
        try:
            run.run()
        finally:
            if own_pool:
                run.pool.close()
    return {k: sorted(v, key=lambda r: r.index) for k, v in run.results.items()}


def group_key(task: EvalTask) -> tuple[bool, bool]:
    """(parallel action sampling, long steps): the tasks that share a policy and its forwards."""
    return task.parallel_actions, task.context.spec.num_obs_tokens >= LONG_STEP_TOKENS


class _Evaluation:
    """State of :func:`evaluate_policy`: slots, their live episodes, the per-group policies and the queue."""

    def __init__(
        self, model, tasks, episodes, batch_size, seed, video_episodes, video_dir, on_episode, policy_kw, done, deadline
    ):
        groups = sorted({group_key(t) for t in tasks})
        self.group_of = {t.task_id: groups.index(group_key(t)) for t in tasks}
        # every policy has a row per slot; a slot's episode lives in its task's group, and idle rows cost no
        # compute (each policy's cache holds every slot, so cache memory grows with the groups, at most 4)
        self.policies = [
            BatchedPolicy(
                model,
                {t.task_id: t.context for t in tasks if group_key(t) == g},
                batch_size=batch_size,
                parallel_actions=g[0],
                **policy_kw,
            )
            for g in groups
        ]
        kept = _kept(done, [t.task_id for t in tasks], episodes)
        # with a deadline round by round, so that it cuts every task alike; else task by task, which ends sooner
        # (the demo's 110 episodes: 143 s, round by round 197 s; docs/results.md), likely because round by round
        # a slot changes task, and rebuilds its env, more often
        order = (
            [(t, i) for i in range(episodes) for t in tasks]
            if deadline is not None
            else [(t, i) for t in tasks for i in range(episodes)]
        )
        self.queue = deque((t, i) for t, i in order if (t.task_id, i) not in kept)
        self.live: list[_Live | None] = [None] * batch_size
        self.results: dict[str, list[EpisodeResult]] = {t.task_id: [] for t in tasks}
        for (tid, _), r in kept.items():
            self.results[tid].append(r)
        self.seed, self.video_episodes, self.video_dir, self.on_episode = seed, video_episodes, video_dir, on_episode
        self.pool = self.sched = None
        self.deadline = deadline

    def run(self) -> None:
        self.sched = Scheduler(self.pool, STARTUP_ALLOWANCE_S)
        if self._past():  # spent before the first round: build no env
            self._cut()
            return
        while self.queue or any(e is not None for e in self.live):
            self._fill()
            while self.sched.busy():  # gather every reply of this round
                for ev in self.sched.wait():
                    self._on(ev)
            if self._past():
                self._cut()
                return
            for g in range(len(self.policies)):
                self._step(g)

    def _past(self) -> bool:
        return self.deadline is not None and _clock() >= self.deadline

    def _cut(self) -> None:
        """The deadline passed (no reply is awaited): drop the queued episodes and the running ones. A task keeps
        only its episodes below the first one it did not finish, the first episodes of a full run: the short
        episodes that finished past it would bias its score (they stay in the journal, where a rerun finds them)."""
        first: dict[str, int] = {}
        unfinished = list(self.queue)
        unfinished += [(ep.task, ep.index) for ep in self.live if ep is not None]
        for task, i in unfinished:
            first[task.task_id] = min(i, first.get(task.task_id, i))
        self.queue.clear()
        for s, ep in enumerate(self.live):
            if ep is not None:
                self.sched.release(s)  # every reply is in, so the slot's job is held and waits on nothing
                self._release(s)
        for tid, k in first.items():
            self.results[tid] = [r for r in self.results[tid] if r.index < k]

    def _row(self, s: int) -> tuple[BatchedPolicy, int]:
        return self.policies[self.live[s].group], s

    def _fill(self) -> None:
        for s, ep in enumerate(self.live):
            if ep is None and self.queue:
                task, i = self._next(s, self.queue)
                g = self.group_of[task.task_id]
                render = i < self.video_episodes
                record = EpisodeRecord(self.seed + i, task.max_steps)
                ep = self.live[s] = _Live(task, i, self.seed + i, g, render, record)
                policy, row = self._row(s)
                policy.reset([row], task.task_id, seeds=[ep.seed])
                self.sched.start(
                    s, ep, (task.task_id, render), "reset", task.task_id, ep.seed, render, limit_s=task.timeout_s
                )

    def _next(self, s: int, queue: deque) -> tuple[EvalTask, int]:
        """The next episode for slot ``s``: the queue's head, or one of at most one round later of the task whose
        env the slot holds (round by round, tasks alternate, and each change of task rebuilds the env)."""
        built, head = self.sched.built.get(s), queue[0][1]
        for j, (task, i) in enumerate(queue):
            if i > head + 1:
                break
            if built == (task.task_id, i < self.video_episodes):
                del queue[j]
                return task, i
        return queue.popleft()

    def _on(self, ev: Event) -> None:
        s, ep = ev.slot, ev.job
        if ev.status == "lost":
            self._requeue(s)
        elif ev.status == "timeout":
            if ev.phase == "prepare":
                msg = f"building the environment exceeded STARTUP_ALLOWANCE_S={STARTUP_ALLOWANCE_S}s"
            else:
                msg = f"environment exceeded the episode budget timeout_s={ep.task.timeout_s}s"
            self._finish(s, "timeout", ev.spent_s, msg)
        elif ev.status != "ok":
            self._finish(s, ev.status, ev.spent_s, ev.message)
        elif ev.phase == "reset":
            ep.obs, frame = ev.payload
            ep.started = True
            if frame is not None:
                ep.frames.append(frame)
        else:
            obs, reward, terminated, truncated, success, frame = ev.payload
            ep.obs = obs
            if frame is not None:
                ep.frames.append(frame)
            if ep.record.add(None, obs, reward, terminated, truncated, success):
                self.sched.release(s)
                self._finish(s, "ok", ev.spent_s)

    def _step(self, g: int) -> None:
        """One batched policy step for every slot of group ``g`` holding a fresh observation."""
        ready = {
            s: e
            for s, e in enumerate(self.live)
            if e is not None and e.group == g and e.started and not self.sched.awaiting(s)
        }
        if not ready:
            return
        actions = self.policies[g].step({s: e.obs for s, e in ready.items()})
        for s, ep in ready.items():
            self.sched.send(s, "step", actions[s], ep.render)

    def _release(self, s: int) -> _Live:
        policy, row = self._row(s)
        policy.release([row])
        ep, self.live[s] = self.live[s], None
        return ep

    def _requeue(self, s: int) -> None:
        ep = self._release(s)
        self.queue.appendleft((ep.task, ep.index))

    def _finish(self, s: int, status: str, spent_s: float, error: str | None = None) -> None:
        ep = self._release(s)
        rec, ok = ep.record, status == "ok"
        res = EpisodeResult(
            ep.task.task_id,
            ep.index,
            ep.seed,
            status,
            rec.episode_return if ok else None,
            rec.length,
            rec.success,
            ok and rec.terminated,
            ok and rec.truncated,
            error,
            round(spent_s, 6),
        )
        if ep.render and ep.frames and ok:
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


def run_rollouts(
    task_ids: list[str],
    policy: str,
    *,
    episodes: int,
    seed: int = 0,
    num_envs: int = 4,
    timeout_s: float | None = None,
    backend: str = "process",
    pool=None,
    max_steps: int | None = None,
    on_episode: Callable[[EpisodeResult], None] | None = None,
    done: dict[str, list[EpisodeResult]] | None = None,
) -> Results:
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
    sched = Scheduler(pool, STARTUP_ALLOWANCE_S)

    def record(tid: str, i: int, status: str, error: str | None = None, rec: EpisodeRecord | None = None) -> None:
        res = EpisodeResult(tid, i, seed + REFERENCE_SEED_OFFSET + i, status, error=error)
        if rec is not None:
            res.episode_return, res.length, res.success = rec.episode_return, rec.length, rec.success
            res.terminated, res.truncated = rec.terminated, rec.truncated
        results[tid].append(res)
        if on_episode is not None:
            on_episode(res)

    try:
        while items or sched.held:
            for s in sched.free():
                if not items:
                    break
                tid, i = items.popleft()
                sched.start(
                    s,
                    (tid, i),
                    (tid, False),
                    "rollout",
                    tid,
                    seed + REFERENCE_SEED_OFFSET + i,
                    policy,
                    max_steps,
                    limit_s=budgets[tid],
                )
            for ev in sched.wait():
                tid, i = ev.job
                if ev.status == "lost":
                    items.appendleft((tid, i))
                elif ev.status == "ok":
                    sched.release(ev.slot)
                    record(tid, i, "ok", rec=ev.payload)
                elif ev.status == "timeout" and ev.phase == "prepare":
                    record(tid, i, "timeout", f"building the env exceeded {STARTUP_ALLOWANCE_S}s")
                elif ev.status == "timeout":
                    record(tid, i, "timeout", f"{policy} episode exceeded timeout_s={budgets[tid]}s")
                else:
                    record(tid, i, ev.status, ev.message)
    finally:
        if own_pool:
            pool.close()
    return {k: sorted(v, key=lambda r: r.index) for k, v in results.items()}
