"""bench/on_policy_agreement.py's labelling core: a policy equal to the expert agrees with its labels on every
visited state, a constant policy does not, and labelling leaves the environment's trajectory alone."""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[2] / "bench"
if str(BENCH) not in sys.path:
    sys.path.insert(0, str(BENCH))

import on_policy_agreement as opa  # noqa: E402

from gato.data.registry import get_task  # noqa: E402

SEED = 2_000_000_000


def recording(task):
    """``task`` whose ``make_env`` remembers the envs it built (an oracle policy reads them)."""
    envs = []

    def make_env(seed=None, render_mode=None):
        envs.append(task.make_env(seed=seed, render_mode=render_mode))
        return envs[-1]

    return dataclasses.replace(task, make_env=make_env), envs


class OraclePolicy:
    """BatchedPolicy's interface, acting with the task's own expert on the recorded env of each row."""

    def __init__(self, task, envs):
        self.task, self.envs, self.experts = task, envs, {}

    def reset(self, rows, task, seeds=None):
        for r in rows:
            self.experts[r] = None

    def step(self, observations):
        out = {}
        for r, obs in observations.items():
            if self.experts[r] is None:  # the env has been reset by now: arm the expert on its first state
                self.experts[r] = self.task.make_expert()
                self.experts[r].reset(self.envs[r], obs, {})
            out[r] = self.experts[r].act(obs)
        return out

    def release(self, rows):
        pass


class ConstantPolicy:
    def __init__(self, action):
        self.action = action

    def reset(self, rows, task, seeds=None):
        pass

    def step(self, observations):
        return {r: self.action for r in observations}

    def release(self, rows):
        pass


def run(task, policy, *, episodes=2, max_steps=60):
    make_labeller, how = opa.labeller_factory(task)
    assert make_labeller is not None, how
    return opa.on_policy_episodes(task, policy, make_labeller, episodes=episodes, seed=SEED, max_steps=max_steps)


@pytest.mark.parametrize("task_id", ["control/CartPole-v1", "babyai/BabyAI-GoToRedBall-v0"])
def test_discrete_expert_policy_agrees_and_constant_policy_does_not(task_id):
    task, envs = recording(get_task(task_id))
    fig = run(task, OraclePolicy(task, envs))
    assert fig["steps"] > 5 and fig["labelled_steps"] == fig["steps"]
    assert fig["agreement"] == 1.0
    const = run(get_task(task_id), ConstantPolicy(0))
    assert const["labelled_steps"] == const["steps"] > 0
    assert const["agreement"] < 0.9
    assert const["policy_top_share"] == 1.0 and const["policy_top_action"] == [0]


def test_continuous_expert_policy_has_no_error_and_constant_policy_has_some():
    task, envs = recording(get_task("control/Pendulum-v1"))
    fig = run(task, OraclePolicy(task, envs))
    assert fig["steps"] == 2 * 60 and fig["labelled_steps"] == fig["steps"]
    assert fig["mean_abs_error"] < 1e-6 and fig["within_0.1"] == 1.0
    assert len(fig["mean_abs_error_per_dim"]) == 1
    const = run(get_task("control/Pendulum-v1"), ConstantPolicy(np.zeros(1, np.float32)))
    assert const["mean_abs_error"] > 0.05 and const["within_0.1"] < 1.0


def test_babyai_labelling_leaves_the_trajectory_alone():
    """A constant policy's episodes are the same with the bot labelling every state as without any expert."""
    task = get_task("babyai/BabyAI-GoToRedBall-v0")
    labelled = run(task, ConstantPolicy(2), episodes=2, max_steps=30)  # "forward": bumps into things

    class NoLabels(opa.Labeller):
        def __init__(self):
            super().__init__(None)

        def reset(self, env, obs, info):
            pass

        def label(self, obs):
            return None

    plain = opa.on_policy_episodes(task, ConstantPolicy(2), NoLabels, episodes=2, seed=SEED, max_steps=30)
    assert plain["labelled_steps"] == 0
    assert labelled["returns"] == plain["returns"] and labelled["lengths"] == plain["lengths"]


def test_tasks_whose_expert_cannot_label_are_refused():
    task = get_task("control/CartPole-v1")
    factory, reason = opa.labeller_factory(dataclasses.replace(task, make_expert=None))
    assert factory is None and "no expert" in reason

    class ReplaysAPlan:
        def reset(self, env, obs, info): ...

        def act(self, obs):
            return 0

    factory, reason = opa.labeller_factory(dataclasses.replace(task, make_expert=ReplaysAPlan))
    assert factory is None and "ReplaysAPlan" in reason
