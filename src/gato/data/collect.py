"""Expert data collection into the episode store (paper §3.1, appendix F).

``collect_task`` runs a task's expert for ``episodes`` stored episodes; expert episode ``i`` is reset with
seed ``base + i`` and random-policy episode ``j`` with ``base + RANDOM_SEED_OFFSET + j``, so a run is
reproducible and resumable: rerunning skips every index already stored in a flushed shard or recorded in
``failures.jsonl`` (a seed that hung or raised once would again) and continues with the lowest unattempted
indices until ``episodes`` are stored. Episodes run in :class:`~gato.data.workers.WorkerPool` processes under
``task.episode_timeout_s``; a hanging expert is killed and an expert that raises is recorded with its
error; either way collection goes on. After ``MAX_CONSECUTIVE_FAILURES`` failures in a row the task is
abandoned (an expert that never works).

The random-policy return over ``random_episodes`` episodes (not stored; run first, since the §3.1 filter
uses it for negative expert returns) and the §3.1 expert return go into ``card.json``. With ``noise`` > 0
(noise injection, :class:`gato.envs.rollout.ActionNoise`) the stored episodes execute random actions at that
rate and keep the expert's as labels; their returns are not the expert's, so the card's ``expert_return`` (the
normalization's, §4.1) then comes from as many unperturbed expert episodes, not stored, on the random
episodes' seeds (``card["expert_reference"]``). The card is rewritten
after every shard, so a killed run leaves a loadable directory.
"""

from __future__ import annotations

import json
import os
import re
import signal
import time
import warnings
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from gato.data import registry
from gato.data.store import SHARD_BYTES, SHARD_EPISODES, EpisodeWriter, json_default, versions
from gato.data.workers import Job, TaskStartupError, WorkerPool

RANDOM_SEED_OFFSET = 1_000_000_000
MAX_CONSECUTIVE_FAILURES = 20
DEFAULT_RANDOM_EPISODES = 20
FAILURES = "failures.jsonl"


@dataclass
class TaskSummary:
    task: str
    stored: int = 0
    new: int = 0
    failures: int = 0
    success_rate: float | None = None
    mean_return: float | None = None
    expert_return: float | None = None
    random_return: float | None = None
    episodes_per_s: float | None = None
    skipped: str | None = None
    error: str | None = None

    def to_dict(self) -> dict:
        return asdict(self)


def append_failure(task_dir, record: dict) -> None:
    """Append one failure record to ``failures.jsonl`` (flushed and fsynced: it survives a kill)."""
    with open(Path(task_dir) / FAILURES, "a") as f:
        f.write(json.dumps(record, default=json_default) + "\n")
        f.flush()
        os.fsync(f.fileno())


def read_failures(task_dir) -> list[dict]:
    path = Path(task_dir) / FAILURES
    if not path.is_file():
        return []
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:  # a line cut by a kill
            continue
    return out


def _failure_counts(task_dir: Path) -> dict:
    fails = read_failures(task_dir)
    kinds: dict[str, int] = {}
    for f in fails:
        kinds[f["kind"]] = kinds.get(f["kind"], 0) + 1
    examples = [{k: f[k] for k in ("policy", "episode_index", "seed", "kind", "message")} for f in fails[:5]]
    return {"count": len(fails), "by_kind": kinds, "examples": examples, "file": "failures.jsonl"}


def _reference_returns(pool, task, policy: str, seed: int, n: int, label: str, on_fail) -> dict | None:
    """Returns of ``n`` unstored ``policy`` episodes on seeds ``seed + RANDOM_SEED_OFFSET + j``: episodes, mean,
    std and the list; None if every one failed (each failure is recorded under ``label``)."""
    returns: dict[int, float] = {}
    jobs = iter([Job(policy, j, seed + RANDOM_SEED_OFFSET + j) for j in range(n)])
    pool.run(
        task,
        lambda: next(jobs, None),
        lambda j, ep: returns.__setitem__(j.index, ep.episode_return),
        lambda j, *why: on_fail(Job(label, j.index, j.seed), *why),
    )
    if not returns:
        return None
    r = np.asarray([returns[k] for k in sorted(returns)])
    return {"episodes": len(r), "mean": float(r.mean()), "std": float(r.std()), "returns": r.tolist()}


