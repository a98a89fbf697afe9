"""Parquet stores for the non-episode datasets: text documents and (image, text) examples (paper §3.2).

Same conventions as the episode store (:mod:`gato.data.store`): one directory per task named by
:func:`~gato.data.store.task_dir_name` (``text/shakespeare`` -> ``text__shakespeare``), a ``card.json`` and
Parquet shards written atomically. Splits are separate files so nothing reads held-out rows by accident::

    DIR/<task dir>/shard-00000.parquet ...     training split
    DIR/<task dir>/heldout-00000.parquet ...   held-out split (evaluation only)
    DIR/<task dir>/card.json

``format == "text"`` rows: ``doc_id`` string, ``title`` string, ``text`` string, ``n_bytes`` int64 (UTF-8).

``format == "image-text"`` rows: ``example_id`` int64, ``image`` binary (raw uint8 pixels, row-major HxWx3),
``height`` / ``width`` int32, ``captions`` list<string> (one or more references; training samples one),
``question`` string (null for captioning), ``answers`` list<string> (empty for captioning), ``meta`` string
(JSON: scene attributes, source file, ...). ``card["kind"]`` is ``"captions"`` or ``"vqa"``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from gato.data.store import CARD, read_card, task_dir_name, write_card

CARD_VERSION = 1
SPLITS = {"train": "shard", "heldout": "heldout"}
"""Split name -> shard file prefix."""
SHARD_ROWS = 4096


@dataclass
class Document:
    doc_id: str
    title: str
    text: str

    @property
    def n_bytes(self) -> int:
        return len(self.text.encode("utf-8"))


@dataclass
class ImageTextExample:
    """One (image, text) pair. ``image`` is (H, W, 3) uint8; ``captions`` are references (captioning) and
    ``question`` / ``answers`` are set for VQA."""

    example_id: int
    image: np.ndarray
    captions: list[str] = field(default_factory=list)
    question: str | None = None
    answers: list[str] = field(default_factory=list)
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        img = np.asarray(self.image)
        if img.ndim != 3 or img.shape[2] != 3 or img.dtype != np.uint8:
            raise ValueError(f"example {self.example_id}: image must be HxWx3 uint8, got {img.shape} {img.dtype}")
        if not self.captions and not (self.question and self.answers):
            raise ValueError(f"example {self.example_id}: needs captions or a question with answers")


def _check_split(split: str) -> str:
    if split not in SPLITS:
        raise ValueError(f"unknown split {split!r}; splits: {sorted(SPLITS)}")
    return SPLITS[split]


def split_paths(task_dir, split: str) -> list[Path]:
    return sorted(Path(task_dir).glob(f"{_check_split(split)}-*.parquet"))


def _write_shards(task_dir: Path, split: str, table: pa.Table, rows_per_shard: int) -> list[str]:
    prefix = _check_split(split)
    for old in task_dir.glob(f"{prefix}-*.parquet"):
        old.unlink()
    names = []
    for i, start in enumerate(range(0, max(table.num_rows, 1), rows_per_shard)):
        path = task_dir / f"{prefix}-{i:05d}.parquet"
        tmp = path.with_name(path.name + ".tmp")
        pq.write_table(table.slice(start, rows_per_shard), tmp, compression="zstd")
        tmp.replace(path)
        names.append(path.name)
    return names


def _card(task_id: str, fmt: str, domain: str, counts: dict, extra: dict) -> dict:
    card = {"card_version": CARD_VERSION, "format": fmt, "task": task_id, "domain": domain, **counts}
    card.update(extra)
    card["updated"] = time.strftime("%Y-%m-%dT%H:%M:%S%z")
    return card


# ---- text documents ------------------------------------------------------------------------------------
def write_documents(root, task_id: str, splits: dict[str, list[Document]], card_extra: dict | None = None) -> Path:
    """Write documents per split under ``root/<task dir>`` and its card (``documents`` and ``bytes`` per
    split). Existing shards of the written splits are replaced."""
    task_dir = Path(root) / task_dir_name(task_id)
    task_dir.mkdir(parents=True, exist_ok=True)
    counts: dict = {"documents": {}, "bytes": {}, "shards": {}}
    for split, docs in splits.items():
        ids = [d.doc_id for d in docs]
        if len(set(ids)) != len(ids):
            raise ValueError(f"{task_id}/{split}: duplicate doc_id")
        table = pa.table(
            {
                "doc_id": pa.array(ids, pa.string()),
                "title": pa.array([d.title for d in docs], pa.string()),
                "text": pa.array([d.text for d in docs], pa.large_string()),
                "n_bytes": pa.array([d.n_bytes for d in docs], pa.int64()),
            }
        )
        counts["shards"][split] = _write_shards(task_dir, split, table, rows_per_shard=256)
        counts["documents"][split] = len(docs)
        counts["bytes"][split] = int(sum(d.n_bytes for d in docs))
    write_card(task_dir, _card(task_id, "text", "text", counts, card_extra or {}))
    return task_dir


def read_documents(task_dir, split: str = "train") -> list[Document]:
    card = read_card(task_dir)
    if card.get("format") != "text":
        raise ValueError(f"{task_dir}: card format is {card.get('format')!r}, expected 'text'")
    out = []
    for path in split_paths(task_dir, split):
        t = pq.read_table(path, columns=["doc_id", "title", "text"]).to_pydict()
        out += [Document(i, ti, tx) for i, ti, tx in zip(t["doc_id"], t["title"], t["text"])]
    return out


# ---- image-text examples -------------------------------------------------------------------------------
def examples_to_table(examples: list[ImageTextExample]) -> pa.Table:
    return pa.table(
        {
            "example_id": pa.array([e.example_id for e in examples], pa.int64()),
            "image": pa.array([np.ascontiguousarray(e.image).tobytes() for e in examples], pa.binary()),
            "height": pa.array([e.image.shape[0] for e in examples], pa.int32()),
            "width": pa.array([e.image.shape[1] for e in examples], pa.int32()),
            "captions": pa.array([list(e.captions) for e in examples], pa.list_(pa.string())),
            "question": pa.array([e.question for e in examples], pa.string()),
            "answers": pa.array([list(e.answers) for e in examples], pa.list_(pa.string())),
            "meta": pa.array([json.dumps(e.meta, sort_keys=True) for e in examples], pa.string()),
        }
    )


def table_to_examples(table: pa.Table) -> list[ImageTextExample]:
    t = table.to_pydict()
    out = []
    for i in range(table.num_rows):
        h, w = t["height"][i], t["width"][i]
        img = np.frombuffer(t["image"][i], np.uint8)
        if img.size != h * w * 3:
            raise ValueError(f"example {t['example_id'][i]}: {img.size} pixel bytes for a {h}x{w}x3 image")
        out.append(
            ImageTextExample(
                t["example_id"][i],
                img.reshape(h, w, 3),
                t["captions"][i],
                t["question"][i],
                t["answers"][i],
                json.loads(t["meta"][i] or "{}"),
            )
        )
    return out


def write_examples(
    root, task_id: str, kind: str, splits: dict[str, list[ImageTextExample]], card_extra: dict | None = None
) -> Path:
    """Write (image, text) examples per split under ``root/<task dir>``. ``kind`` is ``captions`` or ``vqa``.
    The card counts ``examples`` and ``steps`` (= examples: one pair is one step) per split."""
    if kind not in ("captions", "vqa"):
        raise ValueError(f"kind must be 'captions' or 'vqa', got {kind!r}")
    task_dir = Path(root) / task_dir_name(task_id)
    task_dir.mkdir(parents=True, exist_ok=True)
    counts: dict = {"kind": kind, "examples": {}, "steps": {}, "image_shapes": {}, "shards": {}}
    for split, exs in splits.items():
        if kind == "vqa" and any(not (e.question and e.answers) for e in exs):
            raise ValueError(f"{task_id}/{split}: a VQA example lacks a question or answers")
        counts["shards"][split] = _write_shards(task_dir, split, examples_to_table(exs), SHARD_ROWS)
        counts["examples"][split] = counts["steps"][split] = len(exs)
        counts["image_shapes"][split] = sorted({tuple(map(int, e.image.shape)) for e in exs})
    write_card(task_dir, _card(task_id, "image-text", "vision", counts, card_extra or {}))
    return task_dir


def read_examples(task_dir, split: str = "train") -> list[ImageTextExample]:
    card = read_card(task_dir)
    if card.get("format") != "image-text":
        raise ValueError(f"{task_dir}: card format is {card.get('format')!r}, expected 'image-text'")
    out: list[ImageTextExample] = []
    for path in split_paths(task_dir, split):
        out += table_to_examples(pq.read_table(path))
    return out


def is_vl_task_dir(task_dir) -> bool:
    """True for a task directory written by this module (format ``text`` or ``image-text``)."""
    p = Path(task_dir) / CARD
    return p.is_file() and json.loads(p.read_text()).get("format") in ("text", "image-text")
