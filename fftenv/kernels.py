"""The control-step integrator: ``n_sub`` classical RK4 substeps of the plant (1)-(2) and the leader
(27) for B formations, compiled (numba; interpreted without it, the same code).

It composes the equations' one implementation: :func:`fftenv.dynamics.plant` (and
:func:`~fftenv.dynamics.velocity_loop`), :func:`fftenv.paths.path_eval`,
:func:`fftenv.leader.leader_rhs` with :func:`~fftenv.leader.pinned_coupling`, and the disturbance
sinusoids of :mod:`fftenv.disturbances` advanced by :func:`~fftenv.disturbances.advance`.

The method, exact for the coupled RK4:

* Within a control step the robots do not depend on the leader (the action is held), so every
  robot is integrated on its own and the leader's RK4 then uses the robots' stage states, which
  enter (27) only through ``P = sum_j cw_j p_j`` with ``cw = a_0^T H`` (:func:`leader_coupling`).
  A control step costs O(n_sub) per robot and per formation, independent of the graph's edges.
* No trigonometry in a step: the integrator carries the heading as the unit vector
  ``(cos theta, sin theta)`` (``(c, s)' = omega (-s, c)``) beside ``theta`` itself, the leader's
  path angle as ``(cos, sin)(k phi)`` (``' = k phi' (-sin, cos)``), and each disturbance sinusoid's
  phase, advanced exactly by the angle-addition theorem. This is RK4 on the same ODE written with
  extra (redundant) states: fourth order, no polynomial approximations. The unit vectors are part
  of the simulator's state, handed from one step to the next with a key (the ``theta``, ``phi`` or
  time they belong to), so a copied state continues bit for bit; they are rebuilt by ``cos``/``sin``
  only where the key differs (a reset, a state set from outside). A robot spinning faster than
  ``TRIG_ABOVE / h`` (far beyond any ``max_speed`` that makes sense; there RK4 on a rotation is
  neither accurate nor stable) takes its stage headings from ``cos``/``sin`` of the stage angles:
  classical RK4 on ``theta``, bounded positions, so such a fault reads ``speed_limit``.
* The robots of a chunk of :data:`CHUNK` formations sit in 1-D arrays (robot-major rows
  ``r = i F + f``) and a control step runs substep by substep over all of them: the disturbances,
  the pinned robots' stage sums, the robots, the leaders, each one loop. In torque mode without
  damping (the paper's case and the RL default) the robots' loop reads 17 arrays and has no
  branch, and LLVM vectorizes it (4 robots per instruction); so does the leaders' loop for the
  paper's ``beta_s = 1/2`` (:func:`_leaders`). Tried and slower: each robot over all substeps with
  its state in registers (scalar, 2x slower at B = 4096).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

try:
    from numba import prange
except ImportError:  # interpreted
    prange = range

from .disturbances import advance
from .dynamics import lumped, plant, robot_records, velocity_loop
from .leader import LeaderConsts, leader_rhs, pinned_coupling
from .numerics import as_record, jit
from .paths import CIRCLE, FIGURE_EIGHT, LINE, PAPER, SINE, PathSpec, path_eval

__all__ = ["StepConsts", "KernelConsts", "leader_coupling", "control_step", "control_step_parallel",
           "disturbance_rotation", "CHUNK"]

CHUNK = 64  # formations per chunk: the chunk's arrays stay in the L1/L2 caches


class StepConsts(NamedTuple):
    """The integrator's constants. ``h``: the RK4 step (``physics_dt``); ``n_sub`` steps per control
    step; ``velocity``: ``action_mode="velocity"`` (then ``k_inner``, ``lim_v``, ``lim_omega`` of
    :func:`~fftenv.dynamics.velocity_loop`); ``cq_x, cq_y, pp``: the leader coupling of
    :func:`leader_coupling`."""

    h: float
    n_sub: int
    velocity: bool
    k_inner: float
    lim_v: float
    lim_omega: float
    cq_x: float
    cq_y: float
    pp: float


def leader_coupling(H: np.ndarray, pinning: np.ndarray, p_d: np.ndarray):
    """``(cw (N,), cq (2,), pp)`` with ``sum_i a_i0 (dp_r/dphi)^T e_i^p = T . (sum_j cw_j p_j - cq) - pp T . p_r``
    (:func:`fftenv.leader.pinned_coupling`). From (22), ``e = H (p - p_d) - a_0 p_r``: ``cw = a_0^T H``,
    ``cq = cw^T p_d``, ``pp = a_0^T a_0``."""
    cw = np.asarray(pinning, float) @ np.asarray(H, float)
    return cw, cw @ p_d, float(np.dot(pinning, pinning))


def disturbance_rotation(w: np.ndarray, h: float) -> np.ndarray:
    """``(cos, sin)(w h / 2)`` of every sinusoid, ``(2,) + w.shape``: the half-step phase advance."""
    a = (0.5 * h) * w
    return np.ascontiguousarray(np.stack((np.cos(a), np.sin(a))))


@jit(inline=True)
def _stage(velocity, k_inner, lim_v, lim_w, uv, uw, c, s, v, om, dv, dw, a1, a2, im, ii, cv, co):
    """The derivatives ``(x', y', c', s', v', omega', tau_v, tau_omega)`` at one RK4 stage: the applied
    torques (:func:`~fftenv.dynamics.velocity_loop`), (1)-(2) (:func:`~fftenv.dynamics.plant`) and the
    heading's ``(c, s)' = omega (-s, c)``."""
    tv, tw = velocity_loop(velocity, uv, uw, v, om, a1, a2, k_inner, lim_v, lim_w)
    xd, yd, vd, wd = plant(c, s, v, om, tv, tw, dv, dw, a1, a2, im, ii, cv, co)
    return xd, yd, -om * s, om * c, vd, wd, tv, tw


#: ``|omega| h`` above which a robot's substep takes its stage headings from ``theta`` by ``cos``/``sin``
#: (classical RK4 on ``theta``): RK4 on the unit vector is accurate and bounded only for small ``omega h``
#: (a rotation leaves RK4's stability region at ``|omega h| = 2 sqrt 2``); far beyond ``max_speed``
TRIG_ABOVE = 0.5


@jit(inline=True)
def _stage_state(a, x, y, th, c, s, v, om, kx, ky, kc, ks, kv, kw, kt, trig):
    """RK4's stage state ``y + a k``; with ``trig`` the heading vector is ``cos, sin`` of ``theta + a kt``."""
    if trig:
        return x + a * kx, y + a * ky, math.cos(th + a * kt), math.sin(th + a * kt), v + a * kv, om + a * kw
    return x + a * kx, y + a * ky, c + a * kc, s + a * ks, v + a * kv, om + a * kw


