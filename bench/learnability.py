"""Can ``tiny`` learn ONE task at a time in a few CPU minutes? Closed-loop scores on unseen seeds, per task.

For each task: collect expert demonstrations (``gato collect``'s ``collect_task``, collection seeds 0..N-1,
cached in ``--work``), train ``tiny`` on that task alone for ``--minutes`` of training (time-based cosine, so
the learning rate reaches its floor when the budget ends), evaluate it like ``gato eval`` does (prompted,
greedy, batched, ``--episodes`` episodes on seeds ``--seed + i``, disjoint from the collection seeds), and beside
it a non-parametric floor on the same demonstrations: a 1-nearest-neighbour "retrieve and play" agent (the
expert's action at the closest stored, standardized observation; REGENT, Sridhar et al., ICLR 2025), on the
same seeds and step cap, normalized with the same random and expert returns.

Arms (``--arms``): comma-separated subsets of ``ve`` (value embedding), ``vo`` (value-aware output rows),
``za`` (zero action inputs), ``ls`` (a Gaussian label over neighbouring bins for continuous actions), ``ke``
(modality embedding), ``ot`` (observation text as a target), ``pk`` (packed windows), ``nl`` (no lookup row
for continuous observations), ``ew`` (half the windows start in an episode's first 64 timesteps, ``gato train
--early-windows 0.5``), ``so`` (observation tokens read through the timestep summary only, ``gato train
--summary-only``; with ``ts``); ``base`` is the paper's literal reading (none of them); ``preset`` is the preset's
defaults, and ``preset+P+...`` the preset's defaults with parts ``P...`` turned on. Each arm of each task is a
separate run in ``--work/runs``; a finished run or evaluation is reused when the bench is run again, so an
interrupted bench continues. ``--decodes`` evaluates each run with several greedy decodes of continuous
actions. ``--noise P`` trains on demonstrations collected with ``gato collect --noise P`` (noise injection) and
scores them against the clean data's references.

    python bench/learnability.py --tasks control/CartPole-v1 metaworld/reach-v3 --arms preset,base --minutes 3

Prints one table row per (task, arm) and, last, one JSON object with every figure and the machine.
"""

from __future__ import annotations

import argparse
import fnmatch
import json
import sys
import time
from pathlib import Path

import numpy as np
from _machine import machine_info

# task -> (episodes to collect, step cap for evaluation or None: the task's own limit)
TASKS: dict[str, tuple[int, int | None]] = {
    "control/CartPole-v1": (30, None),
    "control/MountainCar-v0": (50, None),
    "control/Acrobot-v1": (50, None),
    "control/LunarLander-v3": (50, None),
    "control/Pendulum-v1": (50, None),
    "babyai/BabyAI-GoToRedBall-v0": (2000, None),
    "babyai/BabyAI-GoToLocal-v0": (2000, None),
    "sokoban/Sokoban-6x6-1box": (1000, None),
    "metaworld/reach-v3": (40, None),
    "metaworld/button-press-topdown-v3": (40, None),
    "dmc/cartpole-balance": (20, None),
    "atari/Breakout": (10, 2000),
}
ARM_FLAGS = {
    "ve": "value_embedding",
    "vo": "value_output",
    "za": "zero_action_inputs",
    "ls": "label_sigma",
    "ke": "kind_embedding",
    "ot": "obs_text_targets",
    "pk": "pack",
    "nl": "observation_lookup",  # inverted below: the arm drops the lookup row
    "ts": "timestep_summary",
    "so": "summary_only",  # needs ts: observation tokens leave the sequence after the summary
    "vf": "value_octaves",  # an int below: the arm sets VALUE_OCTAVES
    "go": "output_sigma",  # a float below: the arm sets OUTPUT_SIGMA
    "ew": "early_windows",  # a float below: the arm sets EARLY_WINDOWS (a sampler option, not the model's)
}
LABEL_SIGMA = 8.0
VALUE_OCTAVES = 3
OUTPUT_SIGMA = 0.1
EARLY_WINDOWS = 0.5


