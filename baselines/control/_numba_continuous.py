"""The compiled fixed-step RK4 of the continuous closed loop (numba); see
:mod:`baselines.control.continuous` for the system and its NumPy reference :class:`ClosedLoop`. Import
fails without numba, and :func:`baselines.control.continuous.simulate_continuous` falls back to NumPy.

One call integrates B formations over all steps: formations are independent, so each is
integrated on its own (outer loop), its state in one ``(M,)`` array. The right-hand side
:func:`rhs` is the NumPy path's scalar by scalar, in its order and without ``fastmath``;
differences are rounding only (matrix products and sums may associate differently), about 1e-15
per step (``tests/control/test_continuous.py`` asserts 1e-12 over 0.5 s).

Packed arguments: ``fpar`` (``F_*`` below), ``ipar`` (``I_*``), ``rob (N, 12)``: plant ``m, I,
r, R, c_v, c_omega``, the controller's ``a1, a2``, ``a_i0, s_i``, offsets ``p_id``; ``H (N, N)``;
``slots (N, K)``, ``wts (N, K)`` the in-neighbour table and weights; the disturbance
coefficients ``dc (B, N, 2)``, ``dA, dw, dphi (B, N, 2, K)``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

# the controller's compiled scalar pieces (sig, angle wrap, ESO injections) and observer codes
from baselines.control._numba_controller import FFTESO, FTESO, LESO, _inject, _sig, _wrap

_OBS_CODE = {"fftESO": FFTESO, "ftESO": FTESO, "lESO": LESO}

(F_ALPHA, F_E2, F_E3, F_B1, F_B2, F_B3, F_G1, F_G2, F_G3, F_KP, F_BP, F_KV, F_BV, F_KT, F_BT, F_KW, F_BW,
 F_VEPS, F_R, F_TK1, F_TK2, F_TA1, F_TA2, F_VS, F_RHO1, F_RHO2, F_BS, F_TMV, F_TMW, F_PK, F_PP) = range(31)
N_FPAR = F_PP + 8  # path params (8)
I_OBS, I_ADAPT, I_PATH, I_LIM = range(4)


@njit(cache=True, inline="always")
def _path(code, k, fp, phi):
    """``(p_x, p_y, t_x, t_y)`` of a built-in path (codes and params of ``fftenv.kernels.path_spec``)."""
    o = F_PP
    if code == 1:  # paper: R [sin, cos](k phi)
        a = k * phi
        R = fp[o]
        Rk = R * k
        return R * math.sin(a), R * math.cos(a), Rk * math.cos(a), Rk * (-math.sin(a))
    if code == 2:  # circle: c + R [cos, sin](k phi)
        a = k * phi
        R = fp[o]
        Rk = R * k
        return fp[o + 1] + R * math.cos(a), fp[o + 2] + R * math.sin(a), Rk * (-math.sin(a)), Rk * math.cos(a)
    if code == 3:  # figure eight: c + a [s, s cos](k phi)
        u = k * phi
        a = fp[o]
        s = math.sin(u)
        ak = a * k
        return fp[o + 1] + a * s, fp[o + 2] + a * (s * math.cos(u)), ak * math.cos(u), ak * math.cos(2.0 * u)
    if code == 4:  # sine: start + [speed phi, amp sin(k phi)]
        return (fp[o + 2] + fp[o] * phi, fp[o + 3] + fp[o + 1] * math.sin(k * phi), fp[o],
                fp[o + 1] * k * math.cos(k * phi))
    # line: start + phi dir
    return fp[o] + phi * fp[o + 2], fp[o + 1] + phi * fp[o + 3], fp[o + 2], fp[o + 3]


@njit(cache=True, inline="always")
def _formation_errors(y, N, H, rob, px, py, tx, ty, ex, ey):
    """(22) ``e = H (p - p_d) - a_i0 p_r`` into ``ex, ey``; returns the coupling
    ``sum_i a_i0 (dp_r/dphi)^T e_i`` of (27)."""
    coup = 0.0
    for i in range(N):
        sx = 0.0
        sy = 0.0
        for j in range(N):
            sx += H[i, j] * (y[5 * j] - rob[j, 10])
            sy += H[i, j] * (y[5 * j + 1] - rob[j, 11])
        pin = rob[i, 8]
        ex[i] = sx - pin * px
        ey[i] = sy - pin * py
        coup += pin * (ex[i] * tx + ey[i] * ty)
    return coup


@njit(cache=True, inline="always")
def _neighbour_sum(y, oE, N, i, K, slots, wts):
    """(24): ``sum_j a_ij v-hat_j [cos, sin](theta-hat_j)`` of robot i."""
    nx = 0.0
    ny = 0.0
    for k in range(K):
        j = slots[i, k]
        w = wts[i, k]
        vj = y[oE + 4 * N + j] * (1.0 if w > 0 else 0.0)
        thj = y[oE + j]
        wv = w * vj
        nx += wv * math.cos(thj)
        ny += wv * math.sin(thj)
    return nx, ny


@njit(cache=True, inline="always")
def _disturbance(t, b, i, KD, dc, dA, dw, dph):
    """Robot i's disturbances ``d = c + sum_k A sin(w t + phi)`` of both channels."""
    dv = 0.0
    dom = 0.0
    for k in range(KD):
        dv += dA[b, i, 0, k] * math.sin(dw[b, i, 0, k] * t + dph[b, i, 0, k])
        dom += dA[b, i, 1, k] * math.sin(dw[b, i, 1, k] * t + dph[b, i, 1, k])
    dv += dc[b, i, 0]
    dom += dc[b, i, 1]
    return dv, dom


