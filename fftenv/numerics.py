"""Numerical helpers shared by the physics and the baseline: the compiler (``jit``, ``elementwise``),
``sig`` and ``wrap_angle``, and the loading of compiled modules (with a notice before their one-time
compilation).

Every equation of the paper is written once, as a plain Python function, and compiled with
:func:`jit` (numba, ``cache=True``). Without numba (not installed, ``NUMBA_DISABLE_JIT=1`` or
``FFTENV_DISABLE_NUMBA=1``) the same functions run interpreted: slow, correct, no second
implementation. ``fastmath={"contract"}`` everywhere: fused multiply-adds only, no reassociation,
IEEE NaN/inf semantics kept.
"""

from __future__ import annotations

import functools
import glob
import hashlib
import math
import os
import pickle
import sys

import numpy as np

__all__ = ["jit", "elementwise", "numba_enabled", "compile_notice", "drop_stale_cache", "as_record", "readable", "sig",
           "wrap_angle", "numba_cache_dirs", "numba_cache_is_warm", "FASTMATH"]

#: numba's fastmath flags for every compiled function: fused multiply-add only
FASTMATH = frozenset({"contract"})


def _numba():
    if os.environ.get("FFTENV_DISABLE_NUMBA", "") not in ("", "0"):
        return None
    try:
        import numba
    except ImportError:
        return None
    return numba


@functools.cache
def numba_enabled() -> bool:
    """Whether :func:`jit` compiles (numba importable, ``FFTENV_DISABLE_NUMBA`` not set and
    ``NUMBA_DISABLE_JIT`` not set)."""
    return _numba() is not None and os.environ.get("NUMBA_DISABLE_JIT", "") in ("", "0")


#: the packages whose compiled functions inline each other's (numba's cache keys a function on its
#: own file only: an edit of an inlined function elsewhere would leave a stale cached caller)
_COMPILED_PACKAGES = ("fftenv", os.path.join("baselines", "control"))
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _sources_digest() -> str:
    h = hashlib.sha256()
    for pkg in _COMPILED_PACKAGES:
        for path in sorted(glob.glob(os.path.join(_ROOT, pkg, "*.py"))):
            with open(path, "rb") as fh:
                h.update(os.path.basename(path).encode() + b"\0" + fh.read())
    return h.hexdigest()


@functools.cache
def drop_stale_cache() -> bool:
    """Once per process, before the first compilation: if any source of :data:`_COMPILED_PACKAGES`
    changed since numba's cache was written, delete that cache (every file of theirs), so no compiled
    function keeps an old copy of a function it inlined. Returns whether it deleted anything."""
    digest = _sources_digest()
    dropped = False
    for pkg in _COMPILED_PACKAGES:
        for d in numba_cache_dirs(os.path.join(_ROOT, pkg, "__init__.py")):
            stamp = os.path.join(d, "fftenv-sources.sha256")
            try:
                with open(stamp) as fh:
                    if fh.read() == digest:
                        continue
            except OSError:
                pass
            old = glob.glob(os.path.join(glob.escape(d), "*.nb[ic]"))
            try:
                for f in old:
                    os.remove(f)
                os.makedirs(d, exist_ok=True)
                with open(stamp, "w") as fh:
                    fh.write(digest)
            except OSError:  # not writable: numba falls back to its user-wide folder, checked too
                continue
            dropped |= bool(old)
    return dropped


def jit(fn=None, *, inline: bool = False, parallel: bool = False):
    """Compile ``fn`` with numba (``cache=True``, :data:`FASTMATH`; ``inline``: inlined into its
    compiled callers, for the small functions of the equations). Without numba: ``fn`` itself."""
    def wrap(f):
        nb = _numba()
        if nb is None:
            return f
        drop_stale_cache()
        opts = dict(cache=True, fastmath=set(FASTMATH), error_model="numpy")  # IEEE division: inf, NaN
        if inline:
            opts["inline"] = "always"
        if parallel:
            opts["parallel"] = True
        return nb.njit(**opts)(f)

    return wrap if fn is None else wrap(fn)


def elementwise(fn):
    """``fn`` of float scalars as a NumPy ufunc (numba's ``vectorize``): it broadcasts over arrays
    from Python and takes scalars inside compiled code, from the one source. Without numba a
    ``np.frompyfunc`` of ``fn``."""
    nin = fn.__code__.co_argcount
    nb = _numba()
    if nb is not None:
        drop_stale_cache()
        sig_ = "float64(" + ", ".join(["float64"] * nin) + ")"
        return nb.vectorize([sig_], cache=True)(fn)
    uf = np.frompyfunc(fn, nin, 1)

    @functools.wraps(fn)
    def call(*args):
        out = uf(*args)
        return out.astype(float) if isinstance(out, np.ndarray) else float(out)

    return call


def _sig(x, alpha):
    r = math.sqrt(abs(x)) if alpha == 0.5 else abs(x) ** alpha  # the paper's 1/2: sqrt is exact and 5x cheaper
    if x > 0:
        return r
    if x < 0:
        return -r
    return 0.0 * r  # 0 (NaN stays NaN)


def _wrap_angle(theta):
    return (theta + math.pi) % (2.0 * math.pi) - math.pi




def _dtype(value):
    if isinstance(value, tuple) and hasattr(value, "_fields"):
        return np.dtype([(k, _dtype(getattr(value, k))) for k in value._fields])
    return np.dtype("?" if isinstance(value, (bool, np.bool_)) else "i8" if isinstance(value, (int, np.integer))
                    else "f8")


def readable(a: np.ndarray) -> np.ndarray:
    """A structured array as compiled code wants it: itself when numba compiles (numba types a
    plain array fast; a ``recarray`` costs ~5 us a call in NumPy's attribute hooks), a
    ``recarray`` view when interpreted (attribute access on the records)."""
    return a if numba_enabled() else a.view(np.recarray)


def as_record(consts) -> np.ndarray:
    """A (nested) NamedTuple of numbers as a one-element record array with the same (nested) field
    names. Compiled code reads it like the NamedTuple (``c = consts[0]; c.eso.alpha``): numba types
    an array argument in ~0.4 us, a NamedTuple in ~1.3 us and a tuple of tuples in ~15 us, at every
    call; see :func:`readable`."""
    rec = np.zeros(1, _dtype(consts))

    def fill(r, v):
        for k in v._fields:
            x = getattr(v, k)
            if isinstance(x, tuple):
                fill(r[k], x)
            else:
                r[k] = x

    fill(rec[0], consts)
    return readable(rec)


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


_NOTICED: set = set()


def compile_notice(what: str, secs: str, *modules) -> None:
    """Once per process and ``what``: if numba's cache holds no current code of some module in
    ``modules``, one line on stderr says the first call compiles ``what`` (which otherwise looks
    like a hang, or a progress bar reading hours)."""
    if what in _NOTICED or not numba_enabled():
        return
    _NOTICED.add(what)
    if any(not numba_cache_is_warm(m.__file__) for m in modules):
        print(f"fftenv: compiling {what} with numba (one time, about {secs} s; cached afterwards)",
              file=sys.stderr, flush=True)


#: ``sig^alpha(x) = |x|^alpha sgn(x)``, elementwise (the paper's Notation section); a ufunc
sig = elementwise(_sig)
#: angles wrapped to ``[-pi, pi)``; a ufunc
wrap_angle = elementwise(_wrap_angle)
