"""The ``"machine"`` block of the benches' JSON output: where a number was measured.

Imported by the scripts in ``bench/`` as ``from _machine import machine_info`` (a script's own directory is
first on ``sys.path`` when it runs as ``python bench/X.py``). torch is imported only when asked for, so a
bench that does not need torch does not load it.
"""

from __future__ import annotations

import os
import platform


def machine_info(*, torch: bool = True, device: str | None = None, python: bool = False) -> dict:
    """Platform, processor, CPU count, CPU model and its native-bf16 flags (``cpu_bf16_flags``: ``amx_bf16``,
    ``avx512_bf16``; empty on an AVX2-only CPU) and 1-minute load average; with ``torch``, its version and intra-op
    thread count; with ``device`` (which needs ``torch``), ``gpu``: the CUDA device's name, ``None`` for a
    non-CUDA device; with ``python``, the interpreter version."""
    if device is not None and not torch:
        raise ValueError(f"machine_info(device={device!r}) reports the GPU through torch: pass torch=True")
    info = {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
    }
    try:  # the CPU model and its native-bf16 flags: what --precision auto decided on
        from gato.utils.precision import cpu_bf16_flags, read_cpu_info

        info["cpu_model"], flags = read_cpu_info()
        info["cpu_bf16_flags"] = cpu_bf16_flags(flags)
    except ImportError:
        pass
    if python:
        info["python"] = platform.python_version()
    if torch:
        import torch as _torch

        info["torch_threads"] = _torch.get_num_threads()
        info["torch"] = _torch.__version__
        if device is not None:
            info["gpu"] = _torch.cuda.get_device_name() if device.startswith("cuda") else None
    info["load_avg_1m"] = round(os.getloadavg()[0], 2)
    return info


def bench_precision(requested: str, device: str = "cpu") -> tuple[str, str]:
    """A bench's ``--precision`` (``auto`` by default, as in the ``gato`` commands) resolved once with
    :func:`gato.utils.precision.resolve_precision` and printed as the bench's first line: ``(precision, why)``."""
    from gato.utils.precision import precision_line, resolve_precision

    precision, why = resolve_precision(requested, device)
    print(precision_line(precision, why), flush=True)
    return precision, why


def matmul_peak_gflops(dtype: str = "bfloat16", n: int = 2048, seconds: float = 3.0) -> float:
    """Best measured GFLOP/s of an ``n``×``n`` @ ``n``×``n`` matmul in ``dtype`` on torch's current threads: the
    denominator of model FLOPs utilization (MFU). On CPU, bf16 matmuls run on AMX where the chip has it."""
    import time

    import torch as _torch

    dt = getattr(_torch, dtype)
    a, b = _torch.randn(n, n).to(dt), _torch.randn(n, n).to(dt)
    a @ b  # warm-up: oneDNN picks its kernel on the first call
    best, start = float("inf"), time.perf_counter()
    while time.perf_counter() - start < seconds:
        t0 = time.perf_counter()
        a @ b
        best = min(best, time.perf_counter() - t0)
    return 2 * n**3 / best / 1e9
