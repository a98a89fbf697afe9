"""Measure a kept expert against a random policy: all episodes run in lockstep, one batched policy call per step.

The episodes are played by the loop of collection (§3.1) and evaluation (:func:`gato.envs.rollout.play_episodes`)
and seeded by its rule: episode ``i``'s env is reset, and its action space seeded, with ``seed + i``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np


def run_episodes(
    task_id: str,
    episodes: int,
    seed: int,
    expert_dir: str | Path | None = None,
    privileged: bool = False,
    progress: bool = True,
) -> np.ndarray:
    """Returns of ``episodes`` episodes on ``task_id``'s env (seeds ``seed .. seed+episodes-1``), acting with the
    expert in ``expert_dir`` or, when it is None, uniformly at random."""
    from tqdm.auto import tqdm

    from gato.data import registry
    from gato.envs.rollout import play_episodes
    from gato.experts.policy import KeptExpert

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    task = registry.get_task(task_id)
    envs = [task.make_env(seed=seed + i) for i in range(episodes)]
    expert = KeptExpert(expert_dir, privileged=privileged, seed=seed, slots=episodes) if expert_dir else None
    bar = tqdm(total=episodes, desc=f"eval {'expert' if expert else 'random'} {task_id}", disable=not progress)
    try:
        records = play_episodes(
            task, envs, [seed + i for i in range(episodes)], expert or "random", on_end=lambda i, rec: bar.update(1)
        )
    finally:
        bar.close()
        for env in envs:
            env.close()
    return np.asarray([rec.episode_return for rec in records], np.float64)


def evaluate_returns(
    task_id: str, expert_dir: str | Path, episodes: int = 20, seed: int = 10_000, progress: bool = True
) -> dict[str, Any]:
    """Card fields: mean ± std return of the expert and of a random policy over ``episodes`` episodes each."""
    ex = run_episodes(task_id, episodes, seed, expert_dir, progress=progress)
    rnd = run_episodes(task_id, episodes, seed, None, progress=progress)
    return {
        "eval_episodes": episodes,
        "eval_seed": seed,
        "expert_return_mean": round(float(ex.mean()), 3),
        "expert_return_std": round(float(ex.std()), 3),
        "random_return_mean": round(float(rnd.mean()), 3),
        "random_return_std": round(float(rnd.std()), 3),
    }
