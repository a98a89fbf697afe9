"""Gymnasium spaces -> Gato tokenization spec; whole episodes tokenized at once (paper §2.1, appendix B).

Space rules (observations and actions):

* ``Dict``: fields by key in lexicographic order, nested keys joined with ``.``;
* ``Box`` of uint8, shape (H, W, C) with H, W >= 16 and C in {1, 3, 4}: image (observations only);
* other integer ``Box``, ``Discrete``, ``MultiDiscrete``, ``MultiBinary``: discrete values in [0, 1024)
  (``Discrete(start=s)`` is shifted by ``-s``); small uint8 grids such as BabyAI's 7x7x3 view are discrete;
* float ``Box``: continuous; observations are mu-law companded, actions are affinely mapped from their
  finite bounds to [-1, 1] (identity for [-1, 1]) and not companded;
* ``Text``: SentencePiece text (observations only).

A timestep is ``[obs fields..., '|', action tokens...]`` (appendix B). Local observation positions count the
timestep's observation tokens from 0; separator and action tokens share ``SHARED_POSITION``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import gymnasium as gym
import numpy as np

from gato.tokenizers import constants as C
from gato.tokenizers.images import patch_intervals, patchify_uint8, to_rgb
from gato.tokenizers.sequence import TokenSequence
from gato.tokenizers.values import detokenize_continuous, tokenize_continuous, tokenize_discrete

KINDS = {"text": C.KIND_TEXT, "image": C.KIND_IMAGE, "discrete": C.KIND_DISCRETE, "continuous": C.KIND_CONTINUOUS}


@dataclass(frozen=True)
class FieldSpec:
    key: str
    kind: str  # text | image | discrete | continuous
    shape: tuple[int, ...]
    compand: bool = False
    nvec: tuple[int, ...] | None = None  # discrete: number of values per element (row-major)
    start: tuple[int, ...] | None = None  # discrete: value of the first id per element
    low: tuple[float, ...] | None = None  # continuous actions: bounds mapped to [-1, 1]
    high: tuple[float, ...] | None = None

    @property
    def size(self) -> int:
        return int(np.prod(self.shape, dtype=np.int64))

    @property
    def num_patches(self) -> int:
        from gato.tokenizers.images import padded_size

        ph, pw = padded_size(self.shape[0], self.shape[1])
        return (ph // C.PATCH_SIZE) * (pw // C.PATCH_SIZE)


def _fields(space: gym.Space, key: str, *, action: bool) -> list[FieldSpec]:
    what = "action" if action else "observation"
    name = key or "<root>"
    if isinstance(space, gym.spaces.Dict):
        out = []
        for k in sorted(space.spaces):
            out += _fields(space.spaces[k], f"{key}.{k}" if key else k, action=action)
        return out
    if isinstance(space, gym.spaces.Discrete):
        return [FieldSpec(key, "discrete", (), nvec=(int(space.n),), start=(int(space.start),))]
    if isinstance(space, gym.spaces.MultiDiscrete):
        nvec = np.asarray(space.nvec).reshape(-1)
        start = np.asarray(getattr(space, "start", np.zeros_like(nvec))).reshape(-1)
        return [
            FieldSpec(key, "discrete", tuple(space.shape), nvec=tuple(map(int, nvec)), start=tuple(map(int, start)))
        ]
    if isinstance(space, gym.spaces.MultiBinary):
        shape = tuple(np.atleast_1d(space.n).tolist()) if np.ndim(space.n) else (int(space.n),)
        size = int(np.prod(shape))
        return [FieldSpec(key, "discrete", shape, nvec=(2,) * size, start=(0,) * size)]
    if isinstance(space, gym.spaces.Text):
        if action:
            raise ValueError(f"{what} field {name!r}: Text actions are not supported")
        return [FieldSpec(key, "text", ())]
    if isinstance(space, gym.spaces.Box):
        shape = tuple(space.shape)
        if np.issubdtype(space.dtype, np.floating):
            if not action:
                return [FieldSpec(key, "continuous", shape, compand=True)]
            low, high = space.low.reshape(-1).astype(float), space.high.reshape(-1).astype(float)
            if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(high > low)):
                raise ValueError(f"{what} field {name!r}: continuous actions need finite bounds low < high")
            return [FieldSpec(key, "continuous", shape, low=tuple(low), high=tuple(high))]
        if np.issubdtype(space.dtype, np.integer) or space.dtype == bool:
            is_img = (
                space.dtype == np.uint8
                and len(shape) == 3
                and shape[0] >= 16
                and shape[1] >= 16
                and shape[2] in (1, 3, 4)
            )
            if is_img:
                if action:
                    raise ValueError(f"{what} field {name!r}: image actions are not supported")
                return [FieldSpec(key, "image", shape)]
            low, high = space.low.reshape(-1).astype(np.int64), space.high.reshape(-1).astype(np.int64)
            if low.min() < 0 or high.max() >= C.DISCRETE_VOCAB:
                raise ValueError(
                    f"{what} field {name!r}: integer Box bounds [{low.min()}, {high.max()}] "
                    f"must lie in [0, {C.DISCRETE_VOCAB})"
                )
            return [FieldSpec(key, "discrete", shape, nvec=tuple(map(int, high + 1)), start=(0,) * len(low))]
    raise ValueError(f"{what} field {name!r}: unsupported space {space!r}")


def flatten_dict(x, prefix: str = "") -> dict:
    """Nested dicts -> ``{'a.b': value}``; a non-dict becomes ``{'': x}`` at the root."""
    if not isinstance(x, dict):
        return {prefix: x}
    out = {}
    for k, v in x.items():
        out.update(flatten_dict(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def unflatten_dict(flat: dict):
    """Inverse of :func:`flatten_dict`: dotted keys back to nested dicts, ``{'': x}`` back to ``x``."""
    if list(flat) == [""]:
        return flat[""]
    root: dict = {}
    for k, v in flat.items():
        node = root
        *parents, last = k.split(".")
        for p in parents:
            node = node.setdefault(p, {})
        node[last] = v
    return root


def _ragged_index(starts: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Flat indices ``starts[t] + arange(lengths[t])`` for all t, without a Python loop."""
    total = int(lengths.sum())
    offsets = np.repeat(starts - (np.cumsum(lengths) - lengths), lengths)
    return offsets + np.arange(total)


