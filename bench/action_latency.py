"""Per-action latency of GatoPolicy at a full 1024-token context: full recompute vs KV cache vs parallel
action sampling (paper §2.4 and appendix G), measured in one run on the same weights.

    .venv/bin/python bench/action_latency.py                   # tiny preset, CPU, 1 torch thread, --precision auto
    .venv/bin/python bench/action_latency.py --precision fp32 # the exact reference (auto: bf16 on AMX/AVX512-BF16)
    .venv/bin/python bench/action_latency.py --device cuda --threads 0
    .venv/bin/python bench/action_latency.py --precision fp32 --profile parallel  # where the time goes

Task shape: Meta-World (39-d continuous observation, 4-d continuous action), so a timestep is
39 + 1 + 4 = 44 tokens, of which a ``config.summary_only`` model's transformer sees 1 + 4 = 5 (the window and
the prompt count those: ``--summary-only`` / ``--no-summary-only`` override the preset). The spec is built from
Box spaces (no metaworld import). The model is the preset with random weights and ``zero_action_inputs=True``
(needed by parallel sampling; the other two modes run the same model). The policy holds a prompt of
max_context / 2 tokens cut at timesteps (11 demonstration timesteps, or 102 with ``summary_only``) and
``overflow_keep=0.5``.

Reported per mode over ``--steps`` consecutive actions after a warm-up that fills the window:
``full_context``: actions taken with >= 1024 - 3 x 44 tokens in the window and no re-prefill (the steady
state at a full context); ``all``: every action, re-prefills included (amortized deployment cost);
``prefill``: the steps that re-prefilled the cache. The last stdout line is one JSON object.
"""

from __future__ import annotations

import argparse
import cProfile
import json
import pstats
import sys
import time
from pathlib import Path

import numpy as np
from _machine import bench_precision, machine_info

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

DEMO_STEPS = 250  # timesteps of the prompt's demonstration (more than half a window holds either way)


