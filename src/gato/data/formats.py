"""Dataset formats the sampler can read: the extension point for text and vision-language data.

A task directory's ``card.json`` names its ``"format"`` (absent means ``"episodes"``). Each format is a
:class:`DataFormat` in :data:`FORMATS` with two functions:

* ``texts(task_dir, card) -> list[str]``: raw text the SentencePiece model must cover (cheap: read only the
  text columns), used when the sampler trains a text tokenizer itself;
* ``load(task_dir, card, text_tokenizer) -> TaskData``: tokenize the whole dataset once into
  :class:`~gato.tokenizers.sequence.TokenSequence` objects plus, per sequence, the offsets where a training
  window may start (timestep boundaries for agent data, ``None`` = any token) and whether §2.3 prompts apply.

To add a format (e.g. image-caption pairs), write its files plus a card with ``"format": "<name>"`` and a
``"domain"``, then ``register_format("<name>", DataFormat(texts=..., load=...))`` before building the sampler.

Built in: ``"episodes"`` (:mod:`gato.data.store`) and ``"text"``: the training shards ``shard-*.parquet`` of a
text task dir (as written by :mod:`gato.vl.store`; only their ``text`` column is read, ``heldout-*`` files
never). Documents are tokenized with an EOS after each and concatenated into one stream per task; every
token is a loss target (§2.3) and shares the observation position ``SHARED_POSITION`` (appendix C.3).
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

from gato.data.store import card_field, load_episodes, read_shards, shard_paths
from gato.tokenizers.constants import KIND_TEXT
from gato.tokenizers.sequence import TokenSequence


@dataclass
class TaskData:
    task_id: str
    domain: str
    sequences: list[TokenSequence]
    starts: list[np.ndarray | None]
    """Per sequence: sorted offsets where windows and prompts may start; ``None`` allows any offset."""
    prompts: bool
    """Whether §2.3 prompt conditioning applies (agent data)."""
    spec: object | None = None
    """The task's :class:`~gato.tokenizers.spec.TimestepSpec` (agent data)."""
    errors: list[tuple[str, str]] = field(default_factory=list)
    """``(file name, message)`` of files that failed to load."""


@dataclass(frozen=True)
class DataFormat:
    texts: Callable[[Path, dict], list[str]]
    load: Callable[[Path, dict, object], TaskData]


FORMATS: dict[str, DataFormat] = {}


def register_format(name: str, fmt: DataFormat) -> None:
    """Make ``card["format"] == name`` loadable by the sampler."""
    if not isinstance(fmt, DataFormat):
        raise ValueError(f"register_format({name!r}): expected a DataFormat, got {type(fmt).__name__}")
    FORMATS[name] = fmt


# Formats whose loader lives in an optional module, imported on first use so the sampler needs no import list.
LAZY_FORMATS = {"image-text": "gato.vl.sequences"}


def get_format(card: dict, task_dir) -> DataFormat:
    name = card.get("format", "episodes")
    if name not in FORMATS and name in LAZY_FORMATS:
        importlib.import_module(LAZY_FORMATS[name])
    if name not in FORMATS:
        raise ValueError(f"{task_dir}: card format {name!r} has no loader; registered formats: {sorted(FORMATS)}")
    return FORMATS[name]


def timestep_boundaries(seq: TokenSequence) -> np.ndarray:
    """Offsets where a new timestep starts (the first token of its observation)."""
    ts = seq.timestep
    if len(ts) == 0:
        return np.zeros(0, np.int64)
    return np.flatnonzero(np.r_[True, ts[1:] != ts[:-1]]).astype(np.int64)


# ---- episodes ---------------------------------------------------------------------------------------------
def _spec(card: dict, task_dir):
    from gato.data.spaces import space_from_json
    from gato.tokenizers.spec import TimestepSpec

    obs, act = (space_from_json(card_field(card, k, task_dir)) for k in ("observation_space", "action_space"))
    return TimestepSpec(obs, act)


def _episode_texts(task_dir: Path, card: dict) -> list[str]:
    spec = _spec(card, task_dir)
    cols = [f"observations.{f.key}" if f.key else "observations" for f in spec.obs_fields if f.kind == "text"]
    out: set[str] = set()
    for path in shard_paths(task_dir) if cols else []:
        try:
            table = pq.read_table(path, columns=cols)
        except Exception:  # noqa: BLE001 - reported by load_episodes
            continue
        for c in cols:
            out.update(table.column(c).combine_chunks().flatten().to_pylist())
    return sorted(out)


def load_episode_task(task_dir: Path, card: dict, text_tokenizer) -> TaskData:
    """Kept (§3.1-filtered) episodes of a task dir, each tokenized once with ``TimestepSpec.tokenize_episode``."""
    loaded = load_episodes(task_dir)
    spec = _spec(card, task_dir)
    if spec.has_text and text_tokenizer is None:
        raise ValueError(f"{task_dir}: task has text observations but no text tokenizer was given")
    seqs = []
    for ep in loaded.episodes:
        try:
            seqs.append(spec.tokenize_episode(ep.observations, ep.actions, text_tokenizer=text_tokenizer))
        except ValueError as e:
            raise ValueError(f"{task_dir}: episode {ep.index} cannot be tokenized: {e}") from e
    task_id, domain = card_field(card, "task", task_dir), card_field(card, "domain", task_dir)
    return TaskData(task_id, domain, seqs, [timestep_boundaries(s) for s in seqs], True, spec, list(loaded.errors))


# ---- text ---------------------------------------------------------------------------------------------------
def _read_docs(task_dir: Path, warn: bool = True) -> tuple[list[str], list[tuple[str, str]]]:
    def read(path):
        return pq.read_table(path, columns=["text"]).column("text").to_pylist()

    parts, errors = read_shards(task_dir, read, warn=warn)
    return [d for part in parts for d in part if d], errors


def load_text_task(task_dir: Path, card: dict, text_tokenizer) -> TaskData:
    if text_tokenizer is None:
        raise ValueError(f"{task_dir}: a text dataset needs a text tokenizer")
    docs, errors = _read_docs(task_dir)
    enc = text_tokenizer.encode_batch(docs)
    eos = np.asarray([text_tokenizer.eos_id], np.int64)
    tokens = np.concatenate([np.concatenate([e, eos]) for e in enc]) if enc else np.zeros(0, np.int64)
    seq = TokenSequence.from_tokens(tokens, kind=KIND_TEXT, loss=True)
    task_id, domain = card_field(card, "task", task_dir), card_field(card, "domain", task_dir)
    return TaskData(task_id, domain, [seq] if len(seq) else [], [None] if len(seq) else [], False, None, errors)


register_format("episodes", DataFormat(texts=_episode_texts, load=load_episode_task))
register_format("text", DataFormat(texts=lambda d, c: _read_docs(d, warn=False)[0], load=load_text_task))

__all__ = ["FORMATS", "DataFormat", "TaskData", "get_format", "register_format"]
