"""Does a checkpoint pick the expert's action on the expert's states when its *own* actions fill the context?

``bench/action_vs_marginal.py`` scores actions teacher-forced: the context holds the expert's earlier actions.
In closed loop it holds the policy's own. Here each stored expert episode's observations are fed in order to
:class:`gato.evaluate.policy.GatoPolicy` (greedy, no prompt, the same tokenization and KV cache as
``gato eval``), and each chosen action is compared with the expert's at that state. The states stay the
expert's, so errors do not compound. If a task's agreement here is far below its teacher-forced accuracy,
the model's accuracy came from reading the expert's action history, not the observations.

Discrete actions: ``agreement`` is the fraction of steps where the chosen action equals the expert's, and
``policy_top_action`` / ``policy_top_share`` name the policy's most frequent action and its share of the steps
(beside the expert's): a share near 1 is a constant policy, whatever the states.
Continuous actions: ``mean_abs_error`` is the mean absolute difference per action dimension.

    python bench/expert_state_replay.py [--checkpoint demo/run] [--data demo/data] [--episodes 5]

The last line is one JSON object with the per-task figures.
"""

from __future__ import annotations

import argparse
import json
import time
from collections import Counter

import gymnasium as gym
import numpy as np
from _checkpoint import load_for_diagnosis
from _machine import machine_info

from gato.data.store import find_task_dirs, load_episodes, read_card
from gato.evaluate.context import index_tree
from gato.evaluate.policy import GatoPolicy
from gato.tokenizers.spec import TimestepSpec, unflatten_dict


def replay(model, task_dir, tokenizer, *, episodes: int, max_steps: int) -> dict:
    """Agreement (discrete) or mean absolute error (continuous) of the greedy policy on expert states."""
    task = load_episodes(task_dir)
    spec = TimestepSpec(task.observation_space, task.action_space)
    continuous = isinstance(task.action_space, gym.spaces.Box)
    hits, errors, steps, chosen_n, expert_n = 0, [], 0, Counter(), Counter()
    for ep in task.episodes[:episodes]:
        policy = GatoPolicy(model, spec, text_tokenizer=tokenizer)
        observations, actions = unflatten_dict(ep.observations), unflatten_dict(ep.actions)
        for t in range(min(len(ep.rewards), max_steps)):
            chosen = np.asarray(policy.act(index_tree(observations, t)))
            expert = np.asarray(index_tree(actions, t))
            if continuous:
                errors.append(np.abs(chosen.astype(np.float64) - expert).mean())
            else:
                hits += int(np.array_equal(chosen, expert))
                chosen_n[tuple(chosen.ravel().tolist())] += 1
                expert_n[tuple(expert.ravel().tolist())] += 1
            steps += 1
    out = {"episodes": min(episodes, len(task.episodes)), "steps": steps}
    if continuous:
        out["mean_abs_error"] = float(np.mean(errors))
    else:
        out["agreement"] = hits / max(steps, 1)
        for who, n in (("policy", chosen_n), ("expert", expert_n)):
            ((a, k),) = n.most_common(1) or [((), 0)]
            out[f"{who}_top_action"] = list(a)
            out[f"{who}_top_share"] = k / max(steps, 1)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default="demo/run", help="a checkpoint or run directory (default: make demo's)")
    ap.add_argument("--data", nargs="+", default=["demo/data"], help="task directories, or folders holding them")
    ap.add_argument("--episodes", type=int, default=5, help="expert episodes per task")
    ap.add_argument("--max-steps", type=int, default=200, help="steps per episode at most")
    ap.add_argument("--threads", type=int, default=0, help="torch threads (0: torch's default)")
    args = ap.parse_args()
    ckpt, model, tokenizer = load_for_diagnosis(args.checkpoint, args.data, args.threads)
    t0, tasks = time.perf_counter(), {}
    for d in find_task_dirs(args.data):
        if read_card(d).get("format", "episodes") != "episodes":
            print(f"{d.name:50s} skipped: not an agent task", flush=True)
            continue
        tasks[d.name] = fig = replay(model, d, tokenizer, episodes=args.episodes, max_steps=args.max_steps)
        if "agreement" in fig:
            what = (
                f"agreement {fig['agreement']:.3f}  policy's top action {fig['policy_top_action']} on "
                f"{fig['policy_top_share']:.2f} of steps (expert's {fig['expert_top_action']} on "
                f"{fig['expert_top_share']:.2f})"
            )
        else:
            what = f"mean |error| {fig['mean_abs_error']:.3f}"
        print(f"{d.name:50s} {what}  ({fig['steps']} steps)", flush=True)
    result = {"checkpoint": str(ckpt), "tasks": tasks, "seconds": time.perf_counter() - t0}
    result["machine"] = machine_info()
    print(json.dumps(result))


if __name__ == "__main__":
    main()
