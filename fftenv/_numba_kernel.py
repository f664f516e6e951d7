"""The compiled control step (numba); see :mod:`fftenv.kernels` for the method and the NumPy
reference it matches. Import fails without numba, and :mod:`fftenv.kernels` falls back.

Two kernels, the same numbers (to ~1e-15):

* :func:`control_step_soa`, the fast path for the common case (torque mode, no damping, at most one
  sinusoid per disturbance channel): the robots of a chunk of formations in 1-D arrays (robot-major),
  a few branch-free loops per substep that LLVM vectorizes (AVX2: 4 robots per instruction; keep
  such loops to a dozen arrays and hoist every parameter out of them, or LLVM's alias checks make it
  give up): each disturbance channel, the pinned robots' sums for (27), the chunk's leaders side by
  side, the robots. A chunk whose angle increments leave the polynomials'
  range is integrated by the general kernel instead. :func:`control_step_soa_parallel` runs the same
  chunks on numba's threads.
* :func:`control_step` (and its threaded twin): every mode; each robot is integrated over the whole
  control step with its state in registers.

The leader of each formation follows from the robots' stage states (see :mod:`fftenv.kernels`).
Tried and measured no faster: the substep loop outside the robot loop (general kernel), scalar
leaders side by side, the leaders' four RK4 stages in four loops (29 ns per leader and substep
against 20 for one loop); chunks of 16 or 32 formations (64 is fastest, 128 no better).

Packed arguments (few arguments keep numba's call overhead low):
``rob (B, N, 7)`` (per formation: domain randomization): ``r/(2m), r/(2IR), 1/m, 1/I, c_v, c_omega, cw``;
``fpar (20,)``: ``k_inner, tau_lim_v, tau_lim_w, h, v_s, rho1, rho2, beta_s, cq_x, cq_y, pp,
k_path, path params (8)``; ``ipar (5,)``: ``n_sub, velocity, adaptive, path code, damped``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

_FM = {"contract"}  # fused multiply-add only: no reassociation, NaN/inf semantics kept
_TINY = 0.00390625  # 2^-8
_SMALL = 0.0625  # |d| below this: cos/sin(d) from Taylor polynomials (remainders below 1e-20)


@njit(cache=True, inline="always", fastmath=_FM)
def _rot(c, s, d):
    """``(cos(a + d), sin(a + d))`` from ``c = cos a, s = sin a`` (angle addition)."""
    ad = abs(d)
    if ad < _TINY:  # the usual case (|omega| h / 2 < 4e-3): shorter polynomials, remainders < 1e-20
        d2 = d * d
        sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0)))
        cd = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0)))
    elif ad < _SMALL:
        d2 = d * d
        sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0) * (1.0 - d2 * (1.0 / 72.0)))))
        cd = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0) * (1.0 - d2 * (1.0 / 90.0)))))
    else:
        sd = math.sin(d)
        cd = math.cos(d)
    return c * cd - s * sd, s * cd + c * sd


@njit(cache=True, inline="always", fastmath=_FM)
def _path(code, k, fpar, phi, cu, su):
    """``(p_x, p_y, t_x, t_y)`` of a built-in path at ``phi`` with ``cu, su = cos, sin(k phi)``."""
    if code == 1:  # paper: R [sin, cos]
        R = fpar[12]
        Rk = R * k
        return R * su, R * cu, Rk * cu, -(Rk * su)
    if code == 2:  # circle: c + R [cos, sin]
        R = fpar[12]
        Rk = R * k
        return fpar[13] + R * cu, fpar[14] + R * su, Rk * (-su), Rk * cu
    if code == 3:  # figure eight: c + a [s, s c]
        a = fpar[12]
        ak = a * k
        return fpar[13] + a * su, fpar[14] + a * (su * cu), ak * cu, ak * (cu * cu - su * su)
    if code == 4:  # sine: start + [speed phi, amp sin]
        return fpar[14] + fpar[12] * phi, fpar[15] + fpar[13] * su, fpar[12], (fpar[13] * k) * cu
    # line: start + phi dir
    return fpar[12] + phi * fpar[14], fpar[13] + phi * fpar[15], fpar[14], fpar[15]


@njit(cache=True, inline="always", fastmath=_FM)
def _sig(x, beta):
    r = math.sqrt(abs(x)) if beta == 0.5 else abs(x) ** beta
    if x > 0:
        return r
    if x < 0:
        return -r
    return 0.0 * r


_TWO_PI = 2.0 * math.pi
_TWO_PI_HI, _TWO_PI_LO = 6.283185243606567, 6.357301884918343e-08  # hi + lo = _TWO_PI exactly; hi has 26 bits


@njit(cache=True, inline="always", fastmath=_FM)
def _wrap_angle(th):
    """:func:`fftenv.numerics.wrap_angle` bit for bit without fmod (a libm call, slow for spinning
    robots): ``x - n 2 pi`` with ``n hi`` and ``n lo`` exact (Cody-Waite), then rounded once, as
    fmod and NumPy's sign adjustment round it; beyond ``|n| = 2^26`` (and for NaN) the ``%`` itself."""
    x = th + math.pi
    n = np.floor(x * (1.0 / _TWO_PI))  # a float (math.floor gives an int64)
    if not abs(n) < 67108864.0:
        return x % _TWO_PI - math.pi if abs(x) < math.inf else math.nan  # NumPy: NaN for +-inf
    r = (x - n * _TWO_PI_HI) - n * _TWO_PI_LO
    if r < 0.0:  # the quotient's rounding: n one too large or small
        n -= 1.0
        r = (x - n * _TWO_PI_HI) - n * _TWO_PI_LO
    elif r >= _TWO_PI:
        n += 1.0
        r = (x - n * _TWO_PI_HI) - n * _TWO_PI_LO
    return r - math.pi


