"""BabyAI tasks: standard spaces, seeding, quiet resets, the bot expert and its failure modes."""

from __future__ import annotations

import signal

import gymnasium as gym
import numpy as np
import pytest

from gato.envs.babyai import (
    BOT_FAILS,
    BabyAIBotExpert,
    BabyAIBotStuckError,
    BabyAIEnv,
    babyai_env_ids,
    babyai_tasks,
    max_steps_bound,
)

LEVELS = ["BabyAI-GoToLocal-v0", "BabyAI-PutNextLocal-v0", "BabyAI-KeyCorridorS3R2-v0", "BabyAI-SynthSeq-v0"]


@pytest.fixture
def alarm():
    """Fail instead of hanging if the bot loops (the failure mode this module guards against)."""

    def _raise(signum, frame):
        raise TimeoutError("episode exceeded its test time limit")

    previous = signal.signal(signal.SIGALRM, _raise)
    signal.alarm(20)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, previous)


def _run_expert(env, seed):
    obs, info = env.reset(seed=seed)
    expert = BabyAIBotExpert()
    expert.reset(env, obs, info)
    observations, total = [obs], 0.0
    while True:
        action = expert.act(obs)
        assert env.action_space.contains(action)
        obs, reward, terminated, truncated, info = env.step(action)
        observations.append(obs)
        total += reward
        if terminated or truncated:
            return observations, total, terminated, info


def test_task_registry_covers_all_levels():
    tasks = babyai_tasks()
    ids = [t.id for t in tasks]
    assert len(ids) == len(set(ids)) == len(babyai_env_ids()) == 96
    assert "babyai/BabyAI-GoToLocal-v0" in ids
    by_id = {t.id: t for t in tasks}
    for level, reason in BOT_FAILS.items():
        assert by_id[f"babyai/{level}"].make_expert is None
        assert by_id[f"babyai/{level}"].notes == reason
    assert sum(t.make_expert is not None for t in tasks) == 92
    task = by_id["babyai/BabyAI-GoToLocal-v0"]
    assert task.domain == "babyai" and task.name == "BabyAI-GoToLocal-v0"
    assert task.success_key == "success" and task.max_episode_steps == 64


def test_declared_spaces_are_standard():
    env = BabyAIEnv("BabyAI-GoToLocal-v0")
    space = env.observation_space
    assert isinstance(space, gym.spaces.Dict)
    assert isinstance(space["mission"], gym.spaces.Text)
    assert space["image"] == gym.spaces.Box(0, 255, (7, 7, 3), np.uint8)
    assert space["direction"] == gym.spaces.Discrete(4)
    assert env.action_space == gym.spaces.Discrete(7)


@pytest.mark.parametrize("level", LEVELS)
def test_expert_solves_level_and_observations_stay_in_space(level, alarm):
    env = BabyAIEnv(level)
    observations, total, terminated, info = _run_expert(env, seed=3)
    assert terminated and info["success"] and total > 0
    assert all(env.observation_space.contains(obs) for obs in observations)
    assert len(observations) - 1 <= env.unwrapped.max_steps <= max_steps_bound(level)


def test_failure_is_not_success():
    env = BabyAIEnv("BabyAI-GoToLocal-v0")
    env.reset(seed=0)
    info = {}
    for _ in range(64):  # turning in place never reaches the goal; the level's limit is 64 steps
        _, reward, terminated, truncated, info = env.step(0)
        assert not info["success"]
        if terminated or truncated:
            break
    assert truncated and reward == 0.0


def test_reset_is_reproducible_by_seed():
    env = BabyAIEnv("BabyAI-GoToLocal-v0")
    first, _ = env.reset(seed=11)
    other, _ = env.reset(seed=12)
    again, _ = env.reset(seed=11)
    fresh, _ = BabyAIEnv("BabyAI-GoToLocal-v0", seed=11).reset()
    for obs in (again, fresh):
        assert np.array_equal(obs["image"], first["image"])
        assert obs["direction"] == first["direction"] and obs["mission"] == first["mission"]
    assert not (np.array_equal(other["image"], first["image"]) and other["mission"] == first["mission"])


def test_reset_is_silent(capfd):
    env = BabyAIEnv("BabyAI-GoToSeq-v0")  # rejection-samples (and prints) on most seeds
    for seed in range(10):
        env.reset(seed=seed)
    assert capfd.readouterr().out == ""


def test_max_steps_bound_holds_over_resets():
    for level in ("BabyAI-GoToSeq-v0", "BabyAI-PutNextLocal-v0", "BabyAI-OpenTwoDoors-v0"):
        env = BabyAIEnv(level)
        bound = max_steps_bound(level)
        for seed in range(10):
            env.reset(seed=seed)
            assert env.unwrapped.max_steps <= bound


def test_stuck_bot_raises_quickly_instead_of_hanging(alarm):
    env = BabyAIEnv("BabyAI-UnlockToUnlock-v0")
    with pytest.raises(BabyAIBotStuckError):
        _run_expert(env, seed=1001)  # minigrid's own bot loops forever on this seed


def test_expert_requires_reset_and_bad_ids_raise():
    with pytest.raises(RuntimeError, match="before reset"):
        BabyAIBotExpert().act(None)
    with pytest.raises(ValueError, match="BabyAI-Nope-v0"):
        BabyAIEnv("BabyAI-Nope-v0")


def test_long_levels_get_an_episode_budget_that_scales_with_their_step_limit():
    from gato.data.registry import get_task
    from gato.envs.babyai import EPISODE_TIMEOUT_S, STEP_TIMEOUT_S

    boss = get_task("babyai/BabyAI-BossLevel-v0")
    assert boss.max_episode_steps == 4608 and boss.episode_timeout_s == pytest.approx(STEP_TIMEOUT_S * 4608)
    assert get_task("babyai/BabyAI-GoToLocal-v0").episode_timeout_s == EPISODE_TIMEOUT_S  # 64 steps: the floor
