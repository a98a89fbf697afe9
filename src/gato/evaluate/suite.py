"""A whole evaluation run (``gato eval``): checkpoint + tasks -> rollouts -> ``eval_info.json`` + figure 5.

Per task: the spec comes from the environment's spaces (and must equal the dataset card's when ``data_dir``
holds the task); the prompt is a kept (§3.1-filtered, i.e. successful) demonstration of the task from
``data_dir``, cut at whole timesteps (:func:`gato.evaluate.context.make_prompt`); ``random_return`` and
``expert_return`` come from its ``card.json``. Without a card (or with ``null`` returns) they are measured on
the spot with ``reference_episodes`` rollouts of the random policy and of the task's expert (when it has
one); ``returns_source`` in the report says which. Without ``data_dir`` the policy runs unprompted.

Every finished episode is appended to ``OUT/episodes.jsonl`` (:mod:`gato.evaluate.journal`), and a run
started again with the same settings and ``OUT`` runs only the episodes that the journal does not hold.

``max_steps`` caps every episode below its task's ``max_episode_steps`` (e.g. Atari's 27,000, which a policy
that never serves the ball plays out in full). A capped task ignores its card's returns, which are of whole
episodes, and measures its random and expert returns under the same cap, so the normalized score compares
like with like; ``max_steps`` and ``returns_source`` in the report say so.
"""

from __future__ import annotations

import fnmatch
import hashlib
import json
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from gato.evaluate.config import SuiteConfig
from gato.evaluate.journal import Journal, weights_stamp
from gato.evaluate.policy import TaskContext
from gato.evaluate.runner import REFERENCE_SEED_OFFSET, EvalTask, evaluate_policy, run_rollouts
from gato.inference.checkpoint import default_max_context, load_pretrained, resolve_checkpoint  # noqa: F401
from gato.tokenizers.sequence import window_size
from gato.utils.history import history_steps_of
from gato.utils.precision import precision_line, resolve_precision
from gato.utils.seeds import collection_overlap

SEED_RULE = (
    f"episode i of a task: seed + i; its reference rollouts: seed + {REFERENCE_SEED_OFFSET} + i; "
    "gato collect --seed 0 (the default) used 0 + i"
)
"""What ``eval_info.json`` records beside ``seed``: the default ``seed`` (:data:`~gato.utils.seeds.EVAL_SEED_BASE`)
keeps evaluation episodes off the training episodes' initial states."""


def _card(data: str | None, task_id: str) -> tuple[Path | None, dict | None]:
    if data is None:
        return None, None
    from gato.data.store import read_card, task_dir_in

    d = task_dir_in(data, task_id, "--data")
    return (d, read_card(d)) if d is not None else (None, None)


def prepare_task(
    cfg: SuiteConfig, task_id: str, text_tokenizer, max_context: int, *, size=len
) -> tuple[EvalTask, dict]:
    """The :class:`EvalTask` of one task and its report metadata (prompt, card returns); ``size`` counts a
    prompt's tokens (``trunk_tokens`` for a ``config.summary_only`` model, whose windows count what it keeps)."""
    from gato.data.registry import get_task
    from gato.evaluate.context import make_prompt
    from gato.tokenizers.spec import TimestepSpec

    task = get_task(task_id)
    env = task.make_env()
    spec = TimestepSpec(env.observation_space, env.action_space)
    env.close()
    task_dir, card = _card(cfg.data, task_id)
    meta: dict = {"card": str(task_dir) if task_dir else None, "prompt": None}
    prompt = None
    if card is not None:
        if card.get("timestep_spec") not in (None, json.loads(json.dumps(spec.to_dict()))):
            raise ValueError(f"{task_id}: the dataset card's timestep_spec differs from the environment's spaces")
        from gato.data.sampler import load_task_sequences

        _, seqs = load_task_sequences(task_dir, text_tokenizer)
        if seqs:
            k = int(np.random.default_rng([cfg.seed, 7]).integers(len(seqs)))
            budget = cfg.prompt_tokens if cfg.prompt_tokens is not None else max_context // 2
            prompt = make_prompt(seqs[k], budget, where=cfg.prompt_from, size=size)
            meta["prompt"] = {"kept_episode": k, "tokens": len(prompt), "where": cfg.prompt_from, "budget": budget}
            digest = hashlib.sha256(prompt.tokens.tobytes())
            digest.update(prompt.patches.tobytes())
            meta["prompt_digest"] = digest.hexdigest()[:16]
        meta["card_returns"] = {"random_return": card.get("random_return"), "expert_return": card.get("expert_return")}
        meta["seed_warning"] = collection_overlap(cfg.seed, cfg.episodes, card)
    parallel = cfg.parallel_actions is not None and (
        not cfg.parallel_actions or any(fnmatch.fnmatchcase(task_id, p) for p in cfg.parallel_actions)
    )
    timeout = cfg.timeout_s if cfg.timeout_s is not None else task.episode_timeout_s
    max_steps = task.max_episode_steps if cfg.max_steps is None else min(task.max_episode_steps, cfg.max_steps)
    history = history_steps_of(cfg.history_steps, task_id)
    ctx = TaskContext(spec, prompt, text_tokenizer, history_steps=history)
    et = EvalTask(task_id, ctx, max_steps, timeout, task.success_key, parallel)
    meta.update(
        history_steps=history,
        has_expert=task.make_expert is not None,
        success_key=task.success_key,
        parallel_actions=parallel,
        max_steps=max_steps,
        capped=max_steps < task.max_episode_steps,
    )
    return et, meta


