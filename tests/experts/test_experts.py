"""Expert training (seconds-long runs), kept-expert loading, preprocessing parity with SB3, action scaling."""

from __future__ import annotations

import json

import gymnasium as gym
import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from gato.envs.atari import make_atari_env  # noqa: E402
from gato.envs.mujoco import DMCEnv, make_dmc_env, make_mujoco_env  # noqa: E402
from gato.experts.policy import KEPT_DIR, KeptExpert, kept_expert_factory  # noqa: E402
from gato.experts.train import CKPT_META, train_expert  # noqa: E402
from gato.experts.zoo import get_spec  # noqa: E402

TASK = "mujoco/InvertedPendulum-v5"


SMALL = {"n_envs": 2, "hyperparameters": {"n_steps": 64, "batch_size": 64, "n_epochs": 2}}
"""Rollouts of 128 steps, so that a budget of seconds spans several updates and periodic checkpoints."""


def test_train_tiny_expert_end_to_end_then_resume(tmp_path):
    card = train_expert(
        TASK, budget_minutes=0.04, out=tmp_path, keep=False, eval_episodes=2, progress=False, overrides=SMALL
    )
    export = tmp_path / TASK / "expert"
    assert (export / "policy.safetensors").is_file()
    on_disk = json.loads((export / "card.json").read_text())
    assert on_disk == json.loads(json.dumps(card))  # the card on disk is what was returned, valid JSON
    for key in ("env_steps", "train_wall_s", "expert_return_mean", "random_return_mean", "spec", "library"):
        assert key in card, key
    assert card["eval_episodes"] == 2 and card["env_steps"] > 0
    assert card["spec"]["hyperparameters"]["learning_rate"] == pytest.approx(3e-4)
    assert card["spec"]["hyperparameters"]["n_steps"] == 64 and card["spec"]["n_envs"] == 2  # overrides recorded
    assert card["env_steps"] >= 2 * 128  # at least two updates happened
    first = json.loads((tmp_path / TASK / CKPT_META).read_text())

    # The budget is checked at every env step, so a run overshoots by at most one PPO update.
    budget = first["elapsed_s"] / 60 + 0.04
    again = train_expert(
        TASK, budget_minutes=budget, out=tmp_path, keep=False, eval_episodes=2, progress=False, overrides=SMALL
    )
    second = json.loads((tmp_path / TASK / CKPT_META).read_text())
    assert second["elapsed_s"] >= budget * 60 > first["elapsed_s"]  # resumed: the total budget, not a new one
    assert again["env_steps"] > card["env_steps"]

    expert = KeptExpert(export)  # the exported file drives an episode of the Gato-facing env
    env = make_mujoco_env("InvertedPendulum-v5", seed=3)
    obs, info = env.reset(seed=3)
    expert.reset(env, obs, info)
    a = expert.act(obs)
    assert a.shape == (1,) and a.dtype == np.float32 and -1 <= a[0] <= 1
    env.step(a)


def test_checkpoint_round_trip_restores_weights_adam_and_normalization(tmp_path):
    import torch
    from stable_baselines3 import PPO

    from gato.experts.train import _load_checkpoint, _save_checkpoint, make_training_env

    spec = get_spec(TASK)
    models = []
    for seed in (0, 1):
        venv = make_training_env(spec, seed)
        models.append((PPO("MlpPolicy", venv, seed=seed, device="cpu", n_steps=64, batch_size=64, n_epochs=1), venv))
    (a, va), (b, vb) = models
    a.learn(256)
    _save_checkpoint(a, va, tmp_path, elapsed=12.5)
    meta = _load_checkpoint(b, vb, tmp_path)
    assert meta["elapsed_s"] == 12.5 and b.num_timesteps == a.num_timesteps == 256
    for (k, x), (_, y) in zip(a.policy.state_dict().items(), b.policy.state_dict().items()):
        torch.testing.assert_close(x, y, rtol=0, atol=0, msg=k)
    sa, sb = a.policy.optimizer.state_dict()["state"], b.policy.optimizer.state_dict()["state"]
    assert sa.keys() == sb.keys() and len(sa) > 0
    for i in sa:
        for key in ("exp_avg", "exp_avg_sq", "step"):
            torch.testing.assert_close(sa[i][key], sb[i][key], rtol=0, atol=0)
    np.testing.assert_array_equal(va.obs_rms.mean, vb.obs_rms.mean)
    np.testing.assert_array_equal(va.ret_rms.var, vb.ret_rms.var)
    assert va.obs_rms.count == vb.obs_rms.count


