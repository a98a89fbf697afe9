"""``--precision auto|bf16|fp32``: one decision, shared by every command and bench.

``auto`` picks bf16 autocast only where the hardware runs bf16 natively: a CUDA device for which
``torch.cuda.is_bf16_supported()`` holds, or a CPU whose flags include AMX (``amx_bf16``) or AVX512-BF16
(``avx512_bf16``). Elsewhere bf16 is emulated: on an AVX2-only CPU bf16 autocast runs about 10x slower than
fp32, so ``auto`` picks fp32 there. ``bf16`` and ``fp32`` force one. Commands resolve the flag once, print the
result with its reason as their first line and record the resolved value (never ``auto``).

torch is imported only to look at a CUDA device, so this module is cheap to import (benches, CLI help).
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from pathlib import Path

PRECISIONS = ("auto", "bf16", "fp32")
"""Accepted ``--precision`` values; :func:`resolve_precision` returns one of the last two."""

CPU_BF16_FLAGS = {"amx_bf16": "AMX", "avx512_bf16": "AVX512-BF16"}
"""``/proc/cpuinfo`` flags that mean native bf16 matmuls, and their names in messages."""

CpuInfo = tuple[str, frozenset[str]]
"""``(model name, flags)``; flags empty when they could not be read."""


def read_cpu_info(path: str | Path = "/proc/cpuinfo") -> CpuInfo:
    """The first processor's ``model name`` and ``flags`` from ``/proc/cpuinfo`` (Linux). Elsewhere, or when
    the file is unreadable, the model name is ``platform.processor()`` (or ``"CPU"``) and the flags are empty."""
    model, flags = "", frozenset()
    try:
        text = Path(path).read_text(errors="replace")
    except OSError:
        text = ""
    for line in text.splitlines():
        key, sep, value = line.partition(":")
        key = key.strip().lower()
        if not sep:
            continue
        if key == "model name" and not model:
            model = value.strip()
        elif key in ("flags", "features") and not flags:  # "Features" on ARM
            flags = frozenset(value.split())
        if model and flags:
            break
    if not model:
        import platform

        model = platform.processor() or platform.machine() or "CPU"
    return model, flags


def cpu_bf16_flags(flags: Iterable[str]) -> list[str]:
    """The native-bf16 flags among ``flags``, in :data:`CPU_BF16_FLAGS` order."""
    have = set(flags)
    return [f for f in CPU_BF16_FLAGS if f in have]


def _device_type(device) -> str:
    """``"cuda"``, ``"cpu"``, ...: of a ``torch.device``, a string such as ``"cuda:0"``, or ``"auto"`` / None
    (CUDA when available, as the trainer's ``--device auto``)."""
    if device is None or device == "auto":
        import torch

        return "cuda" if torch.cuda.is_available() else "cpu"
    return getattr(device, "type", None) or str(device).split(":", 1)[0]


def _cpu_decision(cpu_info: CpuInfo | Callable[[], CpuInfo] | None) -> tuple[bool, str]:
    """(native bf16, why) of this CPU."""
    info = cpu_info() if callable(cpu_info) else (cpu_info if cpu_info is not None else read_cpu_info())
    model, flags = info
    if not flags:
        return False, f"CPU {model!r}: no CPU flags readable (no /proc/cpuinfo), AMX or AVX512-BF16 unknown"
    native = cpu_bf16_flags(flags)
    if native:
        names = " and ".join(f"{CPU_BF16_FLAGS[f]} ({f})" for f in native)
        return True, f"CPU {model!r} has {names}"
    return False, f"CPU {model!r} has no AMX or AVX512-BF16"


def _cuda_decision(device) -> tuple[bool, str]:
    import torch

    if not torch.cuda.is_available():
        return False, "CUDA is not available"
    index = getattr(device, "index", None)
    if index is None and isinstance(device, str) and ":" in device:
        index = int(device.split(":", 1)[1])
    name = torch.cuda.get_device_name(index)
    try:  # native only: emulated bf16 on an older GPU is no faster than fp32
        native = torch.cuda.is_bf16_supported(including_emulation=False)
    except TypeError:  # an older torch without the argument
        native = torch.cuda.is_bf16_supported()
    if native:
        return True, f"CUDA device {name!r} supports bf16"
    return False, f"CUDA device {name!r} does not support bf16"


def resolve_precision(
    requested: str, device=None, *, flag: str = "--precision", cpu_info: CpuInfo | Callable[[], CpuInfo] | None = None
) -> tuple[str, str]:
    """``("bf16" | "fp32", reason)`` for ``requested`` in :data:`PRECISIONS` on ``device`` (a ``torch.device``,
    ``"cpu"``, ``"cuda[:i]"``, or ``"auto"``/None: CUDA when available). ``cpu_info`` replaces the
    ``/proc/cpuinfo`` read (``(model name, flags)`` or a function returning it; tests fake flags with it).

    ``auto``: bf16 on a CUDA device that supports it or a CPU with AMX / AVX512-BF16, fp32 otherwise.
    A bad value raises ``ValueError`` naming ``flag`` and the allowed values."""
    from gato.utils.checks import require

    require([(flag, requested, requested in PRECISIONS, "'auto', 'bf16' or 'fp32'")])
    kind = _device_type(device)
    if requested != "auto":
        why = f"forced by {flag} {requested}"
        if requested == "bf16" and kind == "cpu":
            native, what = _cpu_decision(cpu_info)
            if not native:
                why += f"; {what}: bf16 is emulated there, several times slower than fp32"
        return requested, why
    if kind == "cuda":
        native, what = _cuda_decision(device)
    elif kind == "cpu":
        native, what = _cpu_decision(cpu_info)
    else:
        native, what = False, f"no native-bf16 check for device type {kind!r}"
    return ("bf16" if native else "fp32"), f"auto: {what}"


def precision_line(precision: str, why: str) -> str:
    """The line a command prints first: ``precision: fp32 (auto: CPU 'AMD EPYC' has no AMX or AVX512-BF16)``."""
    return f"precision: {precision} ({why})"
