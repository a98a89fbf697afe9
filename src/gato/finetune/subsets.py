"""Cascading few-shot subsets of a task's episodes (paper appendix E, "Datasets").

"Instead of using all the data for a fine-tuning task, we discarded all but 2000 best episodes (leading to
the highest returns). [...] We randomly took 1000 episodes (out of 2000 preselected episodes), then a subset of
100 episodes from the selected episodes, then 10, 5, 3, and finally a single episode. We repeated this
procedure 3 times to obtain 3 series of cascading subsets for each task."

:func:`cascade` implements that rule on ``(episode_index, return)`` pairs: the ``preselect`` best episodes
by return (ties broken by the lower episode index), then each level a uniform draw without replacement from
the previous level, all from one generator seeded by ``seed``, so a series is a pure function of the
returns and the seed and ``N`` only picks a level of it. Levels larger than the preselected pool are left
out (a small dataset starts its cascade lower down) and :func:`subset_indices` names them in its error.

The §3.1 filter is not applied first: the preselection already keeps the best episodes, as the paper says.
:func:`write_subset` writes the chosen episodes as a task directory in the store format
(:class:`gato.data.store.EpisodeWriter`) whose card keeps the source task's expert and random returns (so
normalized scores stay those of the full task) and disables the filter (every few-shot episode is trained on).
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

from gato.data.spaces import space_from_json
from gato.data.store import (
    EpisodeWriter,
    read_card,
    shard_paths,
    table_to_episodes,
    task_dir_name,
    write_card,
)

PRESELECT = 2000
CASCADE = (1000, 100, 10, 5, 3, 1)
SEEDS = (0, 1, 2)
"""The three cascade series of appendix E."""
_SALT = 0xE5  # keeps cascade draws independent of other generators seeded with the same small seed


def preselect(indices, returns, k: int = PRESELECT) -> np.ndarray:
    """Episode indices of the ``k`` highest returns (ties: lower index first), best first."""
    idx = np.asarray(indices, np.int64).reshape(-1)
    ret = np.asarray(returns, np.float64).reshape(-1)
    if idx.shape != ret.shape:
        raise ValueError(f"indices ({idx.size}) and returns ({ret.size}) differ in length")
    if len(np.unique(idx)) != idx.size:
        raise ValueError("episode indices are not unique")
    if not np.all(np.isfinite(ret)):
        raise ValueError("returns contain NaN or inf")
    if k < 1:
        raise ValueError(f"preselect k must be >= 1, got {k}")
    order = np.lexsort((idx, -ret))  # primary: return descending; secondary: index ascending
    return idx[order[:k]]


def cascade(indices, returns, *, seed: int, sizes=CASCADE, preselect_k: int = PRESELECT) -> dict[int, np.ndarray]:
    """``{size: sorted episode indices}`` of one cascade series (module docstring); key ``preselect_k``
    (or the pool size, if smaller) holds the preselected pool. Each level is a subset of the previous one."""
    sizes = [int(s) for s in sizes]
    if any(s < 1 for s in sizes) or sizes != sorted(set(sizes), reverse=True):
        raise ValueError(f"cascade sizes must be distinct positive ints in decreasing order, got {sizes}")
    pool = preselect(indices, returns, preselect_k)
    rng = np.random.default_rng([int(seed), _SALT])
    out = {len(pool): np.sort(pool)}
    current = pool
    for s in sizes:
        if s > len(current):
            continue
        current = rng.choice(current, size=s, replace=False)
        out[s] = np.sort(current)
    return out


def subset_indices(indices, returns, size: int, *, seed: int, sizes=CASCADE, preselect_k: int = PRESELECT):
    """Episode indices of level ``size`` of cascade ``seed`` (``ValueError`` when the level does not exist)."""
    levels = cascade(indices, returns, seed=seed, sizes=sizes, preselect_k=preselect_k)
    if size not in sizes or size not in levels:
        have = sorted((s for s in levels if s in sizes), reverse=True)
        raise ValueError(
            f"no few-shot subset of {size} episodes: cascade sizes {list(sizes)} from a pool of {max(levels)} "
            f"episodes give {have}"
        )
    return levels[size]


def episode_returns(task_dir) -> tuple[np.ndarray, np.ndarray]:
    """``(episode_index, episode_return)`` of every stored episode of an episode task dir (summary columns only)."""
    task_dir = Path(task_dir)
    card = read_card(task_dir)
    if card.get("format", "episodes") != "episodes":
        raise ValueError(f"{task_dir}: format {card.get('format')!r} is not agent episodes; few-shot subsets need one")
    idx, ret = [], []
    for path in shard_paths(task_dir):
        t = pq.read_table(path, columns=["episode_index", "episode_return"])
        idx += t.column("episode_index").to_pylist()
        ret += t.column("episode_return").to_pylist()
    if not idx:
        raise ValueError(f"{task_dir}: no stored episodes")
    return np.asarray(idx, np.int64), np.asarray(ret, np.float64)


def write_subset(src_task_dir, out_root, episode_indices, *, extra: dict | None = None) -> Path:
    """Copy the episodes ``episode_indices`` of ``src_task_dir`` into ``out_root/<task dir name>`` (replaced
    if present) and return that task dir. The card keeps the source's returns; its filter keeps everything."""
    src = Path(src_task_dir)
    card = read_card(src)
    wanted = np.unique(np.asarray(episode_indices, np.int64))
    if wanted.size == 0:
        raise ValueError("write_subset: no episodes selected")
    obs_space, act_space = space_from_json(card["observation_space"]), space_from_json(card["action_space"])
    dst = Path(out_root) / task_dir_name(card["task"])
    if dst.resolve() == src.resolve():
        raise ValueError(f"write_subset: output {dst} is the source directory")
    shutil.rmtree(dst, ignore_errors=True)
    writer = EpisodeWriter(
        dst, task_id=card["task"], domain=card["domain"], observation_space=obs_space, action_space=act_space
    )
    writer.card_extra = {k: card[k] for k in ("collector", "seeds", "random", "source") if k in card}
    found: set[int] = set()
    for path in shard_paths(src):
        table = pq.read_table(path)
        mask = pc.is_in(table.column("episode_index"), value_set=pa.array(wanted))
        if not pc.any(mask).as_py():
            continue
        for ep in table_to_episodes(table.filter(mask), obs_space, act_space):
            writer.add(ep)
            found.add(int(ep.index))
    writer.flush()
    missing = sorted(set(wanted.tolist()) - found)
    if missing:
        shutil.rmtree(dst, ignore_errors=True)
        raise ValueError(f"{src}: episode indices {missing[:10]} not found (unreadable shard?)")
    out = writer.card()
    out.update(
        expert_return=card.get("expert_return"),
        random_return=card.get("random_return"),
        filter={
            "rule": "few-shot subset (appendix E): every episode is kept",
            "threshold": None,
            "source_filter": card.get("filter"),
        },
        finetune_subset={
            "source": str(src),
            "episodes": int(wanted.size),
            "episode_indices": wanted.tolist(),
            **(extra or {}),
        },
    )
    write_card(dst, out)
    return dst