@jit(inline=True)
def _substep(sc, uv, uw, a1, a2, im, ii, cv, co, x, y, th, c, sn, v, om, dv0, dw0, dvm, dwm, dve, dwe, trig):
    """One RK4 step of (1)-(2) of one robot (disturbances at the step's start, midpoint and end): the
    new state, the stage positions (for the leader's ``P``) and the stage-1 torques. The heading is
    carried as the unit vector ``(c, s)``, ``(c, s)' = omega (-s, c)``; with ``trig`` (a robot spinning
    faster than :data:`TRIG_ABOVE` ``/ h``) the stage headings are ``cos``/``sin`` of the stage angles."""
    h = sc.h
    hh = 0.5 * h
    h6 = h / 6.0
    velocity, k_inner, lim_v, lim_w = sc.velocity, sc.k_inner, sc.lim_v, sc.lim_omega
    k1x, k1y, k1c, k1s, k1v, k1w, tv, tw = _stage(velocity, k_inner, lim_v, lim_w, uv, uw, c, sn, v, om,
                                                  dv0, dw0, a1, a2, im, ii, cv, co)
    x2, y2, c2, s2, v2, om2 = _stage_state(hh, x, y, th, c, sn, v, om, k1x, k1y, k1c, k1s, k1v, k1w, om, trig)
    k2x, k2y, k2c, k2s, k2v, k2w, _, _ = _stage(velocity, k_inner, lim_v, lim_w, uv, uw, c2, s2, v2, om2,
                                                dvm, dwm, a1, a2, im, ii, cv, co)
    x3, y3, c3, s3, v3, om3 = _stage_state(hh, x, y, th, c, sn, v, om, k2x, k2y, k2c, k2s, k2v, k2w, om2, trig)
    k3x, k3y, k3c, k3s, k3v, k3w, _, _ = _stage(velocity, k_inner, lim_v, lim_w, uv, uw, c3, s3, v3, om3,
                                                dvm, dwm, a1, a2, im, ii, cv, co)
    x4, y4, c4, s4, v4, om4 = _stage_state(h, x, y, th, c, sn, v, om, k3x, k3y, k3c, k3s, k3v, k3w, om3, trig)
    k4x, k4y, k4c, k4s, k4v, k4w, _, _ = _stage(velocity, k_inner, lim_v, lim_w, uv, uw, c4, s4, v4, om4,
                                                dve, dwe, a1, a2, im, ii, cv, co)
    th_new = th + h6 * (om + 2.0 * om2 + 2.0 * om3 + om4)  # theta' = omega, (1)
    if trig:
        c_new, s_new = math.cos(th_new), math.sin(th_new)
    else:
        c_new = c + h6 * (k1c + 2.0 * k2c + 2.0 * k3c + k4c)
        s_new = sn + h6 * (k1s + 2.0 * k2s + 2.0 * k3s + k4s)
    return (x + h6 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x), y + h6 * (k1y + 2.0 * k2y + 2.0 * k3y + k4y), th_new,
            c_new, s_new, v + h6 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v), om + h6 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w),
            x2, y2, x3, y3, x4, y4, tv, tw)