def reference_returns(
    cfg: SuiteConfig, metas: dict[str, dict], log=print, on_episode=None, done: dict[str, dict] | None = None
) -> dict[str, dict]:
    """``{task: {random_return, expert_return, returns_source}}`` from cards, else measured here (always
    measured for tasks capped by ``cfg.max_steps``: card returns are of uncapped episodes). ``on_episode(kind,
    result)`` sees each measured episode as it ends; ``done[kind][task]`` holds episodes a stopped run
    already measured (:class:`~gato.evaluate.journal.Journal`), which are not run again."""
    done = done or {}
    out: dict[str, dict] = {}
    need = {"random": [], "expert": []}
    for tid, m in metas.items():
        card = {} if m.get("capped") else (m.get("card_returns") or {})
        out[tid] = {
            "random_return": card.get("random_return"),
            "expert_return": card.get("expert_return"),
            "returns_source": {},
        }
        for kind in ("random", "expert"):
            if out[tid][f"{kind}_return"] is not None:
                out[tid]["returns_source"][kind] = "card"
            elif kind == "expert" and not m["has_expert"]:
                out[tid]["returns_source"][kind] = "unavailable (no card and no expert)"
            else:
                need[kind].append(tid)
    for kind, tids in need.items():
        if not tids:
            continue
        kept = sum(len(done.get(kind, {}).get(tid, [])) for tid in tids)
        log(
            f"measuring {kind} returns ({cfg.reference_episodes} episodes) for {len(tids)} task(s) without "
            "usable card returns" + (f" ({kept} episodes resumed from the journal)" if kept else "")
        )
        hook = None if on_episode is None else (lambda r, kind=kind: on_episode(kind, r))
        res = run_rollouts(
            tids,
            kind,
            episodes=cfg.reference_episodes,
            seed=cfg.seed,
            num_envs=cfg.batch,
            timeout_s=cfg.timeout_s,
            backend=cfg.backend,
            max_steps=cfg.max_steps,
            on_episode=hook,
            done=done.get(kind),
        )
        for tid, eps in res.items():
            rets = [r.episode_return for r in eps if r.status == "ok"]
            fails = len(eps) - len(rets)
            out[tid][f"{kind}_return"] = float(np.mean(rets)) if rets else None
            src = f"measured here: {len(rets)} {kind} episodes" + (f" ({fails} failed)" if fails else "")
            if metas[tid].get("capped"):
                src += f", capped at max_steps={metas[tid]['max_steps']} like the evaluation"
            out[tid]["returns_source"][kind] = src
    return out


