"""A parametric floor: an MLP behaviour-cloned on the current observation alone, played closed loop.

Where ``bench/learnability.py`` asks whether ``tiny`` learns a task in minutes, this asks what a small network
needs on the same demonstrations, so a failure can be told apart: if the MLP also fails at ``tiny``'s sample
count (batches × 256 observation-action pairs) and succeeds with more, the task is sample-bound; if it succeeds
with few, ``tiny``'s representation or context is what fails. Features (``--features``): ``raw`` (each value
divided by its standard deviation over the data), ``mu`` (the mu-law code Gato's tokenizer bins, appendix B,
before binning), ``fourier`` (the code and ``sin(2^j pi c), cos(2^j pi c) - 1``, j < 3: ``GatoConfig.value_octaves=3``).
A 2 × 256 GELU MLP, Adam 1e-3, batches of 256; discrete actions: cross-entropy and the argmax; a ``Box``
action (``--head``): ``regress``, mean squared error, clipped to the box; or ``bins``, Gato's output (appendix
B): each dimension a 1024-way classification over its bin, cross-entropy, decoded at the median bin's centre
(``gato eval``'s default), which asks whether the classified action itself is what ``tiny`` cannot learn; or
``gauss``, the same bins and loss with each dimension's logits ``(c mu - c^2/2) / 0.1^2`` (``c`` a bin's centre,
``mu`` the network's output), the Gaussian ``GatoConfig.continuous_output_sigma=0.1`` puts on them.
``--episodes`` closed-loop episodes on seeds ``--seed + i``,
normalized with the card's random and expert returns.

    python bench/mlp_floor.py --data DATA/control__LunarLander-v3 --features mu --iters 300 1000
    python bench/mlp_floor.py --data DATA/control__Pendulum-v1 --features raw mu fourier --iters 1000 6000
    python bench/mlp_floor.py --data DATA/metaworld__reach-v3 --head regress bins --iters 100 300 1000

The last line printed is one JSON object with every figure and the machine.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
from _machine import machine_info

GAUSS_SIGMA = 0.1  # bench/learnability.py's OUTPUT_SIGMA


def load(task_dir: Path):
    """(observations (N, d) float32, actions (N,) int or (N, k) float32, card) of a one-field task dir."""
    from gato.data.store import load_episodes, read_card

    eps = load_episodes(task_dir).episodes
    keys = sorted(eps[0].observations)
    if len(keys) != 1 or len(eps[0].actions) != 1:
        raise SystemExit(f"{task_dir}: the MLP floor takes one observation and one action field, got {keys}")
    k, a = keys[0], next(iter(eps[0].actions))
    x = np.concatenate([np.asarray(e.observations[k][: e.length], np.float32).reshape(e.length, -1) for e in eps])
    y = np.concatenate([np.asarray(e.actions[a][: e.length]).reshape(e.length, -1) for e in eps])
    return x, y, read_card(task_dir)


def features(x: np.ndarray, kind: str, std: np.ndarray) -> np.ndarray:
    from gato.tokenizers.values import mu_law

    x = np.asarray(x, np.float32).reshape(-1, std.shape[0])
    if kind == "raw":
        return (x / std).astype(np.float32)
    c = np.clip(mu_law(x), -1.0, 1.0)
    if kind == "mu":
        return c.astype(np.float32)
    import torch

    from gato.model.embedding import value_features

    # "fourier": the features GatoConfig.value_octaves=3 gives the model's value term, per value
    return value_features(torch.from_numpy(c.astype(np.float32)), 7).flatten(-2).numpy()


def train_and_play(
    x, y, discrete: bool, kind: str, iters: int, task, episodes: int, seed: int, head: str = "regress"
) -> dict:
    import torch
    import torch.nn as nn

    from gato.tokenizers.values import CONTINUOUS_BINS, CONTINUOUS_OFFSET, detokenize_continuous, tokenize_continuous

    torch.manual_seed(0)
    std = x.std(0) + 1e-6
    xt = torch.tensor(features(x, kind, std))
    bins = not discrete and head in ("bins", "gauss")
    centres = torch.tensor(detokenize_continuous(np.arange(CONTINUOUS_BINS) + CONTINUOUS_OFFSET, compand=False))
    if discrete:
        yt = torch.tensor(y[:, 0].astype(np.int64))
    elif bins:  # (N, k) bin indices, actions binned uncompanded as the tokenizer does
        yt = torch.tensor(tokenize_continuous(y, compand=False).reshape(y.shape) - CONTINUOUS_OFFSET)
    else:
        yt = torch.tensor(y.astype(np.float32))
    n_dims = y.shape[1]
    out = int(yt.max()) + 1 if discrete else (n_dims * CONTINUOUS_BINS if head == "bins" else n_dims)
    net = nn.Sequential(nn.Linear(xt.shape[1], 256), nn.GELU(), nn.Linear(256, 256), nn.GELU(), nn.Linear(256, out))
    opt = torch.optim.Adam(net.parameters(), 1e-3)

    def bin_logits(pred):  # (B, n_dims, 1024)
        if head == "gauss":
            mu = pred.unsqueeze(-1).float()
            return (mu * centres.float() - 0.5 * centres.float() ** 2) / GAUSS_SIGMA**2
        return pred.view(-1, n_dims, CONTINUOUS_BINS)

    t0, loss = time.perf_counter(), torch.tensor(0.0)
    for _ in range(iters):
        i = torch.randint(0, len(xt), (256,))
        pred = net(xt[i])
        if discrete:
            loss = nn.functional.cross_entropy(pred, yt[i])
        elif bins:
            loss = nn.functional.cross_entropy(bin_logits(pred).reshape(-1, CONTINUOUS_BINS), yt[i].reshape(-1))
        else:
            loss = ((pred - yt[i]) ** 2).mean()
        opt.zero_grad()
        loss.backward()
        opt.step()
    train_s = time.perf_counter() - t0
    returns = []
    for k in range(episodes):
        env = task.make_env(seed=seed + k)
        obs, _ = env.reset(seed=seed + k)
        total = 0.0
        for _ in range(task.max_episode_steps):
            with torch.no_grad():
                p = net(torch.tensor(features(obs, kind, std)))[0]
            if discrete:
                action = int(p.argmax())
            elif bins:  # the median bin: the first whose cumulative probability reaches 1/2
                cdf = bin_logits(p[None])[0].softmax(-1).cumsum(-1)
                b = (cdf < 0.5).sum(-1).clamp(max=CONTINUOUS_BINS - 1).numpy()
                action = detokenize_continuous(b + CONTINUOUS_OFFSET, compand=False).astype(np.float32)
            else:
                action = np.clip(p.numpy(), env.action_space.low, env.action_space.high).astype(np.float32)
            obs, r, term, trunc, _ = env.step(action)
            total += float(r)
            if term or trunc:
                break
        env.close()
        returns.append(total)
    return {
        "features": kind,
        "head": "classes" if discrete else head,
        "iters": iters,
        "samples": iters * 256,
        "final_loss": round(loss.item(), 4),
        "train_s": round(train_s, 1),
        "mean_return": float(np.mean(returns)),
        "returns": returns,
    }


def main() -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--data", required=True, help="one collected task directory")
    ap.add_argument("--features", nargs="+", default=["mu"], choices=("raw", "mu", "fourier"))
    ap.add_argument("--iters", nargs="+", type=int, default=[300, 1000], help="Adam steps of 256 pairs")
    ap.add_argument(
        "--head", nargs="+", default=["regress"], choices=("regress", "bins", "gauss"), help="a Box action's output"
    )
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--seed", type=int, default=2_000_000_000, help="episode i: seed SEED + i (unseen in collection)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    if min(args.iters) < 1 or args.episodes < 1:
        ap.error("--iters and --episodes must be >= 1")
    if not (Path(args.data) / "card.json").is_file():
        ap.error(f"--data {args.data}: not a collected task directory (no card.json); `gato collect TASK --out DIR`")
    import torch

    from gato.data.registry import get_task
    from gato.evaluate.report import normalized_score

    torch.set_num_threads(args.threads)
    x, y, card = load(Path(args.data))
    task = get_task(card["task"])
    env = task.make_env()
    discrete = not hasattr(env.action_space, "low")
    env.close()
    rows = []
    heads = ["classes"] if discrete else args.head
    for kind, head, iters in ((f, h, i) for f in args.features for h in heads for i in args.iters):
        row = train_and_play(x, y, discrete, kind, iters, task, args.episodes, args.seed, head)
        ref = (card["random_return"], card["expert_return"])
        row["normalized"] = float(normalized_score(row["mean_return"], *ref))
        rows.append(row)
        print(
            f"{card['task']:32s} {kind:4s} {head:7s} {iters:6d} iters "
            f"({row['samples']:,} pairs, {row['train_s']:.0f} s): "
            f"return {row['mean_return']:9.1f}  normalized {row['normalized']:6.1f}",
            flush=True,
        )
    out = {
        "bench": "mlp_floor",
        "task": card["task"],
        "pairs": int(len(x)),
        "episodes": args.episodes,
        "seed": args.seed,
        "random_return": card["random_return"],
        "expert_return": card["expert_return"],
        "rows": rows,
        "machine": machine_info(),
    }
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
