"""Import existing offline datasets into the episode store (:mod:`gato.data.store`).

* **Minari** (``import_minari``): a dataset directory holding ``data/metadata.json`` and
  ``data/main_data.hdf5`` (or those two files directly). The HDF5 file has one group ``episode_<id>`` per
  episode with ``observations`` (T+1 rows; a group per ``Dict`` key, ``_index_<i>`` per ``Tuple`` element,
  UTF-8 strings for ``Text``), ``actions`` (T), ``rewards``, ``terminations``, ``truncations`` and optional
  ``infos``; the spaces come from ``metadata.json`` (Minari's JSON serialization). ``Tuple`` spaces become
  ``Dict`` spaces keyed ``"00"``, ``"01"``, ... (the Gato spec tokenizes ``Dict`` fields in key order).
  ``infos/success`` (if present) gives per-episode success. Needs ``h5py``.
* **JAT** (``import_jat``): Parquet files of the Hugging Face JAT dataset layout, one row per episode, with
  any of ``continuous_observations`` (list<list<float>>), ``discrete_observations`` (list<list<int>>),
  ``image_observations`` (list of HF ``Image`` structs ``{bytes, path}`` holding PNG/JPEG bytes),
  ``text_observations`` (list<string>), one of ``continuous_actions`` (list<list<float>>) /
  ``discrete_actions`` (list<int>), and ``rewards`` (list<float>); observations and actions both have T rows.
  JAT stores no spaces, so they are inferred: continuous observations ``Box(-inf, inf)``; discrete ones
  ``Box(0, max seen)``; images ``Box(0, 255, (H, W, C), uint8)``; text ``Text`` over the characters seen;
  discrete actions ``Discrete(num_actions or max seen + 1)``; continuous actions ``Box(action_low,
  action_high)``, by default ``[-1, 1]`` when every action lies inside it, else the per-dimension min/max seen
  (with a warning). Episodes are marked terminated (JAT does not record truncation).

Both write a normal task dir (shards, ``card.json`` with the §3.1 filter) and refuse a directory that already
holds shards.
"""

from __future__ import annotations

import io
import json
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np

from gato.data.spaces import flat_spaces, space_from_json
from gato.data.store import Episode, EpisodeWriter, shard_paths, task_dir_name, versions

JAT_OBS = ("continuous", "discrete", "image", "text")


def _writer(out, task_id: str, domain: str | None, obs_space, act_space, source: dict, **kw) -> EpisodeWriter:
    from gato.tokenizers.spec import TimestepSpec

    TimestepSpec(obs_space, act_space)  # fail before writing anything if the spaces cannot be tokenized
    task_dir = Path(out) / task_dir_name(task_id)
    if shard_paths(task_dir):
        raise ValueError(f"{task_dir} already holds shards; delete it or import into another --out")
    w = EpisodeWriter(
        task_dir,
        task_id=task_id,
        domain=domain or task_id.split("/")[0],
        observation_space=obs_space,
        action_space=act_space,
        **kw,
    )
    w.card_extra.update(
        source=source, collector={"name": f"gato.data.importers.{source['format']}", "versions": versions()}
    )
    return w


# ---- Minari -----------------------------------------------------------------------------------------------
def _tuple_to_dict(space: gym.Space) -> gym.Space:
    if isinstance(space, gym.spaces.Tuple):
        return gym.spaces.Dict({f"{i:02d}": _tuple_to_dict(s) for i, s in enumerate(space.spaces)})
    if isinstance(space, gym.spaces.Dict):
        return gym.spaces.Dict({k: _tuple_to_dict(s) for k, s in space.spaces.items()})
    return space


def _read_h5(node, space: gym.Space, prefix: str = "") -> dict:
    """HDF5 episode node -> flat ``{dotted key: array or list[str]}`` following ``space`` (Tuples as Dicts)."""
    if isinstance(space, gym.spaces.Dict):
        out = {}
        for k, s in space.spaces.items():
            name = f"_index_{int(k)}" if k not in node and k.isdigit() else k  # Tuple element
            if name not in node:
                raise ValueError(f"{node.name}: missing key {k!r}; has {list(node.keys())}")
            out.update(_read_h5(node[name], s, f"{prefix}.{k}" if prefix else k))
        return out
    data = node[()]
    if isinstance(space, gym.spaces.Text):
        return {prefix: [v.decode("utf-8") if isinstance(v, bytes) else str(v) for v in data]}
    return {prefix: np.asarray(data)}


