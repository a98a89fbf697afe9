"""Does a checkpoint pick the expert's action on the states its *own* policy visits (DAgger-style labelling)?

``bench/action_vs_marginal.py`` scores actions teacher-forced (expert context, expert states) and
``bench/expert_state_replay.py`` scores them on the expert's states with the policy's own action history. Here
the policy drives: the checkpoint acts in the environment exactly as ``gato eval`` deploys it
(:class:`gato.evaluate.policy.BatchedPolicy` with the task's prompt from ``--data`` and the KV cache, greedy by
default, one row per episode, env and policy seeded with ``seed + i``), and at every state it visits the task's
expert labels that state with the action it would take (Ross et al. 2011, DAgger). The states are the policy's,
so errors compound: agreement far below the teacher-forced accuracy beside it means the model was trained on a
state distribution it does not reach.

How each domain's expert labels a visited state without acting (the env steps with the *policy's* action only;
the env's random generator is restored after every expert call):

- ``control/``: the scripted controllers (LQR, energy pumping, Gymnasium's LunarLander heuristic) are
  functions of the observation (and physical constants read once at reset);
- ``metaworld/``: Meta-World's scripted policy, a function of the observation;
- ``babyai/``: the BabyAI bot reads the env's internal state and keeps a plan; each step it replans with the
  action the policy actually took (``replan(action_taken)``, BabyAI's interface for off-bot trajectories; None
  when the policy took the bot's suggestion); a bot that gives up (an error, e.g. a box the policy opened)
  leaves that step unlabelled and is rebuilt from the env's state at the next step;
- ``sokoban/``: the optimal planner replans from the observed grid whenever it departs from its plan; a state
  with no plan (the policy made the level unsolvable, or the solver hit its limits) is unlabelled;
- kept RL experts (``atari/``, ``mujoco/``, ``dmc/``, ``dmc-pixels/``): the label is the *mode* of the expert's
  action distribution on the visited observation (its frame stack, normalization and privileged simulator
  state follow the visited trajectory);
- tasks without an expert, or with an expert of another kind (which might replay a plan regardless of the
  state), are skipped and named.

Figures per task: discrete actions, ``agreement`` (exact match of the whole action) with the policy's and the
expert's most frequent action and their shares; continuous actions, ``mean_abs_error`` per action dimension in
[-1, 1] units and ``within_0.1`` (fraction of steps with every dimension within 0.1). Beside them the episodes'
return, success rate and normalized score (card returns when ``--max-steps`` does not cap the task; otherwise
the stored demonstrations' returns over their first ``--max-steps`` steps and ``--reference-episodes`` capped
random rollouts), and ``teacher_forced``: ``bench/action_vs_marginal.py``'s figures on the task's stored
demonstrations (its ``accuracy`` is the argmax over the whole vocabulary) plus ``restricted_accuracy``, the
argmax within each action dimension's valid ids as the deployed policy samples (the table's "ids" column; "all"
is the whole-vocabulary one). For continuous actions both are per-token bin accuracies.

    python bench/on_policy_agreement.py [--checkpoint demo/run] [--data demo/data] [--tasks 'control/*']
        [--episodes 3] [--max-steps 200]

The last line is one JSON object with the per-task figures and the machine.
"""

from __future__ import annotations

import argparse
import contextlib
import copy
import fnmatch
import json
import math
import sys
import time
from collections import Counter
from pathlib import Path

import gymnasium as gym
import numpy as np

DEFAULT_SEED = 2_000_000_000
"""Evaluation seeds ``seed + i`` far from collection's (expert ``0 + i``, random ``10**9 + i``) and below 2**31
(ALE's seed is an int32); capped random references use ``seed + 10**6 + i`` like ``gato eval``."""

WITHIN = 0.1
"""Tolerance per continuous action dimension, in [-1, 1] units."""

DISCRETE_SPACES = (gym.spaces.Discrete, gym.spaces.MultiDiscrete, gym.spaces.MultiBinary)


