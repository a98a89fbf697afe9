"""``gato eval-merge``: one report from several ``gato eval`` outputs of one checkpoint.

Example: ``gato eval-merge runs/eval/control runs/eval/babyai --out runs/eval/all`` writes
``runs/eval/all/eval_info.json`` and ``figure5.png`` over every task of both runs (per-domain mean, IQM and
bootstrap interval recomputed over the union).
"""

from __future__ import annotations

import argparse

NAME = "eval-merge"
HELP = "merge gato eval reports of one checkpoint (e.g. one run per domain) into one report and figure 5"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("dirs", nargs="+", help="directories written by gato eval --out")
    parser.add_argument("--out", required=True, help="output directory for the merged eval_info.json")
    parser.add_argument("--markdown", action="store_true", help="also print, as Markdown, the per-domain table "
                        "beside the published Gato and JAT scores and the per-task table")  # fmt: skip


def run(args: argparse.Namespace) -> int:
    from gato.commands.eval import print_summary
    from gato.evaluate.report import domain_table_markdown, merge_reports, task_table_markdown

    try:
        info = merge_reports(args.dirs, args.out)
    except (FileNotFoundError, ValueError) as e:
        raise SystemExit(f"gato eval-merge: {e}") from None
    print_summary(info)
    if args.markdown:
        print("\n" + domain_table_markdown(info) + "\n\n" + task_table_markdown(info) + "\n")
    print(f"wrote {args.out}/eval_info.json")
    return 0
