"""Shared helpers of the benchmarks: timing, the machine line, one printed line per figure."""

from __future__ import annotations

import os
import platform
import time

__all__ = ["timeit", "timeit_interleaved", "machine", "line", "quick"]


def quick() -> bool:
    """``FFTENV_BENCH_QUICK=1`` shortens every benchmark (a smoke run; figures are noisier)."""
    return os.environ.get("FFTENV_BENCH_QUICK", "") not in ("", "0")


def _round(fn, min_time):
    """Wall time per call of ``fn()`` over one round of at least ``min_time`` s."""
    n, t0 = 0, time.perf_counter()
    while True:
        fn()
        n += 1
        dt = time.perf_counter() - t0
        if dt >= min_time:
            return dt / n


def timeit(fn, min_time=1.0, repeat=3, warmup=1):
    """Best wall time per call of ``fn()`` over ``repeat`` rounds of at least ``min_time`` s each."""
    if quick():
        min_time, repeat = min(min_time, 0.2), 1
    for _ in range(warmup):
        fn()
    return min(_round(fn, min_time) for _ in range(repeat))


def timeit_interleaved(fns, min_time=1.0, repeat=5, warmup=1):
    """Best wall time per call of each ``fn`` in ``fns``, the rounds of the functions alternating
    (A B C A B C ...) so that a change in the machine's load affects every side alike."""
    if quick():
        min_time, repeat = min(min_time, 0.2), 2
    for fn in fns:
        for _ in range(warmup):
            fn()
    best = [float("inf")] * len(fns)
    for _ in range(repeat):
        for k, fn in enumerate(fns):
            best[k] = min(best[k], _round(fn, min_time))
    return best


def machine() -> str:
    import numpy as np

    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            for ln in fh:
                if ln.startswith("model name"):
                    cpu = ln.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        import numba

        nb = f"numba {numba.__version__}"
    except ImportError:
        nb = "no numba"
    return (f"{cpu}, {os.cpu_count()} logical cores, Python {platform.python_version()}, "
            f"NumPy {np.__version__}, {nb}")


def line(name: str, ours: str, ref: str, ratio: float, target: str | None = None, ok: bool | None = None) -> str:
    s = f"{name}: {ours} | {ref} | ratio {ratio:.2f}x"
    if target:
        s += f" (target {target}: {'met' if ok else 'NOT met'})"
    print(s, flush=True)
    return s
