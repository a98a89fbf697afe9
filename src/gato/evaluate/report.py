"""Expert-normalized scores, interquartile means with bootstrap intervals, and the paper's figure 5 (§4.1).

§4.1: "We report performance as a percentage, where 100% corresponds to the per-task expert and 0% to a
random policy", i.e. ``normalized_score = 100 * (mean_return - random_return) / (expert_return -
random_return)``. Figure 5 counts, for each threshold of expert score, the tasks whose mean performance is
"equal to or above that percentage". Per domain (and over all tasks) we add the interquartile mean (IQM,
the mean of the middle 50% of task scores, as ``scipy.stats.trim_mean(x, 0.25)`` and rliable) with a 95%
percentile bootstrap interval over tasks; the paper reports neither, they only summarize its figure.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gato.evaluate.runner import EpisodeResult

ALL = "all"


def normalized_score(mean_return: float, random_return: float, expert_return: float) -> float:
    """``100 * (mean - random) / (expert - random)``; ``ValueError`` when expert and random coincide."""
    span = float(expert_return) - float(random_return)
    if not np.isfinite(span) or span == 0.0:
        raise ValueError(
            f"cannot normalize: expert_return={expert_return} and random_return={random_return} "
            "must be finite and differ"
        )
    return 100.0 * (float(mean_return) - float(random_return)) / span


def iqm(scores) -> float:
    """Interquartile mean: drop ``floor(n / 4)`` scores at each end of the sorted scores, average the rest."""
    x = np.sort(np.asarray(scores, np.float64).reshape(-1))
    if x.size == 0:
        raise ValueError("iqm of no scores")
    k = int(0.25 * x.size)
    return float(x[k : x.size - k].mean())


def bootstrap_ci(scores, stat=iqm, *, resamples: int = 2000, confidence: float = 0.95, seed: int = 0):
    """Percentile bootstrap interval of ``stat`` over tasks (resampled with replacement, seeded)."""
    x = np.asarray(scores, np.float64).reshape(-1)
    if x.size == 0:
        raise ValueError("bootstrap of no scores")
    if not 0 < confidence < 1 or resamples < 1:
        raise ValueError(f"confidence={confidence} must be in (0, 1) and resamples={resamples} >= 1")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, x.size, size=(resamples, x.size))
    stats = np.sort(np.asarray([stat(x[i]) for i in idx]))
    alpha = (1.0 - confidence) / 2.0
    return float(np.quantile(stats, alpha)), float(np.quantile(stats, 1.0 - alpha))


def threshold_counts(scores, thresholds) -> np.ndarray:
    """Figure 5: for each threshold (percent of expert), the number of tasks with score >= threshold."""
    s = np.asarray(scores, np.float64).reshape(-1)
    return np.asarray([(s >= t).sum() for t in np.asarray(thresholds, np.float64)], np.int64)


def task_summary(
    results: list[EpisodeResult],
    *,
    random_return: float | None,
    expert_return: float | None,
    has_success: bool,
    returns_source: dict,
) -> dict:
    """Per-task entry of ``eval_info.json`` (failed episodes are listed, not averaged)."""
    ok = [r for r in results if r.status == "ok"]
    rets = np.asarray([r.episode_return for r in ok], np.float64)
    out = {
        "episodes": len(ok),
        "attempted": len(results),
        "mean_return": float(rets.mean()) if len(ok) else None,
        "std_return": float(rets.std()) if len(ok) else None,
        "mean_length": float(np.mean([r.length for r in ok])) if ok else None,
        "success_rate": float(np.mean([bool(r.success) for r in ok])) if has_success and ok else None,
        "random_return": random_return,
        "expert_return": expert_return,
        "returns_source": returns_source,
        "normalized_score": None,
        "failures": [
            {"episode": r.index, "seed": r.seed, "status": r.status, "error": r.error}
            for r in results
            if r.status != "ok"
        ],
        "returns": [None if r.episode_return is None else float(r.episode_return) for r in results],
    }
    if out["mean_return"] is not None and random_return is not None and expert_return is not None:
        try:
            out["normalized_score"] = normalized_score(out["mean_return"], random_return, expert_return)
        except ValueError as e:
            out["normalized_score_error"] = str(e)
    return out


def domain_summaries(tasks: dict[str, dict], *, resamples: int = 2000, seed: int = 0) -> dict[str, dict]:
    """``{domain: {mean, iqm, ci_low, ci_high, tasks}}`` over tasks with a normalized score, plus ``all``."""
    by: dict[str, dict[str, float]] = {}
    for tid, t in tasks.items():
        if t.get("normalized_score") is not None:
            for d in (tid.split("/", 1)[0], ALL):
                by.setdefault(d, {})[tid] = t["normalized_score"]
    out = {}
    for d in sorted(by, key=lambda k: (k == ALL, k)):
        s = np.asarray(list(by[d].values()))
        lo, hi = bootstrap_ci(s, resamples=resamples, seed=seed)
        out[d] = {
            "mean": float(s.mean()),
            "iqm": iqm(s),
            "ci_low": lo,
            "ci_high": hi,
            "tasks": len(s),
            "task_ids": sorted(by[d]),
        }
    return out


def coverage(tasks: dict[str, dict], registered: dict[str, list[str]]) -> dict[str, dict]:
    """Per domain of ``registered`` (``{domain: task ids}``, e.g. every registered task with an expert) and
    ``all``: how many of its tasks have a normalized score in ``tasks``, and which do not (yet)."""
    out, scored_all, missing_all = {}, 0, []
    for d in sorted(registered):
        ids = sorted(set(registered[d]))
        missing = [t for t in ids if tasks.get(t, {}).get("normalized_score") is None]
        out[d] = {"registered": len(ids), "scored": len(ids) - len(missing), "missing": missing}
        scored_all, missing_all = scored_all + len(ids) - len(missing), missing_all + missing
    out[ALL] = {"registered": scored_all + len(missing_all), "scored": scored_all, "missing": missing_all}
    return out


def plot_figure5(domains: dict[str, list[float]], path: str | Path, thresholds=None) -> Path:
    """PNG like the paper's figure 5: tasks with normalized score >= threshold, one line per domain + all."""
    from gato.utils.plotting import save, subplots

    th = np.arange(0, 101) if thresholds is None else np.asarray(thresholds)
    fig, ax = subplots(figsize=(7, 4.5))
    for d, scores in sorted(domains.items(), key=lambda kv: (kv[0] == ALL, kv[0])):
        style = {"color": "black", "linewidth": 2.5} if d == ALL else {}
        ax.step(th, threshold_counts(scores, th), where="post", label=f"{d} ({len(scores)})", **style)
    ax.set_xlabel("score threshold (% of expert; 0 = random)")
    ax.set_ylabel("tasks with normalized score ≥ threshold")
    ax.set_xlim(th[0], th[-1])
    ax.set_ylim(0, max([len(v) for v in domains.values()] + [1]) * 1.05)
    ax.yaxis.get_major_locator().set_params(integer=True)
    ax.grid(alpha=0.3)
    ax.legend()
    return save(fig, path)