def run_suite(cfg: SuiteConfig, log=print) -> dict:
    """Run the evaluation described by ``cfg``; returns the ``eval_info.json`` content."""
    import torch

    from gato.data.registry import resolve_patterns
    from gato.evaluate.report import task_summary, write_report

    cfg.validate()
    deadline = None if cfg.max_minutes is None else time.monotonic() + 60.0 * cfg.max_minutes
    precision, why = resolve_precision(cfg.precision, cfg.device)
    log(f"gato eval: {precision_line(precision, why)}")
    cfg = replace(cfg, precision=precision)  # the journal key and eval_info.json hold the resolved value
    if cfg.video:
        from gato.evaluate.video import require_video

        require_video()
    pre = load_pretrained(cfg.checkpoint, tokenizer=cfg.tokenizer, device=cfg.device)
    ckpt, model, text_tokenizer = pre.path, pre.model, pre.tokenizer
    max_context = cfg.max_context or pre.seq_len
    vl_patterns = [p for p in cfg.tasks if p.split("/", 1)[0] in VL_DOMAINS]
    control_patterns = [p for p in cfg.tasks if p not in vl_patterns]

    def vl_metrics() -> dict:
        return (
            evaluate_vl_patterns(cfg, model, text_tokenizer, vl_patterns, max_context, log=log) if vl_patterns else {}
        )

    if not control_patterns:
        vl = vl_metrics()
        config = vars(cfg) | {"checkpoint_resolved": str(ckpt)}
        config |= {"seed_rule": SEED_RULE, "precision_reason": why}
        return write_report(cfg.out, {}, config=config, seed=cfg.seed, vl=vl)
    task_ids = resolve_patterns(control_patterns)
    size = window_size(model.config.summary_only)
    prepared = {tid: prepare_task(cfg, tid, text_tokenizer, max_context, size=size) for tid in task_ids}
    no_data = [tid for tid, (_, m) in prepared.items() if cfg.data is not None and m["card"] is None]
    if no_data:
        shown = ", ".join(no_data[:5]) + (", ..." if len(no_data) > 5 else "")
        log(
            f"--data {cfg.data} has no task dir for {len(no_data)} task(s) ({shown}): they run unprompted, with "
            "measured reference returns"
        )
    for _, m in prepared.values():
        if m.get("seed_warning"):
            log(m["seed_warning"])
    parallel = [tid for tid, (et, _) in prepared.items() if et.parallel_actions]
    if parallel and not model.config.zero_action_inputs:
        raise ValueError(
            f"--parallel-actions selects {parallel} but {ckpt} was not trained with zero_action_inputs=True "
            "(appendix G: parallel sampling needs zeroed action input embeddings)"
        )
    # opened before the text/vision metrics, so that a journal of other settings is refused at once
    journal = Journal(cfg.out, journal_key(cfg, ckpt, prepared, max_context))
    if journal.resumed:
        log(f"resuming from {journal.path}: {journal.resumed} of {len(task_ids) * cfg.episodes} episodes done")
    vl = vl_metrics()
    refs = journal.references  # the key holds the task ids, so journaled references cover every task
    if refs is None or _failed_references(refs):  # failed reference rollouts run again, like failed episodes
        metas = {tid: m for tid, (_, m) in prepared.items()}
        refs = reference_returns(
            cfg, metas, log=log, on_episode=journal.record_reference_episode, done=journal.reference_episodes
        )
        journal.record_references(refs)
    t0 = time.perf_counter()
    n_done = [journal.resumed]

    def on_episode(r) -> None:
        journal.record_episode(r)
        n_done[0] += 1
        ret = "" if r.episode_return is None else f" return {r.episode_return:.2f}"
        log(f"[{n_done[0]}/{len(task_ids) * cfg.episodes}] {r.task_id} ep {r.index}: {r.status}{ret}")

    with torch.inference_mode():
        results = evaluate_policy(
            model,
            [et for et, _ in prepared.values()],
            episodes=cfg.episodes,
            batch_size=cfg.batch,
            seed=cfg.seed,
            temperature=cfg.temperature,
            continuous_decode=cfg.continuous_decode,
            max_context=max_context,
            precision=cfg.precision,
            backend=cfg.backend,
            envs_per_worker=cfg.envs_per_worker,
            video_episodes=cfg.video_episodes if cfg.video else 0,
            video_dir=Path(cfg.out) / "videos",
            on_episode=on_episode,
            done=journal.episodes,
            deadline=deadline,
        )
    wall = time.perf_counter() - t0
    not_run = {tid: cfg.episodes - len(eps) for tid, eps in results.items() if len(eps) < cfg.episodes}
    if not_run:
        left = sum(not_run.values())
        log(
            f"gato eval: --max-minutes {cfg.max_minutes} ended the rollouts with {left} of "
            f"{len(task_ids) * cfg.episodes} episodes not run or cut; scores are over the episodes that finished "
            f"(fewest: {cfg.episodes - max(not_run.values())} of {cfg.episodes}); gato eval again with "
            "the same --out runs the rest"
        )
    tasks = {}
    for tid, eps in results.items():
        et, meta = prepared[tid]
        tasks[tid] = task_summary(
            eps,
            random_return=refs[tid]["random_return"],
            expert_return=refs[tid]["expert_return"],
            has_success=et.success_key is not None,
            returns_source=refs[tid]["returns_source"],
        )
        tasks[tid].update(prompt=meta["prompt"], parallel_actions=meta["parallel_actions"], max_steps=meta["max_steps"])
        if meta["history_steps"] is not None:
            tasks[tid]["history_steps"] = meta["history_steps"]
        if meta["capped"]:
            tasks[tid]["card_returns_uncapped"] = meta.get("card_returns")
        videos = [r.video for r in eps if r.video]
        if videos:
            tasks[tid]["videos"] = videos
    config = vars(cfg) | {
        "checkpoint_resolved": str(ckpt),
        "max_context_used": max_context,
        "model": model.config.to_dict(),
        "wall_s": round(wall, 3),
        "episodes_run": n_done[0] - journal.resumed,
        "episodes_resumed": journal.resumed,
        "episodes_per_s": round((n_done[0] - journal.resumed) / wall, 4) if wall > 0 else None,
        "stopped_at_deadline": bool(not_run),
        "episodes_not_run": not_run,
        "seed_rule": SEED_RULE,
        "precision_reason": why,
    }
    return write_report(cfg.out, tasks, config=config, seed=cfg.seed, vl=vl)


