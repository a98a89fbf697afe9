"""``gato eval-merge``: one report from several ``gato eval`` outputs of one checkpoint.

Example: ``gato eval-merge runs/eval/control runs/eval/babyai --out runs/eval/all`` writes
``runs/eval/all/eval_info.json`` and ``figure5.png`` over every task of both runs (per-domain mean, IQM and
bootstrap interval recomputed over the union).
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from gato.utils.config_cli import add_config_arguments, config_from_args, option

NAME = "eval-merge"
HELP = "merge gato eval reports of one checkpoint (e.g. one run per domain) into one report and figure 5"


@dataclass(frozen=True)
class EvalMergeConfig:
    """Options of ``gato eval-merge``."""

    dirs: tuple[str, ...] = option(help="directories written by gato eval --out", positional=True)
    out: str = option(help="output directory for the merged eval_info.json")
    markdown: bool = option(
        False,
        "also print, as Markdown, the per-domain table beside the published Gato and JAT scores and the per-task table",
    )
    coverage: bool = option(
        False,
        "count, per domain, the registered tasks with an expert that the reports score "
        "(imports every domain's environments): eval_info.json gets `coverage` (registered, "
        "scored, missing task ids) and the table's tasks column reads "
        "'scored of registered'",
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    add_config_arguments(parser, EvalMergeConfig)


def run(args: argparse.Namespace) -> int:
    from gato.commands.eval import print_summary
    from gato.evaluate.report import domain_table_markdown, merge_reports, task_table_markdown

    cfg = config_from_args(args, EvalMergeConfig)
    try:
        registered = registered_with_experts() if cfg.coverage else None
        info = merge_reports(list(cfg.dirs), cfg.out, registered=registered)
    except (FileNotFoundError, ValueError, ImportError) as e:
        raise SystemExit(f"gato eval-merge: {e}") from None
    print_summary(info)
    if cfg.markdown:
        print("\n" + domain_table_markdown(info) + "\n\n" + task_table_markdown(info) + "\n")
    if registered is not None:
        c = info["coverage"]["all"]
        print(f"coverage: {c['scored']} of {c['registered']} registered tasks with an expert are scored")
    print(f"wrote {cfg.out}/eval_info.json")
    return 0


def registered_with_experts() -> dict[str, list[str]]:
    """``{domain: ids}`` of every registered task (built-in domains and providers) that has an expert; a
    domain whose module does not import raises (its tasks are never dropped silently)."""
    from gato.data import registry

    out: dict[str, list[str]] = {}
    for tid, t in registry.all_tasks().items():
        if t.make_expert is not None:
            out.setdefault(t.domain, []).append(tid)
    return out
