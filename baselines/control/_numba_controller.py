"""The compiled control step of :class:`baselines.control.controller.PaperController` (numba); import
fails without numba, and the controller falls back to its NumPy path, which is the reference.

One call does what :meth:`PaperController._act_numpy` does after the (re-)initialisation of
the observers: unwrap the measured heading, the injections of the observer (7), (15), the
tracking differentiators' derivative estimates, the neighbour sum of (24) from the messages,
guidance (24)-(26) (optionally speed-limited, B20; unwrapped ``theta_id``, held below ``v_eps``), the laws (30), (33), (35),
the torque clip, and the forward-Euler advance of both ESO channels and the three
differentiators. Loops run over formations and robots, without ``fastmath`` (no fused
multiply-adds, no reassociation); the neighbour sums add the slots in order. The two paths agree
to rounding, not bit for bit (NumPy's SIMD functions and its pairwise sums differ in the last
bits): ``tests/control/test_controller_backends.py`` holds them within 16x the NumPy path's own 1-ulp
sensitivity.

Messages. With an ideal :class:`~fftenv.messages.Mailbox` (``route = 1``) the kernel
routes ``(v-hat_j, theta-hat_j)`` itself over the mailbox's ``slots``, ``mask`` and
``weights``. For any other mailbox (``route = 0``, e.g. :class:`fftenv.messages.LinkMailbox`
with delays and dropouts) the controller calls its ``deliver`` in Python and passes the inbox.

Packed arguments (few arguments keep numba's call overhead low):
``fpar``: the gains (see ``F_*`` below); ``rob (N, 4)``: ``a_i0, s_i, a1, a2``;
``ipar``: observation offsets of ``x, y, theta, e_p, leader_ff``, the observer code, ``route``
and whether the torques are clipped (see ``I_*``).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# observer codes
FFTESO, FTESO, LESO = 0, 1, 2

# fpar layout
(F_ALPHA, F_E2, F_E3, F_B1, F_B2, F_B3, F_G1, F_G2, F_G3, F_KP, F_BP, F_KV, F_BV, F_KT, F_BT, F_KW, F_BW,
 F_VEPS, F_NRR, F_R, F_TK1, F_TK2, F_TA1, F_TA2, F_DT, F_TMV, F_TMW, F_VMAX, F_WMAX) = range(29)
N_FPAR = 29
# ipar layout
I_X, I_Y, I_TH, I_EP, I_FF, I_OBS, I_ROUTE, I_LIM = range(8)
N_IPAR = 8

# rec (B, N, N_REC) layout: the controller's record of one call
R_VT, R_NBR, R_VID, R_THID, R_OMID, R_DV, R_DTH, R_DOM, R_EV, R_ETH, R_EOM, R_TAU_RAW, R_TAU = (
    0, 2, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 15)
R_INJ = 17  # e_theta, g1_theta, g2_theta, g3_theta, e_q, g1_q, g2_q, g3_q (the observer's own)
N_REC = 25

_TWO_PI = 2.0 * np.pi
_PI = np.pi


@njit(cache=True, inline="always")
def _sig(x, a):
    """``sign(x) |x|^a`` as NumPy computes it (``x ** 0.5`` is ``sqrt`` there)."""
    r = math.sqrt(abs(x)) if a == 0.5 else abs(x) ** a
    if x > 0.0:
        return r
    if x < 0.0:
        return -r
    return x * r  # +-0 or NaN, like np.sign(x) * r


@njit(cache=True, inline="always")
def _wrap(d):
    return (d + _PI) % _TWO_PI - _PI


@njit(cache=True, inline="always")
def _inject(code, e, alpha, e2, e3):
    """``(g1, g2, g3)`` of :func:`baselines.control.observers.injections`."""
    if code == FFTESO:
        s_a = _sig(e, alpha)
        g1 = s_a + e
        g2 = _sig(e, e2) + 2.0 * s_a + e
        return g1, g2, g2
    if code == FTESO:
        return _sig(e, alpha), _sig(e, e2), _sig(e, e3)
    return e, e, e


@njit(cache=True, inline="always")
def _unwrapped(th_w, new, thp, b, i):
    """The measured heading unwrapped against the previous one, and the previous ``theta_id``
    (both the measurement itself for a fresh formation: (25)'s branch nearest theta_i(0))."""
    if new:
        return th_w, th_w
    tp = thp[0, b, i]
    return tp + _wrap(th_w - tp), thp[1, b, i]


@njit(cache=True, inline="always")
def _speed_law(v_h, v_id, sv_h, g2q, d_v, a1, nkv, bv, ga2):
    """(28), (30): ``(e_v, tau_v)``."""
    e_v = v_h - v_id
    return e_v, (nkv * _sig(e_v, bv) + ga2 * g2q - sv_h + d_v) / a1


@njit(cache=True, inline="always")
def _heading_law(th_h, th_id, om_h, sw_h, g1t, g2t, d_th, d_om, a2, nkt, bt, b1, nkw, bw, b2, wmax):
    """(31), (33), (35) with the B20 limit ``|omega_id| <= omega_max``: ``(e_theta, omega_id,
    e_omega, tau_omega)``."""
    e_th = th_h - th_id
    om_id = nkt * _sig(e_th, bt) + b1 * g1t + d_th
    if om_id > wmax:  # B20: |omega_id| <= omega_max (inf: off)
        om_id = wmax
    elif om_id < -wmax:
        om_id = -wmax
    e_om = om_h - om_id
    return e_th, om_id, e_om, (nkw * _sig(e_om, bw) + b2 * g2t - sw_h + d_om - e_th) / a2


@njit(cache=True, inline="always")
def _neighbour_sum(z, b, i, K, route, slots, mask, in_v, in_th, wts, wb, tx, ty):
    """(24): ``sum_j a_ij v-hat_j [cos, sin](theta-hat_j)`` over robot i's inbox (routed along
    ``slots`` when ``route``, else the given ``in_v, in_th``); ``tx, ty`` are scratch."""
    for k in range(K):
        if route != 0:
            j = slots[i, k]
            m = mask[i, k]
            vj = z[1, 1, b, j] * m
            thj = z[0, 0, b, j] * m
        else:
            vj = in_v[b, i, k]
            thj = in_th[b, i, k]
        wv = wts[wb, i, k] * vj
        tx[k] = wv * math.cos(thj)
        ty[k] = wv * math.sin(thj)
    nx, ny = 0.0, 0.0  # the slots in order
    for k in range(K):
        nx += tx[k]
        ny += ty[k]
    return nx, ny


@njit(cache=True, inline="always")
def _guidance(ep_x, ep_y, ff_x, ff_y, nx, ny, a_i0, s_i, nkp, bp, vmax, v_eps, thid_prev):
    """(24)-(26) with the B20 command saturation: ``(vartheta_id x, y, v_id, theta_id)``."""
    vtx = (nkp * _sig(ep_x, bp) + nx + a_i0 * ff_x) / s_i
    vty = (nkp * _sig(ep_y, bp) + ny + a_i0 * ff_y) / s_i
    # B20: command saturation ||vartheta_id|| <= v_max (laws.limit_speed; v_max = inf: off)
    nv = math.hypot(vtx, vty)
    if nv > vmax:
        sc = vmax / nv
        vtx, vty = vtx * sc, vty * sc
    # (25)-(26)
    v_id = math.hypot(vtx, vty)
    if nv > vmax:
        v_id = vmax
    raw = math.atan2(vty, vtx)
    th_id = thid_prev + _wrap(raw - thid_prev)
    if v_id < v_eps:
        th_id = thid_prev
    return vtx, vty, v_id, th_id


@njit(cache=True, inline="always")
def _limited(tau_v, tau_w, lim, tmv, tmw):
    """The torques clipped to ``[-tau_max, tau_max]`` when ``lim`` (else unchanged)."""
    if lim == 0:
        return tau_v, tau_w
    tv = tau_v
    if tv < -tmv:
        tv = -tmv
    elif tv > tmv:
        tv = tmv
    tw = tau_w
    if tw < -tmw:
        tw = -tmw
    elif tw > tmw:
        tw = tmw
    return tv, tw


@njit(cache=True, inline="always")
def _advance_differentiators(tdn, tz1, tz2, b, i, new, v_id, th_id, om_id, nRR, R, tk1, tk2, ta1, ta2, dt):
    """One forward-Euler step of the three tracking differentiators of robot i (``z1 = u``,
    ``z2 = 0`` where just initialised) into ``tdn``."""
    for r in range(3):
        u = v_id if r == 0 else (th_id if r == 1 else om_id)
        if new:
            z1, z2 = u, 0.0
        else:
            z1, z2 = tz1[r, b, i], tz2[r, b, i]
        d2 = nRR * (tk1 * _sig(z1 - u, ta1) + tk2 * _sig(z2 / R, ta2))
        tdn[0, r, b, i] = z1 + dt * z2
        tdn[1, r, b, i] = z2 + dt * d2


@njit(cache=True)
def controller_step(obs, z, tz1, tz2, thp, fresh, slots, mask, wts, in_v, in_th, rob, fpar, ipar,
                    zn, tdn, stn, rec, act):
    """One control step of B formations.

    Inputs: ``obs (B, N, D)``; ``z (3, 2, B, N)`` the ESO state (already initialised for the
    ``fresh (B,)`` formations); ``tz1, tz2 (3, B, N)`` the differentiators (ignored for fresh
    formations); ``thp (2, B, N)`` the previous unwrapped heading and ``theta_id`` (ignored for
    fresh formations); ``slots, mask (N, K)``, ``wts (Bw, N, K)`` (Bw = 1 or B); ``in_v, in_th
    (B, N, K)`` the inbox when ``ipar[I_ROUTE] == 0``. Outputs (written): ``zn (3, 2, B, N)``,
    ``tdn (2, 3, B, N)`` (z1, z2 of the differentiators), ``stn (2, B, N)`` (the new ``thp``),
    ``rec (B, N, N_REC)``, ``act (B, N, 2)``.
    """
    B, N = obs.shape[0], obs.shape[1]
    K = wts.shape[2]
    ix, iy, ith, iep, iff = ipar[I_X], ipar[I_Y], ipar[I_TH], ipar[I_EP], ipar[I_FF]
    code, route, lim = ipar[I_OBS], ipar[I_ROUTE], ipar[I_LIM]
    alpha, e2, e3 = fpar[F_ALPHA], fpar[F_E2], fpar[F_E3]
    b1, b2, b3, ga1, ga2, ga3 = fpar[F_B1], fpar[F_B2], fpar[F_B3], fpar[F_G1], fpar[F_G2], fpar[F_G3]
    nb1, nb2, nb3, nga1, nga2, nga3 = -b1, -b2, -b3, -ga1, -ga2, -ga3
    nkp, bp, nkv, bv = -fpar[F_KP], fpar[F_BP], -fpar[F_KV], fpar[F_BV]
    nkt, bt, nkw, bw = -fpar[F_KT], fpar[F_BT], -fpar[F_KW], fpar[F_BW]
    v_eps, nRR, R, tk1, tk2, ta1, ta2 = fpar[F_VEPS], fpar[F_NRR], fpar[F_R], fpar[F_TK1], fpar[F_TK2], fpar[F_TA1], fpar[F_TA2]
    dt, tmv, tmw, vmax, wmax = fpar[F_DT], fpar[F_TMV], fpar[F_TMW], fpar[F_VMAX], fpar[F_WMAX]
    wb_step = 1 if wts.shape[0] > 1 else 0
    tx = np.empty(max(K, 1))
    ty = np.empty(max(K, 1))
    for b in range(B):
        new = fresh[b] != 0
        wb = b * wb_step
        for i in range(N):
            x, y, th_w = obs[b, i, ix], obs[b, i, iy], obs[b, i, ith]
            theta, thid_prev = _unwrapped(th_w, new, thp, b, i)
            stn[0, b, i] = theta
            # (7), (15) at t_k: errors and injections of both channels
            c, s = math.cos(theta), math.sin(theta)
            q = x * c + y * s
            th_h, om_h, sw_h = z[0, 0, b, i], z[1, 0, b, i], z[2, 0, b, i]
            q_h, v_h, sv_h = z[0, 1, b, i], z[1, 1, b, i], z[2, 1, b, i]
            coup = om_h * (y * c - x * s)
            et = th_h - theta
            g1t, g2t, g3t = _inject(code, et, alpha, e2, e3)
            eq = q_h - q
            g1q, g2q, g3q = _inject(code, eq, alpha, e2, e3)
            r1t = nb1 * g1t + om_h + 0.0
            r2t = nb2 * g2t + sw_h + 0.0
            r3t = nb3 * g3t
            r1q = nga1 * g1q + v_h + coup
            r2q = nga2 * g2q + sv_h + 0.0
            r3q = nga3 * g3q
            # derivative estimates of v_id, theta_id, omega_id (0 where just initialised)
            if new:
                d_v, d_th, d_om = tz2[0, b, i] * 0.0, tz2[1, b, i] * 0.0, tz2[2, b, i] * 0.0
            else:
                d_v, d_th, d_om = tz2[0, b, i], tz2[1, b, i], tz2[2, b, i]
            nx, ny = _neighbour_sum(z, b, i, K, route, slots, mask, in_v, in_th, wts, wb, tx, ty)
            a_i0, s_i, a1, a2 = rob[i, 0], rob[i, 1], rob[i, 2], rob[i, 3]
            vtx, vty, v_id, th_id = _guidance(obs[b, i, iep], obs[b, i, iep + 1], obs[b, i, iff], obs[b, i, iff + 1],
                                              nx, ny, a_i0, s_i, nkp, bp, vmax, v_eps, thid_prev)
            stn[1, b, i] = th_id
            e_v, tau_v = _speed_law(v_h, v_id, sv_h, g2q, d_v, a1, nkv, bv, ga2)
            e_th, om_id, e_om, tau_w = _heading_law(th_h, th_id, om_h, sw_h, g1t, g2t, d_th, d_om, a2, nkt, bt, b1,
                                                    nkw, bw, b2, wmax)
            tv, tw = _limited(tau_v, tau_w, lim, tmv, tmw)
            if lim != 0:
                act[b, i, 0], act[b, i, 1] = tv / tmv, tw / tmw
            else:
                act[b, i, 0], act[b, i, 1] = tv, tw
            # the record
            r_ = rec[b, i]
            r_[R_VT], r_[R_VT + 1], r_[R_NBR], r_[R_NBR + 1] = vtx, vty, nx, ny
            r_[R_VID], r_[R_THID], r_[R_OMID] = v_id, th_id, om_id
            r_[R_DV], r_[R_DTH], r_[R_DOM] = d_v, d_th, d_om
            r_[R_EV], r_[R_ETH], r_[R_EOM] = e_v, e_th, e_om
            r_[R_TAU_RAW], r_[R_TAU_RAW + 1], r_[R_TAU], r_[R_TAU + 1] = tau_v, tau_w, tv, tw
            r_[R_INJ], r_[R_INJ + 1], r_[R_INJ + 2], r_[R_INJ + 3] = et, g1t, g2t, g3t
            r_[R_INJ + 4], r_[R_INJ + 5], r_[R_INJ + 6], r_[R_INJ + 7] = eq, g1q, g2q, g3q
            # advance the observers over [t_k, t_k + dt) with the applied torque
            r2t = r2t + a2 * tw
            r2q = r2q + a1 * tv
            zn[0, 0, b, i], zn[1, 0, b, i], zn[2, 0, b, i] = th_h + dt * r1t, om_h + dt * r2t, sw_h + dt * r3t
            zn[0, 1, b, i], zn[1, 1, b, i], zn[2, 1, b, i] = q_h + dt * r1q, v_h + dt * r2q, sv_h + dt * r3q
            # and the differentiators (z1 = u, z2 = 0 where just initialised)
            _advance_differentiators(tdn, tz1, tz2, b, i, new, v_id, th_id, om_id, nRR, R, tk1, tk2, ta1, ta2, dt)
