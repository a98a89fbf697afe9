"""Episode store: Parquet shards of whole episodes plus ``card.json``, one directory per task (paper §3).

Layout::

    DIR/<task id, '/' -> '__'>/shard-00000.parquet, shard-00001.parquet, ..., card.json

One Parquet row is one episode (plain Arrow types, readable by ``pyarrow`` and Hugging Face ``datasets``):

* ``observations`` (non-Dict space) or ``observations.<key>`` per flattened Dict key (dotted as in
  :func:`gato.tokenizers.spec.flatten_dict`): ``list<T>`` for scalars, ``list<fixed_size_list<T, prod(shape)>>``
  for arrays (the per-step shape is in the field metadata ``gato.shape`` and in ``card.json``), ``list<string>``
  for text. Collected episodes keep the final observation (T + 1 rows); imported ones may have T.
* ``actions`` / ``actions.<key>``: the same, T rows; ``rewards``: ``list<double>``;
* ``episode_index`` (collection order, the order of the §3.1 filter window), ``seed``, ``length``,
  ``episode_return``, ``terminated``, ``truncated``, ``success`` (null when the task has no success signal).

Shards hold at most ``shard_episodes`` episodes / about ``shard_bytes`` bytes and are written to
``*.tmp`` then ``os.replace``d, so a killed writer leaves no half file. All episodes are stored; the §3.1
filter threshold lives in ``card.json["filter"]`` and :func:`load_episodes` applies it.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from dataclasses import dataclass, field
from importlib import metadata as importlib_metadata
from pathlib import Path

import gymnasium as gym
import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gato.data import filter as flt
from gato.data.layout import (  # noqa: F401  (re-exported: the store's names for its directory layout)
    CARD,
    card_field,
    data_dir_kind,
    find_task_dirs,
    read_card,
    shard_paths,
    task_dir_in,
    task_dir_name,
)
from gato.data.spaces import flat_spaces, leaf_dtype, space_from_json, space_to_json

SHARD_EPISODES = 64
SHARD_BYTES = 64 << 20
CARD_VERSION = 1
_SUMMARY = ["episode_index", "episode_return", "length", "success"]


@dataclass
class Episode:
    """One episode. ``observations`` / ``actions`` map flattened keys (``''`` for a non-Dict space) to arrays
    with a leading time dimension (lists of ``str`` for text)."""

    observations: dict
    actions: dict
    rewards: np.ndarray
    terminated: bool
    truncated: bool
    index: int
    seed: int | None = None
    success: bool | None = None

    @property
    def length(self) -> int:
        return int(len(self.rewards))

    @property
    def episode_return(self) -> float:
        return float(np.sum(np.asarray(self.rewards, np.float64)))

    def nbytes(self) -> int:
        n = 0
        for v in (*self.observations.values(), *self.actions.values()):
            n += v.nbytes if isinstance(v, np.ndarray) else sum(len(s) for s in v)
        return n + 8 * self.length


def versions() -> dict[str, str | None]:
    """Installed versions of the packages that shape the data."""
    out = {}
    for pkg in ("gato", "gymnasium", "minigrid", "metaworld", "mujoco", "numpy", "pyarrow"):
        try:
            out[pkg] = importlib_metadata.version(pkg)
        except importlib_metadata.PackageNotFoundError:
            out[pkg] = None
    return out


def json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serializable")


def atomic_write_bytes(path: Path, data: bytes) -> None:
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def write_card(task_dir: Path, card: dict) -> None:
    atomic_write_bytes(Path(task_dir) / CARD, json.dumps(card, indent=1, default=json_default).encode())


# ---- Arrow conversion ------------------------------------------------------------------------------------
def _column(values: list, space: gym.Space) -> tuple[pa.Array, dict]:
    """Per-episode arrays (time-major) -> one list column and its field metadata."""
    lengths = np.asarray([len(v) for v in values], np.int64)
    offsets = pa.array(np.concatenate([[0], np.cumsum(lengths)]).astype(np.int32))
    dtype = leaf_dtype(space)
    if dtype is None:
        flat = pa.array([str(s) for v in values for s in v], pa.string())
        return pa.ListArray.from_arrays(offsets, flat), {"gato.kind": "text"}
    shape = tuple(space.shape)
    arrs = [np.asarray(v, dtype).reshape(len(v), *shape) for v in values]
    flat = pa.array(np.concatenate([a.reshape(-1) for a in arrs]) if arrs else np.zeros(0, dtype))
    size = int(np.prod(shape, dtype=np.int64))
    inner = pa.FixedSizeListArray.from_arrays(flat, size) if shape else flat
    return pa.ListArray.from_arrays(offsets, inner), {"gato.shape": json.dumps(list(shape))}


def _split(col: pa.ChunkedArray, space: gym.Space) -> list:
    arr = col.combine_chunks() if isinstance(col, pa.ChunkedArray) else col
    offsets = arr.offsets.to_numpy()
    offsets = offsets - offsets[0]
    inner = arr.flatten()
    if leaf_dtype(space) is None:
        flat = inner.to_pylist()
        return [flat[a:b] for a, b in zip(offsets[:-1], offsets[1:])]
    shape = tuple(space.shape)
    if shape:
        inner = inner.flatten()
    flat = inner.to_numpy(zero_copy_only=False).astype(leaf_dtype(space), copy=False).reshape(-1, *shape)
    return [flat[a:b] for a, b in zip(offsets[:-1], offsets[1:])]


def _name(prefix: str, key: str) -> str:
    return f"{prefix}.{key}" if key else prefix


def episodes_to_table(episodes: list[Episode], observation_space: gym.Space, action_space: gym.Space) -> pa.Table:
    cols, fields = [], []
    for prefix, space, attr in (
        ("observations", observation_space, "observations"),
        ("actions", action_space, "actions"),
    ):
        for key, sub in flat_spaces(space).items():
            try:
                col, meta = _column([getattr(e, attr)[key] for e in episodes], sub)
            except KeyError:
                raise ValueError(f"episode is missing {attr} field {key or '<root>'!r}") from None
            cols.append(col)
            fields.append(pa.field(_name(prefix, key), col.type, metadata=meta))
    scalars = {
        "rewards": pa.ListArray.from_arrays(
            pa.array(np.concatenate([[0], np.cumsum([e.length for e in episodes])]).astype(np.int32)),
            pa.array(np.concatenate([np.asarray(e.rewards, np.float64) for e in episodes])),
        ),
        "episode_index": pa.array([e.index for e in episodes], pa.int64()),
        "seed": pa.array([e.seed for e in episodes], pa.int64()),
        "length": pa.array([e.length for e in episodes], pa.int64()),
        "episode_return": pa.array([e.episode_return for e in episodes], pa.float64()),
        "terminated": pa.array([bool(e.terminated) for e in episodes], pa.bool_()),
        "truncated": pa.array([bool(e.truncated) for e in episodes], pa.bool_()),
        "success": pa.array([e.success for e in episodes], pa.bool_()),
    }
    for name, col in scalars.items():
        cols.append(col)
        fields.append(pa.field(name, col.type))
    return pa.Table.from_arrays(cols, schema=pa.schema(fields, metadata={"gato.format": "episodes"}))


def table_to_episodes(table: pa.Table, observation_space: gym.Space, action_space: gym.Space) -> list[Episode]:
    parts = {}
    for prefix, space in (("observations", observation_space), ("actions", action_space)):
        for key, sub in flat_spaces(space).items():
            name = _name(prefix, key)
            if name not in table.column_names:
                raise ValueError(f"column {name!r} missing; columns: {table.column_names}")
            parts[(prefix, key)] = _split(table.column(name), sub)
    rewards = _split(table.column("rewards"), gym.spaces.Box(-np.inf, np.inf, (), np.float64))
    meta = {c: table.column(c).to_pylist() for c in ("episode_index", "seed", "terminated", "truncated", "success")}
    out = []
    for i in range(table.num_rows):
        obs = {k: v[i] for (p, k), v in parts.items() if p == "observations"}
        act = {k: v[i] for (p, k), v in parts.items() if p == "actions"}
        out.append(
            Episode(
                obs,
                act,
                rewards[i],
                meta["terminated"][i],
                meta["truncated"][i],
                meta["episode_index"][i],
                meta["seed"][i],
                meta["success"][i],
            )
        )
    return out


# ---- writing ----------------------------------------------------------------------------------------------
class EpisodeWriter:
    """Appends episodes to a task directory in atomic shards and keeps ``card.json`` current.

    Re-opening an existing directory resumes it: leftover ``*.tmp`` files are removed, stored episode
    indices are read back (:attr:`done`), and unreadable shards are renamed ``*.corrupt`` with a warning
    (their episodes count as missing). ``card_extra`` entries (collector, seeds, random returns, failures)
    are merged into every card written.
    """

    def __init__(
        self,
        task_dir,
        *,
        task_id: str,
        domain: str,
        observation_space: gym.Space,
        action_space: gym.Space,
        shard_episodes: int = SHARD_EPISODES,
        shard_bytes: int = SHARD_BYTES,
        filter_mode: str = "paper",
        filter_fraction: float = flt.FRACTION,
    ):
        if shard_episodes < 1 or shard_bytes < 1:
            raise ValueError(f"shard_episodes={shard_episodes} and shard_bytes={shard_bytes} must be >= 1")
        self.dir = Path(task_dir)
        self.dir.mkdir(parents=True, exist_ok=True)
        self.task_id, self.domain, self.fmt = task_id, domain, "episodes"
        self.observation_space, self.action_space = observation_space, action_space
        self.shard_episodes, self.shard_bytes = shard_episodes, shard_bytes
        self.filter_mode, self.filter_fraction = filter_mode, filter_fraction
        self.card_extra: dict = {}
        self._buffer: list[Episode] = []
        self._summary: dict[int, tuple[float, int, bool | None]] = {}
        for tmp in self.dir.glob("*.tmp"):
            tmp.unlink()
        if (self.dir / CARD).is_file():
            old = read_card(self.dir)
            for key, space in (("observation_space", observation_space), ("action_space", action_space)):
                if old.get(key) != space_to_json(space):
                    raise ValueError(f"{self.dir}: stored {key} differs from the task's; use a new --out directory")
            self.card_extra = {
                k: old[k]
                for k in ("collector", "seeds", "random", "expert_reference", "failures", "wall_time_s", "source")
                if k in old
            }
        for path in shard_paths(self.dir):
            try:
                t = pq.read_table(path, columns=_SUMMARY)
            except Exception as e:  # noqa: BLE001 - any unreadable shard is set aside
                warnings.warn(
                    f"{path.name}: unreadable shard set aside as .corrupt ({type(e).__name__}: {e})", stacklevel=2
                )
                os.replace(path, path.with_name(path.name + ".corrupt"))
                continue
            for i, r, n, s in zip(*(t.column(c).to_pylist() for c in _SUMMARY)):
                self._summary[int(i)] = (float(r), int(n), s)
        nums = [int(p.name.split("-")[1].split(".")[0]) for p in self.dir.glob("shard-*.parquet*")]
        self._next_shard = max(nums, default=-1) + 1
        self.write_card()  # a card exists before the first shard, so a killed writer leaves a loadable dir

    @property
    def done(self) -> set[int]:
        """Episode indices stored in shards (flushed) or buffered."""
        return set(self._summary) | {e.index for e in self._buffer}

    @property
    def num_stored(self) -> int:
        return len(self._summary)

    def add(self, ep: Episode) -> Path | None:
        if ep.index in self.done:
            raise ValueError(f"episode index {ep.index} already stored in {self.dir}")
        self._buffer.append(ep)
        if len(self._buffer) >= self.shard_episodes or sum(e.nbytes() for e in self._buffer) >= self.shard_bytes:
            return self.flush()
        return None

    def flush(self) -> Path | None:
        """Write buffered episodes as one shard (tmp + ``os.replace``) and refresh the card."""
        if not self._buffer:
            return None
        eps = sorted(self._buffer, key=lambda e: e.index)
        table = episodes_to_table(eps, self.observation_space, self.action_space)
        path = self.dir / f"shard-{self._next_shard:05d}.parquet"
        tmp = path.with_name(path.name + ".tmp")
        pq.write_table(table, tmp, compression="zstd")
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
        self._next_shard += 1
        for e in eps:
            self._summary[e.index] = (e.episode_return, e.length, e.success)
        self._buffer = []
        self.write_card()
        return path

    def card(self) -> dict:
        from gato.tokenizers.spec import TimestepSpec

        idx = sorted(self._summary)
        rets = np.asarray([self._summary[i][0] for i in idx], np.float64)
        succ = [self._summary[i][2] for i in idx if self._summary[i][2] is not None]
        rnd = self.card_extra.get("random") or {}
        ref = self.card_extra.get("expert_reference") or {}  # noise-injected episodes: the clean expert's return
        info = None
        if len(rets):
            info = flt.filter_info(
                rets, fraction=self.filter_fraction, mode=self.filter_mode, random_return=rnd.get("mean")
            )
        card = {
            "card_version": CARD_VERSION,
            "format": self.fmt,
            "task": self.task_id,
            "domain": self.domain,
            "observation_space": space_to_json(self.observation_space),
            "action_space": space_to_json(self.action_space),
            "timestep_spec": TimestepSpec(self.observation_space, self.action_space).to_dict(),
            "episodes": len(idx),
            "steps": int(sum(self._summary[i][1] for i in idx)),
            "shards": [p.name for p in shard_paths(self.dir)],
            "mean_return": float(rets.mean()) if len(rets) else None,
            "std_return": float(rets.std()) if len(rets) else None,
            "success_rate": float(np.mean(succ)) if succ else None,
            "expert_return": ref["mean"] if "mean" in ref else info["expert_return"] if info else None,
            "random_return": rnd.get("mean"),
            "filter": info,
            "updated": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        card.update(self.card_extra)
        return card

    def write_card(self) -> dict:
        card = self.card()
        write_card(self.dir, card)
        return card


# ---- reading ----------------------------------------------------------------------------------------------
@dataclass
class LoadedTask:
    """Episodes of one task dir. ``errors`` lists ``(file name, message)`` of shards that failed to load."""

    task_dir: Path
    card: dict
    observation_space: gym.Space
    action_space: gym.Space
    episodes: list[Episode]
    total: int
    errors: list[tuple[str, str]] = field(default_factory=list)


def shard_problem(path: Path, e: Exception) -> str:
    """One line naming an unreadable shard and what is wrong with it."""
    msg = str(e)
    if any(k in msg.lower() for k in ("magic bytes", "footer", "file size is")):
        size = path.stat().st_size if path.is_file() else 0
        return f"{path}: truncated or not a Parquet file ({size} bytes, no Parquet footer); delete it or collect again"
    return f"{path}: unreadable Parquet shard ({type(e).__name__}: {msg.splitlines()[0] if msg else ''})"


def read_shards(task_dir, read, *, warn: bool = True) -> tuple[list, list[tuple[str, str]]]:
    """``read(path)`` of every shard of ``task_dir``: ``(results, errors)``. A bad shard among good ones is a
    warning naming it (unless ``warn`` is False; the rest loads, ``errors`` holds ``(file name, message)``);
    a task dir whose every shard is unreadable raises ``ValueError`` naming them: nothing is left to load."""
    results, errors = [], []
    for path in shard_paths(task_dir):
        try:
            results.append(read(path))
        except Exception as e:  # noqa: BLE001 - reported, the rest still loads
            msg = shard_problem(path, e)
            errors.append((path.name, msg))
    if errors and not results:
        more = f" (and {len(errors) - 1} more unreadable shard(s))" if len(errors) > 1 else ""
        raise ValueError(errors[0][1] + more)
    for _, msg in errors if warn else ():
        warnings.warn(f"skipping a shard: {msg}", stacklevel=3)
    return results, errors


def load_episodes(task_dir, *, apply_filter: bool = True) -> LoadedTask:
    """Load every readable shard of ``task_dir`` (episodes sorted by index). With ``apply_filter`` only
    episodes reaching ``card["filter"]["threshold"]`` are kept (§3.1). Unreadable shards are handled by
    :func:`read_shards`: reported by path while the others load, an error when none can be read."""
    task_dir = Path(task_dir)
    card = read_card(task_dir)
    obs_space = space_from_json(card_field(card, "observation_space", task_dir))
    act_space = space_from_json(card_field(card, "action_space", task_dir))
    parts, errors = read_shards(task_dir, lambda path: table_to_episodes(pq.read_table(path), obs_space, act_space))
    episodes = sorted((e for part in parts for e in part), key=lambda e: e.index)
    total = len(episodes)
    thr = (card.get("filter") or {}).get("threshold")
    if apply_filter and thr is not None:
        keep = flt.keep_mask([e.episode_return for e in episodes], thr)
        episodes = [e for e, k in zip(episodes, keep) if k]
    return LoadedTask(task_dir, card, obs_space, act_space, episodes, total, errors)