@njit(cache=True, inline="always", fastmath=_FM)
def _leader_rhs(code, k, fpar, ph, cu, su, w, Px, Py):
    px, py, tx, ty = _path(code, k, fpar, ph, cu, su)
    coup = (tx * (Px - fpar[8]) + ty * (Py - fpar[9])) - fpar[10] * (tx * px + ty * py)
    return fpar[4] - w, -fpar[5] * (_sig(w, fpar[7]) + fpar[6] * coup)  # phi-dot, (27)


@njit(cache=True, inline="always", fastmath=_FM)
def _accel(velocity, damped, k_inner, lim_v, lim_w, uv, uw, g0, g1, im, ii, c0, c1, Fv, Fw, v, w, dv, dw):
    """``(v', omega', tau_v, tau_w)`` of (2) at one stage."""
    if velocity:  # inner loop on the true velocities, saturated
        tv = min(max(k_inner * (uv - v) / g0, -lim_v), lim_v)
        tw = min(max(k_inner * (uw - w) / g1, -lim_w), lim_w)
        return g0 * tv + im * (dv - c0 * v), g1 * tw + ii * (dw - c1 * w), tv, tw
    if damped:
        return Fv + im * (dv - c0 * v), Fw + ii * (dw - c1 * w), 0.0, 0.0
    return Fv + im * dv, Fw + ii * dw, 0.0, 0.0


@njit(cache=True, fastmath=_FM)
def _leader_one(b, lead, fpar, ipar, P, lead_out):
    """RK4 of (27) for formation b from its robots' stage sums ``P (4 n_sub, 2)``."""
    n_sub, adaptive, code = ipar[0], ipar[2] != 0, ipar[3]
    h = fpar[3]
    hh = 0.5 * h
    h6 = h / 6.0
    ph, w = lead[b, 0], lead[b, 1]
    pk, v_s = fpar[11], fpar[4]
    if adaptive:
        cu, su = math.cos(pk * ph), math.sin(pk * ph)
        for sub in range(n_sub):
            r = 4 * sub
            a1, b1 = _leader_rhs(code, pk, fpar, ph, cu, su, w, P[r, 0], P[r, 1])
            cu2, su2 = _rot(cu, su, pk * (a1 * hh))
            a2, b2 = _leader_rhs(code, pk, fpar, ph + a1 * hh, cu2, su2, w + b1 * hh, P[r + 1, 0], P[r + 1, 1])
            cu3, su3 = _rot(cu, su, pk * (a2 * hh))
            a3, b3 = _leader_rhs(code, pk, fpar, ph + a2 * hh, cu3, su3, w + b2 * hh, P[r + 2, 0], P[r + 2, 1])
            cu4, su4 = _rot(cu, su, pk * (a3 * h))
            a4, b4 = _leader_rhs(code, pk, fpar, ph + a3 * h, cu4, su4, w + b3 * h, P[r + 3, 0], P[r + 3, 1])
            dph = h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
            ph = ph + dph
            cu, su = _rot(cu, su, pk * dph)
            w = w + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
    else:
        for sub in range(n_sub):
            ph = ph + h6 * (v_s + 2.0 * v_s + 2.0 * v_s + v_s)
    lead_out[b, 0], lead_out[b, 1] = ph, w


