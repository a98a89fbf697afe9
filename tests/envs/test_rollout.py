"""The shared episode loop (gato.envs.rollout): one seeding rule, step booking, lockstep batching, and the
same episode from collection, reference rollouts, the experts' evaluation and the step-by-step protocol."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gato.data.registry import get_task
from gato.envs.rollout import EnvGroup, EpisodeRecord, play_episode, play_episodes, reset_episode

TASK = "control/CartPole-v1"


def test_reset_episode_seeds_the_env_and_its_action_space():
    task = get_task(TASK)
    a, b = task.make_env(), task.make_env()
    b.reset(seed=99)
    b.action_space.sample()  # b has a history; the seed alone decides what follows
    oa, _ = reset_episode(a, 7)
    ob, _ = reset_episode(b, 7)
    np.testing.assert_array_equal(oa, ob)
    assert [a.action_space.sample() for _ in range(20)] == [b.action_space.sample() for _ in range(20)]


def test_record_books_return_success_and_the_step_cap():
    rec = EpisodeRecord(seed=0, max_steps=3, success=False)
    assert not rec.add(0, "o1", 1.0, False, False, False)
    assert not rec.add(1, "o2", 0.5, False, False, True)
    assert rec.add(0, "o3", 2.0, False, False, False)  # the cap: over, truncated
    assert (rec.length, rec.episode_return, rec.success, rec.terminated, rec.truncated) == (3, 3.5, True, False, True)
    ended = EpisodeRecord(seed=0, max_steps=3)
    assert ended.add(0, "o", 1.0, True, False) and ended.terminated and not ended.truncated and ended.success is None
    assert EpisodeRecord(seed=0, max_steps=0).done  # nothing allowed: over at once
    kept = EpisodeRecord(seed=0, max_steps=5, observations=["o0"], actions=[], rewards=[])
    kept.add(2, "o1", 1.0, False, False)
    assert (kept.observations, kept.actions, kept.rewards) == (["o0", "o1"], [2], [1.0])


@pytest.mark.parametrize("policy", ["random", "expert"])
def test_lockstep_episodes_are_the_single_episodes(policy):
    task = dataclasses.replace(get_task(TASK), max_episode_steps=80)
    seeds = [3, 4, 5]
    together = play_episodes(task, [task.make_env() for _ in seeds], seeds, policy)
    alone = [play_episode(task, task.make_env(), s, policy) for s in seeds]
    assert [dataclasses.asdict(r) for r in together] == [dataclasses.asdict(r) for r in alone]
    assert all(r.length <= 80 for r in alone) and any(r.truncated and r.length == 80 for r in alone) == (
        policy == "expert"
    )


class CountingBatchExpert:
    """The task's expert behind the batch interface, counting its calls (one per lockstep step)."""

    def __init__(self, task, n):
        self.experts, self.calls = [task.make_expert() for _ in range(n)], []

    def reset(self, env, obs, info, slot=0):
        self.experts[slot].reset(env, obs, info)

    def act_batch(self, observations, slots):
        self.calls.append(list(slots))
        return [self.experts[s].act(o) for o, s in zip(observations, slots)]


def test_a_batch_expert_is_called_once_per_step_for_the_running_episodes():
    task = dataclasses.replace(get_task(TASK), max_episode_steps=40)
    seeds = [0, 1, 2, 3]
    batch = CountingBatchExpert(task, len(seeds))
    ended = []
    recs = play_episodes(task, [task.make_env() for _ in seeds], seeds, batch, on_end=lambda i, r: ended.append(i))
    assert len(batch.calls) == max(r.length for r in recs) and sorted(ended) == [0, 1, 2, 3]
    assert batch.calls[0] == [0, 1, 2, 3]
    assert all(len(batch.calls[t]) == sum(r.length > t for r in recs) for t in range(len(batch.calls)))
    assert [r.episode_return for r in recs] == [play_episode(task, task.make_env(), s).episode_return for s in seeds]


def test_one_episode_whichever_loop_plays_it():
    """Collection, a reference rollout in a worker's env group, the experts' lockstep evaluation and the
    step-by-step protocol of the batched evaluation play the same episode from the same seed."""
    from gato.data.workers import Job, run_episode

    task = get_task(TASK)
    for policy, seed in (("random", 1_000_000_010), ("expert", 12)):
        stored = run_episode(task, task.make_env(), Job(policy, 0, seed))
        group = EnvGroup()
        status, _, rollout = group.handle(("rollout", 0, TASK, seed, policy, None))
        lockstep = play_episodes(task, [task.make_env(seed=seed)], [seed], policy)[0]
        assert status == "ok"
        for rec in (rollout, lockstep):
            assert (rec.episode_return, rec.length, rec.terminated, rec.truncated) == (
                stored.episode_return,
                stored.length,
                stored.terminated,
                stored.truncated,
            )
        _, _, (obs, frame) = group.handle(("reset", 1, TASK, seed, False))
        seen = [obs]
        for action in stored.actions[""]:
            _, _, (obs, *_rest) = group.handle(("step", 1, action, False))
            seen.append(obs)
        np.testing.assert_array_equal(np.asarray(seen), stored.observations[""])
        group.close()


def test_env_group_reports_errors_and_drops_the_broken_env():
    group = EnvGroup()
    assert group.handle(("prepare", 0, TASK, False))[0] == "ok" and 0 in group.envs
    status, slot, message, tb = group.handle(("rollout", 0, TASK, 1, "bogus", None))
    assert (status, slot) == ("error", 0) and "rollout policy must be" in message and tb
    assert 0 not in group.envs
    assert group.handle(("step", 0, 0, False))[2].startswith("RuntimeError: slot 0 stepped before reset")
    assert group.handle(("teleport", 0))[2] == "ValueError: unknown message 'teleport'"
    group.close()
