"""``--history-steps`` rules, shared by ``gato eval`` (the deployment context) and ``gato train`` (the
attention mask that trains the same context): ``N`` for every task or ``PATTERN=N`` for the tasks matching a
glob, the last matching rule winning."""

from __future__ import annotations

import fnmatch


def history_rules(rules) -> list[tuple[str, int]]:
    """``--history-steps`` rules as ``(glob, steps)`` pairs (a bare ``N`` is ``('*', N)``)."""
    out = []
    for rule in rules or []:
        pattern, _, n = rule.rpartition("=")
        if not n.isdigit():
            raise ValueError(f"--history-steps {rule}: each rule is N or PATTERN=N with N an integer >= 0")
        out.append((pattern or "*", int(n)))
    return out


def history_steps_of(rules, task_id: str) -> int | None:
    """The past timesteps ``task_id``'s context keeps under ``--history-steps`` (None: no limit)."""
    hits = [n for pattern, n in history_rules(rules) if fnmatch.fnmatchcase(task_id, pattern)]
    return hits[-1] if hits else None
