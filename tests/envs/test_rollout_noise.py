"""Noise injection into expert demonstrations (``gato collect --noise``, :class:`gato.envs.rollout.ActionNoise`)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from gato.data.registry import get_task
from gato.envs.rollout import play_episode, play_episodes


def _cartpole(steps=120):
    return dataclasses.replace(get_task("control/CartPole-v1"), max_episode_steps=steps)


def test_labels_are_the_experts_actions_at_the_states_the_noise_led_to():
    task = _cartpole()
    rec = play_episode(task, task.make_env(), 7, record=True, noise=0.3)
    clean = play_episode(task, task.make_env(), 7, record=True)
    env = task.make_env()
    env.reset(seed=7)
    expert = task.make_expert()
    expert.reset(env, rec.observations[0], {})
    labels = [expert.act(o) for o in rec.observations[:-1]]
    assert rec.actions == labels  # every stored action is the expert's at the stored state
    assert not np.allclose(rec.observations[5:20], clean.observations[5:20])  # the executed ones were not
    # replaying the stored actions does not reproduce the stored states: some executed action differed
    env.reset(seed=7)
    replay = []
    for a in rec.actions:
        obs, _, terminated, _, _ = env.step(a)
        replay.append(obs)
        if terminated:
            break
    assert not np.allclose(replay, rec.observations[1 : len(replay) + 1])


def test_noise_depends_on_the_episode_seed_alone():
    task = _cartpole(60)
    seeds = [1, 2, 3]
    together = play_episodes(task, [task.make_env() for _ in seeds], seeds, record=True, noise=0.25)
    alone = [play_episode(task, task.make_env(), s, record=True, noise=0.25) for s in seeds]
    for a, b in zip(together, alone):
        np.testing.assert_array_equal(a.observations, b.observations)
        assert a.actions == b.actions


def test_bad_noise_is_refused():
    task = _cartpole(5)
    with pytest.raises(ValueError, match=r"noise=1.0 must be in \[0, 1\)"):
        play_episode(task, task.make_env(), 0, noise=1.0)
    with pytest.raises(ValueError, match="needs policy 'expert'"):
        play_episode(task, task.make_env(), 0, "random", noise=0.1)


class _Recorder:
    """The task's expert, recording what it is told was executed; ``stuck`` from step ``stuck_at`` on."""

    def __init__(self, inner, stuck_at=None):
        self.inner, self.told, self.stuck_at, self.calls = inner, [], stuck_at, 0

    def reset(self, env, obs, info):
        self.inner.reset(env, obs, info)

    def act(self, obs):
        self.calls += 1
        return self.inner.act(obs)

    def executed(self, action):
        self.told.append((self.calls, int(action)))

    @property
    def stuck(self):
        return self.stuck_at is not None and self.calls > self.stuck_at


def test_the_expert_is_told_each_other_action_and_a_stuck_one_ends_the_episode():
    base = _cartpole(200)
    made, stuck_at = [], [None]

    def make_expert():
        made.append(_Recorder(base.make_expert(), stuck_at=stuck_at[0]))
        return made[-1]

    task = dataclasses.replace(base, make_expert=make_expert)
    rec = play_episode(task, task.make_env(), 3, record=True, noise=0.5)
    told = made[-1].told
    assert 0 < len(told) < rec.length and all(a in (0, 1) for _, a in told)
    stuck_at[0] = 10
    rec = play_episode(task, task.make_env(), 3, record=True, noise=0.5)
    assert rec.length == 10 and rec.truncated and not rec.terminated and len(rec.actions) == 10


def test_babyai_bot_recovers_from_injected_actions():
    task = get_task("babyai/BabyAI-GoToRedBall-v0")
    recs = [play_episode(task, task.make_env(), s, record=True, noise=0.3) for s in range(6)]
    assert sum(bool(r.success) for r in recs) >= 5
    assert all(len(r.actions) == r.length for r in recs)
