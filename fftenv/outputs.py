"""What a step hands out, in one compiled pass: the formation error (22), the observation (layout of
:mod:`fftenv.observations`) and the reward terms (:mod:`fftenv.rewards`) of every robot.

It composes :func:`fftenv.formation.formation_error_i`, :func:`fftenv.observations.write_own` /
:func:`~fftenv.observations.write_slot` and :func:`fftenv.rewards.reward_terms_i`. The reward uses
the true state and the graph's weights; the observation what the robot knows: its measured pose,
its neighbours' poses as received and the links' active weights (with ideal sensing and links,
the true states: then the observation's ``e_p`` is the true one, bit for bit).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

try:
    from numba import prange
except ImportError:  # interpreted
    prange = range

from .formation import formation_error_i, slot_error_i
from .numerics import jit
from .observations import write_own, write_slot
from .rewards import reward_terms_i

__all__ = ["outputs", "outputs_parallel", "OutputState", "OutputGraph", "OutputConsts", "OutputArrays"]


# The arguments of :func:`outputs`, each a tuple in the order of one of these (plain tuples type fastest at
# a call from Python; the compiled code reads them by these names).
class OutputState(NamedTuple):
    """The state: ``s (B, N, 5)``; ``meas (B, N, 3)`` the measured poses (or ``s`` itself: ideal sensing);
    ``p_r, T (B, 2)`` the path and its tangent at ``phi``; ``om_s (B,)``; ``tau (B, N, 2)`` the applied
    torques; ``term (B,)`` faults."""

    s: np.ndarray
    meas: np.ndarray
    p_r: np.ndarray
    T: np.ndarray
    om_s: np.ndarray
    tau: np.ndarray
    term: np.ndarray


class OutputGraph(NamedTuple):
    """What the robots receive, over which graph: ``recv (B, N, K, 3)`` the neighbours' poses as received
    (if ``received``; else the slots' robots' ``meas``); ``nbr (N, K)`` the slots' robots, ``W (N, K)`` the
    graph's weights on them, ``Wo (1 or B, N, K)`` the links' active ones; ``pin (N,)``; ``p_d (N, 2)``;
    ``rel_off (N, K, 2)``: ``p_jd - p_id``."""

    recv: np.ndarray
    received: bool
    nbr: np.ndarray
    W: np.ndarray
    Wo: np.ndarray
    pin: np.ndarray
    p_d: np.ndarray
    rel_off: np.ndarray


class OutputConsts(NamedTuple):
    """``v_s`` the path speed, ``tau_ref (2,)`` the reward's torque scale, ``full``: the observation has ``v, omega``."""

    v_s: float
    tau_ref: np.ndarray
    full: bool


class OutputArrays(NamedTuple):
    """What :func:`outputs` writes: ``e (B, N, 2)``, ``obs (B, N, D)``, ``terms (B, N, 6)``."""

    e: np.ndarray
    obs: np.ndarray
    terms: np.ndarray


