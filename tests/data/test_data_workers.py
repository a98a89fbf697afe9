"""Collected episodes are pinned: the shared episode loop (gato.envs.rollout) must store, for a seed, the
bytes collection always stored (digests recorded with this project's numpy and gymnasium)."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from gato.data.collect import RANDOM_SEED_OFFSET

GOLDEN = [  # task, policy, seed -> length, return, terminated, truncated, success, digest
    ("toy/textgrid", "expert", 10, (7, 0.4, True, False, True, "da1e570ad6ed90ef")),
    ("toy/textgrid", "expert", 11, (6, 0.5, True, False, True, "81e9fcea26aef044")),
    ("toy/textgrid", "random", RANDOM_SEED_OFFSET + 10, (20, sum([-0.1] * 20), False, True, False, "a516fefffe94cdcd")),
    ("toy/cartpole", "expert", 10, (60, 60.0, False, True, None, "8f176e8c10fa1ee1")),
    ("toy/cartpole", "random", RANDOM_SEED_OFFSET + 10, (19, 19.0, True, False, None, "d3c2c6e2e37e3871")),
]


def _digest(ep) -> str:
    h = hashlib.sha256()
    for part in (ep.observations, ep.actions):
        for k in sorted(part):
            v = part[k]
            h.update(v.tobytes() if isinstance(v, np.ndarray) else "|".join(v).encode())
    h.update(ep.rewards.tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("task_id, policy, seed, want", GOLDEN)
def test_collected_episodes_are_pinned(toy_provider, task_id, policy, seed, want):
    from gato.data.registry import get_task
    from gato.data.workers import Job, run_episode

    task = get_task(task_id)
    env = task.make_env()
    run_episode(task, env, Job("random", 0, 123))  # an env with a history: the seed alone decides the episode
    ep = run_episode(task, env, Job(policy, 4, seed))
    got = (ep.length, ep.episode_return, ep.terminated, ep.truncated, ep.success, _digest(ep))
    assert got == want and (ep.index, ep.seed) == (4, seed)
    assert len(ep.observations[next(iter(ep.observations))]) == ep.length + 1  # the final observation kept