def import_minari(path, out, *, task_id: str | None = None, domain: str | None = None, **writer_kw) -> dict:
    """Import a Minari HDF5 dataset directory; returns the written card."""
    try:
        import h5py
    except ImportError as e:
        raise ImportError("importing Minari datasets needs h5py (pip install h5py)") from e
    root = Path(path)
    data_dir = root / "data" if (root / "data" / "metadata.json").is_file() else root
    meta_path, h5_path = data_dir / "metadata.json", data_dir / "main_data.hdf5"
    if not meta_path.is_file() or not h5_path.is_file():
        raise ValueError(f"{root}: expected metadata.json and main_data.hdf5 (in {root} or {root / 'data'})")
    meta = json.loads(meta_path.read_text())
    if meta.get("data_format", "hdf5") != "hdf5":
        raise ValueError(f"{root}: Minari data_format {meta.get('data_format')!r}; only 'hdf5' is supported")
    spaces = {}
    for key in ("observation_space", "action_space"):
        if key not in meta:
            raise ValueError(f"{meta_path}: no {key!r} (datasets that only store env_spec are not supported)")
        raw = meta[key]
        spaces[key] = _tuple_to_dict(space_from_json(json.loads(raw) if isinstance(raw, str) else raw))
    obs_space, act_space = spaces["observation_space"], spaces["action_space"]
    dataset_id = meta.get("dataset_id", root.name)
    task_id = task_id or f"minari/{dataset_id.replace('/', '-')}"
    source = {
        "format": "minari",
        "path": str(root.resolve()),
        "dataset_id": dataset_id,
        "minari_version": meta.get("minari_version"),
        "total_episodes": meta.get("total_episodes"),
    }
    w = _writer(out, task_id, domain, obs_space, act_space, source, **writer_kw)
    with h5py.File(h5_path, "r") as f:
        names = sorted((k for k in f.keys() if k.startswith("episode_")), key=lambda k: int(k.split("_")[1]))
        if not names:
            raise ValueError(f"{h5_path}: no episode_<id> groups")
        for name in names:
            g = f[name]
            rewards = np.asarray(g["rewards"][()], np.float64).reshape(-1)
            term, trunc = np.asarray(g["terminations"][()]), np.asarray(g["truncations"][()])
            success = None
            if "infos" in g and isinstance(g["infos"], h5py.Group) and "success" in g["infos"]:
                success = bool(np.any(g["infos"]["success"][()]))
            seed = g.attrs.get("seed")
            w.add(
                Episode(
                    _read_h5(g["observations"], obs_space),
                    _read_h5(g["actions"], act_space),
                    rewards,
                    bool(term[-1]) if term.size else False,
                    bool(trunc[-1]) if trunc.size else False,
                    int(name.split("_")[1]),
                    None if seed is None else int(seed),
                    success,
                )
            )
    w.flush()
    return w.write_card()


# ---- JAT --------------------------------------------------------------------------------------------------
def _decode_image(v) -> np.ndarray:
    from PIL import Image

    if isinstance(v, dict):
        if v.get("bytes") is None:
            raise ValueError(f"image struct without bytes (path={v.get('path')!r}); only embedded images are supported")
        img = np.asarray(Image.open(io.BytesIO(v["bytes"])))
    else:
        img = np.asarray(v, np.uint8)
        img = img.transpose(1, 2, 0) if img.ndim == 3 and img.shape[0] in (1, 3, 4) and img.shape[2] > 4 else img
    return img[..., None] if img.ndim == 2 else img.astype(np.uint8)


def _jat_rows(files: list[Path]):
    import pyarrow.parquet as pq

    for path in files:
        table = pq.read_table(path)
        cols = set(table.column_names)
        if "rewards" not in cols:
            raise ValueError(f"{path}: no 'rewards' column; not a JAT agent dataset (columns: {sorted(cols)})")
        for row in table.to_pylist():
            yield path, row


def _jat_episode(row: dict, index: int) -> tuple[dict, dict, np.ndarray]:
    obs = {}
    for k in JAT_OBS:
        v = row.get(f"{k}_observations")
        if v is None:
            continue
        if k == "image":
            obs[k] = np.stack([_decode_image(x) for x in v])
        elif k == "text":
            obs[k] = [str(x) for x in v]
        else:
            obs[k] = np.asarray(v, np.float32 if k == "continuous" else np.int64)
    acts = {}
    if row.get("continuous_actions") is not None:
        acts["continuous"] = np.asarray(row["continuous_actions"], np.float32)
    if row.get("discrete_actions") is not None:
        acts["discrete"] = np.asarray(row["discrete_actions"], np.int64)
    if len(acts) != 1:
        raise ValueError(f"episode {index}: expected exactly one of continuous_actions / discrete_actions")
    return obs, acts, np.asarray(row["rewards"], np.float64)