def collect_task(
    task_id: str,
    out_dir,
    *,
    episodes: int,
    seed: int = 0,
    random_episodes: int = DEFAULT_RANDOM_EPISODES,
    pool: WorkerPool | None = None,
    workers: int = 1,
    shard_episodes: int = SHARD_EPISODES,
    shard_bytes: int = SHARD_BYTES,
    filter_mode: str = "paper",
    progress: bool = True,
    noise: float = 0.0,
) -> TaskSummary:
    """Collect ``task_id`` into ``out_dir/<task dir>`` until ``episodes`` are stored; see the module docstring."""
    from tqdm import tqdm

    from gato.data.store import task_dir_name
    from gato.tokenizers.spec import TimestepSpec

    if episodes < 0 or random_episodes < 0:
        raise ValueError(f"episodes={episodes} and random_episodes={random_episodes} must be >= 0")
    if not 0.0 <= noise < 1.0:
        raise ValueError(f"noise={noise} must be in [0, 1): the probability that a step's action is random")
    if noise and random_episodes < 1:
        raise ValueError(
            "noise > 0 needs random_episodes >= 1: as many clean expert episodes give the card's expert return"
        )
    task = registry.get_task(task_id)
    summary = TaskSummary(task_id)
    if task.make_expert is None:
        summary.skipped = f"no expert offline ({task.notes})" if task.notes else "no expert offline"
        return summary
    try:
        env = task.make_env()
        obs_space, act_space = env.observation_space, env.action_space
        env.close()
        TimestepSpec(obs_space, act_space)  # fail early if the task cannot be tokenized
    except Exception as e:  # noqa: BLE001 - reported in the summary, other tasks go on
        summary.error = f"cannot build the env or its tokenization spec: {type(e).__name__}: {e}"
        warnings.warn(f"{task_id}: {summary.error}", stacklevel=2)
        return summary
    task_dir = Path(out_dir) / task_dir_name(task_id)
    writer = EpisodeWriter(
        task_dir,
        task_id=task_id,
        domain=task.domain,
        observation_space=obs_space,
        action_space=act_space,
        shard_episodes=shard_episodes,
        shard_bytes=shard_bytes,
        filter_mode=filter_mode,
    )
    old_seed = writer.card_extra.get("seeds", {}).get("base")
    if old_seed is not None and old_seed != seed:
        raise ValueError(f"{task_dir} was collected with --seed {old_seed}; rerun with it or use a new --out")
    old_noise = float(writer.card_extra.get("collector", {}).get("noise", 0.0))
    if writer.num_stored and old_noise != noise:
        raise ValueError(f"{task_dir} was collected with --noise {old_noise}; rerun with it or use a new --out")
    start, wall_before = time.monotonic(), float(writer.card_extra.get("wall_time_s", 0.0))
    writer.card_extra.update(
        collector={
            "name": "gato.data.collect",
            "policy": "expert",
            "versions": versions(),
            "max_episode_steps": task.max_episode_steps,
            "episode_timeout_s": task.episode_timeout_s,
            "workers": pool.num_workers if pool else workers,
            "start_method": "spawn",
            "noise": noise,
        },
        seeds={
            "base": seed,
            "expert_episode": "base + episode_index",
            "random_episode": f"base + {RANDOM_SEED_OFFSET} + i",
        },
        failures=_failure_counts(task_dir),
    )
    failed = {f["episode_index"] for f in read_failures(task_dir) if f.get("policy") == "expert"}
    inflight: set[int] = set()
    state = {"next": 0, "consecutive": 0, "new": 0, "fail": 0}
    bar = tqdm(total=episodes, initial=min(writer.num_stored, episodes), desc=task_id, unit="ep", disable=not progress)

    def next_expert() -> Job | None:
        if len(writer.done) + len(inflight) >= episodes or state["consecutive"] >= MAX_CONSECUTIVE_FAILURES:
            return None
        while state["next"] in writer.done or state["next"] in failed or state["next"] in inflight:
            state["next"] += 1
        job = Job("expert", state["next"], seed + state["next"], noise)
        inflight.add(job.index)
        return job

    def on_done(job: Job, ep) -> None:
        inflight.discard(job.index)
        state["consecutive"], state["new"] = 0, state["new"] + 1
        writer.card_extra["wall_time_s"] = wall_before + time.monotonic() - start
        writer.add(ep)
        bar.update(1)

    def on_fail(job: Job, kind: str, message: str, tb: str) -> None:
        inflight.discard(job.index)
        if job.policy == "expert":
            failed.add(job.index)
            state["consecutive"] += 1
        state["fail"] += 1
        append_failure(
            task_dir,
            {
                "policy": job.policy,
                "episode_index": job.index,
                "seed": job.seed,
                "kind": kind,
                "message": message,
                "traceback": tb[-4000:],
                "time": time.time(),
            },
        )
        writer.card_extra["failures"] = _failure_counts(task_dir)
        bar.set_postfix(failures=state["fail"])

    own_pool = pool is None
    pool = pool or WorkerPool(workers)
    expert_s = None
    try:
        # references on seeds base + RANDOM_SEED_OFFSET + j, not stored: the random policy's return (first: the
        # filter may use it) and, for noisy episodes, the clean expert's (the card's expert return)
        for key, policy, label, wanted in (
            ("random", "random", "env.action_space.sample()", random_episodes > 0),
            (
                "expert_reference",
                "expert",
                "the expert without noise, on the random episodes' seeds (not stored)",
                noise > 0,
            ),
        ):
            if wanted and (writer.card_extra.get(key) or {}).get("episodes") != random_episodes:
                stats = _reference_returns(pool, task, policy, seed, random_episodes, key, on_fail)
                if stats:
                    writer.card_extra[key] = stats | {"policy": label}
        t0 = time.monotonic()
        pool.run(task, next_expert, on_done, on_fail)
        writer.flush()
        expert_s = time.monotonic() - t0
        if state["consecutive"] >= MAX_CONSECUTIVE_FAILURES:
            summary.error = f"abandoned after {MAX_CONSECUTIVE_FAILURES} consecutive failed episodes"
    except TaskStartupError as e:
        summary.error = str(e).splitlines()[0] + " (see the traceback above)"
        warnings.warn(str(e), stacklevel=2)
    finally:
        bar.close()
        writer.flush()
        writer.card_extra["wall_time_s"] = wall_before + time.monotonic() - start
        card = writer.write_card()
        if own_pool:
            pool.close()
    summary.stored, summary.new, summary.failures = writer.num_stored, state["new"], state["fail"]
    summary.success_rate, summary.mean_return = card["success_rate"], card["mean_return"]
    summary.expert_return, summary.random_return = card["expert_return"], card["random_return"]
    if state["new"] and expert_s:
        summary.episodes_per_s = state["new"] / max(expert_s, 1e-9)
    return summary