class TimestepSpec:
    """Tokenization of one task's observation and action spaces."""

    def __init__(self, observation_space: gym.Space, action_space: gym.Space):
        self.observation_space, self.action_space = observation_space, action_space
        self.obs_fields = _fields(observation_space, "", action=False)
        self.action_fields = _fields(action_space, "", action=True)
        self.num_action_tokens = sum(f.size for f in self.action_fields)
        self.has_text = any(f.kind == "text" for f in self.obs_fields)
        fixed = sum(f.num_patches if f.kind == "image" else f.size for f in self.obs_fields if f.kind != "text")
        if fixed > C.MAX_OBS_POSITION:
            raise ValueError(f"observation needs {fixed} tokens per timestep, more than {C.MAX_OBS_POSITION}")
        self.num_obs_tokens = fixed
        """Observation tokens per timestep, text fields excluded (their length varies)."""

    @property
    def tokens_per_timestep(self) -> int:
        """Observation (text excluded) + separator + action tokens: one timestep's length in the context."""
        return self.num_obs_tokens + 1 + self.num_action_tokens

    def to_dict(self) -> dict:
        return {"observation": [asdict(f) for f in self.obs_fields], "action": [asdict(f) for f in self.action_fields]}

    # ---- ranges ---------------------------------------------------------------------------------------
    def action_token_ranges(self) -> tuple[np.ndarray, np.ndarray]:
        """Valid id range [lo, hi) of each action token, shape (num_action_tokens,) each (deployment §2.4)."""
        lo, hi = [], []
        for f in self.action_fields:
            if f.kind == "continuous":
                lo += [C.CONTINUOUS_OFFSET] * f.size
                hi += [C.CONTINUOUS_OFFSET + C.CONTINUOUS_BINS] * f.size
            else:
                lo += [0] * f.size
                hi += list(np.broadcast_to(np.asarray(f.nvec), (f.size,)))
        return np.asarray(lo, np.int64), np.asarray(hi, np.int64)

    def action_kinds(self) -> np.ndarray:
        """Token kind (``KINDS``) of each action token, shape (num_action_tokens,)."""
        return np.concatenate([np.full(f.size, KINDS[f.kind], np.int64) for f in self.action_fields])

    # ---- tokenization ---------------------------------------------------------------------------------
    def _field_tokens(self, f: FieldSpec, values, t: int, text_tokenizer):
        """Tokens of one field for T timesteps: (flat tokens, lengths (T,), kind, uint8 patches or None)."""
        name = f.key or "<root>"
        if f.kind == "text":
            if text_tokenizer is None:
                raise ValueError(f"observation field {name!r} is text but no text tokenizer was given")
            vals = [str(v) for v in (values.tolist() if isinstance(values, np.ndarray) else list(values))]
            if len(vals) != t:
                raise ValueError(f"field {name!r}: {len(vals)} values for {t} timesteps")
            uniq, inv = np.unique(np.asarray(vals, dtype=object).astype(str), return_inverse=True)
            enc = text_tokenizer.encode_batch(list(uniq))
            lengths = np.asarray([len(enc[i]) for i in inv], np.int64)
            flat = np.concatenate([enc[i] for i in inv]) if t else np.zeros(0, np.int64)
            return flat, lengths, C.KIND_TEXT, None
        arr = np.asarray(values)
        if arr.shape[1:] != f.shape or arr.shape[0] != t:
            raise ValueError(f"field {name!r}: expected shape {(t, *f.shape)}, got {arr.shape}")
        if f.kind == "image":
            if arr.dtype != np.uint8:
                raise ValueError(f"field {name!r}: image must be uint8, got {arr.dtype}")
            patches = patchify_uint8(to_rgb(arr))  # (T, m, 16, 16, 3)
            m = patches.shape[1]
            return (
                np.zeros(t * m, np.int64),
                np.full(t, m, np.int64),
                C.KIND_IMAGE,
                patches.reshape(-1, *patches.shape[2:]),
            )
        if f.kind == "discrete":
            if f.start is not None and any(f.start):
                arr = arr.astype(np.int64) - np.asarray(f.start).reshape(f.shape)
            flat = tokenize_discrete(arr, key=name)
            return flat, np.full(t, f.size, np.int64), C.KIND_DISCRETE, None
        return tokenize_continuous(arr, compand=True, key=name), np.full(t, f.size, np.int64), C.KIND_CONTINUOUS, None

    def tokenize_actions(self, actions, t: int | None = None) -> np.ndarray:
        """Actions stacked over T timesteps -> (T, num_action_tokens) int64 ids."""
        flat = flatten_dict(actions)
        cols = []
        for f in self.action_fields:
            name = f.key or "<root>"
            if f.key not in flat:
                raise ValueError(f"action field {name!r} missing; got keys {sorted(flat)}")
            arr = np.asarray(flat[f.key])
            t = arr.shape[0] if t is None else t
            if arr.shape != (t, *f.shape):
                raise ValueError(f"action field {name!r}: expected shape {(t, *f.shape)}, got {arr.shape}")
            if f.kind == "continuous":
                lo, hi = np.asarray(f.low).reshape(f.shape), np.asarray(f.high).reshape(f.shape)
                scaled = 2.0 * (np.asarray(arr, np.float64) - lo) / (hi - lo) - 1.0
                cols.append(tokenize_continuous(scaled, compand=False, key=name).reshape(t, -1))
            else:
                shifted = np.asarray(arr).astype(np.int64) - np.asarray(f.start).reshape(f.shape)
                if np.any(shifted < 0):
                    raise ValueError(f"action field {name!r}: value outside the action space")
                tok = tokenize_discrete(shifted, key=name).reshape(t, -1)
                if np.any(tok < 0) or np.any(tok >= np.asarray(f.nvec)):
                    raise ValueError(f"action field {name!r}: value outside the action space")
                cols.append(tok)
        return np.concatenate(cols, axis=1) if cols else np.zeros((t or 0, 0), np.int64)

    def tokenize_episode(self, observations, actions=None, *, text_tokenizer=None) -> TokenSequence:
        """Tokenize T timesteps at once (vectorized over time; the Python loop runs over fields only).

        ``observations``: (nested) dict of arrays with leading dim T, or one array for a non-Dict space.
        ``actions``: the same for the action space with T (or T-1 is not allowed) rows; ``None`` tokenizes
        observations alone followed by the separator (deployment: the model then samples the action). If
        observations have one more row than actions (the final observation), that row is dropped.
        """
        flat_obs = flatten_dict(observations)
        missing = [f.key or "<root>" for f in self.obs_fields if f.key not in flat_obs]
        if missing:
            raise ValueError(
                f"observation fields {missing} missing; got keys {sorted(k or '<root>' for k in flat_obs)}"
            )
        t = len(flat_obs[self.obs_fields[0].key])
        act = None
        if actions is not None:
            act = self.tokenize_actions(actions)
            if t == act.shape[0] + 1:
                t -= 1
            elif t != act.shape[0]:
                raise ValueError(f"{t} observations for {act.shape[0]} actions")
        parts = [self._field_tokens(f, flat_obs[f.key][:t], t, text_tokenizer) for f in self.obs_fields]
        n_act = self.num_action_tokens if act is not None else 0
        obs_len = np.sum([p[1] for p in parts], axis=0) if parts else np.zeros(t, np.int64)
        if obs_len.size and obs_len.max() > C.MAX_OBS_POSITION:
            raise ValueError(f"a timestep has {obs_len.max()} observation tokens, more than {C.MAX_OBS_POSITION}")
        step_len = obs_len + 1 + n_act
        starts = np.cumsum(step_len) - step_len
        n = int(step_len.sum())
        seq = TokenSequence.from_tokens(np.zeros(n, np.int32), kind=C.KIND_SEPARATOR)
        seq.timestep[:] = np.repeat(np.arange(t, dtype=np.int32), step_len)
        offset = np.zeros(t, np.int64)
        patch_chunks, n_patches = [], 0
        for f, (tok, lengths, kind, patches) in zip(self.obs_fields, parts):
            idx = _ragged_index(starts + offset, lengths)
            seq.tokens[idx], seq.kind[idx] = tok, kind
            seq.obs_pos[idx] = idx - np.repeat(starts, lengths)
            seq.loss_mask[idx] = kind == C.KIND_TEXT  # textual observations are predicted (§2.2)
            if patches is not None:
                rows, cols = patch_intervals(f.shape[0], f.shape[1])
                seq.patch_rows[idx], seq.patch_cols[idx] = np.tile(rows, (t, 1)), np.tile(cols, (t, 1))
                seq.patch_index[idx] = n_patches + np.arange(len(idx))
                patch_chunks.append(patches)
                n_patches += len(idx)
            offset += lengths
        sep = starts + obs_len
        seq.tokens[sep] = C.SEPARATOR_ID
        if act is not None and n_act:
            idx = (sep[:, None] + 1 + np.arange(n_act)).reshape(-1)
            seq.tokens[idx] = act.reshape(-1)
            seq.kind[idx] = np.tile(self.action_kinds(), t)
            seq.is_action[idx] = seq.loss_mask[idx] = True
        if patch_chunks:
            seq.patches = np.concatenate(patch_chunks)
        return seq

    # ---- decoding -------------------------------------------------------------------------------------
    def decode_action(self, tokens):
        """Action tokens (A,) -> one action of the action space; (B, A) -> batched actions (leading B).

        Ids outside a dimension's valid range raise ``ValueError`` (sampling must respect
        :meth:`action_token_ranges`; nothing is clipped silently).
        """
        tok = np.asarray(tokens, np.int64)
        single = tok.ndim == 1
        tok = tok.reshape(-1, tok.shape[-1])
        if tok.shape[1] != self.num_action_tokens:
            raise ValueError(f"expected {self.num_action_tokens} action tokens, got {tok.shape[1]}")
        lo, hi = self.action_token_ranges()
        bad = (tok < lo) | (tok >= hi)
        if bad.any():
            b, j = np.argwhere(bad)[0]
            raise ValueError(f"action token {j} = {tok[b, j]} outside its valid range [{lo[j]}, {hi[j]})")
        out, col = {}, 0
        for f in self.action_fields:
            part = tok[:, col : col + f.size]
            col += f.size
            if f.kind == "continuous":
                lo_f, hi_f = np.asarray(f.low), np.asarray(f.high)
                unit = detokenize_continuous(part, compand=False)
                val = (lo_f + (unit + 1.0) * 0.5 * (hi_f - lo_f)).astype(np.float32)
                val = val.reshape(-1, *f.shape)
            else:
                val = (part + np.asarray(f.start)).reshape(-1, *f.shape).astype(np.int64)
            out[f.key] = val[0] if single else val
        return unflatten_dict(out)