def arm_overrides(arm: str) -> dict:
    """TrainConfig overrides of an arm name ('preset': none; 'base': every addition off; 'preset+P+...': only the
    parts P turned on, the rest left to the preset)."""
    if arm == "preset":
        return {}
    on_preset = arm.startswith("preset+")
    parts = set() if arm == "base" else set(arm.removeprefix("preset+").split("+"))
    unknown = parts - set(ARM_FLAGS)
    if unknown:
        raise ValueError(f"--arms: unknown part(s) {sorted(unknown)} in {arm!r}; parts: {sorted(ARM_FLAGS)}")
    out = {flag: (k in parts) for k, flag in ARM_FLAGS.items()}
    out["observation_lookup"] = "nl" not in parts
    out["label_sigma"] = LABEL_SIGMA if "ls" in parts else 0.0
    out["value_octaves"] = VALUE_OCTAVES if "vf" in parts else 0
    out["output_sigma"] = OUTPUT_SIGMA if "go" in parts else 0.0
    out["early_windows"] = EARLY_WINDOWS if "ew" in parts else 0.0
    if on_preset:  # what the parts turn on, and nothing else ('nl' sets observation_lookup False above)
        return {ARM_FLAGS[k]: out[ARM_FLAGS[k]] for k in parts}
    return out


def preset_digest(preset: str = "tiny") -> str:
    """8 hex digits of ``preset``'s model config and training defaults: the run directory of the 'preset' arm
    changes with either."""
    import hashlib

    from gato.model import get_preset
    from gato.train.config import PRESET_DEFAULTS

    key = {**get_preset(preset).to_dict(), "train_defaults": PRESET_DEFAULTS.get(preset, {})}
    return hashlib.sha1(json.dumps(key, sort_keys=True).encode()).hexdigest()[:8]


def collect(task_id: str, data: Path, episodes: int, noise: float = 0.0) -> Path:
    from gato.data.collect import collect_task
    from gato.data.store import task_dir_name

    collect_task(task_id, data, episodes=episodes, seed=0, workers=1, progress=False, noise=noise)
    return data / task_dir_name(task_id)


def arm_model_config(arm: str, preset: str = "tiny") -> dict:
    """The model config (``config.json``'s dict) that training ``arm`` on ``preset`` would save now."""
    from gato.model import get_preset
    from gato.train.config import TrainConfig
    from gato.train.loop import _model_config

    cfg = TrainConfig(out="-", preset=preset, data=("-",), **arm_overrides(arm)).resolved()
    # any narrowed size stands for "live": the trainer takes the tokenizer's (1,024 without one)
    return _model_config(get_preset(preset), cfg).replace(text_vocab_size=1024 if cfg.live_vocab else 0).to_dict()


def cached_run_matches(run: Path, arm: str, preset: str = "tiny") -> bool:
    """Whether the finished run in ``run`` trained the model config ``arm`` would train now: a run cached under
    an earlier preset (a field added since, a default changed) is trained again, never silently reused."""
    from gato.model import GatoConfig
    from gato.train.checkpoint import latest_checkpoint

    ckpt = latest_checkpoint(run)
    if ckpt is None or not (Path(ckpt) / "config.json").is_file():
        return False
    # a field the saved config lacks takes its class default, which reproduces what the run trained
    saved = GatoConfig.load(Path(ckpt) / "config.json").to_dict()
    now = arm_model_config(arm, preset)
    # the trainer sizes text_vocab_size from the task's tokenizer: only whether it narrows the output is known here
    live = bool(now.pop("text_vocab_size"))
    return bool(saved.pop("text_vocab_size")) == live and saved == now


def train_arm(
    task_dir: Path,
    run: Path,
    arm: str,
    minutes: float,
    threads: int,
    precision: str,
    seq_len,
    batch,
    lr=None,
    compile=False,
    preset: str = "tiny",
) -> dict:
    from gato.train.checkpoint import latest_checkpoint
    from gato.train.config import TrainConfig
    from gato.train.loop import train

    done = run / "done.json"
    if done.is_file() and cached_run_matches(run, arm, preset):
        return json.loads(done.read_text())
    if done.is_file() or latest_checkpoint(run) is not None:  # stale or interrupted: train again from scratch
        import shutil

        print(f"learnability: {run.name}: {'stale' if done.is_file() else 'interrupted'} run, training again")
        shutil.rmtree(run)
    cfg = TrainConfig(
        out=str(run),
        preset=preset,
        data=(str(task_dir),),
        steps=1_000_000,
        max_minutes=minutes,
        save_every=1_000_000,
        log_every=25,
        num_threads=threads,
        precision=precision,
        progress=False,
        seq_len=seq_len,
        batch_size=batch,
        lr=lr,
        compile=compile,
        **arm_overrides(arm),
    )
    t0 = time.perf_counter()
    hist = train(cfg)
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines() if line.strip()]
    last = rows[-1] if rows else {}
    steps = hist[-1]["step"] if hist else 0
    tc = json.loads((Path(latest_checkpoint(run)) / "trainer_state.json").read_text())["train_config"]
    out = {
        "steps": steps,
        "train_s": round(time.perf_counter() - t0, 1),
        "tokens": steps * tc["batch_size"] * tc["seq_len"],
        "seq_len": tc["seq_len"],
        "batch_size": tc["batch_size"],
        "final_loss": round(hist[-1]["loss"], 4) if hist else None,
        "action_loss": next((last[k] for k in last if k.endswith("action_loss") or k == "loss/action"), None),
    }
    done.write_text(json.dumps(out))
    return out