@njit(cache=True, fastmath=_FM)
def _formation(b, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out, P, SC):
    N = s.shape[1]
    K = dA.shape[3]
    n_sub, velocity, adaptive, code, damped = ipar[0], ipar[1] != 0, ipar[2] != 0, ipar[3], ipar[4] != 0
    k_inner, lim_v, lim_w, h = fpar[0], fpar[1], fpar[2], fpar[3]
    hh = 0.5 * h
    h6 = h / 6.0
    t = t0[b]
    P[:, :] = 0.0
    for i in range(N):
        x, y, th, v, om = s[b, i, 0], s[b, i, 1], s[b, i, 2], s[b, i, 3], s[b, i, 4]
        cth, sth = math.cos(th), math.sin(th)
        g0, g1, im, ii, c0, c1, cwi = rob[b, i, 0], rob[b, i, 1], rob[b, i, 2], rob[b, i, 3], rob[b, i, 4], rob[b, i, 5], rob[b, i, 6]
        uv, uw = u[b, i, 0], u[b, i, 1]
        Fv, Fw = g0 * uv, g1 * uw
        tsv, tsw = 0.0, 0.0
        dv0, dw0 = dc[b, i, 0], dc[b, i, 1]
        if K > 0:
            for ch in range(2):
                acc = 0.0
                for q in range(K):
                    ang = dw[b, i, ch, q] * t + dphi[b, i, ch, q]
                    SC[0, ch, q], SC[1, ch, q] = math.sin(ang), math.cos(ang)
                    acc += dA[b, i, ch, q] * SC[0, ch, q]
                if ch == 0:
                    dv0 = dc[b, i, 0] + acc
                else:
                    dw0 = dc[b, i, 1] + acc
        for sub in range(n_sub):
            # disturbances at the substep's midpoint and end: rotate every sinusoid by w h / 2
            dvm, dwm, dve, dwe = dv0, dw0, dv0, dw0
            if K > 0:
                for half in range(2):
                    for ch in range(2):
                        acc = 0.0
                        for q in range(K):
                            sn, cs = SC[0, ch, q], SC[1, ch, q]
                            rc, rs = rot[0, b, i, ch, q], rot[1, b, i, ch, q]
                            sn, cs = sn * rc + cs * rs, cs * rc - sn * rs
                            SC[0, ch, q], SC[1, ch, q] = sn, cs
                            acc += dA[b, i, ch, q] * sn
                        val = dc[b, i, ch] + acc
                        if half == 0:
                            if ch == 0:
                                dvm = val
                            else:
                                dwm = val
                        elif ch == 0:
                            dve = val
                        else:
                            dwe = val
            r = 4 * sub
            # stage 1
            k1v, k1w, tv, tw = _accel(velocity, damped, k_inner, lim_v, lim_w, uv, uw, g0, g1, im, ii, c0, c1, Fv, Fw, v, om, dv0, dw0)
            tsv += tv
            tsw += tw
            k1x, k1y, k1t = v * cth, v * sth, om
            # stage 2
            x2, y2, v2, om2 = x + k1x * hh, y + k1y * hh, v + k1v * hh, om + k1w * hh
            c2, s2 = _rot(cth, sth, k1t * hh)
            k2v, k2w, tv, tw = _accel(velocity, damped, k_inner, lim_v, lim_w, uv, uw, g0, g1, im, ii, c0, c1, Fv, Fw, v2, om2, dvm, dwm)
            k2x, k2y, k2t = v2 * c2, v2 * s2, om2
            # stage 3
            x3, y3, v3, om3 = x + k2x * hh, y + k2y * hh, v + k2v * hh, om + k2w * hh
            c3, s3 = _rot(cth, sth, k2t * hh)
            k3v, k3w, tv, tw = _accel(velocity, damped, k_inner, lim_v, lim_w, uv, uw, g0, g1, im, ii, c0, c1, Fv, Fw, v3, om3, dvm, dwm)
            k3x, k3y, k3t = v3 * c3, v3 * s3, om3
            # stage 4
            x4, y4, v4, om4 = x + k3x * h, y + k3y * h, v + k3v * h, om + k3w * h
            c4, s4 = _rot(cth, sth, k3t * h)
            k4v, k4w, tv, tw = _accel(velocity, damped, k_inner, lim_v, lim_w, uv, uw, g0, g1, im, ii, c0, c1, Fv, Fw, v4, om4, dve, dwe)
            k4x, k4y, k4t = v4 * c4, v4 * s4, om4
            if cwi != 0.0:  # P = sum_j cw_j p_j at the four stage states, for (27)
                P[r, 0] += cwi * x
                P[r, 1] += cwi * y
                P[r + 1, 0] += cwi * x2
                P[r + 1, 1] += cwi * y2
                P[r + 2, 0] += cwi * x3
                P[r + 2, 1] += cwi * y3
                P[r + 3, 0] += cwi * x4
                P[r + 3, 1] += cwi * y4
            # combine
            x = x + h6 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            y = y + h6 * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
            dth = h6 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
            th = th + dth
            cth, sth = _rot(cth, sth, dth)
            v = v + h6 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v)
            om = om + h6 * (k1w + 2.0 * k2w + 2.0 * k3w + k4w)
            dv0, dw0 = dve, dwe
        s_out[b, i, 0], s_out[b, i, 1], s_out[b, i, 2], s_out[b, i, 3], s_out[b, i, 4] = x, y, th, v, om
        if velocity:
            tau_out[b, i, 0], tau_out[b, i, 1] = tsv / n_sub, tsw / n_sub
        else:
            tau_out[b, i, 0], tau_out[b, i, 1] = uv, uw
    _leader_one(b, lead, fpar, ipar, P, lead_out)


@njit(cache=True)
def control_step(s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out):
    P = np.empty((4 * ipar[0], 2))
    SC = np.empty((2, 2, dA.shape[3]))
    for b in range(s.shape[0]):
        _formation(b, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out, P, SC)


