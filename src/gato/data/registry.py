"""Task registry: every :class:`~gato.envs.base.Task` of the four domain modules (paper §3.1, appendix F).

Each domain module exposes one function returning ``list[Task]``; it is imported lazily, only when a task of
that domain is asked for (``get_task("control/CartPole-v1")`` never imports Meta-World). A domain module
that fails to import raises :class:`DomainImportError` naming the domain: tasks are never dropped silently.

User tasks come in two forms, both named by the environment variable ``GATO_TASK_PROVIDERS``
(comma-separated):

* ``module``: a module whose import calls :func:`register_task` (``gato.register_task``) for its tasks;
* ``module:function``: a function returning ``list[Task]``.

An environment variable (rather than an in-process list alone) is used so that worker processes see the
same tasks: collection workers start with ``spawn`` and evaluation workers may be Ray actors, and each
re-imports the modules it names. :func:`register_task` records its caller's module there, :func:`add_provider`
adds an entry, and :func:`load_task_modules` (``--tasks-module`` of ``gato collect``/``train``/``eval``)
imports modules given by name or file path.
"""

from __future__ import annotations

import dataclasses
import difflib
import fnmatch
import importlib
import inspect
import os
import sys
from collections.abc import Callable, Iterable
from pathlib import Path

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
_REGISTERED: dict[str, tuple[str, Task]] = {}  # task id -> (registering module, task)
_UNNAMED_MODULES = ("__main__", "__mp_main__")
"""Modules that cannot be imported by name in another process: their tasks are seen by forked workers (which
copy this process) and by spawned ones that re-run the main script (``multiprocessing`` does, as
``__mp_main__``), provided ``register_task`` runs at the script's top level."""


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
    """Entries of ``GATO_TASK_PROVIDERS``: ``module`` or ``module:function``."""
    return [p.strip() for p in os.environ.get(PROVIDERS_ENV, "").split(",") if p.strip()]


def _check_spec(spec: str) -> None:
    module, sep, function = spec.partition(":")
    if not all(part.isidentifier() for part in module.split(".")) or (sep and not function.isidentifier()):
        raise ValueError(f"task provider must be 'module' or 'module:function' (dotted names), got {spec!r}")


def add_provider(spec: str) -> None:
    """Add ``module`` (registers its tasks on import) or ``module:function`` (returns ``list[Task]``) for this
    process and its future children."""
    _check_spec(spec)
    if spec not in providers():
        os.environ[PROVIDERS_ENV] = ",".join([*providers(), spec])


class _EnvFactory:
    """``make_env(seed=None, render_mode=None)`` over a Gymnasium id or any env constructor (an ``Env``
    class, a function): the arguments are passed only where the constructor takes them, so a constructor
    without ``seed`` still works (episodes are seeded through ``reset``)."""

    def __init__(self, make):
        self.make = make
        self.params = {"seed", "render_mode"}
        if isinstance(make, str):
            return
        try:
            params = inspect.signature(make).parameters
        except (TypeError, ValueError):  # no signature to read (a builtin): pass what is given
            return
        if not any(p.kind is p.VAR_KEYWORD for p in params.values()):
            self.params &= set(params)

    def __call__(self, seed: int | None = None, render_mode: str | None = None):
        import gymnasium as gym

        if isinstance(self.make, str):
            return gym.make(self.make, render_mode=render_mode)
        if render_mode is not None and "render_mode" not in self.params:
            raise ValueError(f"env constructor {self.make!r} takes no render_mode (asked for {render_mode!r})")
        given = {"seed": seed, "render_mode": render_mode}
        env = self.make(**{k: v for k, v in given.items() if v is not None and k in self.params})
        if not isinstance(env, gym.Env):
            raise TypeError(f"env constructor {self.make!r} returned {type(env).__name__}, not a gymnasium.Env")
        return env

    def __repr__(self) -> str:
        return f"make_env({self.make!r})"