def evaluate_arm(
    run: Path, data: Path, task_id: str, out: Path, episodes: int, seed: int, max_steps, precision, decode: str = "mode"
):
    from gato.evaluate.suite import SuiteConfig, run_suite

    info_path = out / "eval_info.json"
    if not info_path.is_file():
        run_suite(
            SuiteConfig(
                checkpoint=str(run),
                tasks=[task_id],
                episodes=episodes,
                out=str(out),
                batch=episodes,
                seed=seed,
                data=str(data),
                max_steps=max_steps,
                reference_episodes=10,  # only a capped task measures its references (under the same cap)
                precision=precision,
                continuous_decode=decode,
            ),
            log=lambda *a: None,
        )
    return json.loads(info_path.read_text())["tasks"][task_id]


# ---- the 1-nearest-neighbour floor ---------------------------------------------------------------------------
class NearestNeighbour:
    """The expert's action at the closest stored observation (standardized Euclidean distance over the numeric
    fields), among the stored steps whose text fields (a BabyAI mission) equal the query's when there are any."""

    def __init__(self, task_dir: Path):
        from gato.data.store import load_episodes

        eps = load_episodes(task_dir).episodes
        keys = sorted(eps[0].observations)
        self.text = [k for k in keys if isinstance(eps[0].observations[k], list)]
        self.num = [k for k in keys if k not in self.text]
        x, texts, acts = [], [], []
        for ep in eps:
            n = ep.length
            x.append(
                np.concatenate([np.asarray(ep.observations[k][:n], np.float32).reshape(n, -1) for k in self.num], 1)
            )
            texts += [tuple(str(ep.observations[k][t]) for k in self.text) for t in range(n)]
            acts += [{k: np.asarray(v[t]) for k, v in ep.actions.items()} for t in range(n)]
        x = np.concatenate(x)
        self.mean, self.std = x.mean(0), np.maximum(x.std(0), 1e-6)
        self.x, self.acts, self.states = (x - self.mean) / self.std, acts, len(acts)
        groups: dict[tuple, list[int]] = {}
        for i, k in enumerate(texts):
            groups.setdefault(k, []).append(i)
        self.groups = {k: np.asarray(v) for k, v in groups.items()}
        self.all = np.arange(len(acts))

    def act(self, obs):
        from gato.tokenizers.spec import flatten_dict, unflatten_dict

        flat = flatten_dict(obs)
        q = np.concatenate([np.asarray(flat[k], np.float32).ravel() for k in self.num])
        idx = self.groups.get(tuple(str(flat[k]) for k in self.text), self.all)
        best = idx[int(np.argmin(((self.x[idx] - (q - self.mean) / self.std) ** 2).sum(1)))]
        a = unflatten_dict(self.acts[best])
        return a.item() if isinstance(a, np.ndarray) and a.ndim == 0 else a


def nn_floor(task_id: str, task_dir: Path, episodes: int, seed: int, max_steps: int | None) -> dict:
    from gato.data import registry

    task = registry.get_task(task_id)
    agent = NearestNeighbour(task_dir)
    cap = min(task.max_episode_steps, max_steps or task.max_episode_steps)
    returns = []
    for i in range(episodes):
        env = task.make_env(seed=seed + i)
        obs, _ = env.reset(seed=seed + i)
        total, t = 0.0, 0
        while t < cap:
            obs, r, term, trunc, _ = env.step(agent.act(obs))
            total, t = total + float(r), t + 1
            if term or trunc:
                break
        env.close()
        returns.append(total)
    return {"mean_return": float(np.mean(returns)), "states": agent.states}