# ---- labelling: one expert per episode, queried at the visited state, never acting ----------------------------
class Labeller:
    """Labels each visited state with the expert's action: ``reset(env, obs, info)`` at the episode's start,
    ``label(obs)`` before every env step (None: no label for this state), ``taken(action)`` after it with the
    action the policy took. This base class suits experts that are functions of the observation."""

    how = "expert.act(obs): a function of the observation"

    def __init__(self, expert):
        self.expert = expert
        self.env = None

    def reset(self, env, obs, info) -> None:
        self.env = env
        self.expert.reset(env, obs, info)

    def label(self, obs):
        return self.expert.act(obs)

    def taken(self, action) -> None:
        pass


class BabyAIBotLabeller(Labeller):
    """The bot replans each step with the action actually taken (None when that was its own suggestion, as
    ``BabyAIBot.replan`` expects); after it fails, it is rebuilt from the env's current state."""

    how = "BabyAI bot, replan(action the policy took) from the env's state; rebuilt after it gives up"

    def __init__(self, expert):
        super().__init__(expert)
        self.suggested = self.last = None
        self.broken = False
        self.restarts = 0

    def reset(self, env, obs, info) -> None:
        super().reset(env, obs, info)
        self.suggested = self.last = None
        self.broken = False

    def label(self, obs):
        if self.broken:  # a fresh bot knows only what it sees from here
            self.expert.reset(self.env, obs, {})
            self.suggested = self.last = None
            self.broken = False
            self.restarts += 1
        taken = None if self.suggested is None or self.last == self.suggested else self.last
        try:
            self.suggested = int(self.expert.bot.replan(taken))
        except Exception:
            self.broken = True
            raise
        return self.suggested

    def taken(self, action) -> None:
        self.last = int(np.asarray(action))


class SokobanLabeller(Labeller):
    """The planner replans from the observed grid when it departs from its plan; no plan, no label."""

    how = "optimal planner, replanned from the observed grid off its plan; unlabelled where no plan exists"

    def label(self, obs):
        action = self.expert.act(obs)
        return None if self.expert.stuck else action


class KeptExpertLabeller(Labeller):
    """A kept RL expert labels with its distribution's mode (also leaves the env's generator alone at reset)."""

    how = "kept RL expert: mode of its action distribution on the visited observations"

    def __init__(self, expert):
        expert.deterministic = True
        super().__init__(expert)


_LABELLERS = {
    ("gato.envs.metaworld", "ScriptedPolicyExpert"): Labeller,
    ("gato.envs.babyai", "BabyAIBotExpert"): BabyAIBotLabeller,
    ("gato.envs.sokoban", "SokobanExpert"): SokobanLabeller,
    ("gato.experts.policy", "KeptExpert"): KeptExpertLabeller,
}
"""Expert classes known to label any visited state; every class of ``gato.envs.control`` does too."""


def labeller_factory(task):
    """``(factory, how)`` where ``factory()`` gives a fresh :class:`Labeller` for one episode, or ``(None,
    reason)`` when the task's expert cannot label a state it did not reach itself."""
    if task.make_expert is None:
        return None, "no expert offline" + (f" ({task.notes})" if task.notes else "")
    cls = type(task.make_expert())
    key = (cls.__module__, cls.__name__)
    kind = Labeller if cls.__module__ == "gato.envs.control" else _LABELLERS.get(key)
    if kind is None:
        return None, f"expert {cls.__module__}.{cls.__name__} has no known way to label states it did not visit"
    if cls.__module__ == "gato.envs.control":
        how = f"{cls.__name__}: scripted controller, a function of the observation"
    elif kind is Labeller:
        how = f"{cls.__name__}: scripted policy, a function of the observation"
    else:
        how = kind.how
    return (lambda: kind(task.make_expert())), how


@contextlib.contextmanager
def env_rng_kept(env):
    """Restore the env's random generator after the block (an expert call must not move the env's stream)."""
    base = env.unwrapped
    gen = getattr(base, "_np_random", None)
    state = copy.deepcopy(gen.bit_generator.state) if gen is not None else None
    try:
        yield
    finally:
        if gen is not None and getattr(base, "_np_random", None) is gen:
            gen.bit_generator.state = state


