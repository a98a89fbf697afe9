"""Kept RL experts: a safetensors file of policy weights plus a JSON card, loaded without pickles.

A kept expert lives in ``<dir>/policy.safetensors`` (the stable-baselines3 policy's ``state_dict`` in
float16, plus VecNormalize observation statistics when the expert was trained with them) and
``<dir>/card.json`` (spec, spaces, training cost, measured returns). The policy object is rebuilt from the
card with stable-baselines3's own classes, so the weights load strictly (aliases of shared
layers excepted).

Experts kept in the repository live under :data:`KEPT_DIR` (``gato/assets/experts/<domain>/<name>``).
"""

from __future__ import annotations

import functools
import json
from collections import deque
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

KEPT_DIR = Path(__file__).resolve().parents[1] / "assets" / "experts"
WEIGHTS, CARD = "policy.safetensors", "card.json"
CLIP_OBS, NORM_EPS = 10.0, 1e-8
"""VecNormalize defaults (``clip_obs``, ``epsilon``), applied identically at act time."""


def kept_dir(task: str) -> Path:
    return KEPT_DIR / task


def kept_expert_factory(task: str, privileged: bool = False):
    """A ``make_expert`` for :class:`~gato.envs.base.Task`, or None when no expert for ``task`` is kept."""
    d = kept_dir(task)
    if not (d / WEIGHTS).is_file() or not (d / CARD).is_file():
        return None
    return functools.partial(KeptExpert, d, privileged)


@functools.cache
def bf16_nature_cnn_class():
    """SB3's NatureCNN under bf16 autocast on a CPU that runs bf16 natively (AMX or AVX512-BF16; elsewhere bf16 is
    emulated and ~10x slower, so it runs in fp32), returning float32 features (see :mod:`gato.experts.zoo`);
    built on first use so that importing this module does not import torch."""
    import torch
    from stable_baselines3.common.torch_layers import NatureCNN

    from gato.utils.precision import resolve_precision

    native_bf16 = resolve_precision("auto", "cpu")[0] == "bf16"

    class BF16NatureCNN(NatureCNN):
        def forward(self, observations: torch.Tensor) -> torch.Tensor:
            if observations.device.type != "cpu" or not native_bf16:
                return super().forward(observations)
            with torch.autocast("cpu", dtype=torch.bfloat16):
                return super().forward(observations).float()

    return BF16NatureCNN


def sb3_policy_kwargs(kwargs: dict[str, Any]) -> dict[str, Any]:
    """JSON-friendly policy kwargs (as in the card) → stable-baselines3 objects."""
    import torch.nn as nn

    out = dict(kwargs)
    if "activation_fn" in out:
        acts = {"tanh": nn.Tanh, "relu": nn.ReLU}
        if out["activation_fn"] not in acts:
            raise ValueError(f"policy_kwargs.activation_fn={out['activation_fn']!r}; allowed: {sorted(acts)}")
        out["activation_fn"] = acts[out["activation_fn"]]
    if out.pop("features_extractor", None) == "bf16_nature_cnn":
        out["features_extractor_class"] = bf16_nature_cnn_class()
    return out


def space_to_json(space: gym.Space) -> dict:
    if isinstance(space, gym.spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n)}
    if isinstance(space, gym.spaces.Box):
        image = space.dtype == np.uint8
        finite = not image and bool(np.isfinite(space.low).all() and np.isfinite(space.high).all())
        return {
            "type": "Box",
            "shape": list(space.shape),
            "dtype": "uint8" if image else "float32",
            "low": space.low.tolist() if finite else None,
            "high": space.high.tolist() if finite else None,
        }
    raise ValueError(f"unsupported space {space}")


def space_from_json(d: dict) -> gym.Space:
    if d["type"] == "Discrete":
        return gym.spaces.Discrete(d["n"])
    shape = tuple(d["shape"])
    if d["dtype"] == "uint8":
        return gym.spaces.Box(0, 255, shape, np.uint8)
    low = np.array(d["low"], np.float32) if d["low"] is not None else np.full(shape, -np.inf, np.float32)
    high = np.array(d["high"], np.float32) if d["high"] is not None else np.full(shape, np.inf, np.float32)
    return gym.spaces.Box(low, high, shape, np.float32)