def continuous_actions(task_id: str) -> bool:
    """Whether the task's action space holds a continuous (Box) part."""
    import gymnasium as gym

    from gato.data import registry

    env = registry.get_task(task_id).make_env()
    try:
        space = env.action_space
        parts = space.spaces.values() if isinstance(space, gym.spaces.Dict) else [space]
        return any(isinstance(p, gym.spaces.Box) for p in parts)
    finally:
        env.close()


def floor_of(floor, nn_path: Path, tid: str, task_dir: Path, ev: dict, args, cap):
    """The 1-NN floor of a task (read from ``nn_path`` when measured before), None with ``--no-nn``."""
    if floor is not None or args.no_nn:
        return floor
    if nn_path.is_file():
        return json.loads(nn_path.read_text())
    floor = nn_floor(tid, task_dir, args.episodes, args.seed, cap)
    floor["normalized"] = normalized(floor["mean_return"], ev["random_return"], ev["expert_return"])
    nn_path.parent.mkdir(parents=True, exist_ok=True)
    nn_path.write_text(json.dumps(floor))
    return floor


def normalized(ret: float, rnd, exp):
    from gato.evaluate.report import normalized_score

    try:
        return float(normalized_score(ret, rnd, exp))
    except (TypeError, ValueError, ZeroDivisionError):
        return None