@jit(inline=True)
def _leader_stage(lc, ps, cq_x, cq_y, pp, ph, w, cu, su, Px, Py):
    """``(phi', omega_s', cu', su')`` at one stage: the path (:func:`~fftenv.paths.path_eval`), (27)
    (:func:`~fftenv.leader.leader_rhs`) and the path angle's ``(cu, su)' = k phi' (-su, cu)``."""
    px, py, tx, ty = path_eval(ps, ph, cu, su)
    a, b = leader_rhs(lc, w, pinned_coupling(tx, ty, px, py, Px, Py, cq_x, cq_y, pp))
    ka = ps.k * a
    return a, b, -ka * su, ka * cu


@jit(inline=True)
def _leaders_loop(F, h, lc, ps, cq_x, cq_y, pp, LP, LW, LC, LS, P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y):
    """One RK4 step of the F leaders (``phi`` in ``LP``, ``omega_s`` in ``LW``, (27)) from the robots'
    stage sums ``P``; the path angle carried as ``(LC, LS) = (cos, sin)(k phi)``. One array per
    quantity (no two views of one array), so LLVM can vectorize the loop over the leaders."""
    hh = 0.5 * h
    h6 = h / 6.0
    for f in range(F):
        ph, w, cu, su = LP[f], LW[f], LC[f], LS[f]
        a1, b1, c1, s1 = _leader_stage(lc, ps, cq_x, cq_y, pp, ph, w, cu, su, P1X[f], P1Y[f])
        a2, b2, c2, s2 = _leader_stage(lc, ps, cq_x, cq_y, pp, ph + hh * a1, w + hh * b1, cu + hh * c1, su + hh * s1,
                                       P2X[f], P2Y[f])
        a3, b3, c3, s3 = _leader_stage(lc, ps, cq_x, cq_y, pp, ph + hh * a2, w + hh * b2, cu + hh * c2, su + hh * s2,
                                       P3X[f], P3Y[f])
        a4, b4, c4, s4 = _leader_stage(lc, ps, cq_x, cq_y, pp, ph + h * a3, w + h * b3, cu + h * c3, su + h * s3,
                                       P4X[f], P4Y[f])
        cu = cu + h6 * (c1 + 2.0 * c2 + 2.0 * c3 + c4)
        su = su + h6 * (s1 + 2.0 * s2 + 2.0 * s3 + s4)
        if abs(ps.k * a4) * h > 1.0:  # back onto the unit circle (as for the robots' heading)
            nrm = 1.0 / math.sqrt(cu * cu + su * su)
            cu, su = cu * nrm, su * nrm
        LP[f] = ph + h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        LW[f] = w + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        LC[f], LS[f] = cu, su


