"""Which RL algorithm and hyperparameters train the expert of each task (paper appendix F: per-task experts).

Algorithms come from stable-baselines3; hyperparameters follow RL-Zoo (``rl-baselines3-zoo/hyperparams``)
with two changes forced by a wall-clock budget instead of a step budget: learning rate and clip range are
constant (RL-Zoo anneals them linearly over a known number of steps), and the Atari CNN runs under bf16
autocast (2.3× faster updates on AMX CPUs; the policy and value heads stay float32 so PPO's probability
ratios are exact).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

PPO_ATARI: dict[str, Any] = {
    "n_steps": 128,
    "n_epochs": 4,
    "batch_size": 256,
    "learning_rate": 2.5e-4,
    "clip_range": 0.1,
    "vf_coef": 0.5,
    "ent_coef": 0.01,
}
"""RL-Zoo ``ppo.yml`` ``atari`` entry (8 envs), with constant learning rate and clip range."""

PPO_MUJOCO: dict[str, Any] = {
    "n_steps": 512,
    "batch_size": 64,
    "n_epochs": 10,
    "learning_rate": 3e-4,
    "gamma": 0.99,
    "gae_lambda": 0.95,
    "clip_range": 0.2,
    "ent_coef": 0.0,
}
"""The PPO paper's MuJoCo settings (SB3 defaults; RL-Zoo's ``normalize: true``), 4 envs × 512 steps per update."""


@dataclass(frozen=True)
class ExpertSpec:
    """How one task's expert is trained. Every field is recorded in the expert's card."""

    task: str
    algorithm: str = "PPO"
    policy: str = "MlpPolicy"
    n_envs: int = 4
    hyperparameters: dict[str, Any] = field(default_factory=lambda: dict(PPO_MUJOCO))
    policy_kwargs: dict[str, Any] = field(default_factory=dict)
    normalize_obs: bool = False
    """VecNormalize observation statistics (RL-Zoo ``normalize``); kept with the expert and applied at act time."""
    normalize_reward: bool = False
    frame_stack: int = 1
    deterministic: bool = True
    """Act with the mode of the policy (continuous control) or sample from it (Atari, as RL-Zoo evaluates)."""
    atari_training_wrappers: bool = False
    """End-of-life episode ends and reward clipping during training only (Mnih et al. 2015)."""
    default_budget_minutes: float = 8.0


def _atari(game: str) -> ExpertSpec:
    return ExpertSpec(
        task=f"atari/{game}",
        policy="CnnPolicy",
        n_envs=8,
        hyperparameters=dict(PPO_ATARI),
        policy_kwargs={"features_extractor": "bf16_nature_cnn"},
        frame_stack=4,
        deterministic=False,
        atari_training_wrappers=True,
    )


def _mujoco(task: str, minutes: float) -> ExpertSpec:
    return ExpertSpec(
        task=task,
        normalize_obs=True,
        normalize_reward=True,
        policy_kwargs={"net_arch": [64, 64], "activation_fn": "tanh"},
        default_budget_minutes=minutes,
    )


def expert_specs() -> dict[str, ExpertSpec]:
    from gato.envs.atari import ATARI_GAMES
    from gato.envs.mujoco import DMC_TASKS, MUJOCO_TASKS

    minutes = {"InvertedPendulum-v5": 2.0, "Reacher-v5": 6.0, "cartpole-balance": 3.0, "point_mass-easy": 6.0}
    specs = [_atari(g) for g in ATARI_GAMES]
    specs += [_mujoco(f"mujoco/{g}", minutes.get(g, 8.0)) for g in MUJOCO_TASKS]
    specs += [_mujoco(f"dmc/{n}", minutes.get(n, 8.0)) for n in DMC_TASKS]
    return {s.task: s for s in specs}


def get_spec(task: str) -> ExpertSpec:
    specs = expert_specs()
    if task not in specs:
        raise ValueError(f"no expert recipe for task {task!r}; trainable tasks: {sorted(specs)}")
    return specs[task]