def main(argv=None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tasks", nargs="+", default=list(TASKS), help="task ids or fnmatch patterns over the defaults")
    ap.add_argument("--arms", default="preset", help="comma-separated arms, e.g. preset,base,ve,za,ve+za,preset+ew")
    ap.add_argument("--minutes", type=float, default=4.0, help="training minutes per run (time-based cosine)")
    ap.add_argument("--episodes", type=int, default=20, help="closed-loop episodes per run, on unseen seeds")
    ap.add_argument("--seed", type=int, default=2_000_000_000, help="episode i uses seed SEED + i (collection: 0 + i)")
    ap.add_argument("--work", default="runs/learnability", help="data, runs and evaluations (reused when present)")
    ap.add_argument("--threads", type=int, default=2, help="torch threads")
    ap.add_argument("--seq-len", type=int, default=None, help="training sequence length (default: the preset's)")
    ap.add_argument("--batch-size", type=int, default=None, help="training batch size (default: the preset's)")
    ap.add_argument("--lr", type=float, default=None, help="peak learning rate (default: the preset's)")
    ap.add_argument("--compile", action="store_true", help="gato train --compile (compiled blocks)")
    ap.add_argument("--preset", default="tiny", help="model preset trained on each task (a CPU preset)")
    ap.add_argument("--precision", default="fp32", help="training and evaluation precision")
    ap.add_argument(
        "--decodes",
        default="median",
        help="comma-separated greedy decodes of continuous actions to evaluate (mode, median: gato eval's default, "
        "mean)",
    )
    ap.add_argument(
        "--noise",
        type=float,
        default=0.0,
        help="train on demonstrations collected with gato collect --noise P (noise injection; data in "
        "--work/data-noiseP, runs suffixed __nP, arms labelled +nP); evaluation prompts and normalization stay the "
        "clean data's, so arms with and without noise are scored alike",
    )
    ap.add_argument("--no-nn", action="store_true", help="skip the 1-nearest-neighbour floor")
    ap.add_argument("--report", action="store_true", help="only print the table of every finished run in --work")
    args = ap.parse_args(argv)
    if args.minutes <= 0 or args.episodes < 1:
        ap.error("--minutes must be > 0 and --episodes >= 1")
    if not 0.0 <= args.noise < 1.0:
        ap.error(f"--noise {args.noise}: a probability in [0, 1)")
    tasks = [t for p in args.tasks for t in (fnmatch.filter(TASKS, p) or [p])]
    arms = [a.strip() for a in args.arms.split(",") if a.strip()]
    for a in arms:
        arm_overrides(a)
    decodes = [d.strip() for d in args.decodes.split(",") if d.strip()]
    from gato.utils.decoding import DECODES

    if not decodes or set(decodes) - set(DECODES):
        ap.error(f"--decodes: {args.decodes!r}; each one of {DECODES}")
    work = Path(args.work)
    if args.report:  # every finished run in --work, one table
        rows = [json.loads(p.read_text()) for p in sorted(work.glob("runs/*/row*.json"))]
        print(markdown(rows, runs=True))
        return {"bench": "learnability", "rows": rows, "machine": machine_info()}
    data = work / "data"
    rows = []
    for tid in tasks:
        n_eps, cap = TASKS.get(tid, (50, None))
        task_dir = collect(tid, data, n_eps)
        noisy, tag = (f"__n{args.noise:g}", f"+n{args.noise:g}") if args.noise else ("", "")  # run name, arm label
        if args.noise:
            task_dir = collect(tid, work / f"data-noise{args.noise:g}", n_eps, args.noise)
        floor = None
        nn_path = work / "nn" / f"{task_dir.name}{noisy}.json"
        # the decode of a continuous action is moot for a task without one: evaluated once, unlabelled
        task_decodes = decodes if continuous_actions(tid) else ["mode"]
        for arm in arms:
            shape = f"__L{args.seq_len}" if args.seq_len else ""
            shape += f"__B{args.batch_size}" if args.batch_size else ""
            shape += f"__lr{args.lr:g}" if args.lr else ""
            shape += "__compiled" if args.compile else ""
            shape += f"__{args.preset}" if args.preset != "tiny" else ""
            shape += noisy
            # 'preset' names what the preset is now: a run cached under an earlier preset is not reused
            name = arm.replace("preset", f"preset-{preset_digest(args.preset)}", 1) if arm.startswith("preset") else arm
            run = work / "runs" / f"{task_dir.name}__{name}__{args.minutes:g}m{shape}"
            tr = train_arm(
                task_dir,
                run,
                arm,
                args.minutes,
                args.threads,
                args.precision,
                args.seq_len,
                args.batch_size,
                args.lr,
                args.compile,
                args.preset,
            )
            for decode in task_decodes:
                ev_dir = run / ("eval" if decode == "mode" else f"eval__{decode}")
                ev = evaluate_arm(run, data, tid, ev_dir, args.episodes, args.seed, cap, args.precision, decode)
                floor = floor_of(floor, nn_path, tid, task_dir, ev, args, cap)
                label = arm + tag + ("" if decode == "mode" else f"@{decode}")
                row = {
                    "task": tid,
                    "arm": label,
                    **tr,
                    "normalized": ev.get("normalized_score"),
                    "mean_return": ev.get("mean_return"),
                    "random_return": ev.get("random_return"),
                    "expert_return": ev.get("expert_return"),
                    "success_rate": ev.get("success_rate"),
                    "nn_normalized": floor and floor.get("normalized"),
                    "nn_states": floor and floor.get("states"),
                }
                rows.append(row)
                name = "row.json" if decode == "mode" else f"row__{decode}.json"
                (run / name).write_text(json.dumps({**row, "run": run.name}))
                f = lambda v: "-" if v is None else f"{v:.1f}"  # noqa: E731
                print(
                    f"{tid:36s} {label:10s} steps {tr['steps']:5d}  normalized {f(row['normalized']):>6s}  "
                    f"return {f(row['mean_return']):>7s}  1-NN {f(row['nn_normalized']):>6s}",
                    flush=True,
                )
    import torch

    out = {
        "bench": "learnability",
        "minutes": args.minutes,
        "episodes": args.episodes,
        "seed": args.seed,
        "precision": args.precision,
        "rows": rows,
        "machine": machine_info() | {"torch_threads": torch.get_num_threads()},
    }
    md = work / "learnability.md"
    md.write_text(markdown(rows) + "\n")
    print(f"table: {md}")
    print(json.dumps(out))
    return out


def markdown(rows: list[dict], runs: bool = False) -> str:
    """One row per (task, arm): steps, tokens, normalized score, success, mean return, the 1-NN floor; with
    ``runs`` the run directory's name too (it holds the budget and any non-default shape)."""
    f = lambda v, p=1: "–" if v is None else f"{v:.{p}f}"  # noqa: E731
    head = "| task | arm | steps | tokens | normalized | success | return | 1-NN normalized |"
    lines = [head + (" run |" if runs else ""), "|---|---|---|---|---|---|---|---|" + ("---|" if runs else "")]
    for r in rows:
        lines.append(
            f"| {r['task']} | {r['arm']} | {r['steps']} | {r['tokens']:,} | {f(r['normalized'])} | "
            f"{f(r['success_rate'], 2)} | {f(r['mean_return'], 2)} | {f(r['nn_normalized'])} |"
            + (f" `{r.get('run', '')}` |" if runs else "")
        )
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main() and 0)
