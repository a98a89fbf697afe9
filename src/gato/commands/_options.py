"""Options that several subcommands share, declared once as config dataclasses (:mod:`gato.utils.config_cli`)."""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from gato.utils.config_cli import add_config_arguments, config_from_args, option


@dataclass(frozen=True)
class TaskModules:
    """``--tasks-module``: the user's task definitions, imported before any task id is resolved."""

    tasks_module: tuple[str, ...] = option(
        (),
        "your tasks: a module that calls gato.register_task, MODULE:FUNCTION returning tasks, or a .py file; "
        "workers import it too (docs/byo_env.md)",
        metavar="MODULE",
    )

    @classmethod
    def add_arguments(cls, parser: argparse.ArgumentParser) -> None:
        add_config_arguments(parser, cls)

    @classmethod
    def load(cls, args: argparse.Namespace) -> None:
        """Import the modules named on the command line (and name them for worker processes)."""
        modules = config_from_args(args, cls).tasks_module
        if modules:
            from gato.data.registry import load_task_modules

            load_task_modules(modules)
