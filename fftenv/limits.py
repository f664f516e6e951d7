"""Documented limits on the sizes that allocate or loop, checked before anything is allocated or
run: a typo (``num_envs=10**9``, ``physics_dt=1e-9``) is a ``ValueError`` naming the parameter
and the limit, never a ``MemoryError``, an ``OverflowError`` or a step that does not return.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["MAX_FORMATIONS", "MAX_BATCH_FLOATS", "MAX_SUBSTEPS", "MAX_CYCLES", "MAX_COMPONENTS", "MIN_DT",
           "check_count", "check_batch", "cycles_for"]

#: formations stepped side by side (``num_envs``, ``batch_size``, ``--n-formations``)
MAX_FORMATIONS = 1 << 20
#: floats of one batched observation (formations x robots x observation size): 2**28 is 1 GiB of
#: float32; a larger batch is refused before the simulator allocates it
MAX_BATCH_FLOATS = 1 << 28
#: RK4 substeps per control step (``control_dt / physics_dt``): the paper uses 1 to 20
MAX_SUBSTEPS = 100_000
#: control steps per episode (``max_cycles``, derived ones too): 1e7 steps are 2.8 h at 1 ms
MAX_CYCLES = 10_000_000
#: sinusoids of a random disturbance (``n_components``)
MAX_COMPONENTS = 10_000
#: the shortest ``physics_dt`` / ``control_dt`` in seconds (shorter ones add nothing to ``t``
#: at the float64 precision of an episode's time)
MIN_DT = 1e-9


def check_count(name: str, value, limit: int, low: int = 1) -> int:
    """``value`` as an ``int`` in ``[low, limit]`` (an integral float such as ``1e3`` too, not
    bool); otherwise ``TypeError``/``ValueError`` naming ``name`` and the limit."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise TypeError(f"{name} must be an integer, got {type(value).__name__} {value!r}")
    if isinstance(value, (float, np.floating)) and not (math.isfinite(value) and float(value).is_integer()):
        raise ValueError(f"{name} must be an integer, got {value!r}")
    if value < low:
        raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if value > limit:
        raise ValueError(f"{name} must be at most {limit} (the documented limit, fftenv.limits), got {value!r}")
    return int(value)


def check_batch(name: str, n_formations, n_robots: int, obs_size: int) -> int:
    """``n_formations`` (:func:`check_count` against :data:`MAX_FORMATIONS`) such that the batched
    observation stays within :data:`MAX_BATCH_FLOATS`."""
    b = check_count(name, n_formations, MAX_FORMATIONS)
    floats = b * int(n_robots) * max(1, int(obs_size))
    if floats > MAX_BATCH_FLOATS:
        raise ValueError(f"{name}={b} with {n_robots} robots and observations of {obs_size} floats needs "
                         f"{floats} floats per step, over the limit of {MAX_BATCH_FLOATS} (fftenv.limits)")
    return b


def cycles_for(horizon, control_dt, name: str = "horizon") -> int:
    """``max(1, round(horizon / control_dt))`` control steps, within :data:`MAX_CYCLES`: a
    ``ValueError`` naming ``name`` rather than an ``OverflowError`` or a run that never ends."""
    h, dt = float(horizon), float(control_dt)
    if not (math.isfinite(h) and h > 0 and math.isfinite(dt) and dt > 0):
        raise ValueError(f"{name} and control_dt must be finite and > 0, got {horizon!r} and {control_dt!r}")
    steps = h / dt
    if not steps <= MAX_CYCLES:  # inf and nan included
        raise ValueError(f"{name}={horizon!r} s at control_dt={control_dt!r} s is {steps:.3g} control steps, over "
                         f"the limit of {MAX_CYCLES} (fftenv.limits.MAX_CYCLES)")
    return max(1, int(round(steps)))
