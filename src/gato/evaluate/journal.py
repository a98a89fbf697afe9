"""Episode journal of a ``gato eval`` run: a stopped run loses nothing it finished.

``OUT/episodes.jsonl`` opens with the run's *key*: everything that decides an episode's outcome (the
checkpoint and its weights file, the resolved task ids, episodes, seed, temperature, context, prompt settings,
each task's prompt digest and card returns, step cap, precision, parallel sampling, data, tokenizer,
reference episodes). One line follows per finished episode, one per measured reference episode (random or
expert rollouts of tasks without usable card returns), and one per set of reference returns once they are
known. A run whose ``OUT`` holds a journal with the same key takes the finished ``ok`` episodes, reference
episodes and reference returns from it, and runs only the rest. Failed episodes are run again, because their
failures (a timeout under load, a dead worker) are mostly transient.
A journal with a different key is refused, naming the fields that differ.

Episode ``i`` of a task uses seed ``seed + i``, and a row's window never depends on the batch
(:mod:`gato.evaluate.policy`), so a resumed run reports what an uninterrupted one would (tested), up to
floating-point rounding: which rows share a batched forward can change the last bits of a logit, and with it
a near-tied greedy action. Measured reference returns with failed rollouts are measured again on resume
(only the failed rollouts run). ``--video`` is not part of the key: a resumed run has no videos of the
episodes it did not run. Text and vision tasks (:func:`gato.evaluate.suite.evaluate_vl_patterns`) are not
journaled: they take minutes, not hours.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from gato.evaluate.runner import EpisodeResult

JOURNAL = "episodes.jsonl"
FORMAT = 1


def weights_stamp(checkpoint: Path) -> dict:
    """Size and modification time of the checkpoint's weights: a retrained checkpoint in the same directory
    gets a new key (hashing a multi-GB file on every start would cost more than it saves)."""
    from gato.model.modeling_gato import WEIGHTS_FILE

    st = (Path(checkpoint) / WEIGHTS_FILE).stat()
    return {"bytes": st.st_size, "mtime_ns": st.st_mtime_ns}


def _dump(v) -> str:
    """Canonical text of a key field: dict order does not matter and a NaN equals itself."""
    return json.dumps(v, sort_keys=True)


def _comparable(old: dict, new: dict) -> tuple[dict, dict]:
    """A journal's key and this run's, made comparable across key versions: journals written before the key
    held ``inputs`` (prompt digests, card returns) or an absolute checkpoint path still resume."""
    old, new = dict(old), dict(new)
    if "inputs" not in old:
        new.pop("inputs", None)
    if "checkpoint" in old:
        old["checkpoint"] = str(Path(old["checkpoint"]).resolve())
    return old, new


class Journal:
    """Append-only record of a run's finished episodes and reference returns (see the module docstring)."""

    def __init__(self, out_dir: str | Path, key: dict):
        self.path = Path(out_dir) / JOURNAL
        self.key = json.loads(json.dumps(key))  # as it reads back from disk
        self.episodes: dict[str, list[EpisodeResult]] = {}
        self.references: dict | None = None
        self.reference_episodes: dict[str, dict[str, list[EpisodeResult]]] = {}  # kind -> task -> ok episodes
        if self.path.is_file() and self.path.stat().st_size > 0:
            self._drop_cut_line()
        if self.path.is_file() and self.path.stat().st_size > 0:
            self._load()
        else:  # a new run, or one stopped while it wrote its first line
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text(json.dumps({"journal": FORMAT, "key": self.key}) + "\n")

    @property
    def resumed(self) -> int:
        """How many finished episodes the journal already held."""
        return sum(len(v) for v in self.episodes.values())

    def _drop_cut_line(self) -> None:
        """A last line cut by the stop is dropped, so appends stay line-aligned. Truncating in place (not
        rewriting the file) means a second stop during this cannot lose the lines before it."""
        data = self.path.read_bytes()
        if not data.endswith(b"\n"):
            os.truncate(self.path, data.rfind(b"\n") + 1)

    def _load(self) -> None:
        lines = self.path.read_text().splitlines()
        try:
            header = json.loads(lines[0]) if lines else {}
        except json.JSONDecodeError:
            header = {}
        if header.get("journal") != FORMAT or "key" not in header:
            msg = f"{self.path} is not a gato eval journal (format {FORMAT}): delete it or use another --out"
            raise ValueError(msg)
        old, new = _comparable(header["key"], self.key)
        diff = sorted(k for k in set(old) | set(new) if _dump(old.get(k)) != _dump(new.get(k)))
        if diff:
            shown = "; ".join(f"{k}: {old.get(k)!r} there, {new.get(k)!r} now" for k in diff)
            raise ValueError(
                f"{self.path} holds episodes of a different evaluation ({shown[:600]}); use another --out, or "
                "delete the journal to start over"
            )
        done: dict[tuple[str, int], EpisodeResult] = {}
        refs_done: dict[tuple[str, str, int], EpisodeResult] = {}
        for line in lines[1:]:
            rec = json.loads(line)
            if "episode" in rec:
                r = EpisodeResult(**rec["episode"])
                if r.status == "ok":
                    done[(r.task_id, r.index)] = r
            elif "reference_episode" in rec:
                ref = dict(rec["reference_episode"])
                kind = ref.pop("policy")
                r = EpisodeResult(**ref)
                if r.status == "ok":
                    refs_done[(kind, r.task_id, r.index)] = r
            elif "references" in rec:
                self.references = rec["references"]
        for (tid, _), r in sorted(done.items()):
            self.episodes.setdefault(tid, []).append(r)
        for (kind, tid, _), r in sorted(refs_done.items()):
            self.reference_episodes.setdefault(kind, {}).setdefault(tid, []).append(r)

    def _append(self, rec: dict) -> None:
        with self.path.open("a") as f:
            f.write(json.dumps(rec) + "\n")
            f.flush()

    def record_episode(self, r: EpisodeResult) -> None:
        self._append({"episode": r.to_dict()})

    def record_reference_episode(self, kind: str, r: EpisodeResult) -> None:
        """One finished rollout of the ``kind`` (random or expert) reference policy."""
        self._append({"reference_episode": {"policy": kind, **r.to_dict()}})

    def record_references(self, refs: dict) -> None:
        self.references = json.loads(json.dumps(refs))
        self._append({"references": self.references})