# ---- figures -------------------------------------------------------------------------------------------------
class Tally:
    """Agreement figures over labelled steps (discrete: exact match; continuous: error in [-1, 1] units)."""

    def __init__(self, action_space: gym.Space):
        self.space = action_space
        self.continuous = isinstance(action_space, gym.spaces.Box)
        if self.continuous:
            low, high = np.asarray(action_space.low, np.float64), np.asarray(action_space.high, np.float64)
            finite = np.isfinite(low) & np.isfinite(high)
            self.low, self.high = np.where(finite, low, -1.0), np.where(finite, high, 1.0)
            self.clip = finite
        self.steps = self.labelled = self.hits = self.within = 0
        self.abs_err: list[np.ndarray] = []
        self.chosen, self.expert = Counter(), Counter()

    def add(self, chosen, label) -> None:
        self.steps += 1
        if label is None:
            return
        self.labelled += 1
        a, e = np.asarray(chosen), np.asarray(label)
        if self.continuous:
            a, e = a.astype(np.float64).reshape(self.low.shape), e.astype(np.float64).reshape(self.low.shape)
            a = np.where(self.clip, np.clip(a, self.low, self.high), a)  # the env clips what it is given
            e = np.where(self.clip, np.clip(e, self.low, self.high), e)
            err = np.abs(a - e) / ((self.high - self.low) / 2.0)
            self.abs_err.append(err.ravel())
            self.within += int(np.all(err <= WITHIN))
        else:
            self.hits += int(np.array_equal(a.ravel(), e.ravel()))
            self.chosen[tuple(a.ravel().tolist())] += 1
            self.expert[tuple(e.ravel().tolist())] += 1

    def figures(self) -> dict:
        out = {"steps": self.steps, "labelled_steps": self.labelled}
        n = max(self.labelled, 1)
        if self.continuous:
            per_dim = np.mean(self.abs_err, axis=0) if self.abs_err else np.full(self.low.size, np.nan)
            out["mean_abs_error"] = float(np.mean(per_dim))
            out["mean_abs_error_per_dim"] = [float(x) for x in per_dim]
            out["within_0.1"] = self.within / n if self.labelled else float("nan")
        else:
            out["agreement"] = self.hits / n if self.labelled else float("nan")
            for who, counts in (("policy", self.chosen), ("expert", self.expert)):
                ((act, k),) = counts.most_common(1) or [((), 0)]
                out[f"{who}_top_action"] = list(act)
                out[f"{who}_top_share"] = k / n
        return out


def on_policy_episodes(
    task,
    policy,
    make_labeller,
    *,
    episodes: int,
    seed: int,
    max_steps: int,
    policy_task: str = "task",
    bar=None,
    on_step=None,
) -> dict:
    """Run ``episodes`` episodes of ``task`` in lockstep, ``policy`` acting (BatchedPolicy's ``reset(rows, task,
    seeds)`` / ``step({row: obs})`` / ``release(rows)``, one row per episode), a fresh labeller per episode
    labelling every visited state. Episode ``i``: env reset and policy seeded with ``seed + i`` (as
    ``gato eval``), at most ``min(max_steps, task.max_episode_steps)`` steps. Returns :class:`Tally`'s figures
    plus ``episodes``, ``returns``, ``lengths``, ``success_rate``, ``label_errors`` and ``expert_restarts``.
    ``on_step(row, t, obs, action, label, return_so_far)``, if given, sees every step before the env takes it
    (``bench/trace_episode.py`` prints them)."""
    cap = min(int(max_steps), int(task.max_episode_steps))
    envs = [task.make_env() for _ in range(episodes)]
    tally = Tally(envs[0].action_space)
    obs, labellers, returns, lengths, success = {}, {}, [0.0] * episodes, [0] * episodes, [False] * episodes
    errors: Counter = Counter()
    try:
        for i, env in enumerate(envs):
            obs[i], info = env.reset(seed=seed + i)
            env.action_space.seed(seed + i)
            labellers[i] = make_labeller()
            with env_rng_kept(env):
                labellers[i].reset(env, obs[i], info)
        policy.reset(range(episodes), policy_task, seeds=[seed + i for i in range(episodes)])
        while obs:
            labels = {}
            for i in obs:
                with env_rng_kept(envs[i]):
                    try:
                        labels[i] = labellers[i].label(obs[i])
                    except Exception as e:  # noqa: BLE001 - an expert that gives up leaves the state unlabelled
                        labels[i] = None
                        errors[f"{type(e).__name__}: {str(e)[:120]}"] += 1
            actions = policy.step(dict(obs))
            done = []
            for i in list(obs):
                tally.add(actions[i], labels[i])
                if on_step is not None:
                    on_step(i, lengths[i], obs[i], actions[i], labels[i], returns[i])
                obs[i], reward, terminated, truncated, info = envs[i].step(actions[i])
                labellers[i].taken(actions[i])
                returns[i] += float(reward)
                lengths[i] += 1
                if task.success_key is not None and info.get(task.success_key):
                    success[i] = True
                if terminated or truncated or lengths[i] >= cap:
                    done.append(i)
            for i in done:
                del obs[i]
            if done:
                policy.release(done)
            if bar is not None:
                bar.update(len(labels))
    finally:
        for env in envs:
            env.close()
    out = tally.figures()
    out.update(
        episodes=episodes,
        max_steps=cap,
        returns=returns,
        lengths=lengths,
        mean_return=float(np.mean(returns)),
        success_rate=float(np.mean(success)) if task.success_key is not None else None,
        label_errors=dict(errors.most_common(5)),
        unlabelled_steps=out["steps"] - out["labelled_steps"],
        expert_restarts=sum(getattr(lab, "restarts", 0) for lab in labellers.values()),
    )
    return out


