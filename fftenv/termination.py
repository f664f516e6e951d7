"""When an episode terminates: the reasons, their codes and the one function that records them.

A control step ends a formation's episode on the first of :data:`TERMINATION_REASONS` that its
new state meets. :func:`step_checks` (compiled) tests every new state and returns bit flags;
:func:`flag_events` turns them into events and :func:`record` writes them into the per-formation
``terminated``/``reason``/``code`` arrays.
"""

from __future__ import annotations

import numpy as np

from .formation import slot_error_i
from .numerics import jit
from .paths import path_at

__all__ = ["TERMINATION_REASONS", "STATE_BOUND", "step_checks", "flag_events", "record"]

TERMINATION_REASONS = ("non_finite_state", "speed_limit", "left_arena")
CODE = {why: i + 1 for i, why in enumerate(TERMINATION_REASONS)}  # fftenv.infos.TerminationCode
NON_FINITE, SPEED, FAR = 1, 2, 4  # the flags of step_checks
#: a state entry beyond this magnitude counts as non-finite (a numerical blow-up)
STATE_BOUND = 1e12


@jit
def step_checks(s, lead, p_d, ps, max_speed, arena2, bound, p_r, T, flags):
    """``s (B, N, 5)``, ``lead (B, 2)`` the new state; writes ``p_r, T (B, 2)`` (the path
    :func:`~fftenv.paths.path_at` the new ``phi``, ``ps`` its :class:`~fftenv.paths.PathSpec` as
    :func:`~fftenv.numerics.as_record`) and
    ``flags (B,)`` (int8: ``NON_FINITE`` an entry beyond ``bound`` or NaN, ``SPEED`` ``|v|`` or
    ``|omega|`` above ``max_speed``, ``FAR`` a robot farther than ``sqrt(arena2)`` from its slot);
    returns the number of formations with a flag."""
    B, N = s.shape[0], s.shape[1]
    n_event = 0
    p = ps[0]
    for b in range(B):
        event = 0
        for c in range(2):
            if not abs(lead[b, c]) <= bound:  # NaN fails too
                event |= NON_FINITE
        p_r[b, 0], p_r[b, 1], T[b, 0], T[b, 1] = path_at(p, lead[b, 0])
        for i in range(N):
            for c in range(5):
                if not abs(s[b, i, c]) <= bound:
                    event |= NON_FINITE
            if abs(s[b, i, 3]) > max_speed or abs(s[b, i, 4]) > max_speed:
                event |= SPEED
            sx, sy = slot_error_i(s[b, i, 0], s[b, i, 1], p_d[i, 0], p_d[i, 1], p_r[b, 0], p_r[b, 1])
            if sx * sx + sy * sy > arena2:
                event |= FAR
        flags[b] = event
        n_event += event != 0
    return n_event


def flag_events(flags):
    """The events ``((mask (B,), reason), ...)`` of :func:`step_checks`' bit flags ``(B,)``, in the
    order of :data:`TERMINATION_REASONS`."""
    return tuple(((flags & bit) != 0, why) for bit, why in zip((NON_FINITE, SPEED, FAR), TERMINATION_REASONS))


def record(terminated, reason, code, events) -> None:
    """Mark the formations of each event ``(mask, why)`` terminated, in place; a formation keeps
    the first reason it met (earlier events and earlier steps win)."""
    for mask, why in events:
        new = mask & ~terminated
        reason[new] = why
        code[new] = CODE[why]
        terminated |= mask