def build_policy(card: dict):
    """An untrained stable-baselines3 policy with the architecture the card describes."""
    from stable_baselines3.common.policies import ActorCriticCnnPolicy, ActorCriticPolicy

    spec = card["spec"]
    cls = {"CnnPolicy": ActorCriticCnnPolicy, "MlpPolicy": ActorCriticPolicy}[spec["policy"]]
    obs_space, act_space = space_from_json(card["policy_observation_space"]), space_from_json(card["action_space"])
    return cls(obs_space, act_space, lambda _: 0.0, **sb3_policy_kwargs(spec["policy_kwargs"]))


def unique_state(module) -> dict:
    """``state_dict`` without aliases: the shared features extractor appears under three names in SB3."""
    out, seen = {}, set()
    for k, v in module.state_dict().items():
        if v.data_ptr() in seen:
            continue
        seen.add(v.data_ptr())
        out[k] = v
    return out


def load_unique_state(module, state: dict) -> None:
    """Inverse of :func:`unique_state`: strict, except for names that alias a loaded tensor."""
    expected_missing = set(module.state_dict()) - set(unique_state(module))
    res = module.load_state_dict(state, strict=False)
    if set(res.missing_keys) != expected_missing or res.unexpected_keys:
        raise ValueError(
            f"state does not match the policy: missing {sorted(set(res.missing_keys) - expected_missing)}"
            f", unexpected {res.unexpected_keys}"
        )


def save_kept(policy, card: dict, obs_rms: Any | None, out_dir: Path) -> None:
    """Write ``policy.safetensors`` (float16 weights, float64 normalization stats) and ``card.json`` atomically."""
    from safetensors.torch import save_file

    out_dir.mkdir(parents=True, exist_ok=True)
    tensors = {f"policy.{k}": v.detach().to("cpu").half().contiguous() for k, v in unique_state(policy).items()}
    if obs_rms is not None:
        import torch

        tensors["obs_rms.mean"] = torch.as_tensor(np.asarray(obs_rms.mean, np.float64))
        tensors["obs_rms.var"] = torch.as_tensor(np.asarray(obs_rms.var, np.float64))
    tmp = out_dir / (WEIGHTS + ".tmp")
    save_file(tensors, str(tmp))
    tmp.replace(out_dir / WEIGHTS)
    write_card(card, out_dir)


def write_card(card: dict, out_dir: Path) -> None:
    tmp = out_dir / (CARD + ".tmp")
    tmp.write_text(json.dumps(card, indent=1) + "\n")
    tmp.replace(out_dir / CARD)


def _load(path: str) -> tuple[dict, Any, np.ndarray | None, np.ndarray | None]:
    """Card, policy and normalization statistics of a kept expert, cached per file version (a retrain in the same
    process reloads)."""
    d = Path(path)
    st = (d / WEIGHTS).stat()
    return _load_version(str(d), st.st_mtime_ns, st.st_size)


@functools.cache
def _load_version(path: str, mtime_ns: int, size: int) -> tuple[dict, Any, np.ndarray | None, np.ndarray | None]:
    from safetensors.torch import load_file

    d = Path(path)
    card = json.loads((d / CARD).read_text())
    tensors = load_file(str(d / WEIGHTS))
    policy = build_policy(card)
    state = {k[len("policy.") :]: v.float() for k, v in tensors.items() if k.startswith("policy.")}
    load_unique_state(policy, state)
    policy.set_training_mode(False)
    mean = tensors["obs_rms.mean"].numpy() if "obs_rms.mean" in tensors else None
    var = tensors["obs_rms.var"].numpy() if "obs_rms.var" in tensors else None
    return card, policy, mean, var


