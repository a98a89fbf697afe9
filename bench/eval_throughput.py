"""Evaluation throughput: episodes/s of batched evaluation (K environments, one batched forward per token)
against one environment at a time, same model, same tasks, same seeds.

    .venv/bin/python bench/eval_throughput.py                       # tiny preset, CartPole-v1, K = 1, 4, 16
    .venv/bin/python bench/eval_throughput.py --preset debug --batches 1 8 32 --episodes 64
    .venv/bin/python bench/eval_throughput.py --tasks control/Pendulum-v1 --max-steps 100 --batches 1 8 32 \
        --episodes 32                                            # fixed-length episodes: stepping, not start-up
    .venv/bin/python bench/eval_throughput.py --preset small --tasks babyai/BabyAI-GoToLocal-v0 \
        --batches 1 16 --precisions fp32 bf16 --episodes 16     # long observations (150 tokens per step)

The model has random weights (greedy CartPole episodes then last ~10 steps) and is prompted with the first
``--prompt-tokens`` tokens of a CartPole expert demonstration (4 + 1 + 1 = 6 tokens per timestep). Environments
run in worker processes (:class:`ProcessEnvPool`, started before timing). Results are checked identical
across batch sizes of one precision (episode i always uses seed i). ``--precisions`` defaults to ``auto``
(``gato eval``'s default: bf16 autocast with bf16 KV caches where the device runs bf16 natively, else fp32);
``--precisions fp32 bf16`` times both. ``--repeats N`` times every batch size N times in turn and reports
the median; ``--envs-per-worker E`` puts E of a batch's environments in each worker process (``gato eval
--envs-per-worker``; one env at a time always has one worker). The last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
from _machine import bench_precision, machine_info

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))


def text_tokenizer(task, spec):
    """None, or a small SentencePiece model of the task's own text observations (e.g. BabyAI missions)."""
    from gato.tokenizers.spec import flatten_dict
    from gato.tokenizers.text import TextTokenizer

    keys = [f.key for f in spec.obs_fields if f.kind == "text"]
    if not keys:
        return None
    env = task.make_env()
    texts = [str(flatten_dict(env.reset(seed=i)[0])[k]) for i in range(300) for k in keys]
    env.close()
    return TextTokenizer.train(texts, vocab_size=128, exact=False)


