"""Task registry: every :class:`~gato.envs.base.Task` of the four domain modules (paper §3.1, appendix F).

Each domain module exposes one function returning ``list[Task]``; it is imported lazily, only when a task of
that domain is asked for (``get_task("control/CartPole-v1")`` never imports Meta-World). A domain module
that fails to import raises :class:`DomainImportError` naming the domain: tasks are never dropped silently.

Extra task providers (tests, plug-ins) are named by the environment variable ``GATO_TASK_PROVIDERS``, a
comma-separated list of ``module:function`` returning ``list[Task]``. An environment variable (rather than
an in-process list) is used so that collection worker processes, started with ``spawn``, see the same tasks;
:func:`add_provider` sets it.
"""

from __future__ import annotations

import difflib
import fnmatch
import importlib
import os

from gato.envs.base import Task

DOMAINS: dict[str, tuple[str, str]] = {
    "atari": ("gato.envs.atari", "atari_tasks"),
    "babyai": ("gato.envs.babyai", "babyai_tasks"),
    "control": ("gato.envs.control", "control_tasks"),
    "dmc": ("gato.envs.mujoco", "dmc_tasks"),
    "dmc-pixels": ("gato.envs.mujoco", "dmc_pixel_tasks"),
    "metaworld": ("gato.envs.metaworld", "metaworld_tasks"),
    "mujoco": ("gato.envs.mujoco", "mujoco_tasks"),
    "sokoban": ("gato.envs.sokoban", "sokoban_tasks"),
}
"""Built-in domains: domain -> (module, function returning ``list[Task]``)."""

PROVIDERS_ENV = "GATO_TASK_PROVIDERS"

_CACHE: dict[str, dict[str, Task]] = {}


class DomainImportError(ImportError):
    """A domain (or provider) module could not be imported or its task function failed."""


def _load(source: str, module: str, function: str) -> list[Task]:
    try:
        mod = importlib.import_module(module)
        tasks = getattr(mod, function)()
    except Exception as e:  # noqa: BLE001 - re-raised with the domain named
        raise DomainImportError(f"task source {source!r} ({module}:{function}) failed: {type(e).__name__}: {e}") from e
    for t in tasks:
        if not isinstance(t, Task):
            raise DomainImportError(f"task source {source!r} returned {type(t).__name__}, expected Task")
    return list(tasks)


def _index(source: str, tasks: list[Task], expect_domain: str | None) -> dict[str, Task]:
    out: dict[str, Task] = {}
    for t in tasks:
        if "/" not in t.id:
            raise DomainImportError(f"task source {source!r}: task id {t.id!r} is not 'domain/name'")
        if expect_domain is not None and t.domain != expect_domain:
            raise DomainImportError(f"domain {expect_domain!r} returned task {t.id!r} of domain {t.domain!r}")
        if t.id in out:
            raise DomainImportError(f"task source {source!r}: duplicate task id {t.id!r}")
        out[t.id] = t
    return out


def providers() -> list[str]:
    """Extra ``module:function`` providers from ``GATO_TASK_PROVIDERS``."""
    return [p.strip() for p in os.environ.get(PROVIDERS_ENV, "").split(",") if p.strip()]


def add_provider(spec: str) -> None:
    """Register ``module:function`` (returning ``list[Task]``) for this process and its future children."""
    if spec.count(":") != 1:
        raise ValueError(f"provider must be 'module:function', got {spec!r}")
    if spec not in providers():
        os.environ[PROVIDERS_ENV] = ",".join([*providers(), spec])


def domain_tasks(domain: str) -> dict[str, Task]:
    """Tasks of one built-in domain, importing its module on first use."""
    if domain not in DOMAINS:
        raise ValueError(f"unknown domain {domain!r}; built-in domains: {sorted(DOMAINS)}")
    if domain not in _CACHE:
        module, function = DOMAINS[domain]
        _CACHE[domain] = _index(domain, _load(domain, module, function), domain)
    return _CACHE[domain]


def provider_tasks() -> dict[str, Task]:
    """Tasks of the extra providers (``GATO_TASK_PROVIDERS``)."""
    out: dict[str, Task] = {}
    for spec in providers():
        key = f"provider:{spec}"
        if key not in _CACHE:
            module, _, function = spec.partition(":")
            _CACHE[key] = _index(spec, _load(spec, module, function), None)
        for tid, t in _CACHE[key].items():
            if tid in out or t.domain in DOMAINS:
                raise DomainImportError(f"provider {spec!r}: task {tid!r} clashes with another task or domain")
            out[tid] = t
    return out


def all_tasks() -> dict[str, Task]:
    """Every task of every built-in domain and provider, by id (imports all domain modules)."""
    out: dict[str, Task] = {}
    for domain in sorted(DOMAINS):
        out.update(domain_tasks(domain))
    out.update(provider_tasks())
    return dict(sorted(out.items()))


def _close(task_id: str, ids) -> str:
    close = difflib.get_close_matches(task_id, list(ids), n=5, cutoff=0.5)
    return f"; close matches: {close}" if close else ""


def get_task(task_id: str) -> Task:
    """The task with this id; imports only its domain's module. Unknown ids raise ``ValueError``."""
    domain = task_id.split("/", 1)[0]
    tasks = domain_tasks(domain) if domain in DOMAINS else provider_tasks()
    if task_id in tasks:
        return tasks[task_id]
    if domain not in DOMAINS and not any(t.startswith(f"{domain}/") for t in tasks):
        raise ValueError(f"unknown task {task_id!r}: no domain {domain!r} (built-in: {sorted(DOMAINS)})")
    raise ValueError(f"unknown task {task_id!r}{_close(task_id, tasks)}")


def resolve_patterns(patterns: list[str]) -> list[str]:
    """Task ids matching ``patterns`` (``all``, exact ids, or :mod:`fnmatch` globs such as ``babyai/*``),
    in pattern order without duplicates. A pattern matching nothing raises ``ValueError``.

    Only the domains a pattern can match are imported (``babyai/*`` imports BabyAI alone).
    """
    if not patterns:
        raise ValueError("no task patterns given (use 'all', 'DOMAIN/*' or task ids)")
    out: dict[str, None] = {}
    for pat in patterns:
        if pat == "all":
            out.update(dict.fromkeys(all_tasks()))
            continue
        domain = pat.split("/", 1)[0]
        if any(c in domain for c in "*?[") or "/" not in pat:
            pool = all_tasks()
        elif domain in DOMAINS:
            pool = domain_tasks(domain)
        else:
            pool = provider_tasks()
        matched = [tid for tid in pool if fnmatch.fnmatchcase(tid, pat)]
        if not matched:
            raise ValueError(f"task pattern {pat!r} matches no task{_close(pat, pool)}")
        out.update(dict.fromkeys(sorted(matched)))
    return list(out)


def clear_cache() -> None:
    """Forget imported task lists (tests; after changing ``GATO_TASK_PROVIDERS``)."""
    _CACHE.clear()
