"""When an episode terminates: the reasons, their codes and the one function that records them.

A control step ends a formation's episode on the first of :data:`TERMINATION_REASONS` that its
new state meets. The simulator finds the events either with the compiled checks of
:mod:`fftenv._numba_checks` (bit flags) or with :func:`numpy_events`; :func:`record` writes
them into the per-formation ``terminated``/``reason``/``code`` arrays.
"""

from __future__ import annotations

import numpy as np

__all__ = ["TERMINATION_REASONS", "STATE_BOUND", "numpy_events", "flag_events", "record"]

TERMINATION_REASONS = ("non_finite_state", "speed_limit", "left_arena")
CODE = {why: i + 1 for i, why in enumerate(TERMINATION_REASONS)}  # fftenv.infos.TerminationCode
NON_FINITE, SPEED, FAR = 1, 2, 4  # the flags of fftenv._numba_checks.step_checks
#: a state entry beyond this magnitude counts as non-finite (a numerical blow-up)
STATE_BOUND = 1e12


def finite_mask(s, lead) -> np.ndarray:
    """``(B,)``: every entry of the formation's state within :data:`STATE_BOUND` (False for NaN)."""
    finite = np.abs(s).max(axis=(1, 2)) <= STATE_BOUND
    finite &= np.abs(lead).max(axis=1) <= STATE_BOUND
    return finite


def numpy_events(finite, s, slot, max_speed, arena_radius):
    """``((mask (B,), reason), ...)`` of a step from the (kept) state ``s (B, N, 5)`` and the slot
    errors ``slot (B, N, 2)``; ``()`` when nothing happened."""
    speed = np.abs(s[..., 3:]).max(axis=(1, 2)) > max_speed
    # the cap keeps the square finite for a huge arena_radius (states are <= STATE_BOUND anyway)
    far = (slot[..., 0] ** 2 + slot[..., 1] ** 2).max(axis=1) > min(arena_radius, 1e150) ** 2
    if finite.all() and not speed.any() and not far.any():
        return ()
    return (~finite, "non_finite_state"), (speed, "speed_limit"), (far, "left_arena")


def flag_events(flags):
    """The events of the compiled checks' speed and arena bit flags ``(B,)``."""
    return ((flags & SPEED) != 0, "speed_limit"), ((flags & FAR) != 0, "left_arena")


def record(terminated, reason, code, events) -> None:
    """Mark the formations of each event ``(mask, why)`` terminated, in place; a formation keeps
    the first reason it met (earlier events and earlier steps win)."""
    for mask, why in events:
        new = mask & ~terminated
        reason[new] = why
        code[new] = CODE[why]
        terminated |= mask
