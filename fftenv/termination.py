"""When an episode terminates: one type, :class:`Termination`, for the codes, names, reasons and
flags, and the functions that test and record it.

A control step ends a formation's episode on the first reason (in code order) that its new state
meets. :func:`step_checks` (compiled) tests every new state and returns bit flags;
:func:`flag_events` turns them into events and :func:`record` writes them into the per-formation
``terminated``/``code`` arrays. Everything else (:data:`TERMINATION_REASONS`, :data:`CODE`,
:data:`REASON_NAMES`, the flags, the docs' table) is derived from :class:`Termination`.
"""

from __future__ import annotations

from enum import IntEnum

import numpy as np

from .formation import slot_error_i
from .numerics import jit
from .paths import path_at

__all__ = ["Termination", "TerminationCode", "TERMINATION_REASONS", "REASON_NAMES", "STATE_BOUND",
           "termination_reason", "termination_table", "step_checks", "flag_events", "record"]

#: a state entry beyond this magnitude counts as non-finite (a numerical blow-up)
STATE_BOUND = 1e12


class Termination(IntEnum):
    """``infos[agent]["termination_code"]``: why the episode terminated (0: it did not). The
    member's lower-case name is the reason users see (``env.termination_reason``); a fault's bit
    in :func:`step_checks`' flags is ``1 << (code - 1)``."""

    NONE = 0
    NON_FINITE_STATE = 1  # a state stopped being finite or exceeded STATE_BOUND in magnitude
    SPEED_LIMIT = 2  # |v| or |omega| above max_speed
    LEFT_ARENA = 3  # a robot farther than arena_radius from its slot
    COLLISION = 4  # a robot's footprint touched an obstacle or another robot (contact mode "fail")

    @property
    def reason(self) -> str:
        """The name users see: ``"left_arena"``, ``""`` for :attr:`NONE`."""
        return "" if self is Termination.NONE else self.name.lower()

    @property
    def flag(self) -> int:
        """The bit of :func:`step_checks`' flags (0 for :attr:`NONE`)."""
        return 0 if self is Termination.NONE else 1 << (self.value - 1)


#: the public name of the type (``fftenv.TerminationCode``)
TerminationCode = Termination
_FAULTS = tuple(Termination)[1:]
#: the fault reasons in code order (code = index + 1)
TERMINATION_REASONS = tuple(c.reason for c in _FAULTS)
CODE = {c.reason: c for c in _FAULTS}
#: ``(len(Termination),)`` reasons indexed by code (``""`` for 0): ``REASON_NAMES[codes]`` names an array of codes
REASON_NAMES = np.array([c.reason for c in Termination], dtype=object)
# the flags of step_checks, as plain module ints (compile-time constants in numba)
#: the faults step_checks flags (the simulator records COLLISION after it, from fftenv.obstacles.contact_flags)
_CHECKED = _FAULTS[:3]
NON_FINITE, SPEED, FAR = (c.flag for c in _CHECKED)


def termination_reason(code) -> str | None:
    """The readable name of a termination code (``None`` for 0): ``termination_reason(3) == "left_arena"``."""
    return Termination(int(code)).reason or None


def termination_table(indent: str = "") -> str:
    """The Markdown table ``| code | name |`` of :class:`Termination` (the env docstring's and docs/api.md's)."""
    lines = ["| code | name |", "|------|------|"]
    lines += [f"| {c.value} | {c.reason or 'none (running or truncated)'} |" for c in Termination]
    return "\n".join(indent + line for line in lines)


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
    """The events ``((mask (B,), Termination), ...)`` of :func:`step_checks`' bit flags ``(B,)``,
    in code order."""
    return tuple(((flags & c.flag) != 0, c) for c in _CHECKED)


def record(terminated, reason, code, events) -> None:
    """Mark the formations of each event ``(mask, Termination)`` terminated, in place; a formation
    keeps the first reason it met (earlier events and earlier steps win). ``reason`` (an object
    array of names, or None) is written too when given."""
    for mask, why in events:
        why = Termination(why) if not isinstance(why, str) else CODE[why]
        new = mask & ~terminated
        if reason is not None:
            reason[new] = why.reason
        code[new] = why
        terminated |= mask
