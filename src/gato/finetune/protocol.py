"""The held-out-task protocol of paper §5.2: "we held-out all data for four tasks from our pre-training set".

:func:`heldout_pretraining_dirs` turns pretraining data arguments (task dirs or parents of task dirs, as
``gato train --data`` takes them) into the task dirs that may be pretrained on, and asserts with
:func:`assert_no_heldout` that no held-out task survives: a task is identified by its card's ``"task"`` id,
not by its directory name, so a renamed or copied directory (a few-shot subset included) is still caught.
Held-out names may be :mod:`fnmatch` globs (``metaworld/assembly-*``).

:func:`checkpoint_tasks` reads the task ids a checkpoint was trained on (the sampler state saved with it, else
the data dirs of its training config) so ``gato finetune`` can refuse to "fine-tune on a held-out task" that
the checkpoint has already seen.

The default held-out pair mirrors the paper's choice of one task per domain that has close relatives in
pretraining: one BabyAI level and one Meta-World task (the paper holds out ``assembly-v2``; this
project's Meta-World is MT50 v3).
"""

from __future__ import annotations

import fnmatch
import json
from pathlib import Path

from gato.data.store import find_task_dirs, read_card

DEFAULT_HELDOUT = ("babyai/BabyAI-PickupLoc-v0", "metaworld/assembly-v3")


class HeldOutLeakError(ValueError):
    """Data of a held-out task would enter pretraining (or a checkpoint was pretrained on it)."""


def _matches(task_id: str, heldout) -> bool:
    return any(fnmatch.fnmatchcase(task_id, h) for h in heldout)


def _check_names(heldout) -> list[str]:
    if isinstance(heldout, str):
        heldout = [heldout]
    out = [str(h) for h in heldout]
    if not out or any("/" not in h for h in out):
        raise ValueError(f"held-out tasks must be non-empty 'domain/name' ids or globs, got {out}")
    return out


def task_of(task_dir) -> str:
    """The task id a task dir holds (its card's ``"task"``)."""
    card = read_card(task_dir)
    if "task" not in card:
        raise ValueError(f"{task_dir}/card.json has no 'task' id")
    return str(card["task"])


def assert_no_heldout(task_dirs, heldout_tasks) -> None:
    """Raise :class:`HeldOutLeakError` naming every task dir among ``task_dirs`` (expanded like ``--data``)
    whose task matches ``heldout_tasks``."""
    heldout = _check_names(heldout_tasks)
    leaks = [(str(d), t) for d in find_task_dirs(task_dirs) if _matches(t := task_of(d), heldout)]
    if leaks:
        raise HeldOutLeakError(f"held-out task data would enter pretraining: {leaks} (held out: {heldout})")


def heldout_pretraining_dirs(data_dirs, heldout_tasks=DEFAULT_HELDOUT) -> list[Path]:
    """Task dirs of ``data_dirs`` minus every held-out task; asserts none of the held-out data remains."""
    heldout = _check_names(heldout_tasks)
    keep = [d for d in find_task_dirs(data_dirs) if not _matches(task_of(d), heldout)]
    if not keep:
        raise ValueError(f"no pretraining data left in {list(map(str, data_dirs))} after holding out {heldout}")
    assert_no_heldout(keep, heldout)
    return keep


def unmatched_heldout(data_dirs, heldout_tasks) -> None:
    """Raise naming every held-out id or pattern that matches neither a registered task nor a task dir of
    ``data_dirs`` (a typo, which would leave the task in pretraining). Holding out a real task that the data
    does not hold is fine: there is nothing to remove."""
    from gato.data.registry import all_tasks

    heldout = _check_names(heldout_tasks)
    known = set(all_tasks()) | {task_of(d) for d in find_task_dirs(data_dirs)}
    missing = [h for h in heldout if not any(_matches(t, [h]) for t in known)]
    if missing:
        raise ValueError(
            f"--heldout {' '.join(missing)}: matches no registered task and no task dir in "
            f"{list(map(str, data_dirs))}; check the spelling"
        )


def checkpoint_tasks(checkpoint) -> list[str] | None:
    """Task ids a training checkpoint's sampler drew from, or None when the checkpoint does not say.

    Read from ``rank_0.json`` (the sampler's ``state_dict()["tasks"]``), else from the cards of the
    ``train_config.data`` dirs in ``trainer_state.json`` when they still exist.
    """
    ckpt = Path(checkpoint)
    rank0 = ckpt / "rank_0.json"
    if rank0.is_file():
        tasks = (json.loads(rank0.read_text()).get("sampler") or {}).get("tasks")
        if tasks is not None:
            return [str(t) for t in tasks]
    state = ckpt / "trainer_state.json"
    if state.is_file():
        data = json.loads(state.read_text()).get("train_config", {}).get("data") or []
        try:
            return [task_of(d) for d in find_task_dirs(data)] if data else None
        except (ValueError, FileNotFoundError):
            return None
    return None


def assert_checkpoint_heldout(checkpoint, task_id: str) -> bool:
    """Raise :class:`HeldOutLeakError` if ``checkpoint`` was trained on ``task_id``. Returns whether that
    could be verified (False: the checkpoint records no training tasks)."""
    tasks = checkpoint_tasks(checkpoint)
    if tasks is None:
        return False
    if task_id in tasks:
        raise HeldOutLeakError(
            f"{checkpoint} was pretrained on {task_id!r}: it is not a held-out task for this checkpoint "
            "(pretrain with gato.finetune.protocol.heldout_pretraining_dirs, or pass --allow-seen-task)"
        )
    return True
