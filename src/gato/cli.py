"""The ``gato`` console script.

Each subcommand lives in its own module under :mod:`gato.commands` and exposes ``NAME``, ``HELP``,
``add_arguments(parser)`` and ``run(args) -> int``. Modules are discovered, so adding a command touches
no shared file.
"""

from __future__ import annotations

import argparse
import importlib
import os
import pkgutil
import sys

import gato.commands


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gato", description="Gato, a generalist agent (Reed et al., 2022).")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for info in sorted(pkgutil.iter_modules(gato.commands.__path__), key=lambda m: m.name):
        if info.name.startswith("_"):
            continue
        mod = importlib.import_module(f"gato.commands.{info.name}")
        p = sub.add_parser(mod.NAME, help=mod.HELP, description=mod.HELP)
        mod.add_arguments(p)
        p.set_defaults(_run=mod.run)
    return parser


# What bad input raises (a wrong path, a value out of range): from the console these print one line
USER_ERRORS = (ValueError, FileNotFoundError, FileExistsError, NotADirectoryError, IsADirectoryError)


def main(argv: list[str] | None = None) -> int:
    """Run one subcommand. From the console (``argv`` None) a :data:`USER_ERRORS` exception prints
    ``gato CMD: error: ...`` and exits 2 (``GATO_TRACEBACK=1`` shows the traceback instead); called with an
    ``argv`` list (tests, scripts) every exception propagates."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "_run", None):
        parser.print_help()
        return 2
    if argv is not None or os.environ.get("GATO_TRACEBACK"):
        return int(args._run(args) or 0)
    try:
        return int(args._run(args) or 0)
    except USER_ERRORS as e:
        print(f"gato {args.command}: error: {e}", file=sys.stderr)
        print("(GATO_TRACEBACK=1 shows where it was raised)", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