def stats(xs: list[float]) -> dict:
    if not xs:
        return {"n": 0}
    a = np.asarray(xs) * 1e3
    return {
        "n": len(xs),
        "median_ms": round(float(np.median(a)), 3),
        "p99_ms": round(float(np.quantile(a, 0.99)), 3),
        "mean_ms": round(float(a.mean()), 3),
    }


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--preset", default="tiny")
    p.add_argument("--max-context", type=int, default=1024)
    p.add_argument("--steps", type=int, default=60, help="timed actions per mode")
    p.add_argument(
        "--full-steps", type=int, default=None, help="timed actions for full recompute (default: --steps / 2)"
    )
    p.add_argument("--threads", type=int, default=1, help="torch threads (0: PyTorch's default)")
    p.add_argument(
        "--summary-only",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="observation tokens read through the timestep summary only (config.summary_only; default: the preset's)",
    )
    p.add_argument("--device", default="cpu")
    p.add_argument(
        "--precision",
        choices=["auto", "fp32", "bf16"],
        default="auto",
        help="auto (gato eval's default): bf16 where the device runs it natively, else fp32; "
        "bf16: autocast with bf16 KV caches",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--profile",
        choices=["full_recompute", "kv_cache", "parallel"],
        default=None,
        help="print where that mode's timed actions spend their time (cProfile, top 15 by own time) to stderr",
    )
    args = p.parse_args()
    if args.device.startswith("cuda"):
        import torch

        if not torch.cuda.is_available():
            why = f"--device {args.device}: no CUDA device on this machine (torch {torch.__version__}); not run"
            print(why, file=sys.stderr)
            print(json.dumps({"bench": "action_latency", "ran": False, "reason": why, "machine": machine_info()}))
            raise SystemExit(1)
    args.precision, precision_why = bench_precision(args.precision, args.device)

    import gymnasium as gym
    import torch

    from gato.evaluate.context import make_prompt
    from gato.evaluate.policy import GatoPolicy
    from gato.evaluate.reference import RecomputePolicy
    from gato.model import GatoModel, get_preset
    from gato.tokenizers.sequence import window_size
    from gato.tokenizers.spec import TimestepSpec

    if args.threads:
        torch.set_num_threads(args.threads)
    torch.manual_seed(args.seed)
    overrides = {} if args.summary_only is None else {"summary_only": args.summary_only}
    model = GatoModel(get_preset(args.preset, zero_action_inputs=True, **overrides)).to(args.device).eval()
    size = window_size(model.config.summary_only)  # what the window and the prompt count
    obs_space = gym.spaces.Box(-np.inf, np.inf, (39,), np.float32)
    spec = TimestepSpec(obs_space, gym.spaces.Box(-1.0, 1.0, (4,), np.float32))
    rng = np.random.default_rng(args.seed)
    demo = spec.tokenize_episode(
        rng.normal(size=(DEMO_STEPS, 39)).astype(np.float32), rng.uniform(-1, 1, (DEMO_STEPS, 4)).astype(np.float32)
    )
    step_tokens = size(demo) // DEMO_STEPS
    prompt = make_prompt(demo, args.max_context // 2, size=size)
    sync = torch.cuda.synchronize if args.device.startswith("cuda") else (lambda: None)
    full_from = args.max_context - 3 * step_tokens
    modes = {
        "full_recompute": (RecomputePolicy, {}),
        "kv_cache": (GatoPolicy, {}),
        "parallel": (GatoPolicy, dict(parallel_actions=True)),
    }
    results = {}
    for name, (cls, kw) in modes.items():
        policy = cls(model, spec, prompt=prompt, max_context=args.max_context, precision=args.precision, **kw)
        obs_rng = np.random.default_rng(args.seed + 1)
        n_steps = args.steps if name != "full_recompute" else (args.full_steps or max(args.steps // 2, 1))
        warmup = (args.max_context - size(prompt)) // step_tokens  # fill the window before timing
        full, every, prefill = [], [], []
        prof = cProfile.Profile() if name == args.profile else None
        for i in range(warmup + n_steps):
            obs = obs_rng.normal(size=39).astype(np.float32)
            before, cuts = size(policy.window(0)), policy.stats["cuts"]
            sync()
            if prof is not None and i == warmup:
                prof.enable()
            t0 = time.perf_counter()
            policy.act(obs)
            sync()
            dt = time.perf_counter() - t0
            if i < warmup:
                continue
            every.append(dt)
            if policy.stats["cuts"] > cuts:  # the window was cut (and re-prefilled) at this step
                prefill.append(dt)
            elif before + step_tokens >= full_from:
                full.append(dt)
        if prof is not None:
            prof.disable()
            print(f"--profile {name}: {n_steps} actions (profiled, so slower than timed above)", file=sys.stderr)
            pstats.Stats(prof, stream=sys.stderr).sort_stats("tottime").print_stats(15)
        results[name] = {
            "full_context": stats(full),
            "all": stats(every),
            "prefill": stats(prefill),
            "forwards": policy.stats["forwards"],
            "tokens": policy.stats["tokens"],
        }
        r = results[name]
        print(
            f"{name:15s} full context: median {r['full_context'].get('median_ms', float('nan')):8.2f} ms  "
            f"p99 {r['full_context'].get('p99_ms', float('nan')):8.2f} ms (n={r['full_context']['n']})   "
            f"all steps: median {r['all']['median_ms']:8.2f} ms  p99 {r['all']['p99_ms']:8.2f} ms  "
            f"({r['prefill']['n']} re-prefills)",
            flush=True,
        )
    base = results["full_recompute"]["full_context"].get("median_ms")
    for name in ("kv_cache", "parallel"):
        m = results[name]["full_context"].get("median_ms")
        if base and m:
            results[name]["speedup_vs_full_recompute"] = round(base / m, 2)
    out = {
        "bench": "action_latency",
        "preset": args.preset,
        "params": model.num_parameters(),
        "max_context": args.max_context,
        "summary_only": model.config.summary_only,
        "prompt_tokens": size(prompt),
        "step_tokens": step_tokens,
        "device": args.device,
        "precision": args.precision,
        "precision_reason": precision_why,
        "results": results,
        "machine": machine_info(device=args.device),
    }
    print(json.dumps(out))


if __name__ == "__main__":
    main()