@jit
def _range(b0, b1, st, gr, cn, out):
    """Formations ``b0..b1`` of :func:`outputs` (its arguments as the named tuples)."""
    s, meas, p_r, T, om_s, tau, term = st
    recv, received, nbr, W, Wo, pin, p_d, rel_off = gr
    v_s, tau_ref, full = cn
    e_out, obs_out, terms_out = out
    N = s.shape[1]
    K = nbr.shape[1]
    D = obs_out.shape[2]
    ideal = not received and meas.shape[2] == s.shape[2]  # meas is s (true poses) and Wo is W (the graph's)
    CS = np.empty((N, 4))  # cos, sin of the measured and the true heading
    for b in range(b0, b1):
        prx, pry, tx, ty, om = p_r[b, 0], p_r[b, 1], T[b, 0], T[b, 1], om_s[b]
        bw = b if Wo.shape[0] > 1 else 0
        for i in range(N):
            CS[i, 0], CS[i, 1] = math.cos(meas[b, i, 2]), math.sin(meas[b, i, 2])
            if ideal:
                CS[i, 2], CS[i, 3] = CS[i, 0], CS[i, 1]
            else:
                CS[i, 2], CS[i, 3] = math.cos(s[b, i, 2]), math.sin(s[b, i, 2])
        for i in range(N):
            # the observation: (22) from what robot i knows (its measurement, its neighbours' as received,
            # the links' active weights)
            x, y, th = meas[b, i, 0], meas[b, i, 1], meas[b, i, 2]
            c, sn = CS[i, 0], CS[i, 1]
            row = obs_out[b, i]
            ox, oy, so = 0.0, 0.0, pin[i]
            for k in range(K):
                w = Wo[bw, i, k]
                j = nbr[i, k]
                if received:
                    xj, yj, cj, sj = recv[b, i, k, 0], recv[b, i, k, 1], math.cos(recv[b, i, k, 2]), math.sin(recv[b, i, k, 2])
                else:
                    xj, yj, cj, sj = meas[b, j, 0], meas[b, j, 1], CS[j, 0], CS[j, 1]
                if w != 0.0:
                    ox += w * (xj - p_d[j, 0])
                    oy += w * (yj - p_d[j, 1])
                    so += w
                m = 1.0 if w > 0.0 else 0.0
                # cos, sin of theta_j - theta_i by angle subtraction
                write_slot(row, k, m, xj - x, yj - y, cj * c + sj * sn, sj * c - cj * sn, rel_off[i, k, 0], rel_off[i, k, 1])
            eox, eoy = formation_error_i(so, x - p_d[i, 0], y - p_d[i, 1], ox, oy, pin[i], prx, pry)
            write_own(row, x, y, th, c, sn, eox, eoy, pin[i], prx + p_d[i, 0] - x, pry + p_d[i, 1] - y,
                      v_s * tx, v_s * ty, om, p_d[i, 0], p_d[i, 1])
            if ideal:  # the same inputs: the true (22) is the observation's
                ex, ey = eox, eoy
            else:  # (22) from the true positions over the graph: the reward's
                qx, qy = s[b, i, 0] - p_d[i, 0], s[b, i, 1] - p_d[i, 1]
                ax, ay, s_i = 0.0, 0.0, pin[i]
                for k in range(K):
                    w = W[i, k]
                    if w != 0.0:
                        j = nbr[i, k]
                        ax += w * (s[b, j, 0] - p_d[j, 0])
                        ay += w * (s[b, j, 1] - p_d[j, 1])
                        s_i += w
                ex, ey = formation_error_i(s_i, qx, qy, ax, ay, pin[i], prx, pry)
            e_out[b, i, 0], e_out[b, i, 1] = ex, ey
            v = s[b, i, 3]
            if full:
                row[D - 2], row[D - 1] = v, s[b, i, 4]
            sx, sy = slot_error_i(s[b, i, 0], s[b, i, 1], p_d[i, 0], p_d[i, 1], prx, pry)
            t0, t1, t2, t3, t4, t5 = reward_terms_i(ex, ey, sx, sy, om, v, CS[i, 2], CS[i, 3], tx, ty, v_s,
                                                    tau[b, i, 0], tau[b, i, 1], tau_ref[0], tau_ref[1], term[b])
            terms_out[b, i, 0], terms_out[b, i, 1], terms_out[b, i, 2] = t0, t1, t2
            terms_out[b, i, 3], terms_out[b, i, 4], terms_out[b, i, 5] = t3, t4, t5


@jit
def outputs(state, graph, consts, out):
    """``out`` :class:`OutputArrays` ``(e, obs, terms)`` of the :class:`OutputState` ``state``
    ``(s, meas, p_r, T, om_s, tau, term)``, over the :class:`OutputGraph` ``graph`` ``(recv, received, nbr,
    W, Wo, pin, p_d, rel_off)`` with the :class:`OutputConsts` ``consts`` ``(v_s, tau_ref, full)``; each a
    tuple in that order."""
    st, gr, cn, o = OutputState(*state), OutputGraph(*graph), OutputConsts(*consts), OutputArrays(*out)
    _range(0, st.s.shape[0], st, gr, cn, o)


@jit(parallel=True)
def outputs_parallel(state, graph, consts, out):
    """:func:`outputs` on numba's threads (the same numbers). numba's parallel loop takes no tuple from
    outside: the arrays are unpacked and the tuples built in the loop."""
    s, meas, p_r, T, om_s, tau, term = state
    recv, received, nbr, W, Wo, pin, p_d, rel_off = graph
    v_s, tau_ref, full = consts
    e_out, obs_out, terms_out = out
    B = s.shape[0]
    n = min(B, 64)
    for c in prange(n):
        _range(c * B // n, (c + 1) * B // n, OutputState(s, meas, p_r, T, om_s, tau, term),
               OutputGraph(recv, received, nbr, W, Wo, pin, p_d, rel_off), OutputConsts(v_s, tau_ref, full),
               OutputArrays(e_out, obs_out, terms_out))
