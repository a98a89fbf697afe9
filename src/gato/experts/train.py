"""Train one task's RL expert on a wall-clock budget, resumably, then keep and measure it (appendix F).

``train_expert`` runs stable-baselines3 with the task's :class:`~gato.experts.zoo.ExpertSpec`. Every
``checkpoint_every_s`` and on exit (budget spent, Ctrl-C, or an exception) it writes
``<out>/<task>/checkpoint.safetensors`` (policy, Adam state, normalization statistics, float32) and
``checkpoint.json`` (timesteps, elapsed seconds); a later call with the same ``out`` continues from there
until the *total* budget is spent. Then the expert is exported (:func:`gato.experts.policy.save_kept`) and
its card gets the mean return of ``eval_episodes`` episodes of the exported file against a random policy,
both on the task's Gato-facing env (full games, unclipped rewards).
"""

from __future__ import annotations

import dataclasses
import json
import platform
import time
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from gato.experts.policy import (
    KEPT_DIR,
    load_unique_state,
    save_kept,
    sb3_policy_kwargs,
    space_to_json,
    unique_state,
    write_card,
)
from gato.experts.zoo import ExpertSpec, get_spec

CKPT, CKPT_META = "checkpoint.safetensors", "checkpoint.json"


def make_training_env(spec: ExpertSpec, seed: int):
    """The vectorized env PPO trains on: the task's own env plus training-only wrappers."""
    from stable_baselines3.common.atari_wrappers import ClipRewardEnv, EpisodicLifeEnv
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecFrameStack, VecNormalize

    from gato.data import registry

    task = registry.get_task(spec.task)

    def one(i: int):
        def make():
            env = Monitor(task.make_env(seed=seed + i))  # inside the training wrappers: logs full-game returns
            if spec.atari_training_wrappers:
                env = ClipRewardEnv(EpisodicLifeEnv(env))
            return env

        return make

    venv = DummyVecEnv([one(i) for i in range(spec.n_envs)])
    if spec.frame_stack > 1:
        venv = VecFrameStack(venv, spec.frame_stack, channels_order="last")
    if spec.normalize_obs or spec.normalize_reward:
        venv = VecNormalize(
            venv,
            norm_obs=spec.normalize_obs,
            norm_reward=spec.normalize_reward,
            gamma=spec.hyperparameters.get("gamma", 0.99),
        )
    return venv


def _save_checkpoint(model, venv, run_dir: Path, elapsed: float) -> None:
    import torch
    from safetensors.torch import save_file

    tensors = {f"policy.{k}": v.detach().cpu().contiguous() for k, v in unique_state(model.policy).items()}
    opt = model.policy.optimizer.state_dict()
    for idx, st in opt["state"].items():
        for k, v in st.items():
            tensors[f"optim.{idx}.{k}"] = torch.as_tensor(v).detach().cpu().contiguous()
    norm = getattr(venv, "obs_rms", None)
    if norm is not None:
        tensors["obs_rms.mean"], tensors["obs_rms.var"] = torch.as_tensor(norm.mean), torch.as_tensor(norm.var)
        tensors["obs_rms.count"] = torch.tensor(float(norm.count), dtype=torch.float64)
    ret = getattr(venv, "ret_rms", None)
    if ret is not None and getattr(venv, "norm_reward", False):
        tensors["ret_rms.mean"], tensors["ret_rms.var"] = torch.as_tensor(ret.mean), torch.as_tensor(ret.var)
        tensors["ret_rms.count"] = torch.tensor(float(ret.count), dtype=torch.float64)
    meta = {
        "num_timesteps": int(model.num_timesteps),
        "elapsed_s": float(elapsed),
        "param_groups": [{k: v for k, v in g.items() if k != "params"} for g in opt["param_groups"]],
    }
    text = json.dumps(meta, indent=1, default=float)
    tmp = run_dir / (CKPT + ".tmp")
    save_file(tensors, str(tmp), metadata={"meta": text})  # one file: weights and counters replaced together
    tmp.replace(run_dir / CKPT)
    (run_dir / (CKPT_META + ".tmp")).write_text(text)  # a readable copy
    (run_dir / (CKPT_META + ".tmp")).replace(run_dir / CKPT_META)


def read_checkpoint_meta(run_dir: Path) -> dict:
    """Counters of the checkpoint in ``run_dir`` (from the safetensors file itself; older ones: the JSON copy)."""
    from safetensors import safe_open

    with safe_open(str(run_dir / CKPT), "pt") as f:
        md = f.metadata() or {}
    return json.loads(md["meta"]) if "meta" in md else json.loads((run_dir / CKPT_META).read_text())


def _load_checkpoint(model, venv, run_dir: Path) -> dict:
    from safetensors.torch import load_file

    t = load_file(str(run_dir / CKPT))
    meta = read_checkpoint_meta(run_dir)
    load_unique_state(model.policy, {k[7:]: v for k, v in t.items() if k.startswith("policy.")})
    opt = model.policy.optimizer.state_dict()
    for idx in opt["state"] or range(len(opt["param_groups"][0]["params"])):
        st = {k.split(".", 2)[2]: v for k, v in t.items() if k.startswith(f"optim.{idx}.")}
        if st:
            opt["state"][idx] = st
    model.policy.optimizer.load_state_dict(opt)
    for name in ("obs_rms", "ret_rms"):
        rms = getattr(venv, name, None)
        if rms is not None and f"{name}.mean" in t:
            rms.mean, rms.var = t[f"{name}.mean"].numpy(), t[f"{name}.var"].numpy()
            rms.count = float(t[f"{name}.count"])
    model.num_timesteps = int(meta["num_timesteps"])
    return meta