@jit
def _leaders(F, h, lc, ps, cq_x, cq_y, pp, LP, LW, LC, LS, P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y):
    """:func:`_leaders_loop`; for the adaptive leader with the paper's ``beta_s = 1/2`` with the path's
    code and ``beta_s`` as literals, so that the loop's body has no branch (and no ``pow``) and LLVM
    vectorizes it."""
    if lc.adaptive and lc.beta_s == 0.5:
        l2 = LeaderConsts(True, lc.v_s, lc.rho1, lc.rho2, 0.5)
        if ps.code == PAPER:
            _leaders_loop(F, h, l2, PathSpec(PAPER, ps.k, ps.a, ps.b, ps.cx, ps.cy), cq_x, cq_y, pp, LP, LW, LC, LS, P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y)
        elif ps.code == CIRCLE:
            _leaders_loop(F, h, l2, PathSpec(CIRCLE, ps.k, ps.a, ps.b, ps.cx, ps.cy), cq_x, cq_y, pp, LP, LW, LC, LS, P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y)
        elif ps.code == FIGURE_EIGHT:
            _leaders_loop(F, h, l2, PathSpec(FIGURE_EIGHT, ps.k, ps.a, ps.b, ps.cx, ps.cy), cq_x, cq_y, pp, LP, LW, LC,
                          LS, P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y)
        elif ps.code == SINE:
            _leaders_loop(F, h, l2, PathSpec(SINE, ps.k, ps.a, ps.b, ps.cx, ps.cy), cq_x, cq_y, pp, LP, LW, LC, LS, P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y)
        else:
            _leaders_loop(F, h, l2, PathSpec(LINE, ps.k, ps.a, ps.b, ps.cx, ps.cy), cq_x, cq_y, pp, LP, LW, LC, LS, P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y)
    else:
        _leaders_loop(F, h, lc, ps, cq_x, cq_y, pp, LP, LW, LC, LS, P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y)