def reference_returns(task, task_dir, card: dict, cap: int, *, seed: int, episodes: int) -> dict:
    """Random and expert returns to normalize by: the card's when ``cap`` does not cut the task's episodes;
    else the stored demonstrations' returns over their first ``cap`` steps and ``episodes`` random rollouts
    capped at ``cap`` (seeds ``seed + 10**6 + i``, as ``gato eval``'s references)."""
    from gato.data.store import load_episodes
    from gato.envs.rollout import play_episode
    from gato.evaluate.runner import REFERENCE_SEED_OFFSET

    if cap >= task.max_episode_steps and card.get("random_return") is not None and card.get("expert_return"):
        return {"random_return": card["random_return"], "expert_return": card["expert_return"], "source": "card"}
    if episodes < 1:
        return {"random_return": None, "expert_return": None, "source": "capped; --reference-episodes 0"}
    demos = load_episodes(task_dir).episodes
    expert = float(np.mean([np.sum(e.rewards[:cap]) for e in demos])) if demos else None
    env = task.make_env()
    try:
        rand = [
            play_episode(task, env, seed + REFERENCE_SEED_OFFSET + i, "random", max_steps=cap).episode_return
            for i in range(episodes)
        ]
    finally:
        env.close()
    return {
        "random_return": float(np.mean(rand)),
        "expert_return": expert,
        "source": f"capped at {cap} steps: {len(demos)} stored demonstrations' first {cap} steps, "
        f"{episodes} random rollouts",
    }


def normalized(mean_return: float, refs: dict) -> float | None:
    from gato.evaluate.report import normalized_score

    if refs.get("random_return") is None or refs.get("expert_return") is None:
        return None
    try:
        return normalized_score(mean_return, refs["random_return"], refs["expert_return"])
    except ValueError:
        return None


def supported_actions(task) -> bool:
    env = task.make_env()
    try:
        return isinstance(env.action_space, (gym.spaces.Box, *DISCRETE_SPACES))
    finally:
        env.close()