def write_report(
    out_dir: str | Path,
    tasks: dict[str, dict],
    *,
    config: dict,
    resamples: int = 2000,
    seed: int = 0,
    vl: dict | None = None,
    registered: dict[str, list[str]] | None = None,
) -> dict:
    """Write ``eval_info.json`` and ``figure5.png`` (when any task has a normalized score) to ``out_dir``.

    ``vl`` holds text / caption / VQA metrics of dataset tasks (no normalized score exists for them);
    ``registered`` (``{domain: task ids}``) adds ``coverage`` (:func:`coverage`)."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    domains = domain_summaries(tasks, resamples=resamples, seed=seed)
    info = {"config": config, "tasks": tasks, "domains": domains}
    if vl:
        info["vl"] = vl
    if registered is not None:
        info["coverage"] = coverage(tasks, registered)
    if domains:
        scores = {d: [tasks[t]["normalized_score"] for t in v["task_ids"]] for d, v in domains.items()}
        info["figure5"] = str(plot_figure5(scores, out_dir / "figure5.png").name)
    (out_dir / "eval_info.json").write_text(json.dumps(info, indent=1, default=_default) + "\n")
    return info


# Published expert-normalized domain scores: Gato (Reed et al. 2022, §4.1 and figure 5) and Hugging Face JAT
# (Gallouédec et al. 2024).
PUBLISHED = {"babyai": {"gato": 93.2, "jat": 99.0}, "metaworld": {"gato": 87.0, "jat": 65.5}, "sokoban": {"gato": 68.0}}


def domain_table_markdown(info: dict) -> str:
    """The per-domain table of an ``eval_info.json`` dict beside the published scores, as Markdown. With a
    ``coverage`` entry the tasks column reads "scored of registered", and domains with no scored task get a
    row too."""

    def f(x):
        return "–" if x is None else f"{x:.1f}"

    tasks, cov, doms = info["tasks"], info.get("coverage", {}), info["domains"]
    lines = [
        "| domain | tasks | episodes per task | mean | IQM | 95% CI (IQM) | Gato (paper) | JAT |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for d in sorted(set(doms) | set(cov), key=lambda k: (k == ALL, k)):
        s, pub = doms.get(d), PUBLISHED.get(d, {})
        n = f"{cov[d]['scored']} of {cov[d]['registered']}" if d in cov else str(s["tasks"])
        if s is None:
            lines.append(f"| {d} | {n} | – | – | – | – | {f(pub.get('gato'))} | {f(pub.get('jat'))} |")
            continue
        eps = sorted({tasks[t]["episodes"] for t in s["task_ids"]})
        eps_s = str(eps[0]) if len(eps) == 1 else f"{eps[0]}–{eps[-1]}"
        lines.append(
            f"| {d} | {n} | {eps_s} | {f(s['mean'])} | {f(s['iqm'])} | "
            f"[{f(s['ci_low'])}, {f(s['ci_high'])}] | {f(pub.get('gato'))} | {f(pub.get('jat'))} |"
        )
    return "\n".join(lines)


def task_table_markdown(info: dict) -> str:
    """One row per task of an ``eval_info.json`` dict: episodes, mean return, random, expert, success, score."""

    def f(x, spec=".2f"):
        return "–" if x is None else format(x, spec)

    lines = [
        "| task | episodes | mean length | mean return | random | expert | success | normalized |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for tid, t in sorted(info["tasks"].items()):
        sr = t.get("success_rate")
        lines.append(
            f"| {tid} | {t['episodes']} | {f(t.get('mean_length'), '.0f')} | {f(t['mean_return'])} | "
            f"{f(t['random_return'])} | {f(t['expert_return'])} | {'–' if sr is None else f'{100 * sr:.0f}%'} | "
            f"{f(t['normalized_score'], '.1f')} |"
        )
    return "\n".join(lines)


def merge_reports(
    dirs, out_dir: str | Path, *, resamples: int = 2000, seed: int = 0, registered: dict[str, list[str]] | None = None
) -> dict:
    """One report (``eval_info.json`` + ``figure5.png`` in ``out_dir``) from several ``gato eval`` outputs of
    the same checkpoint, e.g. one run per domain. Refuses different checkpoints or a task scored twice.
    ``registered`` adds the ``coverage`` of those tasks (:func:`coverage`)."""
    infos = []
    for d in dirs:
        f = Path(d) / "eval_info.json"
        if not f.is_file():
            raise FileNotFoundError(f"{f} not found: pass directories written by `gato eval --out`")
        infos.append((str(d), json.loads(f.read_text())))
    ckpts = {i["config"].get("checkpoint_resolved") for _, i in infos}
    if len(ckpts) > 1:
        raise ValueError(f"reports of different checkpoints cannot be merged: {sorted(map(str, ckpts))}")
    tasks, vl, seen = {}, {}, {}
    for d, info in infos:
        for part, into in ((info.get("tasks", {}), tasks), (info.get("vl", {}), vl)):
            for tid, t in part.items():
                if tid in seen:
                    raise ValueError(f"task {tid!r} is in both {seen[tid]} and {d}")
                seen[tid] = d
                into[tid] = t
    config = {"merged_from": [d for d, _ in infos], "configs": [i["config"] for _, i in infos]}
    seeds = {i["config"].get("seed") for _, i in infos}
    seed = seeds.pop() if len(seeds) == 1 and None not in seeds else seed  # the runs' bootstrap seed
    return write_report(out_dir, tasks, config=config, resamples=resamples, seed=seed, vl=vl, registered=registered)


def _default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray | Path):
        return o.tolist() if isinstance(o, np.ndarray) else str(o)
    raise TypeError(f"{type(o).__name__} is not JSON serializable")
