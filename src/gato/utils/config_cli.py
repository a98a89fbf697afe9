"""One path from a typed config dataclass to its command line and back, shared by every subcommand.

A field's name gives the flag (``warmup_steps`` -> ``--warmup-steps``, :func:`gato.utils.checks.flag_name`), its
type and default give argparse's ``type``, ``nargs`` and default, and its metadata (written with :func:`option`)
gives the help text and what the type cannot say (``choices``, ``metavar``, ``negatable``). Keeping that in
the dataclass means a setting is declared once: the flag, ``--help``, the default a script gets and the
``FLAG VALUE: must be RANGE`` messages of the configs' ``validate`` methods cannot drift apart.

Type rules: ``bool`` is ``--x`` (a switch, default False) or, with ``negatable=True``, ``--x/--no-x``;
``tuple[T, ...]`` and ``list[T]`` take ``nargs="+"`` unless the metadata says otherwise; ``T | None`` parses a
``T`` and defaults to None. A field without a default is a required flag; metadata ``cli=False`` keeps a field
(run-time state) off the command line, and ``positional=True`` makes it a positional argument named after the
field (``gato collect TASK...``), so a command's operands live in the same dataclass as its flags.

A flag without help is refused when the parser is built, so ``--help`` documents every setting.
"""

from __future__ import annotations

import argparse
import dataclasses
import types
import typing
from collections.abc import Mapping
from dataclasses import MISSING

from gato.utils.checks import flag_name

_OWN_KEYS = ("help", "negatable", "cli", "positional")
"""Metadata keys read here; every other key is passed to ``parser.add_argument`` as is."""


def option(default=MISSING, help: str = "", *, factory=MISSING, **cli) -> typing.Any:
    """A dataclass field that documents its own flag: ``help`` plus argparse keywords (``nargs``, ``metavar``,
    ``choices``, ``required``), ``negatable=True`` or ``positional=True``. ``factory`` is ``default_factory``
    (a list default)."""
    return dataclasses.field(default=default, default_factory=factory, metadata={"help": help, **cli})


def _element_and_container(tp) -> tuple[object, object]:
    """``(element type, container)``: ``int | None`` -> (int, None); ``tuple[str, ...] | None`` -> (str, tuple)."""
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) != 1:
            raise TypeError(f"{tp}: only X | None unions map to a flag")
        tp = args[0]
    origin = typing.get_origin(tp)
    if origin in (list, tuple):
        return typing.get_args(tp)[0], origin
    return tp, None


def _default(f: dataclasses.Field):
    if f.default is not MISSING:
        return f.default
    if f.default_factory is not MISSING:
        return f.default_factory()
    return MISSING


def cli_fields(cls, *, need_help: bool = True) -> list[tuple[dataclasses.Field, Mapping]]:
    """``(field, metadata)`` of every field of ``cls`` that is a flag; raises ``TypeError`` (``need_help``) for
    a flag without help."""
    out = []
    for f in dataclasses.fields(cls):
        m = f.metadata
        if m.get("cli", True) is False:
            continue
        if need_help and not m.get("help"):
            raise TypeError(f"{cls.__name__}.{f.name} has no help text for {flag_name(f.name)}")
        out.append((f, m))
    return out


def flag_help(f: dataclasses.Field, m: Mapping) -> str:
    """The help line of one flag: the field's help, then ``(default: X)`` unless the help already says it (or
    the default is None, empty or a switch's)."""
    text, default = str(m["help"]), _default(f)
    shown = default not in (MISSING, None, (), []) and not isinstance(default, bool) and "(default" not in text
    return f"{text} (default: {default})" if shown else text


def add_config_arguments(parser: argparse.ArgumentParser, cls, *, required: bool = True) -> None:
    """Add one ``--flag`` per field of the dataclass ``cls``.

    ``required=False`` leaves fields without a default optional (value None), for a command whose other
    actions (subcommands) do not need them; :func:`missing_flags` then names the ones a run lacks.
    """
    hints = typing.get_type_hints(cls)
    for f, m in cli_fields(cls):
        kw = {k: v for k, v in m.items() if k not in _OWN_KEYS}
        default = _default(f)
        help_text = flag_help(f, m).replace("%", "%%")  # argparse formats help with %
        tp, container = _element_and_container(hints[f.name])
        if m.get("positional"):
            if tp is bool:
                raise TypeError(f"{cls.__name__}.{f.name}: a switch cannot be positional")
            kw["type"] = tp
            if container is not None:
                kw.setdefault("nargs", "+")
            if default is not MISSING:  # argparse uses it only where nargs allows no value ("*", "?")
                kw["default"] = default
            parser.add_argument(f.name, help=help_text, **kw)
            continue
        if tp is bool and container is None:
            if m.get("negatable"):
                kw["action"] = argparse.BooleanOptionalAction
            elif default is False:
                kw["action"] = "store_true"
            else:
                raise TypeError(f"{cls.__name__}.{f.name}: a switch defaulting to {default!r} must be negatable")
        else:
            kw["type"] = tp
            if container is not None:
                kw.setdefault("nargs", "+")
        if default is MISSING:
            kw.setdefault("required", required)
            default = None
        parser.add_argument(flag_name(f.name), default=default, help=help_text, **kw)


def missing_flags(args: argparse.Namespace, cls) -> list[str]:
    """Flags of the fields without a default that ``args`` lacks (after ``required=False``)."""
    return [
        flag_name(f.name)
        for f, _ in cli_fields(cls, need_help=False)
        if _default(f) is MISSING and getattr(args, f.name) is None
    ]


def config_from_args(args: argparse.Namespace, cls, **values):
    """The ``cls`` instance of parsed ``args`` (argparse's lists become tuples where the field is a tuple);
    ``values`` set fields that are not flags."""
    hints = typing.get_type_hints(cls)
    for f, _ in cli_fields(cls, need_help=False):
        value = getattr(args, f.name)
        container = _element_and_container(hints[f.name])[1]
        values[f.name] = container(value) if container is not None and value is not None else value
    return cls(**values)