def finite_json(x):
    """``x`` with NaN/inf as None and numpy scalars as Python numbers (strict JSON)."""
    if isinstance(x, dict):
        return {k: finite_json(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [finite_json(v) for v in x]
    if isinstance(x, np.generic):
        x = x.item()
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def action_dim_index(is_action):
    """(B, T) index of each action token within its timestep's action (0 .. A-1), -1 on other tokens; a
    timestep's action tokens are contiguous and windows start at timestep boundaries (§2.1, §2.3)."""
    import torch

    out = torch.full(is_action.shape, -1, dtype=torch.long)
    for b in range(is_action.shape[0]):
        pos = is_action[b].nonzero().squeeze(-1)
        if pos.numel() == 0:
            continue
        k = torch.arange(pos.numel())
        start = torch.ones_like(pos, dtype=torch.bool)
        start[1:] = pos[1:] != pos[:-1] + 1
        out[b, pos] = k - torch.where(start, k, 0).cummax(0).values
    return out


def restricted_accuracy(model, task_dir, tokenizer, spec, *, batches: int, batch_size: int, seq_len: int):
    """Teacher-forced greedy accuracy of action tokens with the argmax taken, as the deployed policy takes it,
    within each action dimension's valid ids (:meth:`TimestepSpec.action_token_ranges`), on the same windows as
    ``action_vs_marginal.task_figures`` (whose ``accuracy`` takes it over the whole vocabulary)."""
    import torch

    from gato.data.sampler import MixtureSampler

    lo, hi = (torch.from_numpy(x) for x in spec.action_token_ranges())
    sampler = MixtureSampler(
        [str(task_dir)],
        seq_len=seq_len,
        batch_size=batch_size,
        seed=1234,
        text_tokenizer=tokenizer,
        train=False,
        prompt_prob=0.0,
    )
    hits = []
    for _ in range(batches):
        batch = sampler.next_batch()
        with torch.no_grad():
            out = model(batch)
        b, t = out.target_index.cpu().unbind(-1)
        j = action_dim_index(batch["is_action"])[b, t]
        keep = (j >= 0) & (j < lo.numel())
        if not bool(keep.any()):
            continue
        logits, j = out.logits.float().cpu()[keep], j[keep]
        ids = torch.arange(logits.shape[-1])
        logits[(ids[None] < lo[j][:, None]) | (ids[None] >= hi[j][:, None])] = -torch.inf
        hits.append(logits.argmax(-1) == batch["tokens"][b, t][keep])
    return float(torch.cat(hits).float().mean()) if hits else None


# ---- command line --------------------------------------------------------------------------------------------
def precision_of(value: str, device: str = "cpu") -> tuple[str, str]:
    """``(bf16 | fp32, why)``: :func:`gato.utils.precision.resolve_precision` where it exists; else ``auto`` is
    fp32 (the bench runs on the CPU, where bf16 is native only on AMX / AVX512-BF16 chips)."""
    try:
        from gato.utils.precision import resolve_precision
    except ImportError:
        resolve_precision = None
    if resolve_precision is not None:
        return resolve_precision(value, device)
    if value != "auto":
        return value, f"forced by --precision {value}"
    return "fp32", "auto without gato.utils.precision: fp32"


def _default_precision() -> str:
    try:
        import gato.utils.precision  # noqa: F401
    except ImportError:
        return "fp32"
    return "auto"


def _default_seed() -> int:
    try:
        from gato.utils.seeds import EVAL_SEED_BASE
    except ImportError:
        return DEFAULT_SEED
    return EVAL_SEED_BASE


def _fmt(x, spec: str) -> str:
    return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else format(x, spec)


def table_line(tid: str, fig: dict) -> str:
    tf = fig.get("teacher_forced") or {}
    if "agreement" in fig:
        on = f"agree {_fmt(fig['agreement'], '.3f')} (top {_fmt(fig['policy_top_share'], '.2f')})"
    else:
        on = f"mae {_fmt(fig['mean_abs_error'], '.3f')} <=0.1 {_fmt(fig['within_0.1'], '.2f')}"
    tfs = (
        f"{_fmt(tf.get('restricted_accuracy'), '.3f')} {_fmt(tf.get('accuracy'), '.3f')} "
        f"(maj {_fmt(tf.get('majority_accuracy'), '.2f')})"
    )
    return (
        f"{tid:36s} {fig['episodes']:>3d} {fig['steps']:>6d} {fig['labelled_steps']:>6d}  {on:28s} {tfs:28s} "
        f"{_fmt(fig['mean_return'], '10.2f')} {_fmt(fig.get('normalized_score'), '8.1f')}"
    )


HEADER = (
    f"{'task':36s} {'eps':>3s} {'steps':>6s} {'labeld':>6s}  {'on-policy vs expert':28s} "
    f"{'teacher-forced acc: ids/all':28s} {'return':>10s} {'norm':>8s}"
)

LEGEND = (
    "agree: the policy's action equals the expert's label on the states the policy visited (top: share of its most\n"
    "frequent action; 1.00 is a constant policy); mae: mean |policy - expert| per action dimension in [-1, 1] units,\n"
    "<=0.1: share of steps with every dimension within 0.1; teacher-forced acc on the stored demonstrations, fp32:\n"
    "ids = argmax within each action dimension's ids (as deployed), all = over the whole vocabulary\n"
    "(action_vs_marginal.py), maj = the majority action token's share; norm: normalized score (see JSON references)"
)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--checkpoint", default="demo/run", help="a checkpoint or run directory (default: make demo's)")
    ap.add_argument("--data", nargs="+", default=["demo/data"], help="task directories, or folders holding them")
    ap.add_argument(
        "--tasks",
        nargs="+",
        default=["*"],
        help="task id patterns (fnmatch; default: every task in --data whose expert can label states)",
    )
    ap.add_argument("--episodes", type=int, default=3, help="on-policy episodes per task (run in lockstep)")
    ap.add_argument("--max-steps", type=int, default=200, help="steps per episode at most")
    ap.add_argument("--seed", type=int, default=_default_seed(), help="episode i: env and policy seed seed+i")
    ap.add_argument("--temperature", type=float, default=0.0, help="0: greedy, as gato eval's default")
    ap.add_argument("--max-context", type=int, default=None, help="default: the checkpoint's training seq_len")
    ap.add_argument("--prompt-tokens", type=int, default=None, help="default: half the context, as gato eval")
    ap.add_argument(
        "--history-steps",
        nargs="+",
        default=None,
        metavar="[PATTERN=]N",
        help="past timesteps the policy keeps, as gato eval --history-steps (make demo: the DEMO_CONTEXT rules)",
    )
    ap.add_argument(
        "--reference-episodes",
        type=int,
        default=5,
        help="capped random rollouts for the normalized score when --max-steps caps a task",
    )
    ap.add_argument("--tf-batches", type=int, default=2, help="teacher-forced batches per task")
    ap.add_argument("--tf-batch-size", type=int, default=8)
    ap.add_argument("--threads", type=int, default=1, help="torch threads (0: torch's default)")
    ap.add_argument(
        "--precision",
        choices=("auto", "bf16", "fp32"),
        default=_default_precision(),
        help="auto: bf16 where the device runs it natively (gato.utils.precision)",
    )
    ap.add_argument("--no-progress", action="store_true", help="no tqdm bars")
    args = ap.parse_args()
    for flag, v, ok in (
        ("--episodes", args.episodes, args.episodes >= 1),
        ("--max-steps", args.max_steps, args.max_steps >= 1),
        ("--temperature", args.temperature, args.temperature >= 0),
    ):
        if not ok:
            raise SystemExit(f"{flag} {v}: must be {'>= 0' if flag == '--temperature' else '>= 1'}")

    from _checkpoint import load_for_diagnosis
    from _machine import machine_info
    from action_vs_marginal import task_figures
    from tqdm.auto import tqdm

    from gato.data.registry import get_task
    from gato.data.store import find_task_dirs, read_card
    from gato.evaluate.config import SuiteConfig
    from gato.evaluate.policy import BatchedPolicy
    from gato.evaluate.suite import prepare_task
    from gato.inference.checkpoint import default_max_context

    precision, why = precision_of(args.precision)
    print(f"precision: {precision} ({why})", flush=True)
    ckpt, model, tokenizer = load_for_diagnosis(args.checkpoint, args.data, args.threads)
    max_context = args.max_context or default_max_context(Path(ckpt))
    t0, tasks, skipped = time.perf_counter(), {}, {}
    print(
        f"checkpoint {ckpt} | max_context {max_context} | temperature {args.temperature} | "
        f"{args.episodes} episodes x <= {args.max_steps} steps, seeds {args.seed}+i",
        flush=True,
    )
    for d in find_task_dirs(args.data):
        card = read_card(d)
        tid = card.get("task", d.name)
        if not any(fnmatch.fnmatchcase(tid, p) for p in args.tasks):
            continue
        if card.get("format", "episodes") != "episodes":
            skipped[tid] = "not an agent task"
        else:
            try:
                task = get_task(tid)
                make_labeller, how = labeller_factory(task)
            except Exception as e:  # noqa: BLE001 - a domain that does not import here is named, the rest run
                make_labeller, how = None, f"{type(e).__name__}: {e}"
            if make_labeller is None:
                skipped[tid] = how
            elif not supported_actions(task):
                skipped[tid] = "action space neither discrete nor a Box"
        if tid in skipped:
            print(f"{tid:36s} skipped: {skipped[tid]}", flush=True)
            continue
        t_task = time.perf_counter()
        cfg = SuiteConfig(
            checkpoint=str(ckpt),
            tasks=[tid],
            episodes=args.episodes,
            out="",
            seed=args.seed,
            data=str(d.parent),
            temperature=args.temperature,
            prompt_tokens=args.prompt_tokens,
            history_steps=args.history_steps,
            max_steps=args.max_steps,
            precision=precision,
        )
        try:
            et, meta = prepare_task(cfg, tid, tokenizer, max_context)
        except ValueError as e:  # e.g. the card's spec differs from the env's spaces
            skipped[tid] = str(e)
            print(f"{tid:36s} skipped: {e}", flush=True)
            continue
        if meta.get("seed_warning"):
            print(meta["seed_warning"], flush=True)
        policy = BatchedPolicy(
            model,
            {tid: et.context},
            batch_size=args.episodes,
            temperature=args.temperature,
            max_context=max_context,
            seed=args.seed,
            precision=precision,
        )
        cap = min(args.max_steps, task.max_episode_steps)
        with tqdm(total=args.episodes * cap, desc=tid, leave=False, disable=args.no_progress, file=sys.stderr) as bar:
            fig = on_policy_episodes(
                task,
                policy,
                make_labeller,
                episodes=args.episodes,
                seed=args.seed,
                max_steps=args.max_steps,
                policy_task=tid,
                bar=bar,
            )
        refs = reference_returns(task, d, card, cap, seed=args.seed, episodes=args.reference_episodes)
        fig.update(
            labeller=how, prompt=meta["prompt"], references=refs, normalized_score=normalized(fig["mean_return"], refs)
        )
        tf = dict(batches=args.tf_batches, batch_size=args.tf_batch_size, seq_len=max_context)
        fig["teacher_forced"] = task_figures(model, d, tokenizer, **tf) or {}
        fig["teacher_forced"]["restricted_accuracy"] = restricted_accuracy(model, d, tokenizer, et.context.spec, **tf)
        fig["seconds"] = time.perf_counter() - t_task
        tasks[tid] = fig
    if not tasks and not skipped:
        print(f"no task under --data {' '.join(args.data)} matches --tasks {' '.join(args.tasks)}")
    print(HEADER)
    for tid, fig in tasks.items():
        print(table_line(tid, fig))
    print(LEGEND)
    for tid, fig in tasks.items():
        print(
            f"  {tid}: labels by {fig['labeller']}"
            + (f"; {fig['unlabelled_steps']} unlabelled steps {fig['label_errors']}" if fig["unlabelled_steps"] else "")
        )
    for tid, why_not in skipped.items():
        print(f"  {tid}: skipped, {why_not}")
    disc = [f["agreement"] for f in tasks.values() if "agreement" in f]
    cont = [f["mean_abs_error"] for f in tasks.values() if "mean_abs_error" in f]
    mean = {
        "agreement": float(np.nanmean(disc)) if disc else None,
        "mean_abs_error": float(np.nanmean(cont)) if cont else None,
    }
    settings = {k: getattr(args, k) for k in ("episodes", "max_steps", "seed", "temperature", "threads")}
    settings.update(precision=precision, precision_reason=why, max_context=max_context, data=args.data)
    settings["tasks"] = args.tasks
    result = {
        "checkpoint": str(ckpt),
        "settings": settings,
        "tasks": tasks,
        "skipped": skipped,
        "mean": mean,
        "seconds": time.perf_counter() - t0,
        "machine": machine_info(device="cpu"),
    }
    print(json.dumps(finite_json(result)))


if __name__ == "__main__":
    main()
