"""Can the model read the *current* observation? Action loss with and without rotary positions (``config.rope``).

Every timestep's observation tokens share local positions (paper appendix C.3), so without an order signal in
attention the separator cannot tell the current value at a position from the same position in older
timesteps. Task: i.i.d. observations of 4 discrete values, action = the current observation's second value.
A model that reads the current observation drives the action loss to ~0; one that cannot stays at the
marginal entropy ln 4 = 1.386. Both variants train from the same seed on the same batches.

    python bench/order_signal.py [--steps 150] [--threads 1]

The last line is one JSON object: loss curves (means over 10 steps) and the loss ratio at the end.
"""

from __future__ import annotations

import argparse
import json
import math
import time

import gymnasium as gym
import numpy as np
import torch
from _machine import machine_info

from gato.model.configuration_gato import get_preset
from gato.model.modeling_gato import GatoModel
from gato.tokenizers.sequence import collate
from gato.tokenizers.spec import TimestepSpec


def copy_task_losses(rope: bool, steps: int, *, seed: int = 0, seq_len: int = 96, batch: int = 16) -> list[float]:
    """Per-step losses (all targets are actions) of a ``debug`` model trained on the copy-current-value task."""
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    spec = TimestepSpec(gym.spaces.Box(0, 3, (4,), np.uint8), gym.spaces.Discrete(4))
    model = GatoModel(get_preset("debug", rope=rope, stochastic_depth=0.0))
    opt = torch.optim.AdamW(model.parameters(), lr=3e-3, weight_decay=0.0)
    losses = []
    for _ in range(steps):
        seqs = []
        for _ in range(batch):
            obs = rng.integers(0, 4, (seq_len // 6, 4)).astype(np.uint8)  # 6 tokens per timestep
            seqs.append(spec.tokenize_episode(obs, obs[:, 1].astype(np.int64)))
        out = model(collate(seqs, seq_len, train=True, rng=rng))
        opt.zero_grad()
        out.loss.backward()
        opt.step()
        losses.append(out.loss.item())
    return losses


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=150)
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    out: dict = {"bench": "order_signal", "steps": args.steps, "marginal_entropy": math.log(4)}
    for rope in (True, False):
        t0 = time.perf_counter()
        losses = copy_task_losses(rope, args.steps)
        curve = [round(float(np.mean(losses[i : i + 10])), 3) for i in range(0, len(losses), 10)]
        key = "rope" if rope else "no_order_signal"
        out[key] = {"curve_per_10_steps": curve, "final": curve[-1], "seconds": round(time.perf_counter() - t0, 1)}
        print(f"{key:>16}: final action loss {curve[-1]:.3f} nats  (curve {curve})")
    out["final_loss_ratio_no_order_over_rope"] = round(out["no_order_signal"]["final"] / out["rope"]["final"], 1)
    out["machine"] = machine_info()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
