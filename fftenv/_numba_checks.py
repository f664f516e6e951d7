"""The compiled checks after a control step (numba), used by :meth:`fftenv.simulator.FormationSim.step`
with the numba backend; import fails without numba (the NumPy backend never imports it).

:func:`step_checks` answers, in one call and per formation, whether every new state is finite
(within ``STATE_BOUND``), every speed within ``max_speed`` and every robot within ``arena_radius``
of its slot; it writes the answer as bit flags (``NON_FINITE | SPEED | FAR``, 0: nothing to report)
and returns how many formations have one. With none the step needs nothing else; with speed or
arena events only, the simulator reads the flags; with a non-finite state it runs its NumPy code
(which also keeps the last finite state). It also evaluates the built-in path at the
new ``phi`` (the simulator caches it for the observations and rewards), with the operations of
:mod:`fftenv.paths` in their order and no ``fastmath``, so the values are NumPy's to the last bit.
Path codes and parameters are those of :func:`fftenv.kernels.path_spec`.
"""

from __future__ import annotations

import math

from numba import njit

_LINE, _PAPER, _CIRCLE, _EIGHT, _SINE = 0, 1, 2, 3, 4
NON_FINITE, SPEED, FAR = 1, 2, 4


@njit(cache=True)
def step_checks(s, lead, p_d, code, k, prm, max_speed, arena2, bound, p_r, T, flags):
    """``s (B, N, 5)``, ``lead (B, 2)`` the new state; writes ``p_r, T (B, 2)`` (point and
    tangent of the path at ``lead[:, 0]``) and ``flags (B,)`` (int8: ``NON_FINITE | SPEED | FAR``);
    returns the number of formations with a flag."""
    B, N = s.shape[0], s.shape[1]
    n_event = 0
    for b in range(B):
        event = 0
        for c in range(2):
            if not abs(lead[b, c]) <= bound:  # NaN fails too
                event |= NON_FINITE
        phi = lead[b, 0]
        if code == _PAPER:  # R [sin, cos](k phi); (R k) [cos, -sin](k phi)
            a = k * phi
            sa, ca = math.sin(a), math.cos(a)
            R = prm[0]
            p_r[b, 0], p_r[b, 1] = R * sa, R * ca
            Rk = R * k
            T[b, 0], T[b, 1] = Rk * ca, Rk * -sa
        elif code == _CIRCLE:  # c + R [cos, sin](k phi); (R k) [-sin, cos](k phi)
            a = k * phi
            sa, ca = math.sin(a), math.cos(a)
            R = prm[0]
            p_r[b, 0], p_r[b, 1] = prm[1] + R * ca, prm[2] + R * sa
            Rk = R * k
            T[b, 0], T[b, 1] = Rk * -sa, Rk * ca
        elif code == _EIGHT:  # c + a [s, s cos(u)], u = k phi; (a k) [cos u, cos 2u]
            u = k * phi
            su = math.sin(u)
            A = prm[0]
            p_r[b, 0], p_r[b, 1] = prm[1] + A * su, prm[2] + A * (su * math.cos(u))
            Ak = A * k
            T[b, 0], T[b, 1] = Ak * math.cos(u), Ak * math.cos(2.0 * u)
        elif code == _SINE:  # start + [speed phi, amp sin(k phi)]; [speed, (amp k) cos(k phi)]
            p_r[b, 0], p_r[b, 1] = prm[2] + prm[0] * phi, prm[3] + prm[1] * math.sin(k * phi)
            T[b, 0], T[b, 1] = prm[0], (prm[1] * k) * math.cos(k * phi)
        else:  # line: start + phi dir; dir
            p_r[b, 0], p_r[b, 1] = prm[0] + phi * prm[2], prm[1] + phi * prm[3]
            T[b, 0], T[b, 1] = prm[2], prm[3]
        for i in range(N):
            for c in range(5):
                if not abs(s[b, i, c]) <= bound:
                    event |= NON_FINITE
            if abs(s[b, i, 3]) > max_speed or abs(s[b, i, 4]) > max_speed:
                event |= SPEED
            sx = (s[b, i, 0] - p_d[i, 0]) - p_r[b, 0]
            sy = (s[b, i, 1] - p_d[i, 1]) - p_r[b, 1]
            if sx * sx + sy * sy > arena2:
                event |= FAR
        flags[b] = event
        n_event += event != 0
    return n_event