@njit(cache=True, inline="always")
def _td_rates(out, oT, N, i, z1v, z2v, z1t, z2t, z1w, z2w, v_id, th_id, om_id, R, fp):
    """Remark 2 for robot i's three differentiators: ``z1' = z2``,
    ``z2' = -R^2 (k1 sig^a1(z1 - u) + k2 sig^a2(z2 / R))``."""
    nRR = -R * R
    tk1, tk2, ta1, ta2 = fp[F_TK1], fp[F_TK2], fp[F_TA1], fp[F_TA2]
    out[oT + i] = z2v
    out[oT + N + i] = nRR * (tk1 * _sig(z1v - v_id, ta1) + tk2 * _sig(z2v / R, ta2))
    out[oT + 2 * N + i] = z2t
    out[oT + 3 * N + i] = nRR * (tk1 * _sig(z1t - th_id, ta1) + tk2 * _sig(z2t / R, ta2))
    out[oT + 4 * N + i] = z2w
    out[oT + 5 * N + i] = nRR * (tk1 * _sig(z1w - om_id, ta1) + tk2 * _sig(z2w / R, ta2))


@njit(cache=True)
def rhs(t, y, b, N, fp, ip, rob, H, slots, wts, dc, dA, dw, dph, ex, ey, out):
    """``out = y'`` of formation ``b`` at time ``t`` (``ex, ey (N,)``: scratch for (22))."""
    K = slots.shape[1]
    KD = dA.shape[3]
    oL, oE, oT = 5 * N, 5 * N + 2, 11 * N + 2
    code = ip[I_OBS]
    alpha, e2, e3 = fp[F_ALPHA], fp[F_E2], fp[F_E3]
    b1, b2, b3, ga1, ga2, ga3 = fp[F_B1], fp[F_B2], fp[F_B3], fp[F_G1], fp[F_G2], fp[F_G3]
    R = fp[F_R]
    v_s = fp[F_VS]
    phi, om_s = y[oL], y[oL + 1]
    px, py, tx, ty = _path(ip[I_PATH], fp[F_PK], fp, phi)
    coup = _formation_errors(y, N, H, rob, px, py, tx, ty, ex, ey)
    out[oL] = v_s - om_s  # phi-dot = v_s - omega_s
    if ip[I_ADAPT] != 0:
        out[oL + 1] = -fp[F_RHO1] * (_sig(om_s, fp[F_BS]) + fp[F_RHO2] * coup)  # (27)
    else:
        out[oL + 1] = 0.0
    for i in range(N):
        x, yy, th, v, om = y[5 * i], y[5 * i + 1], y[5 * i + 2], y[5 * i + 3], y[5 * i + 4]
        th_h, om_h, sw_h = y[oE + i], y[oE + N + i], y[oE + 2 * N + i]
        q_h, v_h, sv_h = y[oE + 3 * N + i], y[oE + 4 * N + i], y[oE + 5 * N + i]
        z1v, z2v, z1t = y[oT + i], y[oT + N + i], y[oT + 2 * N + i]
        z2t, z1w, z2w = y[oT + 3 * N + i], y[oT + 4 * N + i], y[oT + 5 * N + i]
        c, s = math.cos(th), math.sin(th)
        # (7), (15): errors and injections
        et = th_h - th
        g1t, g2t, g3t = _inject(code, et, alpha, e2, e3)
        eq = q_h - (x * c + yy * s)
        g1q, g2q, g3q = _inject(code, eq, alpha, e2, e3)
        lever = -x * s + yy * c
        nx, ny = _neighbour_sum(y, oE, N, i, K, slots, wts)
        pin, s_i = rob[i, 8], rob[i, 9]
        nkp, bp = -fp[F_KP], fp[F_BP]
        vtx = (nkp * _sig(ex[i], bp) + nx + pin * (pin * (v_s * tx))) / s_i
        vty = (nkp * _sig(ey[i], bp) + ny + pin * (pin * (v_s * ty))) / s_i
        v_id = math.hypot(vtx, vty)  # (26)
        th_id = z1t + _wrap(math.atan2(vty, vtx) - z1t)  # (25), unwrapped against z1
        if v_id < fp[F_VEPS]:
            th_id = z1t
        a1, a2 = rob[i, 6], rob[i, 7]
        e_v = v_h - v_id  # (28)
        tau_v = (-fp[F_KV] * _sig(e_v, fp[F_BV]) + ga2 * g2q - sv_h + z2v) / a1  # (30)
        e_th = th_h - th_id  # (31)
        om_id = -fp[F_KT] * _sig(e_th, fp[F_BT]) + b1 * g1t + z2t  # (33)
        tau_w = (-fp[F_KW] * _sig(om_h - om_id, fp[F_BW]) + b2 * g2t - sw_h + z2w - e_th) / a2  # (35)
        if ip[I_LIM] != 0:
            tau_v = min(max(tau_v, -fp[F_TMV]), fp[F_TMV])
            tau_w = min(max(tau_w, -fp[F_TMW]), fp[F_TMW])
        dv, dom = _disturbance(t, b, i, KD, dc, dA, dw, dph)
        m, I, r, Rr = rob[i, 0], rob[i, 1], rob[i, 2], rob[i, 3]
        out[5 * i] = v * c  # (1)
        out[5 * i + 1] = v * s
        out[5 * i + 2] = om
        out[5 * i + 3] = (-rob[i, 4] * v + 0.5 * r * tau_v + dv) / m  # (2)
        out[5 * i + 4] = (-rob[i, 5] * om + r / (2.0 * Rr) * tau_w + dom) / I
        out[oE + i] = -b1 * g1t + om_h  # (7)
        out[oE + N + i] = -b2 * g2t + sw_h + a2 * tau_w
        out[oE + 2 * N + i] = -b3 * g3t
        out[oE + 3 * N + i] = -ga1 * g1q + v_h + om_h * lever  # (15)
        out[oE + 4 * N + i] = -ga2 * g2q + sv_h + a1 * tau_v
        out[oE + 5 * N + i] = -ga3 * g3q
        _td_rates(out, oT, N, i, z1v, z2v, z1t, z2t, z1w, z2w, v_id, th_id, om_id, R, fp)


