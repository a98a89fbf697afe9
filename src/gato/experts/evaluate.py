"""Measure a kept expert against a random policy: all episodes run in lockstep, one batched policy call per step."""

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
    from gato.experts.policy import KeptExpert

    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    task = registry.get_task(task_id)
    envs = [task.make_env(seed=seed + i) for i in range(episodes)]
    expert = KeptExpert(expert_dir, privileged=privileged, seed=seed, slots=episodes) if expert_dir else None
    obs = []
    for i, env in enumerate(envs):
        o, info = env.reset(seed=seed + i)
        env.action_space.seed(seed + i)
        obs.append(o)
        if expert is not None:
            expert.reset(env, o, info, slot=i)
    returns, alive, t = np.zeros(episodes), list(range(episodes)), 0
    bar = tqdm(total=episodes, desc=f"eval {'expert' if expert else 'random'} {task_id}", disable=not progress)
    while alive and t < task.max_episode_steps:
        if expert is not None:
            actions = expert.act_batch([obs[i] for i in alive], alive)
        else:
            actions = [envs[i].action_space.sample() for i in alive]
        still = []
        for i, a in zip(alive, actions):
            obs[i], r, term, trunc, _ = envs[i].step(a)
            returns[i] += float(r)
            if term or trunc:
                bar.update(1)
            else:
                still.append(i)
        alive, t = still, t + 1
    bar.update(len(alive))
    bar.close()
    for env in envs:
        env.close()
    return returns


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