def journal_key(cfg: SuiteConfig, ckpt: Path, prepared: dict[str, tuple[EvalTask, dict]], max_context: int) -> dict:
    """What decides an episode's outcome (batch size, workers and timeouts do not): a resumed run must match.
    ``inputs`` holds each task's prompt digest and card returns, so data re-collected into the same
    ``--data`` directory between a stop and its resume is noticed, not mixed in."""
    fields = (
        "episodes",
        "seed",
        "data",
        "temperature",
        "parallel_actions",
        "prompt_tokens",
        "prompt_from",
        "reference_episodes",
        "max_steps",
        "tokenizer",
        "precision",
        "device",
    )
    inputs = {
        tid: {"prompt": m.get("prompt_digest"), "card_returns": m.get("card_returns")}
        for tid, (_, m) in sorted(prepared.items())
    }
    return (
        {
            "checkpoint": str(Path(ckpt).resolve()),
            "weights": weights_stamp(ckpt),
            "tasks": sorted(prepared),
            "max_context": max_context,
        }
        | {k: getattr(cfg, k) for k in fields}
        | {"inputs": inputs}
        | ({} if cfg.continuous_decode == "mode" else {"continuous_decode": cfg.continuous_decode})
        | ({} if not cfg.history_steps else {"history_steps": cfg.history_steps})
    )


def _failed_references(refs: dict) -> bool:
    """Whether any measured reference return in ``refs`` lost episodes (a timeout, a dead worker)."""
    return any("failed)" in src for r in refs.values() for src in r["returns_source"].values())


VL_DOMAINS = ("text", "vision")  # dataset-only domains: scored by gato.vl.evaluate, not by rollouts


def evaluate_vl_patterns(
    cfg: SuiteConfig, model, text_tokenizer, patterns: list[str], max_context: int, log=print
) -> dict:
    """Text perplexity / bits per byte, caption BLEU/CIDEr-D and VQA accuracy (issue: §3.2, §4.2 metrics)
    for the ``text/...`` and ``vision/...`` task dirs under ``--data`` whose ids match ``patterns``."""
    import fnmatch

    from gato.vl.evaluate import evaluate_vl, vl_task_dirs

    if not cfg.data:
        raise ValueError(f"--tasks {patterns} are dataset tasks: pass --data DIR holding their directories")
    if text_tokenizer is None:
        raise ValueError("text and vision tasks need a tokenizer: the checkpoint has none; pass --tokenizer")
    dirs = [d for d, card in vl_task_dirs([cfg.data]) if any(fnmatch.fnmatch(card["task"], p) for p in patterns)]
    if not dirs:
        raise ValueError(f"no text/vision task directories under {cfg.data} match {patterns}")
    log(f"vision-language evaluation of {len(dirs)} task(s): {', '.join(d.name for d in dirs)}")
    return evaluate_vl(
        model, dirs, max_examples=max(cfg.episodes, 1) * 4, seed=cfg.seed, tokenizer=text_tokenizer, seq_len=max_context
    )
