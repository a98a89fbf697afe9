"""One way to refuse a bad setting, shared by every subcommand: the message names the flag, the value given
and the allowed range, so a user can fix the command line without reading code."""

from __future__ import annotations

from collections.abc import Iterable

Check = tuple[str, object, bool, str]
"""``(flag, value, ok, allowed)``: ``ok`` is the already evaluated condition; ``allowed`` reads after "must be"."""


def flag_name(field: str) -> str:
    """The command-line flag of a dataclass config field (CleanRL style): ``warmup_steps`` -> ``--warmup-steps``."""
    return "--" + field.replace("_", "-")


def flag_of(config: object, field: str) -> tuple[str, object]:
    """``(flag, value)`` of one field of such a config, the first two items of a :data:`Check`."""
    return flag_name(field), getattr(config, field)


def require(checks: Iterable[Check]) -> None:
    """Raise ``ValueError("FLAG VALUE: must be ALLOWED")`` for the first check whose ``ok`` is false.

    Conditions are written as ``value >= low`` rather than ``not value < low`` so that NaN is refused too.
    """
    for flag, value, ok, allowed in checks:
        if not ok:
            raise ValueError(f"{flag} {value!r}: must be {allowed}")
