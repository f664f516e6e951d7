"""Small numerical helpers shared by the physics and the baseline: ``sig`` and RK4, and the
loading of the optional numba-compiled modules (with a notice before their one-time compilation)."""

from __future__ import annotations

import functools
import glob
import hashlib
import importlib
import os
import pickle
import sys

import numpy as np

__all__ = ["sig", "wrap_angle", "import_compiled", "compiled_loader", "numba_cache_dirs", "numba_cache_is_warm",
           "COMPILE_NOTICE"]


def sig(x: np.ndarray, alpha: float) -> np.ndarray:
    """``sig^alpha(x) = |x|^alpha sgn(x)``, elementwise (the paper's Notation section)."""
    return np.sign(x) * np.abs(x) ** alpha


def wrap_angle(theta: np.ndarray) -> np.ndarray:
    """Wrap angles to ``[-pi, pi)``."""
    return (theta + np.pi) % (2.0 * np.pi) - np.pi


#: what each compiled module is and how long its first compilation takes (measured on a shared
#: 2-core machine: 8 s, 5 s and 7 s idle, up to about 3x that under load)
COMPILE_NOTICE = {
    "fftenv._numba_kernel": ("the simulator", "10-30"),
    "baselines.control._numba_controller": ("the paper's controller", "5-15"),
    "baselines.control._numba_continuous": ("the continuous closed loop", "5-20"),
}


def numba_cache_dirs(py_file: str) -> list[str]:
    """The folders in which numba's ``cache=True`` keeps the code compiled from ``py_file``, in
    numba's order (``numba.core.caching``): ``NUMBA_CACHE_DIR`` if set, else the ``__pycache__``
    beside the file, then the user-wide cache (used when ``__pycache__`` is not writable)."""
    src_dir = os.path.dirname(os.path.abspath(py_file))
    sub = os.path.basename(src_dir) + "_" + hashlib.sha1(src_dir.encode()).hexdigest()
    user_dir = os.environ.get("NUMBA_CACHE_DIR", "")
    if user_dir:
        return [os.path.join(user_dir, sub)]
    cache_home = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return [os.path.join(src_dir, "__pycache__"), os.path.join(cache_home, "numba", sub)]


def _source_stamps(py_file: str) -> list:
    # numba's freshness stamp of a source file: its SHA-256 (numba >= 0.61) or (mtime, size) before
    st = os.stat(py_file)
    with open(py_file, "rb") as fh:
        digest = hashlib.sha256(fh.read()).digest()
    return [digest, (st.st_mtime, st.st_size)]


def numba_cache_is_warm(py_file: str, cache_dirs=None, numba_version: str | None = None) -> bool:
    """Whether numba's cache holds code compiled from ``py_file`` as it is now: some index
    (``<module>.<function>-<line>.pyXY.nbi``) written by this numba version with the file's
    current source stamp and at least one compiled signature (the test numba's own loader applies)."""
    if numba_version is None:
        import numba

        numba_version = numba.__version__
    stem = os.path.splitext(os.path.basename(py_file))[0]
    stamps = _source_stamps(py_file)
    for d in cache_dirs if cache_dirs is not None else numba_cache_dirs(py_file):
        for index in glob.glob(os.path.join(glob.escape(d), glob.escape(stem) + ".*.nbi")):
            try:
                with open(index, "rb") as fh:
                    version = pickle.load(fh)
                    data = fh.read()
                if version != numba_version:
                    continue
                stamp, overloads = pickle.loads(data)
            except Exception:  # unreadable or foreign index: numba recompiles, so does this test
                continue
            if overloads and any(stamp == s for s in stamps):
                return True
    return False


def _compile_notice(module: str, mod) -> None:
    what, secs = COMPILE_NOTICE.get(module, ("compiled code", "10-30"))
    py_file = getattr(mod, "__file__", None)
    if py_file and not numba_cache_is_warm(py_file):
        print(f"fftenv: compiling {what} with numba (one time, about {secs} s; cached afterwards)",
              file=sys.stderr, flush=True)


def import_compiled(module: str):
    """The optional numba-compiled module ``module`` (e.g. ``"fftenv._numba_kernel"``), or
    ``False`` when numba is missing or ``FFTENV_DISABLE_NUMBA`` is set (the NumPy code runs).
    When numba's cache holds no code of the module yet, one line on stderr says the first call
    compiles it (which otherwise looks like a hang, or a progress bar reading hours)."""
    if os.environ.get("FFTENV_DISABLE_NUMBA", "") not in ("", "0"):
        return False
    try:
        mod = importlib.import_module(module)
    except ImportError:
        return False
    _compile_notice(module, mod)
    return mod


def compiled_loader(module: str):
    """A loader of :func:`import_compiled` ``(module)`` that imports once and then returns the
    same module (or ``False``); ``.cache_clear()`` makes the next call re-read the switch."""
    return functools.cache(functools.partial(import_compiled, module))