@jit
def _chunk(b0, b1, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, cw, sc, lc, ps, hv, lv, ph, ph_t, s_out, lead_out,
           tau_out):
    """Formations ``b0..b1``, their robots in 1-D arrays (robot-major rows ``r = i F + f``), one substep
    at a time: the disturbances, the pinned robots' stage sums for (27), the robots, the leaders. The
    unit vectors carried from the last step (``hv``, ``lv``, ``ph``, see :func:`control_step`) are
    taken where their key equals the state's, else rebuilt by ``cos``/``sin``; the step writes them back."""
    N = s.shape[1]
    K = dA.shape[3]
    F = b1 - b0
    R = F * N
    n_sub = sc.n_sub
    fast = not sc.velocity  # torque mode: the torque term a1 tau is held over the step
    undamped = True
    Z = np.empty((21, R))
    X, Y, TH, C, S, V, W = Z[0], Z[1], Z[2], Z[3], Z[4], Z[5], Z[6]
    UV, UW, A1, A2, IM, II, CV, CO = Z[7], Z[8], Z[9], Z[10], Z[11], Z[12], Z[13], Z[14]
    TV, TW, FV, FW, DCV, DCW = Z[15], Z[16], Z[17], Z[18], Z[19], Z[20]
    D = np.empty((6, R))  # (d_v, d_omega) at the substep's start, midpoint and end
    G = np.empty((6, R))  # the same as the lumped disturbances (5)-(6) (torque mode without damping)
    PH = np.empty((2, K, 2, R))  # each sinusoid's phase: sin, cos
    RT = np.empty((2, K, 2, R))  # its half-step rotation: cos, sin
    AMP = np.empty((2, K, R))
    for i in range(N):
        for f in range(F):
            r = i * F + f
            b = b0 + f
            X[r], Y[r], TH[r], V[r], W[r] = s[b, i, 0], s[b, i, 1], s[b, i, 2], s[b, i, 3], s[b, i, 4]
            if hv[b, i, 0] == TH[r]:
                C[r], S[r] = hv[b, i, 1], hv[b, i, 2]
            else:  # a reset, or a state set from outside
                C[r], S[r] = math.cos(TH[r]), math.sin(TH[r])
            UV[r], UW[r] = u[b, i, 0], u[b, i, 1]
            p = rob[b, i]
            A1[r], A2[r], IM[r], II[r], CV[r], CO[r] = p.a1, p.a2, p.inv_m, p.inv_I, p.c_v, p.c_omega
            if CV[r] != 0.0 or CO[r] != 0.0:
                undamped = False
            FV[r], FW[r] = A1[r] * UV[r], A2[r] * UW[r]  # (5)-(6): a1 tau_v, a2 tau_omega
            TV[r], TW[r] = 0.0, 0.0
            DCV[r], DCW[r] = dc[b, i, 0], dc[b, i, 1]
            carried = ph_t[b] == t0[b]
            for ch in range(2):
                acc = 0.0
                for q in range(K):  # the sinusoids at t0 (fftenv.disturbances.sinusoids)
                    if carried:
                        PH[ch, q, 0, r], PH[ch, q, 1, r] = ph[b, i, ch, q, 0], ph[b, i, ch, q, 1]
                    else:
                        ang = dw[b, i, ch, q] * t0[b] + dphi[b, i, ch, q]
                        PH[ch, q, 0, r], PH[ch, q, 1, r] = math.sin(ang), math.cos(ang)
                    RT[ch, q, 0, r], RT[ch, q, 1, r] = rot[0, b, i, ch, q], rot[1, b, i, ch, q]
                    AMP[ch, q, r] = dA[b, i, ch, q]
                    acc += AMP[ch, q, r] * PH[ch, q, 0, r]
                D[ch, r] = dc[b, i, ch] + acc
    fast = fast and undamped
    LP, LW, LC, LS = np.empty(F), np.empty(F), np.empty(F), np.empty(F)  # the leaders: phi, omega_s, (cos, sin)(k phi)
    P1X, P1Y, P2X, P2Y = np.zeros(F), np.zeros(F), np.zeros(F), np.zeros(F)  # P = sum_j cw_j p_j at the stages
    P3X, P3Y, P4X, P4Y = np.zeros(F), np.zeros(F), np.zeros(F), np.zeros(F)
    PP = (P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y)
    for f in range(F):
        LP[f], LW[f] = lead[b0 + f, 0], lead[b0 + f, 1]
        if lv[b0 + f, 0] == LP[f]:
            LC[f], LS[f] = lv[b0 + f, 1], lv[b0 + f, 2]
        else:
            LC[f], LS[f] = math.cos(ps.k * LP[f]), math.sin(ps.k * LP[f])
    for sub in range(n_sub):
        _disturbances(R, K, DCV, DCW, AMP, PH, RT, D)
        wmax = 0.0
        for r in range(R):
            wmax = max(wmax, abs(W[r]))
        fast_sub = fast and wmax * sc.h <= TRIG_ABOVE  # v', omega' do not depend on the state
        if fast_sub:
            _lumped_rows(R, IM, II, D, G)  # G = sigma of (5)-(6)
        if lc.adaptive:  # the pinned robots' stage states enter (27) through P
            for j in range(8):
                PP[j][:] = 0.0
            for i in range(N):
                if cw[i] == 0.0:
                    continue
                if fast_sub:
                    _pinned_fast(i * F, F, cw[i], sc, X, Y, TH, C, S, V, W, FV, FW, G[0], G[1], G[2], G[3], G[4], G[5],
                                 P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y)
                else:
                    _pinned(i * F, F, cw[i], sc, X, Y, TH, C, S, V, W, UV, UW, A1, A2, IM, II, CV, CO, D, PP)
        if fast_sub:
            _robots_fast(R, sc, X, Y, TH, C, S, V, W, FV, FW, G[0], G[1], G[2], G[3], G[4], G[5])
        else:
            _robots(R, sc, X, Y, TH, C, S, V, W, UV, UW, A1, A2, IM, II, CV, CO, D, TV, TW)
        for r in range(R):
            D[0, r], D[1, r] = D[4, r], D[5, r]
        _leaders(F, sc.h, lc, ps, sc.cq_x, sc.cq_y, sc.pp, LP, LW, LC, LS, P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y)
    for i in range(N):
        for f in range(F):
            r = i * F + f
            b = b0 + f
            s_out[b, i, 0], s_out[b, i, 1], s_out[b, i, 2], s_out[b, i, 3], s_out[b, i, 4] = X[r], Y[r], TH[r], V[r], W[r]
            hv[b, i, 0], hv[b, i, 1], hv[b, i, 2] = TH[r], C[r], S[r]
            for ch in range(2):
                for q in range(K):
                    ph[b, i, ch, q, 0], ph[b, i, ch, q, 1] = PH[ch, q, 0, r], PH[ch, q, 1, r]
            if sc.velocity:
                tau_out[b, i, 0], tau_out[b, i, 1] = TV[r] / n_sub, TW[r] / n_sub
            else:
                tau_out[b, i, 0], tau_out[b, i, 1] = UV[r], UW[r]
    for f in range(F):
        lead_out[b0 + f, 0], lead_out[b0 + f, 1] = LP[f], LW[f]
        lv[b0 + f, 0], lv[b0 + f, 1], lv[b0 + f, 2] = LP[f], LC[f], LS[f]