def train_expert(
    task: str,
    budget_minutes: float | None = None,
    out: str | Path = "runs/experts",
    keep: bool = True,
    seed: int = 0,
    eval_episodes: int = 20,
    checkpoint_every_s: float = 60.0,
    progress: bool = True,
    overrides: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Train (or resume) ``task``'s expert until ``budget_minutes`` of training wall time in total, export
    it to ``<out>/<task>/expert`` (and to the kept folder when ``keep``), measure it, and return its card.

    ``overrides`` replaces :class:`~gato.experts.zoo.ExpertSpec` fields (e.g. ``{"n_envs": 2}``) or, under
    ``"hyperparameters"``, single hyperparameters; the card records the spec actually used."""
    import stable_baselines3 as sb3
    import torch
    from stable_baselines3.common.callbacks import BaseCallback
    from tqdm.auto import tqdm

    from gato.experts.evaluate import evaluate_returns

    spec = get_spec(task)
    if overrides:
        hyper = {**spec.hyperparameters, **overrides.get("hyperparameters", {})}
        spec = dataclasses.replace(
            spec, **{k: v for k, v in overrides.items() if k != "hyperparameters"}, hyperparameters=hyper
        )
    budget_s = 60.0 * (spec.default_budget_minutes if budget_minutes is None else budget_minutes)
    if budget_s <= 0:
        raise ValueError(f"budget_minutes must be > 0, got {budget_minutes}")
    run_dir = Path(out) / task
    run_dir.mkdir(parents=True, exist_ok=True)
    resuming = (run_dir / CKPT).is_file()
    resumed_at = read_checkpoint_meta(run_dir)["num_timesteps"] if resuming else 0
    # A resumed run must not replay the first run's episode seeds and RNG streams: offset them by the steps done.
    venv = make_training_env(spec, seed + resumed_at)
    algo = getattr(sb3, spec.algorithm)
    model = algo(
        spec.policy,
        venv,
        seed=seed + resumed_at,
        device="cpu",
        verbose=0,
        policy_kwargs=sb3_policy_kwargs(spec.policy_kwargs),
        **spec.hyperparameters,
    )
    elapsed0 = 0.0
    if resuming:
        elapsed0 = float(_load_checkpoint(model, venv, run_dir)["elapsed_s"])
        print(
            f"[experts] resuming {task} at {model.num_timesteps} steps, {elapsed0 / 60:.1f} of "
            f"{budget_s / 60:.1f} min spent",
            flush=True,
        )
    start = time.monotonic()

    class Budget(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.bar = tqdm(
                total=round(budget_s),
                initial=round(min(elapsed0, budget_s)),
                unit="s",
                desc=f"train {task}",
                disable=not progress,
            )
            self.last_ckpt = time.monotonic()

        def _on_step(self) -> bool:
            return elapsed0 + time.monotonic() - start < budget_s

        def _on_rollout_end(self) -> None:
            now = time.monotonic()
            self.bar.n = round(min(elapsed0 + now - start, budget_s))
            rets = [e["r"] for e in self.model.ep_info_buffer]
            self.bar.set_postfix(steps=self.model.num_timesteps, ret=f"{np.mean(rets):.1f}" if rets else "-")
            self.bar.refresh()
            if now - self.last_ckpt >= checkpoint_every_s:
                _save_checkpoint(self.model, venv, run_dir, elapsed0 + now - start)
                self.last_ckpt = now

    cb = Budget()
    try:
        if elapsed0 < budget_s:
            model.learn(total_timesteps=10**12, callback=cb, reset_num_timesteps=False)
    except KeyboardInterrupt:  # keep what was learnt; an exception instead keeps the last periodic checkpoint
        _save_checkpoint(model, venv, run_dir, elapsed0 + time.monotonic() - start)
        raise
    finally:
        cb.bar.close()
    _save_checkpoint(model, venv, run_dir, elapsed0 + time.monotonic() - start)
    meta = read_checkpoint_meta(run_dir)
    train_returns = [float(e["r"]) for e in (model.ep_info_buffer or [])]

    obs_space = venv.observation_space
    if len(obs_space.shape) == 3 and obs_space.dtype == np.uint8:  # PPO fed it channel-first (VecTransposeImage)
        import gymnasium as gym

        h, w, c = obs_space.shape
        obs_space = gym.spaces.Box(0, 255, (c, h, w), np.uint8)
    card: dict[str, Any] = {
        "task": task,
        "spec": asdict(spec),
        "library": f"stable-baselines3 {sb3.__version__}, torch {torch.__version__}",
        "policy_observation_space": space_to_json(obs_space),
        "action_space": space_to_json(venv.action_space),
        "env_steps": int(meta["num_timesteps"]),
        "train_wall_s": round(float(meta["elapsed_s"]), 1),
        "train_threads": torch.get_num_threads(),
        "machine": f"{platform.machine()} {platform.processor() or ''}".strip(),
        "seed": seed,
        "train_return_last_100": float(np.mean(train_returns)) if train_returns else None,
        "weights_dtype": "float16",
    }
    export = run_dir / "expert"
    save_kept(model.policy, card, getattr(venv, "obs_rms", None), export)
    venv.close()
    ev = evaluate_returns(task, export, episodes=eval_episodes, progress=progress)
    card.update(ev)
    write_card(card, export)
    if keep:
        save_kept_copy(export, KEPT_DIR / task)
    return card


def save_kept_copy(src: Path, dst: Path) -> None:
    import shutil

    dst.mkdir(parents=True, exist_ok=True)
    for name in ("policy.safetensors", "card.json"):
        shutil.copyfile(src / name, dst / (name + ".tmp"))
        (dst / (name + ".tmp")).replace(dst / name)
