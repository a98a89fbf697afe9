"""``gato demo``: collect a default suite, train one ``tiny`` generalist, evaluate it, write demo/report.md.

Its flags are :class:`gato.demo.pipeline.DemoConfig`'s fields (:mod:`gato.utils.config_cli`).
"""

from __future__ import annotations

import argparse

NAME = "demo"
HELP = "the main job: collect → train → resume → evaluate → report (≈30 min on 2 CPU cores)"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gato.demo.pipeline import DemoConfig
    from gato.utils.config_cli import add_config_arguments

    add_config_arguments(parser, DemoConfig)


def run(args: argparse.Namespace) -> int:
    from gato.demo.pipeline import DemoConfig, run_demo
    from gato.utils.config_cli import config_from_args

    run_demo(config_from_args(args, DemoConfig))
    return 0