@jit
def _disturbances(R, K, DCV, DCW, AMP, PH, RT, D):
    """``D[2:6]``: the disturbances at the substep's midpoint and end, each sinusoid's phase advanced
    by ``w h / 2`` twice (:func:`~fftenv.disturbances.advance`)."""
    for r in range(R):
        D[2, r], D[4, r] = DCV[r], DCV[r]
        D[3, r], D[5, r] = DCW[r], DCW[r]
    for ch in range(2):
        for q in range(K):
            Pn, Pc, Rc, Rs, A = PH[ch, q, 0], PH[ch, q, 1], RT[ch, q, 0], RT[ch, q, 1], AMP[ch, q]
            Dm, De = D[2 + ch], D[4 + ch]
            for r in range(R):
                s1, c1 = advance(Pn[r], Pc[r], Rc[r], Rs[r])
                s2, c2 = advance(s1, c1, Rc[r], Rs[r])
                Pn[r], Pc[r] = s2, c2
                Dm[r] += A[r] * s1
                De[r] += A[r] * s2


@jit
def _lumped_rows(R, IM, II, D, G):
    """``G``: the lumped disturbances (5)-(6) of ``D`` at the three times (no damping: ``v`` drops out)."""
    for j in range(3):
        Dv, Dw, Gv, Gw = D[2 * j], D[2 * j + 1], G[2 * j], G[2 * j + 1]
        for r in range(R):
            Gv[r], Gw[r] = lumped(0.0, 0.0, Dv[r], Dw[r], IM[r], II[r], 0.0, 0.0)


