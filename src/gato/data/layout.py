"""Where a dataset lives on disk: task directory names, ``card.json``, shards, and what ``--data`` may name.

A dataset root (``gato collect --out DIR``) holds one directory per task, named by :func:`task_dir_name`,
each with a ``card.json`` (task metadata) and its ``shard-*.parquet`` files (:mod:`gato.data.store`).
Every command that takes ``--data`` (``gato train``, ``eval``, ``finetune``) accepts either a root or one
task's directory; :func:`data_dir_kind` tells them apart. Nothing here imports pyarrow or Gymnasium.
"""

from __future__ import annotations

import json
from pathlib import Path

CARD = "card.json"


def task_dir_name(task_id: str) -> str:
    """Directory name of a task: its id with ``/`` replaced by ``__``."""
    if not task_id or "__" in task_id or task_id.startswith("/"):
        raise ValueError(f"task id {task_id!r} cannot name a directory (empty, leading '/', or contains '__')")
    return task_id.replace("/", "__")


def read_card(task_dir) -> dict:
    """``card.json`` of a task dir; a missing, unparsable or non-object card raises naming the file."""
    path = Path(task_dir) / CARD
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no card.json (not a task directory)")
    try:
        card = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: not valid JSON ({e}); rewrite it or collect the task again") from None
    if not isinstance(card, dict):
        raise ValueError(f"{path}: holds a JSON {type(card).__name__}, expected an object of task metadata")
    return card


def card_field(card: dict, key: str, task_dir):
    """``card[key]``, or a ``ValueError`` naming the card file and the missing key."""
    if key not in card:
        raise ValueError(f"{Path(task_dir) / CARD}: no {key!r} entry (keys: {sorted(card)})")
    return card[key]


def data_dir_kind(path, flag: str = "--data") -> str:
    """``"task"`` for one task's directory (it holds ``card.json``), ``"root"`` for any other directory (a
    dataset root: ``gato collect --out``'s directory of task dirs). Every ``--data`` takes either."""
    p = Path(path)
    if (p / CARD).is_file():
        return "task"
    if not p.is_dir():
        raise FileNotFoundError(f"{flag} {p}: no such directory (pass a dataset directory or one task's directory)")
    return "root"


def find_task_dirs(paths, flag: str = "--data") -> list[Path]:
    """Task directories among ``paths``: each is a task dir (has ``card.json``) or a parent of task dirs."""
    out: list[Path] = []
    for p in map(Path, paths):
        if data_dir_kind(p, flag) == "task":
            out.append(p)
            continue
        kids = sorted(c for c in p.iterdir() if (c / CARD).is_file())
        if not kids:
            raise ValueError(f"{flag} {p}: neither a task directory ({CARD}) nor a parent of task directories")
        out += kids
    return out


def task_dir_in(data, task_id: str, flag: str = "--data") -> Path | None:
    """The directory of ``task_id`` in ``data`` (a dataset root or one task's directory, as
    :func:`data_dir_kind`), or None when ``data`` does not hold that task."""
    d = Path(data)
    if data_dir_kind(d, flag) == "task":
        return d if read_card(d).get("task") == task_id else None
    d = d / task_dir_name(task_id)
    return d if (d / CARD).is_file() else None


def shard_paths(task_dir) -> list[Path]:
    return sorted(Path(task_dir).glob("shard-*.parquet"))
