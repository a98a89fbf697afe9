"""``gato finetune``: few-shot fine-tuning on a held-out task (paper §5.2, appendix E).

One run: ``gato finetune --checkpoint runs/tiny --task metaworld/assembly-v3 --data DATA --episodes 10
--steps 2000 --eval-every 100 --out ft/assembly-10-s0`` (add ``--from-scratch`` for the random-init baseline).
The paper's grid is every subset size of the cascade x 3 cascade seeds x {pretrained, scratch}::

    for n in 1 3 5 10 100 1000; do for s in 0 1 2; do
      gato finetune --checkpoint CK --task T --data DATA --episodes $n --seed $s --out ft/pre-$n-$s
      gato finetune --checkpoint CK --task T --data DATA --episodes $n --seed $s --out ft/scr-$n-$s --from-scratch
    done; done
    gato finetune plot ft/* --out fewshot.png

``gato finetune heldout-dirs --data DATA --heldout T1 T2`` prints the task dirs that may be pretrained on
(``gato train --data $(gato finetune heldout-dirs ...)``), asserting none of the held-out tasks is among them.
"""

from __future__ import annotations

import argparse
import sys

NAME = "finetune"
HELP = "few-shot fine-tuning on a held-out task (appendix E); 'plot' draws score vs demonstrations"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    from gato.commands._options import TaskModules
    from gato.finetune.runner import FinetuneConfig
    from gato.utils.config_cli import add_config_arguments

    # not required by argparse: the plot and heldout-dirs actions need none of them (run() checks them)
    add_config_arguments(parser, FinetuneConfig, required=False)
    TaskModules.add_arguments(parser)
    sub = parser.add_subparsers(dest="finetune_action", metavar="{plot,heldout-dirs}")
    p = sub.add_parser("plot", help="score vs number of demonstrations from finetune_results.json files")
    p.add_argument("results", nargs="+", help="finetune_results.json files or the run dirs holding them")
    p.add_argument("--out", dest="plot_out", metavar="PNG", required=True, help="PNG to write")
    h = sub.add_parser("heldout-dirs", help="print the pretraining task dirs with the held-out tasks removed")
    h.add_argument("--data", dest="heldout_data", nargs="+", required=True, help="dataset dirs (as gato train)")
    h.add_argument(
        "--heldout",
        nargs="+",
        default=None,
        help="held-out task ids or globs (default: gato.finetune.protocol.DEFAULT_HELDOUT)",
    )


def _plot(args) -> int:
    from gato.finetune.plot import load_results, plot_fewshot, summarize

    results = load_results(args.results)
    path = plot_fewshot(results, args.plot_out)
    for task, inits in summarize(results).items():
        for init, pts in inits.items():
            row = ", ".join(f"N={n}: {sum(v) / len(v):.2f} ({len(v)} runs)" for n, v in sorted(pts.items()))
            print(f"{task} {init}: {row}")
    print(f"wrote {path}")
    return 0


def run(args: argparse.Namespace) -> int:
    from gato.commands._options import TaskModules

    try:
        if args.finetune_action == "plot":
            return _plot(args)
        if args.finetune_action == "heldout-dirs":
            from gato.finetune.protocol import DEFAULT_HELDOUT, heldout_pretraining_dirs, unmatched_heldout

            TaskModules.load(args)
            if args.heldout:  # a typo would silently leave the task in pretraining
                unmatched_heldout(args.heldout_data, args.heldout)
            for d in heldout_pretraining_dirs(args.heldout_data, args.heldout or DEFAULT_HELDOUT):
                print(d)
            return 0
        from gato.finetune.runner import FinetuneConfig, run_finetune
        from gato.utils.config_cli import config_from_args, missing_flags

        missing = missing_flags(args, FinetuneConfig)
        if missing:
            print(f"gato finetune: error: the following arguments are required: {', '.join(missing)}", file=sys.stderr)
            return 2
        TaskModules.load(args)
        cfg = config_from_args(args, FinetuneConfig)
        res = run_finetune(cfg, log=lambda m: print(m, flush=True))
    except ValueError as e:
        print(f"gato finetune: error: {e}", file=sys.stderr)
        return 2
    score = "n/a" if res["final_score"] is None else f"{res['final_score']:.3f}"
    print(f"final score ({res['score_key']}, max of the {res['window']}-evaluation moving average): {score}")
    print(f"wrote {args.out}/finetune_results.json")
    return 0
