"""Small numerical helpers shared by the physics and the baseline: ``sig`` and RK4."""

from __future__ import annotations

import numpy as np

__all__ = ["sig", "wrap_angle", "import_compiled", "compiled_loader"]


def sig(x: np.ndarray, alpha: float) -> np.ndarray:
    """``sig^alpha(x) = |x|^alpha sgn(x)``, elementwise (the paper's Notation section)."""
    return np.sign(x) * np.abs(x) ** alpha


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Wrap angles to ``[-pi, pi)``."""
    return (theta + np.pi) % (2.0 * np.pi) - np.pi


def import_compiled(module: str):
    """The optional numba-compiled module ``module`` (e.g. ``"fftenv._numba_kernel"``), or
    ``False`` when numba is missing or ``FFTENV_DISABLE_NUMBA`` is set (the NumPy code runs)."""
    import importlib
    import os

    if os.environ.get("FFTENV_DISABLE_NUMBA", "") not in ("", "0"):
        return False
    try:
        return importlib.import_module(module)
    except ImportError:
        return False


def compiled_loader(module: str):
    """A loader of :func:`import_compiled` ``(module)`` that imports once and then returns the
    same module (or ``False``); ``.cache_clear()`` makes the next call re-read the switch."""
    import functools

    return functools.cache(functools.partial(import_compiled, module))