class KeptExpert:
    """A kept expert with the :class:`~gato.envs.base.Expert` API, and ``act_batch`` for many envs at once.

    Observations are those of the task's Gato-facing env; the expert adds what it was trained with: the last
    ``frame_stack`` frames (zeros before the first, as VecFrameStack, and again after a lost life, where training's
    EpisodicLifeEnv ended an episode), VecNormalize statistics, and, when ``privileged``, the simulator state
    (``env.unwrapped.state``) instead of the observation (pixel tasks).

    Sampling (stochastic experts) uses ``seed``; without one, each ``reset`` draws the stream from the env's own
    seeded generator, so an episode collected with ``reset(seed=s)`` is reproducible.
    """

    def __init__(self, path: str | Path, privileged: bool = False, seed: int | None = None, slots: int = 1):
        self.card, self.policy, self._mean, self._var = _load(str(Path(path).resolve()))
        spec = self.card["spec"]
        self.frame_stack, self.deterministic = int(spec["frame_stack"]), bool(spec["deterministic"])
        self.privileged = privileged
        self.action_space = space_from_json(self.card["action_space"])
        self._seeded = seed is not None
        self._rng = np.random.default_rng(seed)
        self._track_lives = bool(spec.get("atari_training_wrappers", False))
        self._envs: list[gym.Env | None] = [None] * slots
        self._lives = [0] * slots
        self._frames: list[deque] = [deque(maxlen=self.frame_stack) for _ in range(slots)]

    def reset(self, env: gym.Env, obs: Any, info: dict, slot: int = 0) -> None:
        self._envs[slot] = env
        if not self._seeded and not self.deterministic:  # a deterministic expert leaves the env's stream alone
            self._rng = np.random.default_rng(int(env.unwrapped.np_random.integers(2**63)))
        if self._track_lives:
            self._lives[slot] = int(env.unwrapped.ale.lives())
        self._clear_frames(slot, obs)

    def _clear_frames(self, slot: int, obs: Any) -> None:
        frames = self._frames[slot]
        frames.clear()
        if self.frame_stack > 1:
            frames.extend(np.zeros_like(obs) for _ in range(self.frame_stack))

    def act(self, obs: Any) -> Any:
        return self.act_batch([obs], [0])[0]

    def _policy_obs(self, obs: Any, slot: int) -> np.ndarray:
        if self.privileged:
            env = self._envs[slot]
            if env is None:
                raise ValueError("KeptExpert.act called before reset (a privileged expert reads the env)")
            obs = env.unwrapped.state
        if self._track_lives and self._envs[slot] is not None:
            lives = int(self._envs[slot].unwrapped.ale.lives())
            if lives < self._lives[slot]:
                self._clear_frames(slot, obs)
            self._lives[slot] = lives
        if self.frame_stack > 1:
            self._frames[slot].append(np.asarray(obs))
            x = np.concatenate(list(self._frames[slot]), axis=-1)  # (H, W, stack), newest last
            return np.transpose(x, (2, 0, 1))  # channel-first, as VecTransposeImage fed the policy
        x = np.asarray(obs, np.float64)  # VecNormalize normalizes in float64; the policy casts to float32
        if self._mean is not None:
            x = np.clip((x - self._mean) / np.sqrt(self._var + NORM_EPS), -CLIP_OBS, CLIP_OBS)
        return x.astype(np.float32)

    def act_batch(self, observations: list[Any], slots: list[int]) -> list[Any]:
        import torch

        x = np.stack([self._policy_obs(o, s) for o, s in zip(observations, slots)])
        with torch.no_grad():
            dist = self.policy.get_distribution(self.policy.obs_to_tensor(x)[0])
            if isinstance(self.action_space, gym.spaces.Discrete):
                probs = dist.distribution.probs.double().numpy()
                if self.deterministic:
                    return [int(a) for a in probs.argmax(-1)]
                return [int(self._rng.choice(len(p), p=p / p.sum())) for p in probs]
            a = dist.mode() if self.deterministic else dist.sample()
            return list(np.clip(a.numpy().astype(np.float32), -1.0, 1.0))
