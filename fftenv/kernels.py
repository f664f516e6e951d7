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
* What the robots carry from step to step (the heading vectors, the sinusoids' phases) and their
  constants are kept in that row order (:func:`chunk_rows`) and the robots' dtype, so a chunk works on
  them in place; only the state and the actions are copied from their ``(B, N, ...)`` arrays.
* Every argument is named: :func:`control_step` takes five tuples laid out as :class:`StepState`,
  :class:`Coefficients`, :class:`Constants`, :class:`Carried` and :class:`StepOut` (plain tuples: numba
  types them at a call in about the time of their arrays; NamedTuples would take twice that) and
  hands them on as those NamedTuples; inside a chunk a robot is a :class:`RobotState`, the robots'
  rows :class:`RobotRows` and :class:`PlantRows`, the leaders :class:`LeaderRows` and their pull
  :class:`StageSums`. After inlining these are the same loads and stores as separate arrays.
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
from .dynamics import InnerLoop, RobotConsts, lumped, plant, robot_records, velocity_loop
from .leader import LeaderConsts, leader_rhs, pinned_coupling
from .numerics import as_record, jit
from .paths import CIRCLE, FIGURE_EIGHT, LINE, PAPER, SINE, PathSpec, path_eval

__all__ = ["IntegratorConsts", "LeaderCoupling", "StepState", "Coefficients", "Constants", "Carried", "StepOut",
           "KernelConsts", "chunk_rows", "leader_coupling", "control_step", "control_step_parallel", "disturbance_rotation", "CHUNK"]

CHUNK = 64  # formations per chunk: the chunk's arrays stay in the L1/L2 caches


class LeaderCoupling(NamedTuple):
    """The robots' pull on the leader (27), from :func:`leader_coupling`: ``cq = cw^T p_d`` and ``pp = a_0^T a_0``."""

    cq_x: float
    cq_y: float
    pp: float


class IntegratorConsts(NamedTuple):
    """The integrator's constants. ``h``: the RK4 step (``physics_dt``); ``n_sub`` steps per control
    step; ``loop``: the velocity mode's inner loop (:class:`~fftenv.dynamics.InnerLoop`);
    ``coupling``: the leader's (:class:`LeaderCoupling`)."""

    h: float
    n_sub: int
    loop: InnerLoop
    coupling: LeaderCoupling


# The arguments of :func:`control_step`, each a tuple in the order of one of these (plain tuples type
# fastest at a call from Python; the compiled code reads them by these names).
class StepState(NamedTuple):
    """The state a control step starts from: ``s (B, N, 5)``, ``lead (B, 2)``, ``t0 (B,)`` and the held
    actions ``u (B, N, 2)``."""

    s: np.ndarray
    lead: np.ndarray
    t0: np.ndarray
    u: np.ndarray


class Coefficients(NamedTuple):
    """The disturbance coefficients (:mod:`fftenv.disturbances`): ``c (B, N, 2)``, ``A, w, phi (B, N, 2, K)``
    and the sinusoids' half-step rotation ``rot (2, B, N, 2, K)`` (:func:`disturbance_rotation`)."""

    c: np.ndarray
    A: np.ndarray
    w: np.ndarray
    phi: np.ndarray
    rot: np.ndarray


class Constants(NamedTuple):
    """Per-config constants (:class:`KernelConsts`): the robots' :class:`~fftenv.dynamics.RobotConsts` as rows
    ``pr (6, B N)`` (one per field, in :func:`chunk_rows` order, in the robots' dtype), ``cw (N,)``, the
    one-record arrays ``sc`` (:class:`IntegratorConsts`), ``lc`` (:class:`~fftenv.leader.LeaderConsts`),
    ``ps`` (:class:`~fftenv.paths.PathSpec`), and ``hc (9,)`` the :class:`StepConsts` in the robots'
    precision: its dtype is the dtype the robots are integrated in (float64, or float32 with
    ``precision="float32"``)."""

    pr: np.ndarray
    cw: np.ndarray
    sc: np.ndarray
    lc: np.ndarray
    ps: np.ndarray
    hc: np.ndarray


class StepConsts(NamedTuple):
    """The robots' RK4 constants ``h, h/2, h/6``, the numbers ``2, 1, 0`` and the inner loop's
    :class:`~fftenv.dynamics.InnerLoop` numbers, all of the robots' dtype (a float64 number, a literal such
    as ``2.0`` included, would promote a float32 equation to float64)."""

    h: float
    hh: float
    h6: float
    two: float
    one: float
    zero: float
    k_inner: float
    lim_v: float
    lim_omega: float


class Carried(NamedTuple):
    """The unit vectors carried from step to step, read and written in place: ``hv (3, B N)`` the rows
    ``theta, cos theta, sin theta`` and ``ph (4 K, B N)`` each sinusoid's rows ``sin, cos`` of its phase at
    the times ``ph_t (B,)`` (row ``2 (ch K + q)`` the sine of channel ``ch``'s sinusoid ``q``), both in
    :func:`chunk_rows` order and the robots' dtype, so that a step works on them in place; ``lv (B, 3)``
    ``[phi, cos k phi, sin k phi]``."""

    hv: np.ndarray
    lv: np.ndarray
    ph: np.ndarray
    ph_t: np.ndarray


class StepOut(NamedTuple):
    """What a control step writes: ``s (B, N, 5)``, ``lead (B, 2)``, ``tau (B, N, 2)`` (the torques applied)."""

    s: np.ndarray
    lead: np.ndarray
    tau: np.ndarray


# Inside a chunk: one robot's numbers, and the chunk's rows (one 1-D array per quantity).
class RobotState(NamedTuple):
    """One robot at one time: ``[x, y, theta, v, omega]`` and the heading as ``(c, s) = (cos, sin) theta``."""

    x: float
    y: float
    theta: float
    c: float
    s: float
    v: float
    omega: float


class Rates(NamedTuple):
    """A stage's derivatives ``(x', y', c', s', v', omega')`` and the torques ``(tau_v, tau_omega)`` applied."""

    x: float
    y: float
    c: float
    s: float
    v: float
    omega: float
    tau_v: float
    tau_omega: float


class Forces(NamedTuple):
    """``(d_v, d_omega)`` at a substep's start, midpoint and end (or the lumped ``sigma`` of (5)-(6))."""

    v0: float
    omega0: float
    v_mid: float
    omega_mid: float
    v_end: float
    omega_end: float


class RobotRows(NamedTuple):
    """The chunk's robots' :class:`RobotState`, one array per field, robot-major rows ``r = i F + f``."""

    x: np.ndarray
    y: np.ndarray
    theta: np.ndarray
    c: np.ndarray
    s: np.ndarray
    v: np.ndarray
    omega: np.ndarray


class PlantRows(NamedTuple):
    """The chunk's held actions ``(u_v, u_omega)`` and the :class:`~fftenv.dynamics.RobotConsts` fields, by row."""

    u_v: np.ndarray
    u_omega: np.ndarray
    a1: np.ndarray
    a2: np.ndarray
    inv_m: np.ndarray
    inv_I: np.ndarray
    c_v: np.ndarray
    c_omega: np.ndarray


class LeaderRows(NamedTuple):
    """The chunk's leaders: ``phi``, ``omega_s`` and the path angle ``(c, s) = (cos, sin)(k phi)``."""

    phi: np.ndarray
    omega_s: np.ndarray
    c: np.ndarray
    s: np.ndarray


class StageSums(NamedTuple):
    """``P = sum_j cw_j p_j`` of each formation at the four RK4 stages, the robots' stage positions' pull on (27)."""

    x1: np.ndarray
    y1: np.ndarray
    x2: np.ndarray
    y2: np.ndarray
    x3: np.ndarray
    y3: np.ndarray
    x4: np.ndarray
    y4: np.ndarray


def leader_coupling(H: np.ndarray, pinning: np.ndarray, p_d: np.ndarray):
    """``(cw (N,), cq (2,), pp)`` with ``sum_i a_i0 (dp_r/dphi)^T e_i^p = T . (sum_j cw_j p_j - cq) - pp T . p_r``
    (:func:`fftenv.leader.pinned_coupling`). From (22), ``e = H (p - p_d) - a_0 p_r``: ``cw = a_0^T H``,
    ``cq = cw^T p_d``, ``pp = a_0^T a_0``."""
    cw = np.asarray(pinning, float) @ np.asarray(H, float)
    return cw, cw @ p_d, float(np.dot(pinning, pinning))


def chunk_rows(B: int, N: int) -> np.ndarray:
    """``(B, N)``: the row of robot ``i`` of formation ``b`` in the integrator's row order, chunk by chunk
    (:data:`CHUNK` formations ``b0..b1``, ``F = b1 - b0``), robot-major inside a chunk: ``b0 N + i F + b - b0``.
    The carried vectors (:class:`Carried`) and the robot constants (:class:`Constants`) are kept in this
    order between steps, so a chunk reads them as contiguous rows, in place."""
    b = np.arange(B)[:, None]
    b0 = b - b % CHUNK
    F = np.minimum(CHUNK, B - b0)
    return b0 * N + np.arange(N)[None, :] * F + (b - b0)


def disturbance_rotation(w: np.ndarray, h: float) -> np.ndarray:
    """``(cos, sin)(w h / 2)`` of every sinusoid, ``(2,) + w.shape``: the half-step phase advance."""
    a = (0.5 * h) * w
    return np.ascontiguousarray(np.stack((np.cos(a), np.sin(a))))


@jit(inline=True)
def _stage(loop, uv, uw, p, st, dv, dw):
    """The :class:`Rates` at one RK4 stage ``st``: the applied torques (:func:`~fftenv.dynamics.velocity_loop`),
    (1)-(2) (:func:`~fftenv.dynamics.plant`) and the heading's ``(c, s)' = omega (-s, c)``."""
    tv, tw = velocity_loop(loop, uv, uw, st.v, st.omega, p)
    xd, yd, vd, wd = plant(st.c, st.s, st.v, st.omega, tv, tw, dv, dw, p)
    return Rates(xd, yd, -st.omega * st.s, st.omega * st.c, vd, wd, tv, tw)


#: ``|omega| h`` above which a robot's substep takes its stage headings from ``theta`` by ``cos``/``sin``
#: (classical RK4 on ``theta``): RK4 on the unit vector is accurate and bounded only for small ``omega h``
#: (a rotation leaves RK4's stability region at ``|omega h| = 2 sqrt 2``); far beyond ``max_speed``
TRIG_ABOVE = 0.5


@jit(inline=True)
def _stage_state(a, st, k, kt, trig):
    """RK4's stage state ``st + a k`` (``theta`` moved by ``a kt``); with ``trig`` the heading vector is
    ``cos, sin`` of ``theta + a kt``."""
    if trig:
        return RobotState(st.x + a * k.x, st.y + a * k.y, st.theta + a * kt, math.cos(st.theta + a * kt),
                          math.sin(st.theta + a * kt), st.v + a * k.v, st.omega + a * k.omega)
    return RobotState(st.x + a * k.x, st.y + a * k.y, st.theta + a * kt, st.c + a * k.c, st.s + a * k.s,
                      st.v + a * k.v, st.omega + a * k.omega)


@jit(inline=True)
def _rk4(a, h6, two, k1, k2, k3, k4):
    """RK4's combination ``a + h/6 (k1 + 2 k2 + 2 k3 + k4)``; ``two`` of the dtype of the ``k``."""
    return a + h6 * (k1 + two * k2 + two * k3 + k4)


@jit(inline=True)
def _substep(hk, loop, uv, uw, p, st, d, trig):
    """One RK4 step of (1)-(2) of one robot ``st`` (:class:`RobotState`; ``hk`` the :class:`StepConsts`,
    ``loop`` the :class:`~fftenv.dynamics.InnerLoop`, ``p`` the robot's :class:`~fftenv.dynamics.RobotConsts`,
    ``uv, uw`` the held action, ``d`` the :class:`Forces`):
    ``(new state, stage positions (x2, y2, x3, y3, x4, y4) for the leader's P, stage-1 torques)``. The
    heading is carried as the unit vector ``(c, s)``, ``(c, s)' = omega (-s, c)``; with ``trig`` (a robot
    spinning faster than :data:`TRIG_ABOVE` ``/ h``) the stage headings are ``cos``/``sin`` of the stage angles."""
    h, hh, h6, two = hk.h, hk.hh, hk.h6, hk.two
    k1 = _stage(loop, uv, uw, p, st, d.v0, d.omega0)
    s2 = _stage_state(hh, st, k1, st.omega, trig)
    k2 = _stage(loop, uv, uw, p, s2, d.v_mid, d.omega_mid)
    s3 = _stage_state(hh, st, k2, s2.omega, trig)
    k3 = _stage(loop, uv, uw, p, s3, d.v_mid, d.omega_mid)
    s4 = _stage_state(h, st, k3, s3.omega, trig)
    k4 = _stage(loop, uv, uw, p, s4, d.v_end, d.omega_end)
    th_new = _rk4(st.theta, h6, two, st.omega, s2.omega, s3.omega, s4.omega)  # theta' = omega, (1)
    if trig:
        c_new, s_new = math.cos(th_new), math.sin(th_new)
    else:
        c_new = _rk4(st.c, h6, two, k1.c, k2.c, k3.c, k4.c)
        s_new = _rk4(st.s, h6, two, k1.s, k2.s, k3.s, k4.s)
    new = RobotState(_rk4(st.x, h6, two, k1.x, k2.x, k3.x, k4.x), _rk4(st.y, h6, two, k1.y, k2.y, k3.y, k4.y), th_new, c_new,
                     s_new, _rk4(st.v, h6, two, k1.v, k2.v, k3.v, k4.v), _rk4(st.omega, h6, two, k1.omega, k2.omega, k3.omega, k4.omega))
    return new, (s2.x, s2.y, s3.x, s3.y, s4.x, s4.y), k1.tau_v, k1.tau_omega


@jit(inline=True)
def _leader_stage(lc, ps, cp, ph, w, cu, su, P):
    """``(phi', omega_s', cu', su')`` at one stage (``P = (P_x, P_y)``, ``cp`` the :class:`LeaderCoupling`): the
    path (:func:`~fftenv.paths.path_eval`), (27) (:func:`~fftenv.leader.leader_rhs`) and the path angle's
    ``(cu, su)' = k phi' (-su, cu)``."""
    px, py, tx, ty = path_eval(ps, ph, cu, su)
    a, b = leader_rhs(lc, w, pinned_coupling(tx, ty, px, py, P[0], P[1], cp.cq_x, cp.cq_y, cp.pp))
    ka = ps.k * a
    return a, b, -ka * su, ka * cu


@jit(inline=True)
def _leaders_loop(F, sc, lc, ps, L, P):
    """One RK4 step of the F leaders :class:`LeaderRows` ``L`` ((27)) from the robots' :class:`StageSums`
    ``P``; the path angle carried as ``(L.c, L.s) = (cos, sin)(k phi)``. One array per quantity (no two
    views of one array), so LLVM can vectorize the loop over the leaders."""
    h = sc.h
    cp = sc.coupling
    hh = 0.5 * h
    h6 = h / 6.0
    LP, LW, LC, LS = L
    for f in range(F):
        ph, w, cu, su = LP[f], LW[f], LC[f], LS[f]
        a1, b1, c1, s1 = _leader_stage(lc, ps, cp, ph, w, cu, su, (P.x1[f], P.y1[f]))
        a2, b2, c2, s2 = _leader_stage(lc, ps, cp, ph + hh * a1, w + hh * b1, cu + hh * c1, su + hh * s1,
                                       (P.x2[f], P.y2[f]))
        a3, b3, c3, s3 = _leader_stage(lc, ps, cp, ph + hh * a2, w + hh * b2, cu + hh * c2, su + hh * s2,
                                       (P.x3[f], P.y3[f]))
        a4, b4, c4, s4 = _leader_stage(lc, ps, cp, ph + h * a3, w + h * b3, cu + h * c3, su + h * s3,
                                       (P.x4[f], P.y4[f]))
        cu = _rk4(cu, h6, 2.0, c1, c2, c3, c4)
        su = _rk4(su, h6, 2.0, s1, s2, s3, s4)
        if abs(ps.k * a4) * h > 1.0:  # back onto the unit circle (as for the robots' heading)
            nrm = 1.0 / math.sqrt(cu * cu + su * su)
            cu, su = cu * nrm, su * nrm
        LP[f] = _rk4(ph, h6, 2.0, a1, a2, a3, a4)
        LW[f] = _rk4(w, h6, 2.0, b1, b2, b3, b4)
        LC[f], LS[f] = cu, su


@jit(inline=True)
def _on_path(code, ps):
    """``ps`` with its path code ``code`` (a literal at the call, so the inlined path has no branch)."""
    return PathSpec(code, ps.k, ps.a, ps.b, ps.cx, ps.cy)


@jit
def _leaders(F, sc, lc, ps, L, P):
    """:func:`_leaders_loop`; for the adaptive leader with the paper's ``beta_s = 1/2`` with the path's
    code and ``beta_s`` as literals, so that the loop's body has no branch (and no ``pow``) and LLVM
    vectorizes it."""
    if lc.adaptive and lc.beta_s == 0.5:
        l2 = LeaderConsts(True, lc.v_s, lc.rho1, lc.rho2, 0.5)
        if ps.code == PAPER:
            _leaders_loop(F, sc, l2, _on_path(PAPER, ps), L, P)
        elif ps.code == CIRCLE:
            _leaders_loop(F, sc, l2, _on_path(CIRCLE, ps), L, P)
        elif ps.code == FIGURE_EIGHT:
            _leaders_loop(F, sc, l2, _on_path(FIGURE_EIGHT, ps), L, P)
        elif ps.code == SINE:
            _leaders_loop(F, sc, l2, _on_path(SINE, ps), L, P)
        else:
            _leaders_loop(F, sc, l2, _on_path(LINE, ps), L, P)
    else:
        _leaders_loop(F, sc, lc, ps, L, P)


@jit(inline=True)
def _integrator_consts(rec):
    """The :class:`IntegratorConsts` record ``rec`` as the NamedTuple: a value, held in registers (LLVM
    does not vectorize a loop that reads a nested record)."""
    lp, cp = rec.loop, rec.coupling
    return IntegratorConsts(rec.h, rec.n_sub, InnerLoop(lp.velocity, lp.k_inner, lp.lim_v, lp.lim_omega),
                            LeaderCoupling(cp.cq_x, cp.cq_y, cp.pp))


@jit
def _chunk(b0, b1, st, co, kc, cv, out):
    """Formations ``b0..b1`` (:func:`control_step`'s named arguments), their robots in 1-D arrays
    (robot-major rows ``r = i F + f``), one substep at a time: the disturbances, the pinned robots' stage
    sums for (27), the robots, the leaders. The carried unit vectors (:class:`Carried`) are taken where
    their key equals the state's, else rebuilt by ``cos``/``sin``; the step advances them in place (its rows
    ``b0 N .. b1 N``, :func:`chunk_rows`) and sets their keys."""
    s, t0, u = st.s, st.t0, st.u
    hv, lv, ph, ph_t = cv.hv, cv.lv, cv.ph, cv.ph_t
    sc, lc, ps, cw = _integrator_consts(kc.sc[0]), kc.lc[0], kc.ps[0], kc.cw
    hc, dt = kc.hc, kc.hc.dtype  # the robots' dtype (their rows below)
    hk = StepConsts(hc[0], hc[1], hc[2], hc[3], hc[4], hc[5], hc[6], hc[7], hc[8])
    loop = InnerLoop(sc.loop.velocity, hk.k_inner, hk.lim_v, hk.lim_omega)
    N = s.shape[1]
    K = co.A.shape[3]
    F = b1 - b0
    R = F * N
    o = b0 * N  # the chunk's first row (chunk_rows)
    n_sub = sc.n_sub
    fast = not sc.loop.velocity  # torque mode: the torque term a1 tau is held over the step
    undamped = True
    Z = np.empty((13, R), dt)
    HK, pc = hv[0, o:o + R], kc.pr  # the headings' keys; the robot constants' rows
    rows = RobotRows(Z[0], Z[1], Z[2], hv[1, o:o + R], hv[2, o:o + R], Z[3], Z[4])
    pr = PlantRows(Z[5], Z[6], pc[0, o:o + R], pc[1, o:o + R], pc[2, o:o + R], pc[3, o:o + R], pc[4, o:o + R],
                   pc[5, o:o + R])
    TV, TW = Z[7], Z[8]  # the torques applied, summed over the substeps (velocity mode)
    FV, FW = Z[9], Z[10]  # a1 tau_v, a2 tau_omega of (5)-(6), held (torque mode)
    DCV, DCW = Z[11], Z[12]  # the disturbances' constant terms
    D = np.empty((6, R), dt)  # (d_v, d_omega) at the substep's start, midpoint and end
    G = np.empty((6, R), dt)  # the same as the lumped disturbances (5)-(6) (torque mode without damping)
    RT = np.empty((2, K, 2, R), dt)  # each sinusoid's half-step rotation: cos, sin
    AMP = np.empty((2, K, R), dt)
    for i in range(N):
        for f in range(F):
            r = i * F + f
            b = b0 + f
            th = s[b, i, 2]
            rows.x[r], rows.y[r], rows.theta[r], rows.v[r], rows.omega[r] = s[b, i, 0], s[b, i, 1], th, s[b, i, 3], s[b, i, 4]
            if HK[r] != th:  # a reset, or a state set from outside
                rows.c[r], rows.s[r] = math.cos(th), math.sin(th)
            pr.u_v[r], pr.u_omega[r] = u[b, i, 0], u[b, i, 1]
            TV[r], TW[r] = 0.0, 0.0
            DCV[r], DCW[r] = co.c[b, i, 0], co.c[b, i, 1]
            carried, j = ph_t[b] == t0[b], o + r
            for ch in range(2):
                acc = hk.zero
                for q in range(K):  # the sinusoids at t0 (fftenv.disturbances.sinusoids)
                    if not carried:
                        ang = co.w[b, i, ch, q] * t0[b] + co.phi[b, i, ch, q]
                        ph[2 * (ch * K + q), j], ph[2 * (ch * K + q) + 1, j] = math.sin(ang), math.cos(ang)
                    RT[ch, q, 0, r], RT[ch, q, 1, r] = co.rot[0, b, i, ch, q], co.rot[1, b, i, ch, q]
                    AMP[ch, q, r] = co.A[b, i, ch, q]
                    acc += AMP[ch, q, r] * ph[2 * (ch * K + q), j]
                D[ch, r] = co.c[b, i, ch] + acc
    for r in range(R):
        FV[r], FW[r] = pr.a1[r] * pr.u_v[r], pr.a2[r] * pr.u_omega[r]  # (5)-(6): a1 tau_v, a2 tau_omega
        undamped = undamped and pr.c_v[r] == 0.0 and pr.c_omega[r] == 0.0
    fast = fast and undamped
    L = LeaderRows(np.empty(F), np.empty(F), np.empty(F), np.empty(F))
    P = StageSums(np.zeros(F), np.zeros(F), np.zeros(F), np.zeros(F), np.zeros(F), np.zeros(F), np.zeros(F),
                  np.zeros(F))
    for f in range(F):
        L.phi[f], L.omega_s[f] = st.lead[b0 + f, 0], st.lead[b0 + f, 1]
        if lv[b0 + f, 0] == L.phi[f]:
            L.c[f], L.s[f] = lv[b0 + f, 1], lv[b0 + f, 2]
        else:
            L.c[f], L.s[f] = math.cos(ps.k * L.phi[f]), math.sin(ps.k * L.phi[f])
    g_on = False  # G holds the last substep's lumped disturbances
    for sub in range(n_sub):
        spinning = _disturbances(sub > 0, R, sc.h, DCV, DCW, AMP, ph, o, RT, D, rows.omega)
        fast_sub = fast and spinning == 0  # v', omega' do not depend on the state
        if fast_sub:
            _lumped_rows(R, hk, pr, D, G, g_on)  # G = sigma of (5)-(6)
        g_on = fast_sub
        if lc.adaptive:  # the pinned robots' stage states enter (27) through P
            for j in range(8):
                P[j][:] = 0.0
            for i in range(N):
                if cw[i] == 0.0:
                    continue
                if fast_sub:
                    _pinned_fast(i * F, F, cw[i], hk, loop, rows, (FV, FW), G, P)
                else:
                    _pinned(i * F, F, cw[i], hk, loop, rows, pr, D, P)
        if fast_sub:
            _robots_fast(R, hk, loop, rows, (FV, FW), G)
        else:
            _robots(R, hk, loop, rows, pr, D, TV, TW)
        _leaders(F, sc, lc, ps, L, P)
    for i in range(N):
        for f in range(F):
            r = i * F + f
            b = b0 + f
            out.s[b, i, 0], out.s[b, i, 1], out.s[b, i, 2] = rows.x[r], rows.y[r], rows.theta[r]
            out.s[b, i, 3], out.s[b, i, 4] = rows.v[r], rows.omega[r]
            HK[r] = rows.theta[r]
            if sc.loop.velocity:
                out.tau[b, i, 0], out.tau[b, i, 1] = TV[r] / n_sub, TW[r] / n_sub
            else:
                out.tau[b, i, 0], out.tau[b, i, 1] = pr.u_v[r], pr.u_omega[r]
    for f in range(F):
        out.lead[b0 + f, 0], out.lead[b0 + f, 1] = L.phi[f], L.omega_s[f]
        lv[b0 + f, 0], lv[b0 + f, 1], lv[b0 + f, 2] = L.phi[f], L.c[f], L.s[f]


@jit
def _disturbances(shift, R, h, DCV, DCW, AMP, ph, o, RT, D, W):
    """A substep's disturbances ``D``: with ``shift`` its start ``D[0:2]`` is the last substep's end
    ``D[4:6]``; ``D[2:6]`` at its midpoint and end (constant terms ``DCV, DCW``, the sinusoids' amplitudes
    ``AMP``, phases ``ph`` (the :class:`Carried` rows ``o..o+R``) and half-step rotations ``RT``), each
    sinusoid's phase advanced by ``w h / 2`` twice (:func:`~fftenv.disturbances.advance`). Returns how many
    robots spin with ``|omega| h`` (``W`` the rows' ``omega``) above :data:`TRIG_ABOVE` (or NaN): a count, which
    LLVM vectorizes (a max is not); in the same pass as the shift, so one loop fewer a substep."""
    spinning = 0
    for r in range(R):
        if shift:
            D[0, r], D[1, r] = D[4, r], D[5, r]
        D[2, r], D[4, r] = DCV[r], DCV[r]
        D[3, r], D[5, r] = DCW[r], DCW[r]
        spinning += not abs(W[r]) * h <= TRIG_ABOVE
    K = AMP.shape[1]
    for ch in range(2):
        for q in range(K):
            j = 2 * (ch * K + q)
            Pn, Pc, Rc, Rs, A = ph[j, o:o + R], ph[j + 1, o:o + R], RT[ch, q, 0], RT[ch, q, 1], AMP[ch, q]
            Dm, De = D[2 + ch], D[4 + ch]
            for r in range(R):
                s1, c1 = advance(Pn[r], Pc[r], Rc[r], Rs[r])
                s2, c2 = advance(s1, c1, Rc[r], Rs[r])
                Pn[r], Pc[r] = s2, c2
                Dm[r] += A[r] * s1
                De[r] += A[r] * s2
    return spinning


@jit
def _lumped_rows(R, hk, pr, D, G, carried):
    """``G``: the lumped disturbances (5)-(6) of ``D`` at the three times (no damping: ``v`` drops out). With
    ``carried`` (``G`` is the last substep's), the start's are its end's: the same numbers, as ``D[0:2]`` is."""
    IM, II = pr.inv_m, pr.inv_I
    one, zero = hk.one, hk.zero
    D0, D1, D2, D3, D4, D5 = D[0], D[1], D[2], D[3], D[4], D[5]
    G0, G1, G2, G3, G4, G5 = G[0], G[1], G[2], G[3], G[4], G[5]
    for r in range(R):
        p = RobotConsts(one, one, IM[r], II[r], zero, zero)
        if carried:
            G0[r], G1[r] = G4[r], G5[r]
        else:
            G0[r], G1[r] = lumped(zero, zero, D0[r], D1[r], p)
        G2[r], G3[r] = lumped(zero, zero, D2[r], D3[r], p)
        G4[r], G5[r] = lumped(zero, zero, D4[r], D5[r], p)


@jit
def _robots_fast(R, hk, loop, rows, held, G):
    """:func:`_substep` of rows ``0..R`` in torque mode without damping, where (2) reads
    ``v' = a1 tau_v + sigma_v`` with both terms known: ``plant`` with ``a1 = 1, tau = a1 tau`` (``held``)
    and ``1/m = 1, d = sigma`` (the rows of ``G``). Few arrays and no branch, so LLVM vectorizes the loop
    (over plain arrays: the rows are unpacked first)."""
    X, Y, TH, C, S, V, W = rows
    G0, G1, G2, G3, G4, G5 = G[0], G[1], G[2], G[3], G[4], G[5]
    FV, FW = held
    unit = RobotConsts(hk.one, hk.one, hk.one, hk.one, hk.zero, hk.zero)
    for r in range(R):
        new = _substep(hk, loop, FV[r], FW[r], unit, RobotState(X[r], Y[r], TH[r], C[r], S[r], V[r], W[r]),
                       Forces(G0[r], G1[r], G2[r], G3[r], G4[r], G5[r]), False)[0]
        X[r], Y[r], TH[r], C[r], S[r], V[r], W[r] = new


@jit
def _robots(R, hk, loop, rows, pr, D, TV, TW):
    """:func:`_substep` of rows ``0..R``, every mode (velocity loop, damping, fast spin); ``TV, TW`` sum
    the torques applied."""
    X, Y, TH, C, S, V, W = rows
    UV, UW, A1, A2, IM, II, CV, CO = pr
    for r in range(R):
        new, _, tv, tw = _substep(hk, loop, UV[r], UW[r], RobotConsts(A1[r], A2[r], IM[r], II[r], CV[r], CO[r]),
                                  RobotState(X[r], Y[r], TH[r], C[r], S[r], V[r], W[r]),
                                  Forces(D[0, r], D[1, r], D[2, r], D[3, r], D[4, r], D[5, r]),
                                  abs(W[r]) * hk.h > TRIG_ABOVE)
        X[r], Y[r], TH[r], C[r], S[r], V[r], W[r] = new
        TV[r] += tv
        TW[r] += tw


@jit
def _pinned_fast(o, F, cwi, hk, loop, rows, held, G, P):
    """:func:`_pinned` in torque mode without damping, as :func:`_robots_fast` calls :func:`_substep`."""
    X, Y, TH, C, S, V, W = rows
    G0, G1, G2, G3, G4, G5 = G[0], G[1], G[2], G[3], G[4], G[5]
    FV, FW = held
    P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y = P
    unit = RobotConsts(hk.one, hk.one, hk.one, hk.one, hk.zero, hk.zero)
    for f in range(F):
        r = o + f
        x2, y2, x3, y3, x4, y4 = _substep(hk, loop, FV[r], FW[r], unit, RobotState(X[r], Y[r], TH[r], C[r], S[r], V[r], W[r]),
                                          Forces(G0[r], G1[r], G2[r], G3[r], G4[r], G5[r]), False)[1]
        P1X[f] += cwi * X[r]
        P1Y[f] += cwi * Y[r]
        P2X[f] += cwi * x2
        P2Y[f] += cwi * y2
        P3X[f] += cwi * x3
        P3Y[f] += cwi * y3
        P4X[f] += cwi * x4
        P4Y[f] += cwi * y4


@jit
def _pinned(o, F, cwi, hk, loop, rows, pr, D, P):
    """Add the stage positions of rows ``o..o+F`` (one pinned robot of each formation), weighted by
    ``cwi``, to the :class:`StageSums` ``P``: the same :func:`_substep` as the robots' (its new state unused here)."""
    X, Y, TH, C, S, V, W = rows
    UV, UW, A1, A2, IM, II, CV, CO = pr
    for f in range(F):
        r = o + f
        x2, y2, x3, y3, x4, y4 = _substep(hk, loop, UV[r], UW[r], RobotConsts(A1[r], A2[r], IM[r], II[r], CV[r], CO[r]),
                                          RobotState(X[r], Y[r], TH[r], C[r], S[r], V[r], W[r]),
                                          Forces(D[0, r], D[1, r], D[2, r], D[3, r], D[4, r], D[5, r]),
                                          abs(W[r]) * hk.h > TRIG_ABOVE)[1]
        P.x1[f] += cwi * X[r]
        P.y1[f] += cwi * Y[r]
        P.x2[f] += cwi * x2
        P.y2[f] += cwi * y2
        P.x3[f] += cwi * x3
        P.y3[f] += cwi * y3
        P.x4[f] += cwi * x4
        P.y4[f] += cwi * y4


@jit
def control_step(step, coeffs, consts, carried, out):
    """One control step of every formation. Each argument is a tuple in the order of a NamedTuple
    (plain tuples type fastest at a call from Python): ``step`` :class:`StepState` ``(s, lead, t0, u)``,
    ``coeffs`` :class:`Coefficients` ``(c, A, w, phi, rot)``, ``consts`` :class:`Constants`
    ``(pr, cw, sc, lc, ps, hc)``, ``carried`` :class:`Carried` ``(hv, lv, ph, ph_t)`` and ``out``
    :class:`StepOut` ``(s, lead, tau)``, written.

    The carried unit vectors are read and written in place; each is used only where its key
    (``theta``, ``phi``, ``ph_t``) equals the state's (``s[..., 2]``, ``lead[:, 0]``, ``t0``); a NaN key
    means: rebuild it by ``cos``/``sin``."""
    st, co, kc, cv, o = StepState(*step), Coefficients(*coeffs), Constants(*consts), Carried(*carried), StepOut(*out)
    B = st.s.shape[0]
    for c in range((B + CHUNK - 1) // CHUNK):
        _chunk(c * CHUNK, min(B, (c + 1) * CHUNK), st, co, kc, cv, o)


@jit(parallel=True)
def control_step_parallel(step, coeffs, consts, carried, out):
    """:func:`control_step` with the chunks on numba's threads (the same chunks: the same numbers). numba's
    parallel loop takes no tuple from outside: the arrays are unpacked and the tuples built in the loop."""
    s, lead, t0, u = step
    dc, dA, dw, dphi, rot = coeffs
    pr, cw, sc, lc, ps, hc = consts
    hv, lv, ph, ph_t = carried
    s_out, lead_out, tau_out = out
    B = s.shape[0]
    n = (B + CHUNK - 1) // CHUNK
    for c in prange(n):
        _chunk(c * CHUNK, min(B, (c + 1) * CHUNK), StepState(s, lead, t0, u), Coefficients(dc, dA, dw, dphi, rot),
               Constants(pr, cw, sc, lc, ps, hc), Carried(hv, lv, ph, ph_t), StepOut(s_out, lead_out, tau_out))


class KernelConsts:
    """Per-config constants of the integrator, computed once: :class:`IntegratorConsts`,
    :class:`~fftenv.leader.LeaderConsts`, :class:`~fftenv.paths.PathSpec`, ``cw (N,)``, the robot
    records ``rob (B, N)`` (:data:`fftenv.dynamics.ROBOT_DTYPE`; per formation under domain
    randomization, see :meth:`set_robot`) and the same as the integrator's rows ``pr`` (:class:`Constants`);
    ``rows (B, N)`` is :func:`chunk_rows`."""

    def __init__(self, cfg, p, H, pin, p_d, batch_size=1):
        lim = cfg.tau_max if cfg.tau_max is not None else (np.inf, np.inf)
        cw, cq, pp = leader_coupling(H, pin, p_d)
        self.cw = np.ascontiguousarray(cw, dtype=float)
        loop = InnerLoop(cfg.action_mode == "velocity", float(cfg.inner_loop_gain), float(lim[0]), float(lim[1]))
        self.consts = IntegratorConsts(float(cfg.physics_dt), int(cfg.n_substeps), loop,
                                       LeaderCoupling(float(cq[0]), float(cq[1]), float(pp)))
        # as one-record arrays: numba types those at a call in a third of a NamedTuple's time
        self.sc, self.lc, self.ps = (as_record(x) for x in (self.consts, cfg.leader.consts(), cfg.path.spec()))
        h = float(cfg.physics_dt)
        self.hc = np.array(StepConsts(h, 0.5 * h, h / 6.0, 2.0, 1.0, 0.0, loop.k_inner, loop.lim_v, loop.lim_omega),
                           dtype=cfg.precision)
        self.rob = robot_records({k: np.broadcast_to(v, (int(batch_size), cfg.n_robots)) for k, v in p.items()})
        if not self.rob.flags.c_contiguous:
            self.rob = np.ascontiguousarray(self.rob).view(type(self.rob))
        self.rows = chunk_rows(int(batch_size), cfg.n_robots)
        self.pr = np.empty((len(RobotConsts._fields), self.rows.size), dtype=cfg.precision)
        self._pack(slice(None))

    def _pack(self, index):
        """The integrator's rows ``pr`` of the records of formations ``index``."""
        rec, rows = self.rob[index], self.rows[index]
        for j, name in enumerate(RobotConsts._fields):
            self.pr[j, rows] = rec[name]

    def arrays(self) -> tuple:
        """The :class:`Constants` argument of :func:`control_step`, as a plain tuple."""
        return (self.pr, self.cw, self.sc, self.lc, self.ps, self.hc)

    def set_robot(self, p, index=slice(None)):
        """Write the per-robot parameters ``p`` (arrays ``(N,)`` or ``(len(index), N)``, keys of
        :meth:`RobotParams.arrays`) into the formations ``index``."""
        self.rob[index] = robot_records(p)
        self._pack(index)
