"""Gato: a generalist agent (Reed et al., TMLR 2022), reimplemented in PyTorch.

See ``docs/design.md`` for the map of the code and the paper section each module follows.

``gato.register_task`` and ``gato.Task`` (a task of your own: ``docs/byo_env.md``) are resolved on first use,
so ``import gato`` stays cheap: it imports neither torch nor Gymnasium.
"""

__version__ = "0.1.0"

__all__ = ["Task", "register_task"]

_LAZY = {"Task": "gato.envs.base", "register_task": "gato.data.registry"}


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'gato' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