def test_kept_normalization_matches_vecnormalize(tmp_path):
    """Act-time normalization is VecNormalize's (float64, epsilon 1e-8, clip 10) with the kept statistics."""
    card = train_expert(
        TASK, budget_minutes=0.01, out=tmp_path, keep=False, eval_episodes=1, progress=False, overrides=SMALL
    )
    assert card["spec"]["normalize_obs"]
    from safetensors.numpy import load_file
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    export = tmp_path / TASK / "expert"
    t = load_file(str(export / "policy.safetensors"))
    vn = VecNormalize(DummyVecEnv([lambda: make_mujoco_env("InvertedPendulum-v5")]), training=False)
    vn.obs_rms.mean, vn.obs_rms.var = t["obs_rms.mean"], t["obs_rms.var"]
    expert = KeptExpert(export)
    obs = np.random.default_rng(0).normal(scale=5.0, size=(50, 4))
    mine = np.stack([expert._policy_obs(o, 0) for o in obs])
    np.testing.assert_array_equal(mine, vn.normalize_obs(obs).astype(np.float32))
    assert np.abs(mine).max() <= 10.0


def test_bad_inputs_name_the_problem(tmp_path):
    with pytest.raises(ValueError, match="no expert recipe for task 'atari/NotAGame'"):
        get_spec("atari/NotAGame")
    with pytest.raises(ValueError, match="budget_minutes must be > 0"):
        train_expert(TASK, budget_minutes=0, out=tmp_path)
    with pytest.raises(ValueError, match="not a DM Control suite task"):
        DMCEnv("cartpole-fly")
    assert kept_expert_factory("mujoco/DoesNotExist-v5") is None


def test_action_scaling_round_trip():
    """Experts act in [-1, 1]; RescaleAction maps that affinely onto the native range and back."""
    from gato.tokenizers.spec import TimestepSpec

    env = make_mujoco_env("InvertedPendulum-v5", seed=0)
    assert env.action_space.low.tolist() == [-1.0] and env.action_space.high.tolist() == [1.0]
    native = env.unwrapped.action_space
    assert native.low.tolist() == [-3.0] and native.high.tolist() == [3.0]
    a = np.array([-1.0, -0.25, 0.0, 0.5, 1.0], np.float32)
    scaled = np.array([env.action(np.array([x], np.float32))[0] for x in a])  # RescaleAction.action
    np.testing.assert_allclose(scaled, 3.0 * a, atol=1e-6)
    np.testing.assert_allclose(scaled / 3.0, a, atol=1e-6)
    spec = TimestepSpec(env.observation_space, env.action_space)  # Gato tokens of [-1, 1] actions round-trip
    acts = a.reshape(-1, 1)
    tok = spec.tokenize_actions(acts)
    assert tok[0, 0] == spec.action_token_ranges()[0][0] and tok[-1, 0] == spec.action_token_ranges()[1][0] - 1
    back = spec.decode_action(tok)
    np.testing.assert_allclose(np.asarray(back).reshape(-1, 1), acts, atol=1.0 / 1024 + 1e-6)


