"""Evaluation environments stepped outside the model's process, with isolation and timeouts (§4.1).

The model stays in the evaluating process and keeps one batched forward for all episodes; their
environments live in worker processes, so a hanging or crashing environment costs its episode only. Each
worker holds an :class:`~gato.envs.rollout.EnvGroup` (the envs of a few slots; it answers ``prepare``,
``reset``, ``step`` and whole-episode ``rollout`` messages, seeding every episode by the rule of
:mod:`gato.envs.rollout`). :class:`ProcessEnvPool` runs the groups in processes; :mod:`gato.evaluate.ray_backend`
runs them as Ray actors. The runner (:mod:`gato.evaluate.runner`) schedules episodes on either through
:class:`gato.utils.processes.Scheduler`: it never blocks on one environment, waits on all of them with a
deadline, kills a worker whose environment exceeds its episode budget and starts a new one. This module does
not import torch.
"""

from __future__ import annotations

import multiprocessing as mp
import sys

from gato.envs.rollout import EnvGroup
from gato.utils.processes import ProcessPool, init_worker, serve

__all__ = ["STARTUP_ALLOWANCE_S", "EnvGroup", "ProcessEnvPool"]

STARTUP_ALLOWANCE_S = 300.0
"""Limit on a ``prepare`` message: worker start-up (a Ray actor, a spawned process), the domain import and
the env build. Episodes are charged only for ``reset``/``step``/``rollout``."""


def _worker_main(conn) -> None:
    init_worker()  # dies with the parent: an evaluation killed with SIGKILL leaves no orphan stuck in an env
    torch = sys.modules.get("torch")
    if torch is not None:
        # Forked from a parent whose OpenMP pool is running (it loaded and ran the model): the child's first
        # parallel region would wait forever for threads that fork did not copy (e.g. a kept Atari expert's
        # conv in a reference rollout). One thread runs torch ops inline, without that pool.
        torch.set_num_threads(1)
    serve(conn, EnvGroup())


class ProcessEnvPool(ProcessPool):
    """``num_workers`` processes of ``envs_per_worker`` env slots each (``fork`` where available: a worker
    starts in milliseconds, without re-importing the parent's modules)."""

    def __init__(self, num_workers: int, envs_per_worker: int = 1, *, start_method: str | None = None):
        if num_workers < 1 or envs_per_worker < 1:
            raise ValueError(f"num_workers={num_workers} and envs_per_worker={envs_per_worker} must be >= 1")
        default = "fork" if "fork" in mp.get_all_start_methods() else "spawn"
        super().__init__(
            _worker_main, num_workers, envs_per_worker, start_method=start_method or default, name="gato-eval-env"
        )