def _infer_spaces(eps, num_actions, action_low, action_high) -> tuple[gym.Space, gym.Space]:
    obs0, act0, _ = eps[0]
    sub = {}
    for k in obs0:
        if k == "text":
            chars = "".join(sorted({c for o, _, _ in eps for s in o[k] for c in s})) or " "
            sub[k] = gym.spaces.Text(max(len(s) for o, _, _ in eps for s in o[k]) or 1, min_length=0, charset=chars)
        elif k == "image":
            sub[k] = gym.spaces.Box(0, 255, obs0[k].shape[1:], np.uint8)
        elif k == "continuous":
            sub[k] = gym.spaces.Box(-np.inf, np.inf, obs0[k].shape[1:], np.float32)
        else:
            hi = np.max(np.stack([o[k].max(axis=0) for o, _, _ in eps]), axis=0)
            sub[k] = gym.spaces.Box(0, np.maximum(hi, 1).astype(np.int64), obs0[k].shape[1:], np.int64)
    if "discrete" in act0:
        seen = (int(min(a["discrete"].min() for _, a, _ in eps)), int(max(a["discrete"].max() for _, a, _ in eps)))
        if seen[0] < 0:
            raise ValueError(f"JAT discrete actions must be >= 0, found {seen[0]}")
        if num_actions is not None and not num_actions > seen[1]:
            raise ValueError(
                f"--num-actions {num_actions}: the data holds action {seen[1]}, so it must be >= {seen[1] + 1}"
            )
        act = gym.spaces.Discrete(num_actions or seen[1] + 1)
    else:
        allv = np.concatenate([a["continuous"] for _, a, _ in eps])
        given = {"--action-low": action_low, "--action-high": action_high}
        given = " ".join(f"{k} {v}" for k, v in given.items() if v is not None)
        if allv.min() >= -1 and allv.max() <= 1:  # a side not given: [-1, 1] when the data fits
            auto_low, auto_high = np.float32(-1.0), np.float32(1.0)
        else:
            auto_low, auto_high = allv.min(axis=0), np.maximum(allv.max(axis=0), allv.min(axis=0) + 1e-6)
            if action_low is None or action_high is None:
                warnings.warn(
                    "JAT continuous actions leave [-1, 1]; using per-dimension min/max as bounds", stacklevel=3
                )
        shape = act0["continuous"].shape[1:]
        low = np.broadcast_to(np.float32(auto_low if action_low is None else action_low), shape)
        high = np.broadcast_to(np.float32(auto_high if action_high is None else action_high), shape)
        if not np.all(low < high):
            raise ValueError(f"{given}: the low bound must be below the high bound in every dimension")
        if (allv < low - 1e-6).any() or (allv > high + 1e-6).any():
            raise ValueError(
                f"actions in the data span [{allv.min():.4g}, {allv.max():.4g}], outside the bounds set by {given}: "
                "the bounds must contain every action (they set the tokenizer's range)"
            )
        act = gym.spaces.Box(low.astype(np.float32), high.astype(np.float32), shape, np.float32)
    return gym.spaces.Dict(sub), act


def import_jat(
    path,
    out,
    *,
    task_id: str | None = None,
    domain: str | None = None,
    split: str = "train",
    num_actions: int | None = None,
    action_low=None,
    action_high=None,
    **writer_kw,
) -> dict:
    """Import JAT-layout Parquet files (a file, or a directory of ``<split>-*.parquet``); returns the card.

    The default task id of ``DIR/babyai-go-to/`` is ``babyai/jat-go-to`` (domain ``babyai``).
    """
    p = Path(path)
    files = [p] if p.is_file() else sorted(p.glob(f"{split}-*.parquet")) or sorted(p.glob("*.parquet"))
    if not files:
        raise ValueError(f"{p}: no Parquet files")
    name = (p.parent if p.is_file() else p).name
    prefix, _, rest = name.partition("-")
    task_id = task_id or f"{prefix}/jat-{rest or prefix}"
    # Spaces are inferred from all episodes, so rows are decoded once and kept until written.
    eps = [_jat_episode(row, i) for i, (_, row) in enumerate(_jat_rows(files))]
    if not eps:
        raise ValueError(f"{p}: no episodes")
    obs_space, act_space = _infer_spaces(eps, num_actions, action_low, action_high)
    keys = set(flat_spaces(obs_space))
    source = {"format": "jat", "path": str(p.resolve()), "files": [f.name for f in files], "episodes": len(eps)}
    w = _writer(out, task_id, domain, obs_space, act_space, source, **writer_kw)
    for i, (obs, acts, rew) in enumerate(eps):
        if set(obs) != keys:
            raise ValueError(f"episode {i}: observation fields {sorted(obs)} differ from the first's {sorted(keys)}")
        w.add(Episode(obs, {"": next(iter(acts.values()))}, rew, True, False, i))  # the action space is not a Dict
    w.flush()
    return w.write_card()