@njit(cache=True)
def integrate(y0, t0, h, n_steps, every, fp, ip, rob, H, slots, wts, dc, dA, dw, dph, rec):
    """The classical RK4 of every formation of ``y0 (B, M)``; writes the states at steps
    ``0, every, 2 every, ..., n_steps`` into ``rec (n_rec, B, M)``."""
    B, M = y0.shape
    N = rob.shape[0]
    y = np.empty(M)
    yt = np.empty(M)
    k1 = np.empty(M)
    k2 = np.empty(M)
    k3 = np.empty(M)
    k4 = np.empty(M)
    ex = np.empty(N)
    ey = np.empty(N)
    hh = 0.5 * h
    h6 = h / 6.0
    for b in range(B):
        for m in range(M):
            y[m] = y0[b, m]
            rec[0, b, m] = y[m]
        r = 1
        for n in range(n_steps):
            t = t0 + n * h
            rhs(t, y, b, N, fp, ip, rob, H, slots, wts, dc, dA, dw, dph, ex, ey, k1)
            for m in range(M):
                yt[m] = y[m] + hh * k1[m]
            rhs(t + hh, yt, b, N, fp, ip, rob, H, slots, wts, dc, dA, dw, dph, ex, ey, k2)
            for m in range(M):
                yt[m] = y[m] + hh * k2[m]
            rhs(t + hh, yt, b, N, fp, ip, rob, H, slots, wts, dc, dA, dw, dph, ex, ey, k3)
            for m in range(M):
                yt[m] = y[m] + h * k3[m]
            rhs(t + h, yt, b, N, fp, ip, rob, H, slots, wts, dc, dA, dw, dph, ex, ey, k4)
            for m in range(M):
                y[m] = y[m] + h6 * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m])
            if (n + 1) % every == 0 or n + 1 == n_steps:
                for m in range(M):
                    rec[r, b, m] = y[m]
                r += 1


