"""The paper's controller equations written out from the formulas in NumPy, robot-vectorized: the
independent reference of the tests (not used by the package). Names and numbers follow the paper."""

from __future__ import annotations

import numpy as np


def sig(x, a):
    """``sig^a(x) = |x|^a sgn(x)`` (Notation)."""
    return np.sign(x) * np.abs(x) ** a


def injections(observer, e, alpha):
    """``(g1, g2, g3)``: FFTESO (7)/(8)/(15), FTESO ref. [26], LESO ref. [29]."""
    if observer == "fftESO":
        g2 = sig(e, 2 * alpha - 1) + 2 * sig(e, alpha) + e
        return sig(e, alpha) + e, g2, g2
    if observer == "ftESO":
        return sig(e, alpha), sig(e, 2 * alpha - 1), sig(e, 3 * alpha - 2)
    return e, e, e


def td_rates(td, z1, z2, u):
    """Remark 2: ``z1' = z2``, ``z2' = -R^2 (k1 sig^a1(z1 - u) + k2 sig^a2(z2 / R))``."""
    R = td.R
    return z2, -R ** 2 * (td.k1 * sig(z1 - u, td.a1) + td.k2 * sig(z2 / R, td.a2))


def controller_at(observer, g, x, y, theta, eso, e_p, leader_ff, theta_id_prev, deriv, A, a_i0, a1, a2,
                  tau_max=None):
    """The controller of N robots at one instant. ``eso (6, N)``: theta-hat, omega-hat, sigma_omega-hat,
    q-hat, v-hat, sigma_v-hat; ``e_p, leader_ff (N, 2)``; ``deriv (3, N)`` the derivative estimates of
    v_id, theta_id, omega_id; ``A (N, N)`` the adjacency ``a_ij``. Returns a dict of the commands, the
    torques (raw and clipped), the ESO rates ``(6, N)`` with the clipped torques, ``scale`` (the largest
    term) and ``inj_tol`` (what a rounding of the output errors can move the rates and torques by)."""
    og, cg = g.observer, g.control
    th_h, om_h, sw_h, q_h, v_h, sv_h = eso
    q = x * np.cos(theta) + y * np.sin(theta)  # (15)
    g1t, g2t, g3t = injections(observer, th_h - theta, og.alpha)
    g1q, g2q, g3q = injections(observer, q_h - q, og.alpha)
    nbr = A @ (v_h[:, None] * np.stack((np.cos(th_h), np.sin(th_h)), axis=-1))  # sum_j a_ij v-hat_j [cos, sin]
    s = A.sum(axis=1) + a_i0
    vt = (-cg.k_p * sig(e_p, cg.beta_p) + nbr + a_i0[:, None] * leader_ff) / s[:, None]  # (24)
    v_id = np.hypot(vt[:, 0], vt[:, 1])  # (26)
    if g.v_max is not None:  # B20
        capped = v_id > g.v_max
        vt = np.where(capped[:, None], vt * (g.v_max / v_id)[:, None], vt)
        v_id = np.where(capped, g.v_max, v_id)
    d = np.arctan2(vt[:, 1], vt[:, 0]) - theta_id_prev
    theta_id = theta_id_prev + (d + np.pi) % (2 * np.pi) - np.pi  # (25), the branch nearest the last one
    theta_id = np.where(v_id < g.v_eps, theta_id_prev, theta_id)
    e_v = v_h - v_id  # (28)
    tau_v = (-cg.k_v * sig(e_v, cg.beta_v) + og.gamma2 * g2q - sv_h + deriv[0]) / a1  # (30)
    e_theta = th_h - theta_id  # (31)
    omega_id = -cg.k_theta * sig(e_theta, cg.beta_theta) + og.b1 * g1t + deriv[1]  # (33)
    if g.omega_max is not None:
        omega_id = np.clip(omega_id, -g.omega_max, g.omega_max)
    e_omega = om_h - omega_id
    tau_w = (-cg.k_omega * sig(e_omega, cg.beta_omega) + og.b2 * g2t - sw_h + deriv[2] - e_theta) / a2  # (35)
    tau_raw = np.stack((tau_v, tau_w), axis=-1)
    tau = tau_raw if tau_max is None else np.clip(tau_raw, -np.asarray(tau_max), np.asarray(tau_max))
    lever = -x * np.sin(theta) + y * np.cos(theta)
    rates = np.stack((-og.b1 * g1t + om_h, -og.b2 * g2t + sw_h + a2 * tau[:, 1], -og.b3 * g3t,  # (7)
                      -og.gamma1 * g1q + v_h + om_h * lever, -og.gamma2 * g2q + sv_h + a1 * tau[:, 0],
                      -og.gamma3 * g3q))  # (15)
    scale = np.max(np.abs(np.stack((og.b2 * g2t, og.gamma2 * g2q, og.b3 * g3t, og.gamma3 * g3q, tau_v * a1,
                                    tau_w * a2))), initial=1.0)
    # sig^p is not Lipschitz at 0: a rounding de of the output error e (the measured q is rounded
    # differently with and without fused multiply-adds) moves g by up to about 4 de^p near e = 0
    de = 8 * np.finfo(float).eps * max(1.0, float(np.max(np.abs(x) + np.abs(y) + np.abs(theta))))
    p_min = {"fftESO": 2 * og.alpha - 1, "ftESO": 3 * og.alpha - 2, "lESO": 1.0}[observer]
    inj_tol = max(og.b3, og.gamma3) * 4 * de ** p_min / min(np.min(a1), np.min(a2), 1.0)
    return dict(inj_tol=inj_tol, vartheta_id=vt, v_id=v_id, theta_id=theta_id, omega_id=omega_id, e_v=e_v, e_theta=e_theta,
                e_omega=e_omega, tau_raw=tau_raw, tau=tau, rates=rates, scale=scale)
