"""One closed-loop episode of a checkpoint, step by step, beside the expert's label for each visited state.

Where ``bench/on_policy_agreement.py`` sums a policy's disagreement with its expert over many episodes, this
prints one episode as a person would read it: every ``--every`` steps the first ``--obs-dims`` observation
values, the policy's action, the action the task's expert would take in that state (where the expert can act
from the state alone: Meta-World's scripted policies, the control heuristics, the Sokoban planner, the BabyAI
bot) and the return so far. A policy that never leaves an expert's first phase, or skips it, shows at a glance.

    python bench/trace_episode.py --checkpoint demo/run --data demo/data --task metaworld/drawer-close-v3 \\
        --prompt-tokens 0 --history-steps 0

The episode runs through ``on_policy_agreement.on_policy_episodes`` (the same seeding, labelling and figures).
Ends with one JSON line: the episode's return, length and success, the policy's mean absolute error against the
labels per action dimension in [-1, 1] units (Box actions) or agreement (discrete actions), and the machine.
"""

from __future__ import annotations

import argparse
import json

import numpy as np
from _checkpoint import load_for_diagnosis
from _machine import machine_info
from on_policy_agreement import labeller_factory, on_policy_episodes, precision_of


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--checkpoint", default="demo/run", help="a checkpoint or run directory (default: make demo's)")
    ap.add_argument("--data", nargs="+", default=["demo/data"], help="the task's dataset (prompts, tokenizer)")
    ap.add_argument("--task", default="metaworld/drawer-close-v3", help="one task id in --data")
    ap.add_argument("--seed", type=int, default=None, help="env and policy seed (default: gato eval's first)")
    ap.add_argument("--max-steps", type=int, default=500, help="steps at most")
    ap.add_argument("--every", type=int, default=20, help="print every N steps (and the first 5)")
    ap.add_argument("--obs-dims", type=int, default=7, help="observation values printed (the first N)")
    ap.add_argument("--temperature", type=float, default=0.0, help="0: greedy, as gato eval's default")
    ap.add_argument("--prompt-tokens", type=int, default=None, help="default: half the context, as gato eval")
    ap.add_argument("--history-steps", nargs="+", default=None, metavar="[PATTERN=]N", help="as gato eval")
    ap.add_argument("--precision", default="auto", choices=("auto", "bf16", "fp32"))
    args = ap.parse_args()
    if args.every < 1 or args.max_steps < 1 or args.obs_dims < 0:
        ap.error("--every and --max-steps must be >= 1, --obs-dims >= 0")

    from gato.data.registry import get_task
    from gato.data.store import find_task_dirs, read_card
    from gato.evaluate.config import SuiteConfig
    from gato.evaluate.policy import BatchedPolicy
    from gato.evaluate.suite import prepare_task
    from gato.inference.checkpoint import default_max_context
    from gato.utils.seeds import EVAL_SEED_BASE

    seed = EVAL_SEED_BASE if args.seed is None else args.seed
    dirs = [d for d in find_task_dirs(args.data) if read_card(d).get("task", d.name) == args.task]
    if not dirs:
        raise SystemExit(f"--task {args.task}: not in --data {' '.join(args.data)}")
    precision, why = precision_of(args.precision)
    ckpt, model, tokenizer = load_for_diagnosis(args.checkpoint, args.data, 1)
    max_context = default_max_context(ckpt)
    cfg = SuiteConfig(
        checkpoint=str(ckpt),
        tasks=[args.task],
        episodes=1,
        out="",
        seed=seed,
        data=str(dirs[0].parent),
        temperature=args.temperature,
        prompt_tokens=args.prompt_tokens,
        history_steps=args.history_steps,
        precision=precision,
    )
    et, _ = prepare_task(cfg, args.task, tokenizer, max_context)
    policy = BatchedPolicy(
        model, {args.task: et.context}, batch_size=1, temperature=args.temperature, max_context=max_context,
        seed=seed, precision=precision,
    )  # fmt: skip
    task = get_task(args.task)
    make_labeller, how = labeller_factory(task)
    if make_labeller is None:
        raise SystemExit(f"--task {args.task}: no expert labels its states ({how})")
    print(f"precision {precision} ({why}) | {ckpt} | seed {seed} | labels: {how}", flush=True)

    def show(row, t, obs, action, label, ret) -> None:
        if t < 5 or t % args.every == 0:
            o = np.asarray(obs, dtype=float).ravel()[: args.obs_dims].round(3).tolist()
            act = np.asarray(action, dtype=float).round(2).tolist()
            lab = None if label is None else np.asarray(label, dtype=float).round(2).tolist()
            print(f"{t:4d} obs {o} action {act} expert {lab} return {ret:.2f}", flush=True)

    fig = on_policy_episodes(
        task, policy, make_labeller, episodes=1, seed=seed, max_steps=args.max_steps, policy_task=args.task,
        on_step=show,
    )  # fmt: skip
    ret, length, success = fig["returns"][0], fig["lengths"][0], fig["success_rate"] == 1.0
    out = dict(bench="trace_episode", task=args.task, seed=seed, checkpoint=str(ckpt), precision=precision)
    out.update(episode_return=ret, length=length, success=success, labelled_steps=fig["labelled_steps"])
    for key in ("mean_abs_error_per_dim", "agreement"):  # Box actions in [-1, 1] units / discrete actions
        if key in fig:
            out[key] = fig[key]
    print(f"return {ret:.2f}, {length} steps, success {success}", flush=True)
    print(json.dumps({**out, "machine": machine_info()}))


if __name__ == "__main__":
    main()
