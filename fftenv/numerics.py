"""Numerical helpers shared by the physics and the baseline: the compiler (``jit``, ``elementwise``),
``sig`` and ``wrap_angle``, and the loading of compiled modules (with a notice before their one-time
compilation).

Every equation of the paper is written once, as a plain Python function, and compiled with
:func:`jit` (numba, ``cache=True``). Without numba (not installed, ``NUMBA_DISABLE_JIT=1`` or
``FFTENV_DISABLE_NUMBA=1``) the same functions run interpreted: slow, correct, no second
implementation. ``fastmath={"contract"}`` everywhere: fused multiply-adds only, no reassociation,
IEEE NaN/inf semantics kept.

numba's cache keys a compiled function on its own file only, but compiled functions inline each
other's across files: an edit of an inlined function would leave a stale cached caller. So the cache
of fftenv's and the baseline's compiled code lives in a folder named for a digest of all their
sources (:func:`cache_root`): an edit moves it to a new folder, a stale cache is never read, and
nothing is ever deleted (old folders stay until removed by hand: ``rm -r fftenv/__pycache__/numba-*``).
"""

from __future__ import annotations

import functools
import glob
import hashlib
import math
import os
import sys

import numpy as np

__all__ = ["jit", "elementwise", "numba_enabled", "compile_notice", "cache_root", "as_record", "readable", "sig",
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


#: the packages whose compiled functions inline each other's: their sources make the cache's digest
_COMPILED_PACKAGES = ("fftenv", os.path.join("baselines", "control"))
_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _sources_digest() -> str:
    h = hashlib.sha256()
    for pkg in _COMPILED_PACKAGES:
        for path in sorted(glob.glob(os.path.join(_ROOT, pkg, "*.py"))):
            with open(path, "rb") as fh:
                h.update(os.path.basename(path).encode() + b"\0" + fh.read())
    return h.hexdigest()


def _writable(d: str) -> bool:
    try:
        os.makedirs(d, exist_ok=True)
    except OSError:
        return False
    return os.access(d, os.W_OK)


@functools.cache
def cache_root() -> str | None:
    """The folder of numba's cache for this version of the compiled sources (once per process):
    ``numba-<numba version>-<digest>`` under ``NUMBA_CACHE_DIR`` if set, else under
    ``fftenv/__pycache__``, else (not writable) under the user's cache folder (``XDG_CACHE_HOME`` or
    ``~/.cache``, then ``fftenv/``). None when none is writable: then nothing is cached."""
    nb = _numba()
    name = f"numba-{nb.__version__ if nb is not None else 'none'}-{_sources_digest()[:16]}"
    user = os.environ.get("NUMBA_CACHE_DIR", "")
    cache_home = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    bases = [user] if user else [os.path.join(_ROOT, "fftenv", "__pycache__"), os.path.join(cache_home, "fftenv")]
    for base in bases:
        d = os.path.join(base, name) if not user else os.path.join(base, "fftenv-" + name)
        if _writable(d):
            return d
    return None


def _cached(make):
    """``make(cache)`` with numba's cache folder set to :func:`cache_root` (numba reads
    ``numba.config.CACHE_DIR``, the setting of ``NUMBA_CACHE_DIR``, when a function is decorated)."""
    import numba

    root = cache_root()
    if root is None:
        return make(False)
    old = numba.config.CACHE_DIR
    numba.config.CACHE_DIR = root
    try:
        return make(True)
    finally:
        numba.config.CACHE_DIR = old


def jit(fn=None, *, inline: bool = False, parallel: bool = False):
    """Compile ``fn`` with numba (cached in :func:`cache_root`, :data:`FASTMATH`; ``inline``: inlined into its
    compiled callers, for the small functions of the equations). Without numba: ``fn`` itself."""
    def wrap(f):
        nb = _numba()
        if nb is None:
            return f
        opts = dict(fastmath=set(FASTMATH), error_model="numpy")  # IEEE division: inf, NaN
        if inline:
            opts["inline"] = "always"
        if parallel:
            opts["parallel"] = True
        return _cached(lambda cache: nb.njit(cache=cache, **opts)(f))

    return wrap if fn is None else wrap(fn)


def elementwise(fn):
    """``fn`` of float scalars as a NumPy ufunc (numba's ``vectorize``): it broadcasts over arrays
    from Python and takes scalars inside compiled code, from the one source. Without numba a
    ``np.frompyfunc`` of ``fn``."""
    nin = fn.__code__.co_argcount
    nb = _numba()
    if nb is not None:
        sig_ = "float64(" + ", ".join(["float64"] * nin) + ")"
        return _cached(lambda cache: nb.vectorize([sig_], cache=cache)(fn))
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
    x = theta + math.pi
    # Python's floor modulo is fmod (a libm call) and a sign fix-up; on (-2 pi, 2 pi), fmod is exact and both
    # reduce to these two sums, bit for bit
    if 0.0 <= x < 2.0 * math.pi:
        return x - math.pi
    if -2.0 * math.pi < x < 0.0:
        return (x + 2.0 * math.pi) - math.pi
    return x % (2.0 * math.pi) - math.pi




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
    """The folders in which :func:`jit` keeps the code compiled from ``py_file``: numba's subfolder
    ``<folder>_<sha1 of the folder's path>`` of :func:`cache_root` (empty: nothing is cached)."""
    root = cache_root()
    if root is None:
        return []
    src_dir = os.path.dirname(os.path.abspath(py_file))
    return [os.path.join(root, os.path.basename(src_dir) + "_" + hashlib.sha1(src_dir.encode()).hexdigest())]


def numba_cache_is_warm(py_file: str, cache_dirs=None) -> bool:
    """Whether the cache holds code compiled from ``py_file`` as it is now: some numba index
    (``<module>.<function>-<line>.pyXY.nbi``) in its folder (:func:`numba_cache_dirs`, named for the
    sources' digest, so any index there is current; numba writes one with a compiled signature)."""
    stem = os.path.splitext(os.path.basename(py_file))[0]
    for d in cache_dirs if cache_dirs is not None else numba_cache_dirs(py_file):
        if glob.glob(os.path.join(glob.escape(d), glob.escape(stem) + ".*.nbi")):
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
