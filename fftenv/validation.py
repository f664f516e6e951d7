"""The argument checks every view shares (parallel, AEC, Gymnasium, vector), so that they accept
and reject the same seeds, actions and keywords with the same exception types: ``TypeError``
or ``ValueError`` for bad values, :class:`ResetNeeded` (a ``RuntimeError``, raised by the envs) for a
wrong call order."""

from __future__ import annotations

import difflib

import gymnasium
import numpy as np

__all__ = ["check_seed", "check_kwargs", "as_real_array", "check_options", "ResetNeeded", "check_number",
           "check_positive", "check_pair", "check_choice"]


class ResetNeeded(RuntimeError, gymnasium.error.ResetNeeded):
    """A call in the wrong order: ``step``, ``render``, ``observe`` or ``state`` before ``reset``,
    or ``step`` after the episode ended. The one type of every view (parallel, AEC, Gymnasium,
    vector); it is a ``RuntimeError`` and a ``gymnasium.error.ResetNeeded``."""


def check_options(options, accepted=(), strict: bool = True) -> dict:
    """``reset(options=...)``: ``None`` or a dict (else ``TypeError``). With ``strict`` (the
    Gymnasium views), a key not in ``accepted`` raises ``ValueError`` rather than being ignored;
    the PettingZoo views accept any dict, as PettingZoo's API requires (its ``api_test`` resets
    with ``options={"options": 1}``)."""
    if options is None:
        return {}
    if not isinstance(options, dict):
        raise TypeError(f"options must be None or a dict, got {type(options).__name__} {options!r}")
    unknown = [k for k in options if k not in accepted]
    if unknown and strict:
        raise ValueError(f"reset(options=...): unknown option(s) {unknown}; "
                         + (f"accepted: {list(accepted)}" if accepted else "this env takes no reset options"))
    return dict(options)


def check_seed(seed, name: str = "seed"):
    """``None`` or an integer >= 0 (Python or NumPy int, not bool), returned as ``int``."""
    if seed is None:
        return None
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)):
        raise TypeError(f"{name} must be None or an integer >= 0, got {type(seed).__name__} {seed!r}")
    if seed < 0:
        raise ValueError(f"{name} must be None or an integer >= 0, got {seed!r}")
    return int(seed)


def check_kwargs(owner: str, kwargs, accepted) -> None:
    """Python's own text for an unknown keyword (``X.__init__() got an unexpected keyword
    argument 'frameskip'``, which TorchRL's ``GymEnv`` parses), then the accepted names."""
    unknown = [k for k in kwargs if k not in accepted]
    if unknown:
        name = unknown[0]
        close = difflib.get_close_matches(str(name), list(accepted), n=1)
        hint = f" Did you mean {close[0]!r}?" if close else ""
        more = f" (also unknown: {unknown[1:]})" if len(unknown) > 1 else ""
        raise TypeError(f"{owner}() got an unexpected keyword argument {name!r}.{hint}{more} "
                        f"Accepted: {list(accepted)}")


def as_real_array(x, shape: tuple, name: str, rows=None, keep_float32=False) -> np.ndarray:
    """``x`` as a finite float64 array of ``shape`` (``keep_float32``: a float32 array as it is, for a
    reader that takes both). Bool, complex, string and object dtypes,
    ragged nesting, another shape and NaN/inf raise ``ValueError`` naming ``name``; for NaN/inf
    also the offending rows: ``rows`` is a label (``"formations"``: indices along axis 0) or
    one name per equal block of the flattened array (``["robot_1", ...]``)."""
    shape = tuple(shape)
    try:
        arr = np.asarray(x)
    except (TypeError, ValueError) as exc:  # ragged nesting and the like
        raise ValueError(f"{name} must be a real array of shape {shape}, got {x!r} ({exc})") from None
    if arr.dtype.kind not in "fiu" or arr.shape != shape:
        raise ValueError(f"{name} must be a real array of shape {shape} (float or integer dtype), "
                         f"got dtype {arr.dtype} shape {arr.shape}")
    if not (keep_float32 and arr.dtype == np.float32):
        arr = arr.astype(np.float64, copy=False)
    finite = np.isfinite(arr)
    if not finite.all():
        if isinstance(rows, str):
            bad = np.flatnonzero(~finite.reshape(arr.shape[0], -1).all(axis=1)).tolist()
            raise ValueError(f"{name} is not finite for {rows} {bad}")
        if rows is not None:
            bad = [rows[i] for i in np.flatnonzero(~finite.reshape(len(rows), -1).all(axis=1))]
            raise ValueError(f"{name} is not finite for {bad}")
        raise ValueError(f"{name} is not finite: {arr.tolist()}")
    return arr


# ------------------------------------------------------------------ values of the config keywords
def short(value, n=80) -> str:
    r = repr(value)
    return r if len(r) <= n else r[:n - 3] + "..."


def as_float_array(name, value) -> np.ndarray:
    """``np.array(value, dtype=float)`` with an error that names the parameter and the value."""
    try:
        return np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be numeric (a number or a regular array of numbers), got {short(value)}") from None


def check_number(name, value) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a number, got {value!r}")
    try:
        return float(value)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be a number, got {short(value)}") from None


def check_positive(name, value, integer=False):
    v = check_number(name, value)
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name} must be finite and > 0, got {value!r}")
    if integer:
        if v != int(v):
            raise ValueError(f"{name} must be an integer, got {value!r}")
        return int(v)
    return v


def check_pair(name, value, allow_none=False, low: float = 0.0, strict: bool = True):
    """One or two finite numbers above ``low`` (``>= low`` without ``strict``) as a pair of floats
    (one number stands for both; ``None`` passes with ``allow_none``); else ``ValueError`` naming
    ``name`` and the rule."""
    if value is None and allow_none:
        return None
    arr = as_float_array(name, value).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 2)
    ok = arr > low if strict else arr >= low
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or not np.all(ok):
        raise ValueError(f"{name} must be one or two finite values {'>' if strict else '>='} {low:g}, got {value!r}")
    return (float(arr[0]), float(arr[1]))


def check_choice(name, value, choices):
    if not isinstance(value, str) or value not in choices:
        raise ValueError(f"{name} must be one of {tuple(choices)}, got {value!r}")
    return value


def check_flag(name, value) -> bool:
    """``True`` or ``False`` (a Python or NumPy bool; not 0/1 or a string, which would hide a typo in a file)."""
    if not isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be true or false, got {short(value)}")
    return bool(value)