def pack(f, spec):
    """The packed constants of :func:`rhs` for the :class:`~baselines.control.continuous.ClosedLoop` ``f``
    and the path spec ``(code, k, params)`` of ``fftenv.kernels.path_spec``."""
    cfg, g = f.cfg, f.g
    og, cg, td, lp = g.observer, g.control, g.td, cfg.leader
    code, pk, prm = spec
    tm = f.tau_max if f.tau_max is not None else np.array([np.inf, np.inf])
    fp = np.zeros(N_FPAR)
    fp[:F_PP] = (og.alpha, 2.0 * og.alpha - 1.0, 3.0 * og.alpha - 2.0, og.b1, og.b2, og.b3, og.gamma1, og.gamma2,
                 og.gamma3, cg.k_p, cg.beta_p, cg.k_v, cg.beta_v, cg.k_theta, cg.beta_theta, cg.k_omega, cg.beta_omega,
                 g.v_eps, td.R, td.k1, td.k2, td.a1, td.a2, lp.v_s, lp.rho1, lp.rho2, lp.beta_s, tm[0], tm[1], pk)
    fp[F_PP:] = prm
    ip = np.array([_OBS_CODE[f.obs], lp.mode == "adaptive", code, f.tau_max is not None], dtype=np.int64)
    p = f.p
    rob = np.stack((p["m"], p["I"], p["r"], p["R"], p["c_v"], p["c_omega"], f.a1, f.a2, f.pin, f.s_i,
                    cfg.formation[:, 0], cfg.formation[:, 1]), axis=-1)
    d = f.dist
    c = np.ascontiguousarray
    return (c(fp), ip, c(rob, dtype=float), c(f.H, dtype=float), c(f.slots, dtype=np.int64), c(f.w, dtype=float),
            c(d.c, dtype=float), c(d.A, dtype=float), c(d.w, dtype=float), c(d.phi, dtype=float))


def run(f, spec, y0, t0, h, n_steps, every):
    """Integrate ``y0 (B, M)``; returns the recorded states ``(n_rec, B, M)``."""
    y0 = np.ascontiguousarray(y0, dtype=float)
    n_rec = 1 + (n_steps + every - 1) // every
    rec = np.empty((n_rec, y0.shape[0], y0.shape[1]))
    integrate(y0, float(t0), float(h), int(n_steps), int(every), *pack(f, spec), rec)
    return rec


@njit(cache=True)
def rhs_all(t, y, fp, ip, rob, H, slots, wts, dc, dA, dw, dph, out):
    """``out = y'`` for every formation of ``y (B, M)`` at time ``t``."""
    N = rob.shape[0]
    ex = np.empty(N)
    ey = np.empty(N)
    for b in range(y.shape[0]):
        rhs(t, y[b], b, N, fp, ip, rob, H, slots, wts, dc, dA, dw, dph, ex, ey, out[b])


def make_rhs(f, spec):
    """The compiled ``f.rhs`` as a ``solve_ivp`` function of flat ``(B * M,)`` states (used for
    tight reference solutions, where the NumPy right-hand side would dominate the run time)."""
    consts = pack(f, spec)
    M = f.M

    def fun(t, y):
        y = np.ascontiguousarray(y, dtype=float).reshape(-1, M)
        out = np.empty_like(y)
        rhs_all(float(t), y, *consts, out)
        return out.ravel()

    return fun