@jit
def _robots_fast(R, sc, X, Y, TH, C, S, V, W, FV, FW, GV0, GW0, GVm, GWm, GVe, GWe):
    """:func:`_substep` of rows ``0..R`` in torque mode without damping, where (2) reads
    ``v' = a1 tau_v + sigma_v`` with both terms known: ``plant`` with ``a1 = 1, tau = a1 tau`` and
    ``1/m = 1, d = sigma``. Few arrays and no branch, so LLVM vectorizes the loop."""
    for r in range(R):
        x, y, th, c, s_, v, w, _, _, _, _, _, _, _, _ = _substep(
            sc, FV[r], FW[r], 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, X[r], Y[r], TH[r], C[r], S[r], V[r], W[r],
            GV0[r], GW0[r], GVm[r], GWm[r], GVe[r], GWe[r], False)
        X[r], Y[r], TH[r], C[r], S[r], V[r], W[r] = x, y, th, c, s_, v, w


@jit
def _robots(R, sc, X, Y, TH, C, S, V, W, UV, UW, A1, A2, IM, II, CV, CO, D, TV, TW):
    """:func:`_substep` of rows ``0..R``, every mode (velocity loop, damping, fast spin)."""
    for r in range(R):
        x, y, th, c, s_, v, w, _, _, _, _, _, _, tv, tw = _substep(
            sc, UV[r], UW[r], A1[r], A2[r], IM[r], II[r], CV[r], CO[r], X[r], Y[r], TH[r], C[r], S[r], V[r], W[r],
            D[0, r], D[1, r], D[2, r], D[3, r], D[4, r], D[5, r], abs(W[r]) * sc.h > TRIG_ABOVE)
        X[r], Y[r], TH[r], C[r], S[r], V[r], W[r] = x, y, th, c, s_, v, w
        TV[r] += tv
        TW[r] += tw


@jit
def _pinned_fast(o, F, cwi, sc, X, Y, TH, C, S, V, W, FV, FW, GV0, GW0, GVm, GWm, GVe, GWe,
                 P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y):
    """:func:`_pinned` in torque mode without damping, as :func:`_robots_fast` calls :func:`_substep`
    (one array per quantity: LLVM vectorizes the loop)."""
    for f in range(F):
        r = o + f
        _, _, _, _, _, _, _, x2, y2, x3, y3, x4, y4, _, _ = _substep(
            sc, FV[r], FW[r], 1.0, 1.0, 1.0, 1.0, 0.0, 0.0, X[r], Y[r], TH[r], C[r], S[r], V[r], W[r],
            GV0[r], GW0[r], GVm[r], GWm[r], GVe[r], GWe[r], False)
        P1X[f] += cwi * X[r]
        P1Y[f] += cwi * Y[r]
        P2X[f] += cwi * x2
        P2Y[f] += cwi * y2
        P3X[f] += cwi * x3
        P3Y[f] += cwi * y3
        P4X[f] += cwi * x4
        P4Y[f] += cwi * y4


@jit
def _pinned(o, F, cwi, sc, X, Y, TH, C, S, V, W, UV, UW, A1, A2, IM, II, CV, CO, D, PP):
    """Add the stage positions of rows ``o..o+F`` (one pinned robot of each formation), weighted by
    ``cwi``, to ``PP``: the same :func:`_substep` as the robots' (its new state unused here)."""
    for f in range(F):
        r = o + f
        _, _, _, _, _, _, _, x2, y2, x3, y3, x4, y4, _, _ = _substep(
            sc, UV[r], UW[r], A1[r], A2[r], IM[r], II[r], CV[r], CO[r], X[r], Y[r], TH[r], C[r], S[r], V[r], W[r],
            D[0, r], D[1, r], D[2, r], D[3, r], D[4, r], D[5, r], abs(W[r]) * sc.h > TRIG_ABOVE)
        PP[0][f] += cwi * X[r]
        PP[1][f] += cwi * Y[r]
        PP[2][f] += cwi * x2
        PP[3][f] += cwi * y2
        PP[4][f] += cwi * x3
        PP[5][f] += cwi * y3
        PP[6][f] += cwi * x4
        PP[7][f] += cwi * y4