def register_task(
    task: Task | str,
    make_env: str | Callable | None = None,
    make_expert: Callable | None = None,
    *,
    max_episode_steps: int | None = None,
    **fields,
) -> Task:
    """Register a task for this process and the worker processes it starts; returns the :class:`Task`.

    Pass a :class:`Task`, or its fields: ``register_task("mine/Corridor-v0", Corridor, WalkToGoal,
    max_episode_steps=50)`` with ``make_env`` a Gymnasium id (``"CartPole-v1"``) or an env constructor, and
    ``make_expert`` a factory of objects with ``reset(env, obs, info)`` and ``act(obs)`` (None: no expert).
    ``fields`` are the other :class:`Task` fields (``success_key``, ``episode_timeout_s``, ``notes``, ``tags``).

    The calling module is added to ``GATO_TASK_PROVIDERS``, so worker processes import it (and so register
    the task) by name: call this at the top level of an importable module. Registering an id again from the
    same module replaces it (a re-imported module, a re-run notebook cell).
    """
    if isinstance(task, Task):
        if make_env is not None or make_expert is not None or max_episode_steps is not None or fields:
            raise ValueError("register_task(Task(...)) takes no other arguments: set them on the Task")
    else:
        allowed = {f.name for f in dataclasses.fields(Task)} - {"id", "make_env", "make_expert", "max_episode_steps"}
        unknown = sorted(set(fields) - allowed)
        if unknown:
            raise ValueError(f"register_task: unknown Task field(s) {unknown}; allowed: {sorted(allowed)}")
        if make_env is None or not (isinstance(make_env, str) or callable(make_env)):
            raise ValueError(f"register_task({task!r}): make_env must be a Gymnasium id or an env constructor")
        if make_expert is not None and not callable(make_expert):
            raise ValueError(f"register_task({task!r}): make_expert must be an expert factory (a class) or None")
        if not isinstance(max_episode_steps, int) or max_episode_steps < 1:
            raise ValueError(f"register_task({task!r}): max_episode_steps {max_episode_steps!r}: must be an int >= 1")
        task = Task(str(task), _EnvFactory(make_env), make_expert, max_episode_steps, **fields)
    domain, _, name = task.id.partition("/")
    if not domain or not name or "__" in task.id:
        raise ValueError(f"register_task: task id {task.id!r} is not 'domain/name' (without '__', which names dirs)")
    if task.domain in DOMAINS:
        raise ValueError(f"register_task: {task.id!r} is in built-in domain {task.domain!r}; pick another domain")
    module = sys._getframe(1).f_globals.get("__name__", "__main__")
    if task.id in _REGISTERED and _REGISTERED[task.id][0] != module:
        raise ValueError(f"register_task: {task.id!r} is already registered by module {_REGISTERED[task.id][0]!r}")
    _REGISTERED[task.id] = (module, task)
    if module not in _UNNAMED_MODULES:
        add_provider(module)
    return task


def unregister_task(task_id: str) -> None:
    """Forget a task of :func:`register_task` (tests; its module stays in ``GATO_TASK_PROVIDERS``)."""
    _REGISTERED.pop(task_id, None)


def load_task_modules(specs: Iterable[str]) -> list[str]:
    """Import each ``--tasks-module``: a module name (``mytasks``), ``module:function`` or a file path
    (``path/mytasks.py``), and name it in ``GATO_TASK_PROVIDERS`` for worker processes; returns the entries.

    Like ``python -m``, the working directory (for a name) or the file's folder (for a path) goes on
    ``sys.path``, which spawned workers inherit, so a module beside the user's data needs no ``PYTHONPATH``.
    """
    out = []
    for spec in specs:
        spec = spec.strip()
        if spec.endswith(".py") or os.sep in spec:
            path = Path(spec).expanduser().resolve()
            if not path.is_file():
                raise FileNotFoundError(f"--tasks-module {spec}: no such file")
            folder, entry = str(path.parent), path.stem
        else:
            folder, entry = os.getcwd(), spec
        try:
            _check_spec(entry)
        except ValueError as e:
            raise ValueError(f"--tasks-module {spec!r}: {e}; or give a file path ending in .py") from None
        if folder not in sys.path:
            sys.path.insert(0, folder)
        module, _, function = entry.partition(":")
        try:
            importlib.import_module(module)
        except ModuleNotFoundError as e:
            if e.name != module:
                raise
            raise ValueError(
                f"--tasks-module {spec}: no module {module!r} in {folder} or on sys.path (pass a file path, or "
                "set PYTHONPATH)"
            ) from None
        if function and f"provider:{entry}" not in _CACHE:  # a failing function is reported here, not in a worker
            _CACHE[f"provider:{entry}"] = _index(entry, _load(entry, module, function), None)
        add_provider(entry)
        out.append(entry)
    provider_tasks()  # clashes between the modules' tasks are reported now too
    return out


def domain_tasks(domain: str) -> dict[str, Task]:
    """Tasks of one built-in domain, importing its module on first use."""
    if domain not in DOMAINS:
        raise ValueError(f"unknown domain {domain!r}; built-in domains: {sorted(DOMAINS)}")
    if domain not in _CACHE:
        module, function = DOMAINS[domain]
        _CACHE[domain] = _index(domain, _load(domain, module, function), domain)
    return _CACHE[domain]


def provider_tasks() -> dict[str, Task]:
    """Tasks of ``GATO_TASK_PROVIDERS`` (its modules are imported first) and of :func:`register_task`."""
    out: dict[str, Task] = {}

    def add(source: str, tid: str, t: Task) -> None:
        if tid in out or t.domain in DOMAINS:
            raise DomainImportError(f"provider {source!r}: task {tid!r} clashes with another task or domain")
        out[tid] = t

    for spec in providers():
        module, _, function = spec.partition(":")
        if not function:
            try:
                importlib.import_module(module)  # registers its tasks (once: Python keeps imported modules)
            except Exception as e:  # noqa: BLE001 - re-raised with the provider named
                raise DomainImportError(f"task module {module!r} failed: {type(e).__name__}: {e}") from e
            continue
        key = f"provider:{spec}"
        if key not in _CACHE:
            _CACHE[key] = _index(spec, _load(spec, module, function), None)
        for tid, t in _CACHE[key].items():
            add(spec, tid, t)
    for tid, (module, t) in _REGISTERED.items():
        add(f"{module} (register_task)", tid, t)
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
        raise ValueError(
            f"unknown task {task_id!r}: no domain {domain!r} (built-in: {sorted(DOMAINS)}; a task of your own needs "
            f"--tasks-module MODULE or {PROVIDERS_ENV}, see docs/byo_env.md)"
        )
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