def test_frame_stack_matches_sb3_vecframestack():
    """The kept expert rebuilds exactly the channel-first 4-frame stack PPO was trained on."""
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack, VecTransposeImage

    venv = VecTransposeImage(VecFrameStack(DummyVecEnv([lambda: make_atari_env("Breakout", seed=5)]), 4, "last"))
    venv.seed(5)
    stacked = venv.reset()
    env = make_atari_env("Breakout")
    obs, info = env.reset(seed=5)
    expert = KeptExpert.__new__(KeptExpert)  # preprocessing only: no weights needed
    expert.frame_stack, expert.privileged, expert._mean, expert._seeded, expert._track_lives = (
        4,
        False,
        None,
        True,
        False,
    )
    expert._envs, expert._frames = [None], [__import__("collections").deque(maxlen=4)]
    KeptExpert.reset(expert, env, obs, info)
    rng = np.random.default_rng(0)
    for _ in range(6):
        mine = expert._policy_obs(obs, 0)
        assert mine.shape == (4, 84, 84)
        np.testing.assert_array_equal(mine, stacked[0])
        a = int(rng.integers(env.action_space.n))
        stacked, *_ = venv.step(np.array([a]))
        obs, *_ = env.step(a)


def test_atari_and_dmc_pixel_observations_tokenize():
    from gato.tokenizers.spec import TimestepSpec

    env = make_atari_env("Freeway", seed=0)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (84, 84, 1) and obs.dtype == np.uint8
    assert isinstance(env.action_space, gym.spaces.Discrete)
    spec = TimestepSpec(env.observation_space, env.action_space)
    assert sum(f.num_patches for f in spec.obs_fields if f.kind == "image") == 36  # 84 padded to 96: 6x6
    assert spec.tokens_per_timestep == 38  # 36 patches, separator, one action

    px = make_dmc_env("cartpole-balance", pixels=True, seed=1)
    obs, _ = px.reset(seed=1)
    assert obs.shape == (64, 64, 3) and obs.dtype == np.uint8 and obs.std() > 0
    assert px.unwrapped.state.shape == (5,)
    st = make_dmc_env("cartpole-balance", seed=1)
    obs_state, _ = st.reset(seed=1)
    np.testing.assert_array_equal(obs_state, px.unwrapped.state)  # same seed, same simulator state
    spec = TimestepSpec(px.observation_space, px.action_space)
    assert sum(f.num_patches for f in spec.obs_fields if f.kind == "image") == 16
    assert spec.tokens_per_timestep == 18


@pytest.mark.skipif(not (KEPT_DIR / TASK / "card.json").is_file(), reason="no kept InvertedPendulum expert")
def test_kept_expert_collects_an_episode(tmp_path):
    """A fresh clone collects with the kept expert, without training, and it beats random."""
    from gato.data.collect import collect_task
    from gato.data.store import read_card, task_dir_name

    summary = collect_task(TASK, tmp_path, episodes=2, random_episodes=2, progress=False)
    assert summary.error is None and summary.skipped is None
    card = read_card(tmp_path / task_dir_name(TASK))
    assert card["episodes"] == 2
    assert card["mean_return"] > 5 * card["random_return"] > 0  # returns of the episodes just collected


@pytest.mark.parametrize("task_id", ["atari/Breakout", "dmc-pixels/cartpole-balance"])
def test_kept_image_experts_collect_frames(tmp_path, task_id):
    """Kept CNN (frame-stacking) and privileged state experts drive collection of image-observation tasks."""
    import dataclasses

    from gato.data import registry
    from gato.data.workers import Job, run_episode

    task = registry.get_task(task_id)
    if task.make_expert is None:
        pytest.skip(f"no kept expert for {task_id}")
    task = dataclasses.replace(task, max_episode_steps=300) if task_id.startswith("atari") else task  # seconds
    env = task.make_env()
    ep = run_episode(task, env, Job("expert", 0, seed=11))
    frames = next(iter(ep.observations.values()))
    assert frames.dtype == np.uint8 and frames.shape[1:] == env.observation_space.shape
    assert len(ep.rewards) == len(frames) - 1 > 0
    if task_id.startswith("atari"):
        again = run_episode(task, task.make_env(), Job("expert", 0, seed=11))
        np.testing.assert_array_equal(again.rewards, ep.rewards)  # reproducible from the job's seed alone
    else:
        rnd = run_episode(task, task.make_env(), Job("random", 1, seed=11))
        assert ep.rewards.sum() > rnd.rewards.sum() + 100  # measured ~812 vs ~345 over 20 episodes