@njit(cache=True, parallel=True)
def control_step_parallel(s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out):
    B = s.shape[0]
    n_chunks = min(B, 64)
    for c in prange(n_chunks):
        P = np.empty((4 * ipar[0], 2))
        SC = np.empty((2, 2, dA.shape[3]))
        for b in range(c * B // n_chunks, (c + 1) * B // n_chunks):
            _formation(b, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out, P, SC)


@njit(cache=True, fastmath=_FM)
def _outputs_range(b0, b1, s, p_r, T, om_s, tau, term, nbr, W, deg, pin, p_d, template, v_s, tau_ref, full, e_out,
                   obs_out, terms_out):
    N = s.shape[1]
    K = nbr.shape[1]
    D = template.shape[1]
    itr0, itr1 = 1.0 / tau_ref[0], 1.0 / tau_ref[1]
    TH = np.empty((b1 - b0) * N)
    for b in range(b0, b1):
        for i in range(N):
            TH[(b - b0) * N + i] = s[b, i, 2]
    SN, CS = np.empty_like(TH), np.empty_like(TH)
    _sincos(TH, SN, CS)  # the neighbours' relative headings by angle subtraction
    for b in range(b0, b1):
        prx, pry, tx, ty, om = p_r[b, 0], p_r[b, 1], T[b, 0], T[b, 1], om_s[b]
        tn = max(math.hypot(tx, ty), 1e-12)
        itn = 1.0 / tn
        o0 = (b - b0) * N
        for i in range(N):
            x, y, th, v = s[b, i, 0], s[b, i, 1], s[b, i, 2], s[b, i, 3]
            qx, qy = x - p_d[i, 0], y - p_d[i, 1]
            ax, ay = 0.0, 0.0
            for k in range(K):
                w = W[i, k]
                if w != 0.0:
                    j = nbr[i, k]
                    ax += w * (s[b, j, 0] - p_d[j, 0])
                    ay += w * (s[b, j, 1] - p_d[j, 1])
            ex = deg[i] * qx - ax - pin[i] * prx  # (22)
            ey = deg[i] * qy - ay - pin[i] * pry
            e_out[b, i, 0], e_out[b, i, 1] = ex, ey
            c, sn = CS[o0 + i], SN[o0 + i]
            for d in range(D):
                obs_out[b, i, d] = template[i, d]
            obs_out[b, i, 0], obs_out[b, i, 1] = x, y
            obs_out[b, i, 2] = _wrap_angle(th)
            obs_out[b, i, 3], obs_out[b, i, 4], obs_out[b, i, 5], obs_out[b, i, 6] = c, sn, ex, ey
            hr = template[i, 7]
            if hr != 0.0:
                obs_out[b, i, 8] = hr * (prx + p_d[i, 0] - x)
                obs_out[b, i, 9] = hr * (pry + p_d[i, 1] - y)
                obs_out[b, i, 10] = hr * (v_s * tx)
                obs_out[b, i, 11] = hr * (v_s * ty)
                obs_out[b, i, 12] = hr * om
            for k in range(K):
                base = 15 + 7 * k
                m = template[i, base]
                if m != 0.0:
                    j = nbr[i, k]
                    obs_out[b, i, base + 1] = (s[b, j, 0] - x) * m
                    obs_out[b, i, base + 2] = (s[b, j, 1] - y) * m
                    cj, sj = CS[o0 + j], SN[o0 + j]
                    obs_out[b, i, base + 3] = (cj * c + sj * sn) * m
                    obs_out[b, i, base + 4] = (sj * c - cj * sn) * m
            if full:
                obs_out[b, i, D - 2], obs_out[b, i, D - 1] = v, s[b, i, 4]
            sx, sy = qx - prx, qy - pry  # slot error
            terms_out[b, i, 0] = math.sqrt(ex * ex + ey * ey)  # states are within STATE_BOUND: no overflow
            terms_out[b, i, 1] = math.sqrt(sx * sx + sy * sy)
            terms_out[b, i, 2] = abs(om)
            along = v * (c * tx + sn * ty) * itn
            terms_out[b, i, 3] = abs(along - tn * (v_s - om))
            a0, a1 = tau[b, i, 0] * itr0, tau[b, i, 1] * itr1
            terms_out[b, i, 4] = a0 * a0 + a1 * a1
            terms_out[b, i, 5] = 1.0 if term[b] else 0.0


@njit(cache=True)
def outputs(s, p_r, T, om_s, tau, term, nbr, W, deg, pin, p_d, template, v_s, tau_ref, full, e_out, obs_out, terms_out):
    """(22) ``e_p``, the observation (layout of :mod:`fftenv.observations`, ideal sensing) and the
    reward terms of every robot, in one pass (see ``FormationSim.outputs``)."""
    _outputs_range(0, s.shape[0], s, p_r, T, om_s, tau, term, nbr, W, deg, pin, p_d, template, v_s, tau_ref, full,
                   e_out, obs_out, terms_out)


@njit(cache=True, parallel=True)
def outputs_parallel(s, p_r, T, om_s, tau, term, nbr, W, deg, pin, p_d, template, v_s, tau_ref, full, e_out, obs_out,
                     terms_out):
    """:func:`outputs` on numba's threads (identical numbers)."""
    B = s.shape[0]
    n = min(B, 64)
    for c in prange(n):
        _outputs_range(c * B // n, (c + 1) * B // n, s, p_r, T, om_s, tau, term, nbr, W, deg, pin, p_d, template, v_s,
                       tau_ref, full, e_out, obs_out, terms_out)


# --------------------------------------------------------------------------- vectorized fast path
# Torque mode, no damping, at most one sinusoid per disturbance channel (the paper's case and the
# RL default): the robots of a chunk of formations are laid out in 1-D arrays and every loop is
# branch-free, so LLVM vectorizes it (AVX2: 4 robots or leaders per instruction). Angle increments
# beyond the polynomials' range make it return False, and the caller runs the general kernel instead.
_SOA_CHUNK = 64  # formations per chunk: the chunk's arrays stay in the L1/L2 caches


# Taylor coefficients of sin and cos (Horner in d^2: one fused multiply-add per term)
_S1, _S2, _S3, _S4, _S5, _S6 = -1.0 / 6.0, 1.0 / 120.0, -1.0 / 5040.0, 1.0 / 362880.0, -1.0 / 39916800.0, 1.0 / 6227020800.0
_C1, _C2, _C3, _C4, _C5, _C6, _C7 = (-0.5, 1.0 / 24.0, -1.0 / 720.0, 1.0 / 40320.0, -1.0 / 3628800.0, 1.0 / 479001600.0,
                                     -1.0 / 87178291200.0)


@njit(cache=True, inline="always", fastmath=_FM)
def _cs(d):
    """``(cos d, sin d)`` for ``|d| < _SOA_RANGE``: Taylor to d^14 / d^13, remainders < 1e-20."""
    d2 = d * d
    sd = d + (d * d2) * (_S1 + d2 * (_S2 + d2 * (_S3 + d2 * (_S4 + d2 * (_S5 + d2 * _S6)))))
    cd = 1.0 + d2 * (_C1 + d2 * (_C2 + d2 * (_C3 + d2 * (_C4 + d2 * (_C5 + d2 * (_C6 + d2 * _C7))))))
    return cd, sd


@njit(cache=True, inline="always", fastmath=_FM)
def _cs_short(d):
    """``(cos d, sin d)`` for ``|d| < _TINY``: Taylor to d^6 / d^5, remainders < 3e-21."""
    d2 = d * d
    return 1.0 + d2 * (_C1 + d2 * (_C2 + d2 * _C3)), d + (d * d2) * (_S1 + d2 * _S2)


@njit(cache=True, inline="always", fastmath=_FM)
def _cs_mid(d):
    """``(cos d, sin d)`` for ``|d| < _MID``: Taylor to d^10 / d^9, remainders < 2e-21."""
    d2 = d * d
    cd = 1.0 + d2 * (_C1 + d2 * (_C2 + d2 * (_C3 + d2 * (_C4 + d2 * _C5))))
    return cd, d + (d * d2) * (_S1 + d2 * (_S2 + d2 * (_S3 + d2 * _S4)))


_MID = 0.0625  # rad (2^-4)


@njit(cache=True, inline="always", fastmath=_FM)
def _poly(c, s, d):
    """``(cos(a + d), sin(a + d))`` for ``|d| < _SOA_RANGE``."""
    cd, sd = _cs(d)
    return c * cd - s * sd, s * cd + c * sd


_SOA_RANGE = 0.25  # rad: |omega| h / 2 up to 0.25 (500 rad/s at h = 1 ms)


# sin and cos of whole arrays in a loop LLVM vectorizes (the chunk's start: headings, disturbance phases)
_2_PI = 0.6366197723675814  # 2 / pi
_PIO2_1, _PIO2_2, _PIO2_3 = 1.5707963267341256, 6.077100506303966e-11, 2.0222662487959506e-21  # pi/2: 33 + 33 + 53 bits
_SINCOS_MAX = 524288.0  # 2^19: n pi/2 with n < 2^19 (n _PIO2_1 and n _PIO2_2 exact); beyond: math.sin/cos


@njit(cache=True, fastmath=_FM)
def _sincos(X, SN, CN):
    """``SN, CN = sin X, cos X`` (three distinct arrays): Cody-Waite reduction by pi/2, Taylor to r^17 / r^18 on
    ``|r| <= pi/4`` (remainders < 1e-19), within 2 ulp of libm."""
    far = 0
    for r in range(X.shape[0]):
        x = X[r]
        far += not abs(x) < _SINCOS_MAX  # NaN too
        n = math.floor(x * _2_PI + 0.5)
        y = ((x - n * _PIO2_1) - n * _PIO2_2) - n * _PIO2_3
        y2 = y * y
        sy = y + (y * y2) * (-1.0 / 6.0 + y2 * (1.0 / 120.0 + y2 * (-1.0 / 5040.0 + y2 * (1.0 / 362880.0 + y2 * (
            -1.0 / 39916800.0 + y2 * (1.0 / 6227020800.0 + y2 * (-1.0 / 1307674368000.0 + y2 * (1.0 / 355687428096000.0))))))))
        cy = 1.0 + y2 * (-0.5 + y2 * (1.0 / 24.0 + y2 * (-1.0 / 720.0 + y2 * (1.0 / 40320.0 + y2 * (-1.0 / 3628800.0 + y2 * (
            1.0 / 479001600.0 + y2 * (-1.0 / 87178291200.0 + y2 * (1.0 / 20922789888000.0 + y2 * (-1.0 / 6402373705728000.0)))))))))
        q = np.int64(min(max(n, -1e9), 1e9)) & 3
        swap = (q & 1) != 0
        ss = 1.0 - 2.0 * ((q >> 1) & 1)
        sc = 1.0 - 2.0 * (((q + 1) >> 1) & 1)
        SN[r] = ss * (cy if swap else sy)
        CN[r] = sc * (sy if swap else cy)
    if far:
        for r in range(X.shape[0]):
            x = X[r]
            if not abs(x) < _SINCOS_MAX:
                SN[r], CN[r] = math.sin(x), math.cos(x)
    return far


@njit(cache=True, fastmath=_FM)
def _soa_disturbance(R, F, IM, SN, CN, RC, RS, A, DC, K2, K4):
    """One channel of (2) over a substep (state independent in torque mode without damping):
    ``K2 (= K3), K4`` at the midpoint and end (``K1`` is the last substep's ``K4``); the sinusoid is
    rotated by ``w h / 2`` twice."""
    for r in range(R):
        sn, cs = SN[r], CN[r]
        sn, cs = sn * RC[r] + cs * RS[r], cs * RC[r] - sn * RS[r]
        dm = DC[r] + A[r] * sn
        sn, cs = sn * RC[r] + cs * RS[r], cs * RC[r] - sn * RS[r]
        de = DC[r] + A[r] * sn
        SN[r], CN[r] = sn, cs
        K2[r] = F[r] + IM[r] * dm
        K4[r] = F[r] + IM[r] * de


@njit(cache=True, inline="always", fastmath=_FM)
def _rot_tiny(c, s, e):
    """``(cos(a + e), sin(a + e))`` for ``|e| < _TINY_RANGE``: Taylor to e^3 / e^4, remainders < 1e-17 e."""
    e2 = e * e
    se = e - e * (e2 * (1.0 / 6.0))
    ce = 1.0 - e2 * (0.5 - e2 * (1.0 / 24.0))
    return c * ce - s * se, s * ce + c * se


_TINY_RANGE = 0.0009765625  # rad (2^-10)


@njit(cache=True, fastmath=_FM)
def _soa_robots(deg, R, h, X, Y, TH, V, W, C, S, K1V, K1W, K2V, K2W, K4V, K4W):
    """(1) at the four stages, then the RK4 combination (every angle increment is in range: checked
    by :func:`_soa_chunk` for the whole step). ``deg``: the polynomial the bound on ``|omega| h / 2``
    allows (0: :func:`_cs_short`, 1: :func:`_cs_mid`, 2: :func:`_cs`); the branch is loop invariant,
    LLVM makes one vectorized loop of each.

    One polynomial per robot and substep: the stage headings are ``theta + d`` (stage 2) and
    ``theta + 2 d`` (from the same increment), each turned by a tiny angle of order
    ``h^2 omega-dot``: ``theta + d + e3`` (stage 3), ``theta + 2 d + e4`` (stage 4),
    ``theta + 2 d + e5`` (the new heading); ``d = omega h / 2``."""
    hh = 0.5 * h
    h6 = h / 6.0
    hhh = hh * hh
    hhf = hh * h
    for r in range(R):
        x, y, v, w, c, s_ = X[r], Y[r], V[r], W[r], C[r], S[r]
        k1x, k1y, k1t = v * c, v * s_, w
        v2, w2 = v + K1V[r] * hh, w + K1W[r] * hh
        d = k1t * hh
        cd, sd = _cs_short(d) if deg == 0 else (_cs_mid(d) if deg == 1 else _cs(d))
        c2, s2 = c * cd - s_ * sd, s_ * cd + c * sd  # theta + d
        cq, sq = c2 * cd - s2 * sd, s2 * cd + c2 * sd  # theta + 2 d
        k2x, k2y, k2t = v2 * c2, v2 * s2, w2
        v3, w3 = v + K2V[r] * hh, w + K2W[r] * hh
        e = K1W[r] * hhh  # k2t hh - d
        c3, s3 = _rot_tiny(c2, s2, e)
        k3x, k3y, k3t = v3 * c3, v3 * s3, w3
        v4, w4 = v + K2V[r] * h, w + K2W[r] * h
        e = K2W[r] * hhf  # k3t h - 2 d
        c4, s4 = _rot_tiny(cq, sq, e)
        k4x, k4y, k4t = v4 * c4, v4 * s4, w4
        X[r] = x + h6 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
        Y[r] = y + h6 * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
        dth = h6 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
        TH[r] = TH[r] + dth
        e = dth - 2.0 * d
        C[r], S[r] = _rot_tiny(cq, sq, e)
        V[r] = v + h6 * ((K1V[r] + K4V[r]) + 4.0 * K2V[r])  # K3 = K2 (state-independent)
        W[r] = w + h6 * ((K1W[r] + K4W[r]) + 4.0 * K2W[r])


@njit(cache=True, fastmath=_FM)
def _soa_pinned(o, F, first, h, cw, X, Y, V, W, C, S, K1V, K1W, K2V, P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y):
    """Add robot ``rows o..o+F`` to ``P = sum_j cw_j p_j`` at the four stage states (``first``: set)."""
    hh = 0.5 * h
    z = 0.0 if first else 1.0
    for f in range(F):
        r = o + f
        cj = cw[r]
        x, y, v, w, c, s_ = X[r], Y[r], V[r], W[r], C[r], S[r]
        P1X[f] = z * P1X[f] + cj * x
        P1Y[f] = z * P1Y[f] + cj * y
        P2X[f] = z * P2X[f] + cj * (x + (v * c) * hh)
        P2Y[f] = z * P2Y[f] + cj * (y + (v * s_) * hh)
    for f in range(F):
        r = o + f
        cj = cw[r]
        x, y, v, w, c, s_ = X[r], Y[r], V[r], W[r], C[r], S[r]
        c2, s2 = _poly(c, s_, w * hh)
        v2, w2 = v + K1V[r] * hh, w + K1W[r] * hh
        c3, s3 = _poly(c, s_, w2 * hh)
        v3 = v + K2V[r] * hh
        P3X[f] = z * P3X[f] + cj * (x + (v2 * c2) * hh)
        P3Y[f] = z * P3Y[f] + cj * (y + (v2 * s2) * hh)
        P4X[f] = z * P4X[f] + cj * (x + (v3 * c3) * h)
        P4Y[f] = z * P4Y[f] + cj * (y + (v3 * s3) * h)


@njit(cache=True, inline="always", fastmath=_FM)
def _lpath(code, k, q, phi, cu, su):
    """:func:`_path` with the parameters in a tuple (loop invariants, no array loads in the loop)."""
    if code == 1:
        Rk = q[0] * k
        return q[0] * su, q[0] * cu, Rk * cu, -(Rk * su)
    if code == 2:
        Rk = q[0] * k
        return q[1] + q[0] * cu, q[2] + q[0] * su, Rk * (-su), Rk * cu
    if code == 3:
        ak = q[0] * k
        return q[1] + q[0] * su, q[2] + q[0] * (su * cu), ak * cu, ak * (cu * cu - su * su)
    if code == 4:
        return q[2] + q[0] * phi, q[3] + q[1] * su, q[0], (q[1] * k) * cu
    return q[0] + phi * q[2], q[1] + phi * q[3], q[2], q[3]


@njit(cache=True, inline="always", fastmath=_FM)
def _lrhs(code, half, k, q, ph, cu, su, w, Px, Py):
    """(27) as :func:`_leader_rhs`; ``q = (path params (4), cq_x, cq_y, pp, v_s, rho1, rho2, beta_s)``."""
    px, py, tx, ty = _lpath(code, k, q, ph, cu, su)
    coup = (tx * (Px - q[4]) + ty * (Py - q[5])) - q[6] * (tx * px + ty * py)
    r = math.sqrt(abs(w)) if half else abs(w) ** q[10]
    sg = r if w > 0 else (-r if w < 0 else 0.0 * r)
    return q[7] - w, -q[8] * (sg + q[9] * coup)


@njit(cache=True, inline="always", fastmath=_FM)
def _poly_lead(c, s, d):
    """:func:`_poly` for ``|d| < _LEAD_RANGE`` (the leaders' path angle ``k phi``): Taylor to d^7 / d^8,
    remainders < 1e-21."""
    d2 = d * d
    sd = d + (d * d2) * (_S1 + d2 * (_S2 + d2 * _S3))
    cd = 1.0 + d2 * (_C1 + d2 * (_C2 + d2 * (_C3 + d2 * _C4)))
    return c * cd - s * sd, s * cd + c * sd


_LEAD_RANGE = 0.015625  # rad (2^-6): k |v_s - omega_s| h up to 1/64


@njit(cache=True, inline="always", fastmath=_FM)
def _leader_sub(code, half, one, F, k, h, L, PP, q, o, CW, X, Y, V, W, C, S, K1V, K1W, K2V):
    """One RK4 substep of (27) for the F leaders side by side (one loop LLVM vectorizes: the
    stages of one leader are a chain, the leaders are independent). ``L (4, F)``: phi, omega_s,
    cos and sin of k phi; ``PP (8, F)``: P at the four stages, or if ``one`` (a single pinned robot,
    rows ``o..o+F``) P from that robot's stage states, as :func:`_soa_pinned` would add them.
    Returns the number of angle increments out of range."""
    hh = 0.5 * h
    h6 = h / 6.0
    big = 0
    LP, LW, LC, LS = L[0], L[1], L[2], L[3]
    P1X, P1Y, P2X, P2Y, P3X, P3Y, P4X, P4Y = PP[0], PP[1], PP[2], PP[3], PP[4], PP[5], PP[6], PP[7]
    for f in range(F):
        if one:
            r = o + f
            cj = CW[r]
            x, y, v, w_, c, s_ = X[r], Y[r], V[r], W[r], C[r], S[r]
            c2, s2 = _poly(c, s_, w_ * hh)
            v2 = v + K1V[r] * hh
            c3, s3 = _rot_tiny(c2, s2, K1W[r] * (hh * hh))  # as in _soa_robots
            v3 = v + K2V[r] * hh
            p1x, p1y = cj * x, cj * y
            p2x, p2y = cj * (x + (v * c) * hh), cj * (y + (v * s_) * hh)
            p3x, p3y = cj * (x + (v2 * c2) * hh), cj * (y + (v2 * s2) * hh)
            p4x, p4y = cj * (x + (v3 * c3) * h), cj * (y + (v3 * s3) * h)
        else:
            p1x, p1y, p2x, p2y = P1X[f], P1Y[f], P2X[f], P2Y[f]
            p3x, p3y, p4x, p4y = P3X[f], P3Y[f], P4X[f], P4Y[f]
        ph, w, cu, su = LP[f], LW[f], LC[f], LS[f]
        a1, b1 = _lrhs(code, half, k, q, ph, cu, su, w, p1x, p1y)
        d = k * (a1 * hh)
        big += abs(d) >= _LEAD_RANGE
        cu2, su2 = _poly_lead(cu, su, d)
        a2, b2 = _lrhs(code, half, k, q, ph + a1 * hh, cu2, su2, w + b1 * hh, p2x, p2y)
        d = k * (a2 * hh)
        big += abs(d) >= _LEAD_RANGE
        cu3, su3 = _poly_lead(cu, su, d)
        a3, b3 = _lrhs(code, half, k, q, ph + a2 * hh, cu3, su3, w + b2 * hh, p3x, p3y)
        d = k * (a3 * h)
        big += abs(d) >= _LEAD_RANGE
        cu4, su4 = _poly_lead(cu, su, d)
        a4, b4 = _lrhs(code, half, k, q, ph + a3 * h, cu4, su4, w + b3 * h, p4x, p4y)
        dph = h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        big += abs(k * dph) >= _LEAD_RANGE
        LP[f] = ph + dph
        LC[f], LS[f] = _poly_lead(cu, su, k * dph)
        LW[f] = w + h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
    return big


@njit(cache=True, fastmath=_FM)
def _soa_leaders(code, one, F, k, h, q, L, PP, o, CW, X, Y, V, W, C, S, K1V, K1W, K2V):
    """:func:`_leader_sub` with the loop-invariant branches (path code, beta_s = 1/2, one pinned
    robot) taken outside the loop."""
    if one:
        if q[10] == 0.5:
            if code == 1:
                return _leader_sub(1, True, True, F, k, h, L, PP, q, o, CW, X, Y, V, W, C, S, K1V, K1W, K2V)
            return _leader_sub(code, True, True, F, k, h, L, PP, q, o, CW, X, Y, V, W, C, S, K1V, K1W, K2V)
        return _leader_sub(code, False, True, F, k, h, L, PP, q, o, CW, X, Y, V, W, C, S, K1V, K1W, K2V)
    if q[10] == 0.5:
        return _leader_sub(code, True, False, F, k, h, L, PP, q, o, CW, X, Y, V, W, C, S, K1V, K1W, K2V)
    return _leader_sub(code, False, False, F, k, h, L, PP, q, o, CW, X, Y, V, W, C, S, K1V, K1W, K2V)


@njit(cache=True, fastmath=_FM)
def _soa_chunk(b0, b1, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out):
    """Formations ``b0..b1`` on the vectorized path: robot-major rows ``r = i F + f``; False (nothing
    written) if an angle increment leaves the polynomials' range."""
    N = s.shape[1]
    K = dA.shape[3]
    F = b1 - b0
    R = F * N
    n_sub, adaptive, code = ipar[0], ipar[2] != 0, ipar[3]
    h = fpar[3]
    h6 = h / 6.0
    pk, v_s = fpar[11], fpar[4]
    q = (fpar[12], fpar[13], fpar[14], fpar[15], fpar[8], fpar[9], fpar[10], v_s, fpar[5], fpar[6], fpar[7])
    Z = np.empty((24, R))
    X, Y, TH, V, W, C, S = Z[0], Z[1], Z[2], Z[3], Z[4], Z[5], Z[6]
    FV, FW, IM, II, CW = Z[7], Z[8], Z[9], Z[10], Z[11]
    SNV, CNV, SNW, CNW, RCV, RSV, RCW, RSW, AV, AW, DCV, DCW = (Z[12], Z[13], Z[14], Z[15], Z[16], Z[17], Z[18],
                                                                Z[19], Z[20], Z[21], Z[22], Z[23])
    KK = np.empty((6, R))
    K1V, K1W, K2V, K2W, K4V, K4W = KK[0], KK[1], KK[2], KK[3], KK[4], KK[5]
    pinned = np.zeros(N, np.bool_)
    for i in range(N):
        for f in range(F):
            r = i * F + f
            b = b0 + f
            X[r], Y[r], TH[r], V[r], W[r] = s[b, i, 0], s[b, i, 1], s[b, i, 2], s[b, i, 3], s[b, i, 4]
            IM[r], II[r], CW[r] = rob[b, i, 2], rob[b, i, 3], rob[b, i, 6]
            if CW[r] != 0.0:
                pinned[i] = True
            FV[r], FW[r] = rob[b, i, 0] * u[b, i, 0], rob[b, i, 1] * u[b, i, 1]
            DCV[r], DCW[r] = dc[b, i, 0], dc[b, i, 1]
            if K == 1:
                AV[r], AW[r] = dA[b, i, 0, 0], dA[b, i, 1, 0]
                K1V[r] = dw[b, i, 0, 0] * t0[b] + dphi[b, i, 0, 0]  # the phases (K1, K2 are free until the first substep)
                K1W[r] = dw[b, i, 1, 0] * t0[b] + dphi[b, i, 1, 0]
                RCV[r], RSV[r], RCW[r], RSW[r] = rot[0, b, i, 0, 0], rot[1, b, i, 0, 0], rot[0, b, i, 1, 0], rot[1, b, i, 1, 0]
            else:
                AV[r], AW[r], SNV[r], CNV[r], SNW[r], CNW[r] = 0.0, 0.0, 0.0, 1.0, 0.0, 1.0
                RCV[r], RSV[r], RCW[r], RSW[r] = 1.0, 0.0, 1.0, 0.0
    _sincos(TH, S, C)
    if K == 1:
        _sincos(K1V, SNV, CNV)
        _sincos(K1W, SNW, CNW)
    wmax, kmax = 0.0, 0.0
    for r in range(R):  # (2) at the start (K4 is swapped into K1 by the first substep)
        K4V[r] = FV[r] + IM[r] * (DCV[r] + AV[r] * SNV[r])
        K4W[r] = FW[r] + II[r] * (DCW[r] + AW[r] * SNW[r])
        wmax = max(wmax, abs(W[r]))
        kmax = max(kmax, abs(FW[r]) + abs(II[r]) * (abs(DCW[r]) + abs(AW[r])))  # |omega-dot| in the step
    # the robots' angle increments over the whole step: d = omega h / 2 within the polynomial's range,
    # the tiny turns (|e| <= |omega-dot| h^2 / 2) within theirs; else the general kernel
    dmax = (wmax + kmax * (h * n_sub)) * (0.5 * h)
    if not (dmax < _SOA_RANGE and kmax * (0.5 * h * h) < _TINY_RANGE):
        return False
    deg = 0 if dmax < _TINY else (1 if dmax < _MID else 2)  # the shortest polynomial in range
    n_pin, i_pin = 0, 0  # one pinned robot (the usual case): the leaders' loop takes its stage states
    for i in range(N):
        if pinned[i]:
            n_pin += 1
            i_pin = i
    L = np.empty((4, F))  # the leaders: phi, omega_s, cos and sin of k phi
    PP = np.zeros((8, F))  # P at the four stages (x, y)
    for f in range(F):
        L[0, f], L[1, f] = lead[b0 + f, 0], lead[b0 + f, 1]
        L[2, f], L[3, f] = math.cos(pk * L[0, f]), math.sin(pk * L[0, f])
    for sub in range(n_sub):
        K1V, K4V, K1W, K4W = K4V, K1V, K4W, K1W  # K1: the last substep's end
        _soa_disturbance(R, FV, IM, SNV, CNV, RCV, RSV, AV, DCV, K2V, K4V)
        _soa_disturbance(R, FW, II, SNW, CNW, RCW, RSW, AW, DCW, K2W, K4W)
        big = 0
        if adaptive:  # the robots' stage states enter (27) through P = sum_j cw_j p_j
            if n_pin != 1:
                first = True
                for i in range(N):
                    if pinned[i]:
                        _soa_pinned(i * F, F, first, h, CW, X, Y, V, W, C, S, K1V, K1W, K2V,
                                    PP[0], PP[1], PP[2], PP[3], PP[4], PP[5], PP[6], PP[7])
                        first = False
            big += _soa_leaders(code, n_pin == 1, F, pk, h, q, L, PP, i_pin * F, CW, X, Y, V, W, C, S, K1V, K1W, K2V)
        else:
            for f in range(F):
                L[0, f] = L[0, f] + h6 * (v_s + 2.0 * v_s + 2.0 * v_s + v_s)
        _soa_robots(deg, R, h, X, Y, TH, V, W, C, S, K1V, K1W, K2V, K2W, K4V, K4W)
        if big:
            return False
    for i in range(N):
        for f in range(F):
            r = i * F + f
            b = b0 + f
            s_out[b, i, 0], s_out[b, i, 1], s_out[b, i, 2], s_out[b, i, 3], s_out[b, i, 4] = X[r], Y[r], TH[r], V[r], W[r]
            tau_out[b, i, 0], tau_out[b, i, 1] = u[b, i, 0], u[b, i, 1]
    for f in range(F):
        lead_out[b0 + f, 0], lead_out[b0 + f, 1] = L[0, f], L[1, f]
    return True


@njit(cache=True)
def _soa_block(c, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out):
    """Chunk ``c`` (formations ``c _SOA_CHUNK ..``): the vectorized path, or the general kernel if it
    declines; returns 1 if declined. The chunks are the same serial or threaded: the same numbers."""
    B = s.shape[0]
    b0 = c * _SOA_CHUNK
    b1 = min(B, b0 + _SOA_CHUNK)
    if _soa_chunk(b0, b1, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out):
        return 0
    P = np.empty((4 * ipar[0], 2))
    SC = np.empty((2, 2, dA.shape[3]))
    for b in range(b0, b1):
        _formation(b, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out, P, SC)
    return 1


@njit(cache=True)
def control_step_soa(s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out):
    """The vectorized fast path (torque mode, no damping, K <= 1), chunk by chunk; a chunk it
    declines runs through the general kernel. Returns the number of declined chunks."""
    declined = 0
    for c in range((s.shape[0] + _SOA_CHUNK - 1) // _SOA_CHUNK):
        declined += _soa_block(c, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out)
    return declined


@njit(cache=True, parallel=True)
def control_step_soa_parallel(s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out):
    """:func:`control_step_soa` with the chunks on numba's threads (identical numbers)."""
    n = (s.shape[0] + _SOA_CHUNK - 1) // _SOA_CHUNK
    declined = np.zeros(n, np.int64)
    for c in prange(n):
        declined[c] = _soa_block(c, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out)
    return declined.sum()