@jit
def control_step(s, lead, t0, u, dc, dA, dw, dphi, rot, rob, cw, sc, lc, ps, hv, lv, ph, ph_t, s_out, lead_out,
                 tau_out):
    """One control step of every formation: ``s (B, N, 5)``, ``lead (B, 2)``, ``t0 (B,)``, held actions
    ``u (B, N, 2)``, the disturbance coefficients ``dc (B, N, 2)``, ``dA, dw, dphi (B, N, 2, K)`` and
    their half-step rotation ``rot (2, B, N, 2, K)`` (:func:`disturbance_rotation`), robot records
    ``rob (B, N)``, ``cw (N,)``; writes ``s_out``, ``lead_out``, ``tau_out`` (the torques applied).

    The unit vectors the integrator carries from step to step, read and written in place:
    ``hv (B, N, 3)`` ``[theta, cos theta, sin theta]``, ``lv (B, 3)`` ``[phi, cos k phi, sin k phi]``
    and ``ph (B, N, 2, K, 2)`` each sinusoid's ``[sin, cos]`` of its phase at the times ``ph_t (B,)``.
    Each is used only where its key (``theta``, ``phi``, ``ph_t``) equals the state's (``s[..., 2]``,
    ``lead[:, 0]``, ``t0``); a NaN key means: rebuild it by ``cos``/``sin``."""
    B = s.shape[0]
    for c in range((B + CHUNK - 1) // CHUNK):
        _chunk(c * CHUNK, min(B, (c + 1) * CHUNK), s, lead, t0, u, dc, dA, dw, dphi, rot, rob, cw, sc[0], lc[0], ps[0],
               hv, lv, ph, ph_t, s_out, lead_out, tau_out)


@jit(parallel=True)
def control_step_parallel(s, lead, t0, u, dc, dA, dw, dphi, rot, rob, cw, sc, lc, ps, hv, lv, ph, ph_t, s_out,
                          lead_out, tau_out):
    """:func:`control_step` with the chunks on numba's threads (the same chunks: the same numbers)."""
    B = s.shape[0]
    n = (B + CHUNK - 1) // CHUNK
    for c in prange(n):
        _chunk(c * CHUNK, min(B, (c + 1) * CHUNK), s, lead, t0, u, dc, dA, dw, dphi, rot, rob, cw, sc[0], lc[0], ps[0],
               hv, lv, ph, ph_t, s_out, lead_out, tau_out)


class KernelConsts:
    """Per-config constants of the integrator, computed once: :class:`StepConsts`,
    :class:`~fftenv.leader.LeaderConsts`, :class:`~fftenv.paths.PathSpec`, ``cw (N,)`` and the robot
    records ``rob (B, N)`` (:data:`fftenv.dynamics.ROBOT_DTYPE`; per formation under domain
    randomization, see :meth:`set_robot`)."""

    def __init__(self, cfg, p, H, pin, p_d, batch_size=1):
        lim = cfg.tau_max if cfg.tau_max is not None else (np.inf, np.inf)
        cw, cq, pp = leader_coupling(H, pin, p_d)
        self.cw = np.ascontiguousarray(cw, dtype=float)
        self.consts = StepConsts(float(cfg.physics_dt), int(cfg.n_substeps), cfg.action_mode == "velocity",
                             float(cfg.inner_loop_gain), float(lim[0]), float(lim[1]), float(cq[0]), float(cq[1]),
                             float(pp))
        # as one-record arrays: numba types those at a call in a third of a NamedTuple's time
        self.sc, self.lc, self.ps = (as_record(x) for x in (self.consts, cfg.leader.consts(), cfg.path.spec()))
        self.rob = robot_records({k: np.broadcast_to(v, (int(batch_size), cfg.n_robots)) for k, v in p.items()})
        if not self.rob.flags.c_contiguous:
            self.rob = np.ascontiguousarray(self.rob).view(type(self.rob))

    def set_robot(self, p, index=slice(None)):
        """Write the per-robot parameters ``p`` (arrays ``(N,)`` or ``(len(index), N)``, keys of
        :meth:`RobotParams.arrays`) into the formations ``index``."""
        self.rob[index] = robot_records(p)
