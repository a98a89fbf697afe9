"""Ray backend: the evaluation's environment groups as Ray actors (``gato eval --backend ray``).

Optional: ``pip install '.[ray]'`` (``ray[default]``; ray 2.61 measured here). The model stays in the driver
and keeps its one batched forward per token; each actor holds one :class:`~gato.evaluate.workers.EnvGroup`,
so environments fan out over a Ray cluster (``address=...``) or a local instance. :class:`RayEnvPool` has
the interface of :class:`~gato.evaluate.workers.ProcessEnvPool` (``send``/``poll``/``restart``), so the
runner's timeouts and isolation are the same: a hanging actor is killed with ``ray.kill`` and replaced.

Without Ray, :func:`require_ray` raises an ``ImportError`` that says how to install it; the default
``process`` backend needs nothing extra.
"""

from __future__ import annotations

import os
import sys


def require_ray():
    """Import ray or fail loudly with the install command."""
    try:
        import ray
    except ImportError as e:
        raise ImportError(
            "the Ray backend needs ray: pip install 'gato[ray]' (or 'ray[default]'); "
            "use --backend process to evaluate with local worker processes instead"
        ) from e
    return ray


class _EnvActor:
    """Ray actor body: one :class:`EnvGroup`. Gets the driver's task providers and import path."""

    def __init__(self, providers: str, extra_path: list[str]):
        from gato.data.registry import PROVIDERS_ENV

        for p in extra_path:
            if p not in sys.path:
                sys.path.append(p)
        if providers:
            os.environ[PROVIDERS_ENV] = providers
        from gato.evaluate.workers import EnvGroup

        self.group = EnvGroup()

    def handle(self, msg: tuple) -> tuple:
        return self.group.handle(msg)


class RayEnvPool:
    """``num_workers`` Ray actors of ``envs_per_worker`` slots (global slot ``s`` in actor ``s // G``).

    ``ray.init(**init_kwargs)`` is called if Ray is not initialized yet (and ``ray.shutdown()`` at
    :meth:`close` only in that case). ``actor_options`` go to ``ActorClass.options`` (default: spread
    actors over nodes, no CPU reserved, since environments mostly wait for the model).
    """

    def __init__(
        self,
        num_workers: int,
        envs_per_worker: int = 1,
        *,
        init_kwargs: dict | None = None,
        actor_options: dict | None = None,
    ):
        if num_workers < 1 or envs_per_worker < 1:
            raise ValueError(f"num_workers={num_workers} and envs_per_worker={envs_per_worker} must be >= 1")
        ray = self.ray = require_ray()
        self._owns_ray = not ray.is_initialized()
        if self._owns_ray:
            ray.init(**({"include_dashboard": False, "logging_level": "ERROR"} | dict(init_kwargs or {})))
        from gato.data.registry import PROVIDERS_ENV

        self._args = (os.environ.get(PROVIDERS_ENV, ""), [p for p in sys.path if p])
        options = {"num_cpus": 0, "scheduling_strategy": "SPREAD"} | dict(actor_options or {})
        self._cls = ray.remote(_EnvActor).options(**options)
        self.group_size, self.num_slots = envs_per_worker, num_workers * envs_per_worker
        self.actors = [self._cls.remote(*self._args) for _ in range(num_workers)]
        self.inflight: list[list[tuple[int, object]]] = [[] for _ in range(num_workers)]  # (local slot, ref)

    def worker_of(self, slot: int) -> int:
        return slot // self.group_size

    def send(self, slot: int, op: str, *args) -> None:
        w, local = divmod(slot, self.group_size)
        self.inflight[w].append((local, self.actors[w].handle.remote((op, local, *args))))

    def poll(self, timeout: float) -> list[tuple]:
        refs = [ref for q in self.inflight for _, ref in q]
        if not refs:
            return []
        ready, _ = self.ray.wait(refs, num_returns=1, timeout=max(0.0, timeout))
        if ready:
            ready, _ = self.ray.wait(refs, num_returns=len(refs), timeout=0)
        done = {id(r) for r in ready}
        out = []
        for w, q in enumerate(self.inflight):
            for local, ref in list(q):
                if id(ref) not in done or (local, ref) not in q:
                    continue
                try:
                    status, _, *rest = self.ray.get(ref)
                    q.remove((local, ref))
                    out.append((status, w * self.group_size + local, *rest))
                except self.ray.exceptions.RayError as e:
                    lost = self.restart(w)
                    out.append(("died", lost[0], f"Ray actor died: {type(e).__name__}: {e}"))
                    out += [("lost", s) for s in lost[1:]]
                    break
        return out

    def restart(self, w: int) -> list[int]:
        """Kill actor ``w`` and start a new one; returns the global slots that were in flight on it."""
        lost = [w * self.group_size + local for local, _ in self.inflight[w]]
        self.ray.kill(self.actors[w], no_restart=True)
        self.actors[w] = self._cls.remote(*self._args)
        self.inflight[w] = []
        return lost

    def close(self) -> None:
        for a in self.actors:
            self.ray.kill(a, no_restart=True)
        self.actors = []
        if self._owns_ray:
            self.ray.shutdown()

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()