def expert_prompt(task, spec, tokens: int, tok=None):
    from gato.evaluate.context import make_prompt, stack_observations

    env, expert = task.make_env(), task.make_expert()
    obs, info = env.reset(seed=12345)
    expert.reset(env, obs, info)
    observations, actions = [obs], []
    for _ in range(tokens):  # more timesteps than needed
        actions.append(expert.act(obs))
        obs, _, term, trunc, _ = env.step(actions[-1])
        observations.append(obs)
        if term or trunc:
            break
    env.close()
    seq = spec.tokenize_episode(stack_observations(spec, observations), np.asarray(actions), text_tokenizer=tok)
    return make_prompt(seq, tokens)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--preset", default="tiny")
    p.add_argument("--tasks", nargs="+", default=["control/CartPole-v1"])
    p.add_argument("--episodes", type=int, default=64, help="episodes per task and batch size")
    p.add_argument("--batches", type=int, nargs="+", default=[1, 4, 16])
    p.add_argument("--precisions", nargs="+", default=["auto"], choices=["auto", "fp32", "bf16"])
    p.add_argument("--prompt-tokens", type=int, default=256)
    p.add_argument("--max-context", type=int, default=1024)
    p.add_argument(
        "--max-steps",
        type=int,
        default=None,
        help="cap every episode at this many steps (with a task that never ends early, e.g. "
        "control/Pendulum-v1, every episode has this length: stepping, not start-up, is measured)",
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads (0: PyTorch's default)")
    p.add_argument(
        "--envs-per-worker",
        type=int,
        default=1,
        help="environments per worker process when batching (gato eval --envs-per-worker; 1 env at a time has one)",
    )
    p.add_argument(
        "--repeats",
        type=int,
        default=1,
        help="time every batch size this many times, in turn, and report the median (a shared machine's load "
        "then hits every batch size alike)",
    )
    p.add_argument("--device", default="cpu")
    args = p.parse_args()
    resolved = [bench_precision(prec, args.device) for prec in args.precisions]
    args.precisions = list(dict.fromkeys(prec for prec, _ in resolved))  # "auto fp32" on AVX2 times fp32 once
    reasons = {prec: why for prec, why in reversed(resolved)}

    import torch

    from gato.data.registry import get_task
    from gato.evaluate.policy import TaskContext
    from gato.evaluate.runner import EvalTask, evaluate_policy
    from gato.evaluate.workers import ProcessEnvPool
    from gato.model import GatoModel, get_preset
    from gato.tokenizers.spec import TimestepSpec

    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    model = GatoModel(get_preset(args.preset)).to(args.device).eval()
    tasks = []
    for tid in args.tasks:
        task = get_task(tid)
        env = task.make_env()
        spec = TimestepSpec(env.observation_space, env.action_space)
        env.close()
        tok = text_tokenizer(task, spec)
        prompt = expert_prompt(task, spec, args.prompt_tokens, tok) if task.make_expert else None
        cap = min(task.max_episode_steps, args.max_steps or task.max_episode_steps)
        tasks.append(EvalTask(tid, TaskContext(spec, prompt, tok), cap, 600.0, task.success_key))
    if args.repeats < 1 or args.envs_per_worker < 1:
        p.error("--repeats and --envs-per-worker must be >= 1")
    runs, reference, walls, episodes = {}, {}, {}, {}  # reference: each precision's first batch size
    for prec in args.precisions:
        for _ in range(args.repeats):
            for k in args.batches:
                epw = 1 if k == 1 else args.envs_per_worker
                with ProcessEnvPool(-(-k // epw), epw) as pool:
                    t0 = time.perf_counter()
                    res = evaluate_policy(
                        model,
                        tasks,
                        episodes=args.episodes,
                        batch_size=k,
                        max_context=args.max_context,
                        pool=pool,
                        precision=prec,
                    )
                    walls.setdefault((prec, k), []).append(time.perf_counter() - t0)
                summary = {t: [(r.status, r.episode_return, r.length) for r in v] for t, v in res.items()}
                reference.setdefault(prec, summary)
                if episodes.setdefault((prec, k), summary) != summary:  # repeats replay the same episodes
                    raise RuntimeError(f"{prec} batch {k}: a repeat gave other episodes than the first run")
        for k in args.batches:
            wall, summary = float(np.median(walls[(prec, k)])), episodes[(prec, k)]
            n_eps = sum(len(v) for v in summary.values())
            steps = sum(length for v in summary.values() for _, _, length in v)
            runs[f"{prec}/{k}"] = {
                "precision": prec,
                "batch": k,
                "envs_per_worker": 1 if k == 1 else args.envs_per_worker,
                "wall_s_each": [round(w, 3) for w in walls[(prec, k)]],
                "episodes": n_eps,
                "env_steps": steps,
                "wall_s": round(wall, 3),
                "episodes_per_s": round(n_eps / wall, 3),
                "env_steps_per_s": round(steps / wall, 1),
                "same_results_as_first": summary == reference[prec],
            }
            print(
                f"{prec} batch {k:3d}: {n_eps} episodes ({steps} env steps) in {wall:6.2f} s = "
                f"{n_eps / wall:7.2f} episodes/s, {steps / wall:8.1f} env steps/s",
                flush=True,
            )
    first = runs[f"{args.precisions[0]}/{args.batches[0]}"]
    for r in runs.values():  # env steps/s: episodes differ in length between precisions
        r[f"speedup_vs_{args.precisions[0]}_batch_{args.batches[0]}"] = round(
            r["env_steps_per_s"] / first["env_steps_per_s"], 2
        )
    out = {
        "bench": "eval_throughput",
        "preset": args.preset,
        "params": model.num_parameters(),
        "tasks": args.tasks,
        "prompt_tokens": [len(t.context.prompt) if t.context.prompt is not None else 0 for t in tasks],
        "max_context": args.max_context,
        "max_steps": args.max_steps,
        "repeats": args.repeats,
        "device": args.device,
        "precision_reasons": reasons,
        "runs": runs,
        "machine": machine_info(),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
