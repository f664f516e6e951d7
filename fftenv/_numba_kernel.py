"""The compiled control step (numba); see :mod:`fftenv.kernels` for the method and the NumPy
reference it matches. Import fails without numba, and :mod:`fftenv.kernels` falls back.

Two kernels, the same numbers (to ~1e-15):

* :func:`control_step_soa`, the fast path for the common case (torque mode, no damping, at most one
  sinusoid per disturbance channel): the robots of a chunk of formations in 1-D arrays, one
  branch-free loop per substep that LLVM vectorizes (AVX2: 4 robots per instruction; keep such
  loops to a dozen arrays, or LLVM's alias checks make it give up). A chunk whose angle
  increments leave the polynomials' range is integrated by the general kernel instead.
* :func:`control_step` (and its threaded twin): every mode; each robot is integrated over the whole
  control step with its state in registers.

The leader of each formation follows from the robots' stage states (see :mod:`fftenv.kernels`).
Tried and measured no faster: the substep loop outside the robot loop, leaders side by side.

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
def outputs(s, p_r, T, om_s, tau, term, nbr, W, deg, pin, p_d, template, v_s, tau_ref, full, e_out, obs_out, terms_out):
    """(22) ``e_p``, the observation (layout of :mod:`fftenv.observations`, ideal sensing) and the
    reward terms of every robot, in one pass (see ``FormationSim.outputs``)."""
    B, N = s.shape[0], s.shape[1]
    K = nbr.shape[1]
    D = template.shape[1]
    for b in range(B):
        prx, pry, tx, ty, om = p_r[b, 0], p_r[b, 1], T[b, 0], T[b, 1], om_s[b]
        tn = max(math.hypot(tx, ty), 1e-12)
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
            c, sn = math.cos(th), math.sin(th)
            o = obs_out[b, i]
            for d in range(D):
                o[d] = template[i, d]
            o[0], o[1] = x, y
            o[2] = (th + math.pi) % (2.0 * math.pi) - math.pi
            o[3], o[4], o[5], o[6] = c, sn, ex, ey
            hr = template[i, 7]
            if hr != 0.0:
                o[8] = hr * (prx + p_d[i, 0] - x)
                o[9] = hr * (pry + p_d[i, 1] - y)
                o[10] = hr * (v_s * tx)
                o[11] = hr * (v_s * ty)
                o[12] = hr * om
            for k in range(K):
                base = 15 + 7 * k
                m = template[i, base]
                if m != 0.0:
                    j = nbr[i, k]
                    o[base + 1] = (s[b, j, 0] - x) * m
                    o[base + 2] = (s[b, j, 1] - y) * m
                    dth = s[b, j, 2] - th
                    o[base + 3] = math.cos(dth) * m
                    o[base + 4] = math.sin(dth) * m
            if full:
                o[D - 2], o[D - 1] = v, s[b, i, 4]
            sx, sy = qx - prx, qy - pry  # slot error
            tr = terms_out[b, i]
            tr[0] = math.hypot(ex, ey)
            tr[1] = math.hypot(sx, sy)
            tr[2] = abs(om)
            along = v * (c * tx + sn * ty) / tn
            tr[3] = abs(along - tn * (v_s - om))
            a0, a1 = tau[b, i, 0] / tau_ref[0], tau[b, i, 1] / tau_ref[1]
            tr[4] = a0 * a0 + a1 * a1
            tr[5] = 1.0 if term[b] else 0.0


# --------------------------------------------------------------------------- vectorized fast path
# Torque mode, no damping, at most one sinusoid per disturbance channel (the paper's case and the
# RL default): the robots of a chunk of formations are laid out in 1-D arrays and every loop is
# branch-free, so LLVM vectorizes it (AVX2: 4 robots per instruction). Angle increments beyond the
# polynomials' range make it return False, and the caller runs the general kernel instead.
_SOA_CHUNK = 64  # formations per chunk: the chunk's arrays stay in the L1/L2 caches


@njit(cache=True, inline="always", fastmath=_FM)
def _poly(c, s, d):
    """``(cos(a + d), sin(a + d))`` for ``|d| < _SOA_RANGE``: Taylor to d^13 / d^14, remainders < 1e-20."""
    d2 = d * d
    sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0) * (1.0 - d2 * (1.0 / 72.0)
              * (1.0 - d2 * (1.0 / 110.0) * (1.0 - d2 * (1.0 / 156.0)))))))
    cd = 1.0 - d2 * 0.5 * (1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0) * (1.0 - d2 * (1.0 / 90.0)
              * (1.0 - d2 * (1.0 / 132.0) * (1.0 - d2 * (1.0 / 182.0)))))))
    return c * cd - s * sd, s * cd + c * sd


_SOA_RANGE = 0.25  # rad: |omega| h up to 0.25 (250 rad/s at h = 1 ms)


@njit(cache=True, fastmath=_FM)
def _soa_chunk(b0, b1, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out):
    N = s.shape[1]
    K = dA.shape[3]
    F = b1 - b0
    R = F * N
    n_sub, adaptive, code = ipar[0], ipar[2] != 0, ipar[3]
    h = fpar[3]
    hh = 0.5 * h
    h6 = h / 6.0
    e = np.empty
    X, Y, TH, V, W, C, S = e(R), e(R), e(R), e(R), e(R), e(R), e(R)
    FV, FW, IM, II, CW = e(R), e(R), e(R), e(R), e(R)
    D0V, D0W = e(R), e(R)
    SNV, CNV, SNW, CNW, RCV, RSV, RCW, RSW, AV, AW, DCV, DCW = (e(R), e(R), e(R), e(R), e(R), e(R), e(R), e(R),
                                                                e(R), e(R), e(R), e(R))
    K1V, K1W, K2V, K2W, K4V, K4W = e(R), e(R), e(R), e(R), e(R), e(R)
    for r in range(R):
        b, i = b0 + r // N, r % N
        X[r], Y[r], TH[r], V[r], W[r] = s[b, i, 0], s[b, i, 1], s[b, i, 2], s[b, i, 3], s[b, i, 4]
        C[r], S[r] = math.cos(TH[r]), math.sin(TH[r])
        IM[r], II[r], CW[r] = rob[b, i, 2], rob[b, i, 3], rob[b, i, 6]
        FV[r], FW[r] = rob[b, i, 0] * u[b, i, 0], rob[b, i, 1] * u[b, i, 1]
        DCV[r], DCW[r] = dc[b, i, 0], dc[b, i, 1]
        if K == 1:
            AV[r], AW[r] = dA[b, i, 0, 0], dA[b, i, 1, 0]
            a = dw[b, i, 0, 0] * t0[b] + dphi[b, i, 0, 0]
            SNV[r], CNV[r] = math.sin(a), math.cos(a)
            a = dw[b, i, 1, 0] * t0[b] + dphi[b, i, 1, 0]
            SNW[r], CNW[r] = math.sin(a), math.cos(a)
            RCV[r], RSV[r], RCW[r], RSW[r] = rot[0, b, i, 0, 0], rot[1, b, i, 0, 0], rot[0, b, i, 1, 0], rot[1, b, i, 1, 0]
            D0V[r], D0W[r] = DCV[r] + AV[r] * SNV[r], DCW[r] + AW[r] * SNW[r]
        else:
            AV[r], AW[r], SNV[r], CNV[r], SNW[r], CNW[r] = 0.0, 0.0, 0.0, 1.0, 0.0, 1.0
            RCV[r], RSV[r], RCW[r], RSW[r] = 1.0, 0.0, 1.0, 0.0
            D0V[r], D0W[r] = DCV[r], DCW[r]
    PP = np.zeros((F, 4 * n_sub, 2))
    for sub in range(n_sub):
        for r in range(R):  # disturbances at the midpoint and the end (one sinusoid per channel)
            K1V[r], K1W[r] = FV[r] + IM[r] * D0V[r], FW[r] + II[r] * D0W[r]  # (2): state independent
            sn, cs = SNV[r], CNV[r]
            sn, cs = sn * RCV[r] + cs * RSV[r], cs * RCV[r] - sn * RSV[r]
            dmv = DCV[r] + AV[r] * sn
            sn, cs = sn * RCV[r] + cs * RSV[r], cs * RCV[r] - sn * RSV[r]
            D0V[r] = DCV[r] + AV[r] * sn  # the end value starts the next substep
            SNV[r], CNV[r] = sn, cs
            sn, cs = SNW[r], CNW[r]
            sn, cs = sn * RCW[r] + cs * RSW[r], cs * RCW[r] - sn * RSW[r]
            dmw = DCW[r] + AW[r] * sn
            sn, cs = sn * RCW[r] + cs * RSW[r], cs * RCW[r] - sn * RSW[r]
            D0W[r] = DCW[r] + AW[r] * sn
            SNW[r], CNW[r] = sn, cs
            K2V[r], K2W[r] = FV[r] + IM[r] * dmv, FW[r] + II[r] * dmw
            K4V[r], K4W[r] = FV[r] + IM[r] * D0V[r], FW[r] + II[r] * D0W[r]
        if adaptive:  # P = sum_j cw_j p_j at the four stage states (few robots have cw_j != 0)
            r0 = 4 * sub
            for f in range(F):
                for i in range(N):
                    r = f * N + i
                    cj = CW[r]
                    if cj != 0.0:
                        x, y, v, w, c, s_ = X[r], Y[r], V[r], W[r], C[r], S[r]
                        c2, s2 = _poly(c, s_, w * hh)
                        v2, w2 = v + K1V[r] * hh, w + K1W[r] * hh
                        c3, s3 = _poly(c, s_, w2 * hh)
                        v3 = v + K2V[r] * hh
                        PP[f, r0, 0] += cj * x
                        PP[f, r0, 1] += cj * y
                        PP[f, r0 + 1, 0] += cj * (x + (v * c) * hh)
                        PP[f, r0 + 1, 1] += cj * (y + (v * s_) * hh)
                        PP[f, r0 + 2, 0] += cj * (x + (v2 * c2) * hh)
                        PP[f, r0 + 2, 1] += cj * (y + (v2 * s2) * hh)
                        PP[f, r0 + 3, 0] += cj * (x + (v3 * c3) * h)
                        PP[f, r0 + 3, 1] += cj * (y + (v3 * s3) * h)
        big = 0
        for r in range(R):  # (1) at the four stages, then the RK4 combination
            x, y, v, w, c, s_ = X[r], Y[r], V[r], W[r], C[r], S[r]
            k1x, k1y, k1t = v * c, v * s_, w
            v2, w2 = v + K1V[r] * hh, w + K1W[r] * hh
            d = k1t * hh
            big += abs(d) >= _SOA_RANGE
            c2, s2 = _poly(c, s_, d)
            k2x, k2y, k2t = v2 * c2, v2 * s2, w2
            v3, w3 = v + K2V[r] * hh, w + K2W[r] * hh
            d = k2t * hh
            big += abs(d) >= _SOA_RANGE
            c3, s3 = _poly(c, s_, d)
            k3x, k3y, k3t = v3 * c3, v3 * s3, w3
            v4, w4 = v + K2V[r] * h, w + K2W[r] * h
            d = k3t * h
            big += abs(d) >= _SOA_RANGE
            c4, s4 = _poly(c, s_, d)
            k4x, k4y, k4t = v4 * c4, v4 * s4, w4
            X[r] = x + h6 * (k1x + 2.0 * k2x + 2.0 * k3x + k4x)
            Y[r] = y + h6 * (k1y + 2.0 * k2y + 2.0 * k3y + k4y)
            dth = h6 * (k1t + 2.0 * k2t + 2.0 * k3t + k4t)
            big += abs(dth) >= _SOA_RANGE
            TH[r] = TH[r] + dth
            C[r], S[r] = _poly(c, s_, dth)
            V[r] = v + h6 * (K1V[r] + 2.0 * K2V[r] + 2.0 * K2V[r] + K4V[r])
            W[r] = w + h6 * (K1W[r] + 2.0 * K2W[r] + 2.0 * K2W[r] + K4W[r])
        if big:
            return False
    for r in range(R):
        b, i = b0 + r // N, r % N
        s_out[b, i, 0], s_out[b, i, 1], s_out[b, i, 2], s_out[b, i, 3], s_out[b, i, 4] = X[r], Y[r], TH[r], V[r], W[r]
        tau_out[b, i, 0], tau_out[b, i, 1] = u[b, i, 0], u[b, i, 1]
    for f in range(F):  # the leaders (running them side by side measured no faster)
        _leader_one(b0 + f, lead, fpar, ipar, PP[f], lead_out)
    return True


@njit(cache=True)
def control_step_soa(s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out):
    """The vectorized fast path (torque mode, no damping, K <= 1), chunk by chunk; a chunk it
    declines runs through the general kernel. Returns the number of declined chunks."""
    B = s.shape[0]
    P = np.empty((4 * ipar[0], 2))
    SC = np.empty((2, 2, dA.shape[3]))
    declined = 0
    for b0 in range(0, B, _SOA_CHUNK):
        b1 = min(B, b0 + _SOA_CHUNK)
        if not _soa_chunk(b0, b1, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out):
            declined += 1
            for b in range(b0, b1):
                _formation(b, s, lead, t0, u, dc, dA, dw, dphi, rot, rob, fpar, ipar, s_out, lead_out, tau_out, P, SC)
    return declined