def _raise_interrupt(signum, frame):
    raise KeyboardInterrupt(f"signal {signum}")


def collect(
    patterns: Iterable[str], out_dir, *, episodes: int, workers: int = 1, seed: int = 0, **kwargs
) -> list[TaskSummary]:
    """Collect every task matching ``patterns`` (``all``, ``DOMAIN/*``, ids) with one shared worker pool.

    SIGTERM is turned into ``KeyboardInterrupt`` so that buffered finished episodes are flushed first.
    """
    ids = registry.resolve_patterns(list(patterns))
    previous = signal.signal(signal.SIGTERM, _raise_interrupt)
    summaries = []
    try:
        with WorkerPool(workers) as pool:
            for tid in ids:
                summaries.append(collect_task(tid, out_dir, episodes=episodes, seed=seed, pool=pool, **kwargs))
    finally:
        signal.signal(signal.SIGTERM, previous)
    return summaries


def format_summaries(summaries: list[TaskSummary]) -> str:
    """A fixed-width table: task, stored, new, failures, success rate, mean/expert/random return, eps/s."""

    def f(v, fmt):
        width = int(re.match(r"\d+", fmt).group())
        return "-".rjust(width) if v is None else format(v, fmt)

    head = f"{'task':44s} {'stored':>7s} {'new':>6s} {'fail':>5s} {'success':>7s} {'mean R':>9s} {'expert R':>9s}"
    lines = [head + f" {'random R':>9s} {'eps/s':>7s}  note"]
    for s in summaries:
        note = s.error or s.skipped or ""
        lines.append(
            f"{s.task:44s} {s.stored:7d} {s.new:6d} {s.failures:5d} {f(s.success_rate, '7.1%')} "
            f"{f(s.mean_return, '9.2f')} {f(s.expert_return, '9.2f')} {f(s.random_return, '9.2f')} "
            f"{f(s.episodes_per_s, '7.1f')}  {note}"
        )
    return "\n".join(lines)
