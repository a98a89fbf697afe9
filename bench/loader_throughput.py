"""Loader throughput: ``MixtureSampler.next_batch()`` tokens/s against the trainer's consumption rate.

    .venv/bin/python bench/loader_throughput.py                      # synthetic data in three domains
    .venv/bin/python bench/loader_throughput.py --data DATA/         # collected task dirs
    .venv/bin/python bench/loader_throughput.py --no-model --trainer-tokens-per-s 7000

The trainer rate is measured here with a ``gato.model`` preset (fwd + bwd + AdamW on CPU, ``--precision``
auto: bf16 autocast where the CPU runs bf16 natively, else fp32)
unless ``--no-model``; ``--trainer-tokens-per-s`` is the fallback (7000 tok/s: the tiny-model rate measured
on this project's 2-core CPU machine). The ratio says how many trainer processes one loader keeps fed.
Padding: the share of window tokens that are padding, per domain, for the literal sampler (episodes shorter than
the window are padded) and for ``pack=True`` (the following episodes fill the window), over ``--batches``
batches of each; the loader rate is measured with ``--pack`` (default on).
The last line printed is one JSON object with every figure and the machine.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from _machine import bench_precision, machine_info

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))


def synthetic(root: Path, episodes: int, seed: int = 0) -> list[str]:
    """Three domains shaped like the real ones: Meta-World (39-d state, 4-d action, 200 steps), BabyAI
    (7x7x3 symbolic grid + direction + text mission, Discrete(7), ~30 steps) and Sokoban-like pixels
    (80x80 RGB = 25 patches, Discrete(5), ~40 steps)."""
    import gymnasium as gym

    from gato.data.store import Episode, EpisodeWriter

    rng = np.random.default_rng(seed)
    sp = gym.spaces
    kinds = {
        "mw/state": (sp.Box(-np.inf, np.inf, (39,), np.float32), sp.Box(-1, 1, (4,), np.float32), 200),
        "grid/babyai-like": (
            sp.Dict(
                {
                    "image": sp.Box(0, 10, (7, 7, 3), np.uint8),
                    "direction": sp.Discrete(4),
                    "mission": sp.Text(64, charset="abcdefghijklmnopqrstuvwxyz "),
                }
            ),
            sp.Discrete(7),
            30,
        ),
        "pix/sokoban-like": (sp.Box(0, 255, (80, 80, 3), np.uint8), sp.Discrete(5), 40),
    }
    colors, objs = ["red", "green", "blue", "purple"], ["ball", "box", "key"]
    for tid, (obs_space, act_space, steps) in kinds.items():
        w = EpisodeWriter(
            root / tid.replace("/", "__"),
            task_id=tid,
            domain=tid.split("/")[0],
            observation_space=obs_space,
            action_space=act_space,
        )
        for i in range(episodes):
            t = int(steps * rng.uniform(0.5, 1.5))
            if tid.startswith("mw"):
                obs = {"": rng.normal(size=(t + 1, 39)).astype(np.float32)}
                act = {"": rng.uniform(-1, 1, (t, 4)).astype(np.float32)}
            elif tid.startswith("grid"):
                m = f"go to the {colors[i % 4]} {objs[i % 3]}"
                obs = {
                    "image": rng.integers(0, 11, (t + 1, 7, 7, 3)).astype(np.uint8),
                    "direction": rng.integers(0, 4, t + 1),
                    "mission": [m] * (t + 1),
                }
                act = {"": rng.integers(0, 7, t)}
            else:
                obs = {"": rng.integers(0, 256, (t + 1, 80, 80, 3)).astype(np.uint8)}
                act = {"": rng.integers(0, 5, t)}
            w.add(Episode(obs, act, np.ones(t), True, False, i))
        w.flush()
    return [str(root)]


def measure_model(preset: str, seq_len: int, batch_size: int, sampler, steps: int, precision: str) -> float | None:
    try:
        import torch

        from gato.model import GatoModel, get_preset
    except ImportError as e:
        print(f"no model measurement ({e})", file=sys.stderr)
        return None
    torch.manual_seed(0)
    model = GatoModel(get_preset(preset))
    opt = torch.optim.AdamW(model.parameters(), lr=1e-4)
    batches = [sampler.next_batch() for _ in range(steps + 2)]
    times = []
    for k, batch in enumerate(batches):
        t0 = time.perf_counter()
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=precision == "bf16"):
            out = model(batch)
        loss = out.loss_sum / max(float(out.num_targets), 1.0)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if k >= 2:  # two warm-up steps
            times.append(time.perf_counter() - t0)
    return batch_size * seq_len * len(times) / sum(times)


def padding_by_domain(sampler, batches: int) -> dict[str, float]:
    """Share of padding tokens per domain over ``batches`` batches."""
    pad, tot = np.zeros(len(sampler.domains)), np.zeros(len(sampler.domains))
    for i in range(batches):
        b = sampler.batch(i)
        rows_pad = (~b["valid"]).sum(1).numpy()
        for d, n in zip(b["domain"].numpy(), rows_pad):
            pad[d] += n
            tot[d] += b["valid"].shape[1]
    return {d: round(float(pad[k] / tot[k]), 4) for k, d in enumerate(sampler.domains) if tot[k]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", nargs="*", help="task dirs or parents (default: synthetic data)")
    ap.add_argument("--episodes", type=int, default=40, help="synthetic episodes per task")
    ap.add_argument("--seq-len", type=int, default=1024)
    ap.add_argument("--batch-size", type=int, default=8)
    ap.add_argument("--batches", type=int, default=100)
    ap.add_argument("--trainer-tokens-per-s", type=float, default=7000.0)
    ap.add_argument("--preset", default="tiny", help="model preset for the trainer-rate measurement")
    ap.add_argument("--model-steps", type=int, default=5)
    ap.add_argument("--no-model", action="store_true", help="do not measure a model; use --trainer-tokens-per-s")
    ap.add_argument("--no-pack", dest="pack", action="store_false", help="time the unpacked sampler")
    ap.add_argument("--precision", default="auto", choices=("auto", "bf16", "fp32"), help="of the trainer measurement")
    args = ap.parse_args()
    precision = None if args.no_model else bench_precision(args.precision, "cpu")[0]

    from gato.data.sampler import MixtureSampler

    with tempfile.TemporaryDirectory() as tmp:
        data = args.data or synthetic(Path(tmp), args.episodes)
        t0 = time.perf_counter()
        sampler = MixtureSampler(data, seq_len=args.seq_len, batch_size=args.batch_size, seed=0, pack=args.pack)
        init_s = time.perf_counter() - t0
        other = MixtureSampler(
            data,
            seq_len=args.seq_len,
            batch_size=args.batch_size,
            seed=0,
            pack=not args.pack,
            text_tokenizer=sampler.text_tokenizer,
        )
        by_pack = {args.pack: sampler, not args.pack: other}  # batch(i) does not move the timed sampler's cursor
        padding = {
            name: padding_by_domain(by_pack[pack], args.batches)
            for name, pack in (("unpacked", False), ("packed", True))
        }
        stats = sampler.stats()
        sampler.next_batch()  # warm-up
        valid, t0 = 0, time.perf_counter()
        for _ in range(args.batches):
            valid += int(sampler.next_batch()["valid"].sum())
        dt = time.perf_counter() - t0
        loader = args.batches * args.batch_size * args.seq_len / dt
        trainer, source = args.trainer_tokens_per_s, "argument"
        if not args.no_model:
            measured = measure_model(args.preset, args.seq_len, args.batch_size, sampler, args.model_steps, precision)
            if measured:
                trainer, source = measured, f"measured: {args.preset} fwd+bwd+AdamW, {precision}, CPU"
    print(f"tasks: {len(stats)}  domains: {sampler.domains}  tokens loaded: {sum(s['tokens'] for s in stats.values())}")
    print(f"sampler init (load + tokenize): {init_s:.2f} s")
    print(f"loader: {loader:,.0f} tok/s ({valid / dt:,.0f} non-padding tok/s), {args.batches / dt:.1f} batches/s")
    print(f"trainer: {trainer:,.0f} tok/s ({source}); loader / trainer = {loader / trainer:.1f}x")
    for dom in sampler.domains:
        u, p = padding["unpacked"].get(dom), padding["packed"].get(dom)
        print(f"padding {dom:12s} unpacked {100 * u:5.1f}%  packed {100 * p:5.1f}%" if u is not None else "")
    print(
        json.dumps(
            {
                "loader_tokens_per_s": round(loader),
                "loader_valid_tokens_per_s": round(valid / dt),
                "batches_per_s": round(args.batches / dt, 2),
                "init_s": round(init_s, 2),
                "trainer_tokens_per_s": round(trainer),
                "trainer_source": source,
                "ratio": round(loader / trainer, 2),
                "pack": args.pack,
                "padding_fraction": padding,
                "seq_len": args.seq_len,
                "batch_size": args.batch_size,
                "data": args.data or "synthetic",
                "tasks": len(stats),
                "machine": machine_info(torch=False, python=True),
            }
        )
    )


if __name__ == "__main__":
    main()
