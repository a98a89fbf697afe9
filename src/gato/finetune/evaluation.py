"""Repeated checkpoint evaluation on fixed tasks with :mod:`gato.evaluate`, for fine-tuning and scaling curves.

Prompts (a kept demonstration from the task's data dir, cut at whole timesteps, §2.4) and the random / expert
reference returns (§4.1) are prepared once with :func:`gato.evaluate.suite.prepare_task` and
:func:`~gato.evaluate.suite.reference_returns`; one environment worker pool serves every evaluation.
Evaluation ``k`` runs episodes with seeds ``seed + k * episodes + i``, so successive evaluations see fresh
episodes and a moving average over them pools distinct runs (appendix E: "to gather 50 runs together");
``seed`` defaults to :data:`~gato.utils.seeds.EVAL_SEED_BASE`, apart from the seeds the data was collected with.

Aggregate score (§5.1, figure 8): normalized scores are averaged within each domain, then over domains.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gato.data.store import task_dir_name
from gato.utils.seeds import EVAL_SEED_BASE


class TaskEvaluator:
    """Score models on ``task_dirs`` (``{task_id: task dir}``; the dir gives the prompt and card returns)."""

    def __init__(
        self,
        task_dirs: dict[str, Path | None],
        *,
        episodes: int,
        batch: int = 16,
        seed: int = EVAL_SEED_BASE,
        max_context: int = 1024,
        text_tokenizer=None,
        temperature: float = 0.0,
        backend: str = "process",
        reference_episodes: int = 20,
        timeout_s: float | None = None,
        log=print,
    ):
        from gato.evaluate.suite import SuiteConfig, prepare_task, reference_returns

        if episodes < 1 or batch < 1:
            raise ValueError(f"evaluation episodes={episodes} and batch={batch} must be >= 1")
        if not task_dirs:
            raise ValueError("no tasks to evaluate")
        self.episodes, self.seed, self.temperature = episodes, seed, temperature
        self.batch = min(batch, episodes * len(task_dirs))
        self.max_context, self.backend, self.log = max_context, backend, log
        self.tasks, self.meta = {}, {}
        for tid, d in task_dirs.items():
            if d is not None and Path(d).name != task_dir_name(tid):
                raise ValueError(f"task dir {d} is not named {task_dir_name(tid)!r} (prompts are looked up by name)")
            cfg = SuiteConfig(
                checkpoint="",
                tasks=[tid],
                episodes=episodes,
                out="",
                batch=self.batch,
                seed=seed,
                data=str(Path(d).parent) if d is not None else None,
                timeout_s=timeout_s,
                reference_episodes=reference_episodes,
                backend=backend,
            )
            self.tasks[tid], self.meta[tid] = prepare_task(cfg, tid, text_tokenizer, max_context)
            if self.meta[tid].get("seed_warning"):
                log(self.meta[tid]["seed_warning"])
        self.refs = reference_returns(cfg, self.meta, log=log)
        self.calls = 0
        self._pool = None

    def _get_pool(self):
        if self._pool is None:
            from gato.evaluate.runner import make_pool

            self._pool = make_pool(self.backend, self.batch)
        return self._pool

    def evaluate(self, model, seed: int | None = None) -> dict:
        """One evaluation: ``{"seed", "tasks": {task: task_summary}, "domains": {domain: mean score}, "score":
        float | None, "mean_return"}``, ``score`` the domain-then-overall mean of normalized scores. Episodes use
        seeds ``seed + i``; ``seed`` None continues the fresh-seed series of the module docstring."""
        import torch

        from gato.evaluate.report import task_summary
        from gato.evaluate.runner import evaluate_policy

        if seed is None:
            seed = self.seed + self.calls * self.episodes
            self.calls += 1
        with torch.inference_mode():
            results = evaluate_policy(
                model.eval(),
                list(self.tasks.values()),
                episodes=self.episodes,
                batch_size=self.batch,
                seed=seed,
                temperature=self.temperature,
                max_context=self.max_context,
                pool=self._get_pool(),
            )
        tasks = {}
        for tid, eps in results.items():
            ref = self.refs[tid]
            tasks[tid] = task_summary(
                eps,
                random_return=ref["random_return"],
                expert_return=ref["expert_return"],
                has_success=self.tasks[tid].success_key is not None,
                returns_source=ref["returns_source"],
            )
        return {"seed": seed, "tasks": tasks, **aggregate(tasks)}

    def close(self) -> None:
        if self._pool is not None:
            self._pool.close()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()


def aggregate(tasks: dict[str, dict]) -> dict:
    """Per-domain means of normalized scores, their mean (``score``), and the mean return over tasks."""
    by: dict[str, list[float]] = {}
    for tid, t in tasks.items():
        if t.get("normalized_score") is not None:
            by.setdefault(tid.split("/", 1)[0], []).append(float(t["normalized_score"]))
    domains = {d: float(np.mean(v)) for d, v in sorted(by.items())}
    rets = [t["mean_return"] for t in tasks.values() if t.get("mean_return") is not None]
    return {
        "domains": domains,
        "score": float(np.mean(list(domains.values()))) if domains else None,
        "mean_return": float(np.mean(rets)) if rets else None,
    }
