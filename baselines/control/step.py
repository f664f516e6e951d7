"""The control step of :class:`baselines.control.controller.PaperController` for B formations: the
composition of the observers (7), (15), the messages of (24), guidance (24)-(26), the laws (28),
(30), (31), (33), (35) and the tracking differentiators (Remark 2), as one compiled call.

Every equation comes from the module named for it (:mod:`~baselines.control.observers`,
:mod:`~baselines.control.laws`, :mod:`~baselines.control.differentiator`); this module only loops over
formations and robots, reads the observation and writes the new state. Without numba
(``NUMBA_DISABLE_JIT=1`` or ``FFTENV_DISABLE_NUMBA=1``) the same code runs interpreted.

Messages. With an ideal :class:`~fftenv.messages.Mailbox` (``ControllerConsts.route``) the step routes
``(v-hat_j, theta-hat_j)`` itself over the mailbox's ``slots``, ``mask`` and ``weights``. For any
other mailbox (e.g. :class:`fftenv.messages.LinkMailbox` with delays and dropouts) the controller
calls its ``deliver`` and passes the inbox.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from fftenv.numerics import as_record, jit, readable, wrap_angle

from baselines.control.differentiator import TDConsts, td_rhs
from baselines.control.laws import (ControlConsts, clip, guidance, heading_and_speed, limit_speed, neighbour_term,
                                    omega_id_law, tau_omega_law, tau_v_law)
from baselines.control.observers import EsoConsts, eso_rates, injections, q_and_lever

__all__ = ["ControllerConsts", "as_record", "readable", "CONTROLLER_ROBOT_DTYPE", "RECORD_DTYPE", "controller_step"]


class ControllerConsts(NamedTuple):
    """Everything constant over a run of :func:`controller_step` (which receives it as :func:`as_record`)."""

    eso: EsoConsts  # (7), (15)
    ctl: ControlConsts  # (24), (30), (33), (35)
    td: TDConsts  # Remark 2
    v_eps: float  # [m/s] heading guard of (25)
    v_max: float  # [m/s] B20 guidance speed limit (inf: off)
    omega_max: float  # [rad/s] B20 limit on (33) (inf: off)
    dt: float  # [s] the forward-Euler step of observers and differentiators
    limited: bool  # torques clipped to tau_max and normalized
    tau_max_v: float  # [N m] (inf when not limited)
    tau_max_omega: float
    route: bool  # ideal mailbox: route the messages here
    i_x: int  # offsets of the observation's fields
    i_y: int
    i_theta: int
    i_e_p: int
    i_leader_ff: int


#: per robot: pinning ``a_i0``, ``s_i = sum_j a_ij + a_i0`` and the model knowledge ``a1, a2`` of (5)-(6)
CONTROLLER_ROBOT_DTYPE = np.dtype([("a_i0", "f8"), ("s_i", "f8"), ("a1", "f8"), ("a2", "f8")])

#: what one call records per robot (``PaperController.commands()``)
RECORD_DTYPE = np.dtype([(k, "f8") for k in (
    "vartheta_x", "vartheta_y", "nbr_x", "nbr_y", "v_id", "theta_id", "omega_id", "v_id_dot", "theta_id_dot",
    "omega_id_dot", "e_v", "e_theta", "e_omega", "tau_raw_v", "tau_raw_omega", "tau_v", "tau_omega")])


@jit
def controller_step(consts, rob, obs, z, tz1, tz2, thp, fresh, slots, mask, wts, in_v, in_th, zn, tdn, stn, rec, inj, act):
    """One control step of B formations (``consts``: :func:`as_record` of a :class:`ControllerConsts`, or ``(B,)``
    such records, one per formation (per-formation gains); ``rob (N,)``: :data:`CONTROLLER_ROBOT_DTYPE`).

    In: ``obs (B, N, D)``; ``z (3, 2, B, N)`` the ESO state (already initialised for the ``fresh (B,)``
    formations); ``tz1, tz2 (3, B, N)`` the differentiators of ``v_id, theta_id, omega_id`` and
    ``thp (2, B, N)`` the previous unwrapped heading and ``theta_id`` (both ignored for fresh
    formations); ``slots, mask (N, K)``, ``wts (Bw, N, K)`` (Bw = 1 or B); ``in_v, in_th (B, N, K)``
    the inbox when not ``c.route``. Out: ``zn`` (like ``z``), ``tdn (2, 3, B, N)`` (``z1, z2``),
    ``stn (2, B, N)`` (the new ``thp``), ``rec (B, N)`` :data:`RECORD_DTYPE`, ``inj (8, B, N)``
    (:data:`~baselines.control.observers.INJECTION_NAMES`), ``act (B, N, 2)``.
    """
    B, N = obs.shape[0], obs.shape[1]
    K = wts.shape[2]
    cb_step = 1 if consts.shape[0] > 1 else 0  # one record for all formations, or one per formation
    wb_step = 1 if wts.shape[0] > 1 else 0
    for b in range(B):
        c = consts[b * cb_step]
        ec, cg, dt = c.eso, c.ctl, c.dt
        new = fresh[b] != 0
        for i in range(N):
            x, y, th_w = obs[b, i, c.i_x], obs[b, i, c.i_y], obs[b, i, c.i_theta]
            if new:  # (25)'s initial branch: the one nearest theta_i(0)
                theta, thid_prev = th_w, th_w
            else:  # the measurement unwrapped against the previous one
                theta, thid_prev = thp[0, b, i] + wrap_angle(th_w - thp[0, b, i]), thp[1, b, i]
            stn[0, b, i] = theta
            th_h, om_h, sw_h = z[0, 0, b, i], z[1, 0, b, i], z[2, 0, b, i]
            q_h, v_h, sv_h = z[0, 1, b, i], z[1, 1, b, i], z[2, 1, b, i]
            q, lever = q_and_lever(x, y, math.cos(theta), math.sin(theta))  # (15)
            e_t, e_q = th_h - theta, q_h - q
            g1t, g2t, g3t = injections(ec.kind, e_t, ec.alpha)  # (7)
            g1q, g2q, g3q = injections(ec.kind, e_q, ec.alpha)  # (15)
            # the derivative estimates of v_id, theta_id, omega_id (0 where just initialised)
            d_v, d_th, d_om = (0.0, 0.0, 0.0) if new else (tz2[0, b, i], tz2[1, b, i], tz2[2, b, i])
            # (24): the neighbour sum over robot i's inbox, the slots in order
            nx, ny = 0.0, 0.0
            for k in range(K):
                if c.route:
                    j = slots[i, k]
                    vj, thj = z[1, 1, b, j] * mask[i, k], z[0, 0, b, j] * mask[i, k]
                else:
                    vj, thj = in_v[b, i, k], in_th[b, i, k]
                tx, ty = neighbour_term(wts[b * wb_step, i, k], vj, thj)
                nx += tx
                ny += ty
            r = rob[i]
            vx, vy = guidance(cg.k_p, cg.beta_p, obs[b, i, c.i_e_p], obs[b, i, c.i_e_p + 1], nx, ny,
                              obs[b, i, c.i_leader_ff], obs[b, i, c.i_leader_ff + 1], r.a_i0, r.s_i)  # (24)
            vx, vy, v_id = limit_speed(vx, vy, c.v_max)  # B20, (26)
            th_id = heading_and_speed(vx, vy, thid_prev, c.v_eps)[1]  # (25)
            stn[1, b, i] = th_id
            e_v = v_h - v_id  # (28)
            tau_v = tau_v_law(e_v, g2q, sv_h, d_v, r.a1, ec.gamma2, cg.k_v, cg.beta_v)  # (30)
            e_th = th_h - th_id  # (31)
            om_id = clip(omega_id_law(e_th, g1t, d_th, ec.b1, cg.k_theta, cg.beta_theta), c.omega_max)  # (33), B20
            e_om = om_h - om_id
            tau_w = tau_omega_law(e_om, e_th, g2t, sw_h, d_om, r.a2, ec.b2, cg.k_omega, cg.beta_omega)  # (35)
            tv, tw = clip(tau_v, c.tau_max_v), clip(tau_w, c.tau_max_omega)
            if c.limited:
                act[b, i, 0], act[b, i, 1] = tv / c.tau_max_v, tw / c.tau_max_omega
            else:
                act[b, i, 0], act[b, i, 1] = tv, tw
            # the record
            rc = rec[b, i]
            rc.vartheta_x, rc.vartheta_y, rc.nbr_x, rc.nbr_y = vx, vy, nx, ny
            rc.v_id, rc.theta_id, rc.omega_id = v_id, th_id, om_id
            rc.v_id_dot, rc.theta_id_dot, rc.omega_id_dot = d_v, d_th, d_om
            rc.e_v, rc.e_theta, rc.e_omega = e_v, e_th, e_om
            rc.tau_raw_v, rc.tau_raw_omega, rc.tau_v, rc.tau_omega = tau_v, tau_w, tv, tw
            inj[0, b, i], inj[1, b, i], inj[2, b, i], inj[3, b, i] = e_t, g1t, g2t, g3t
            inj[4, b, i], inj[5, b, i], inj[6, b, i], inj[7, b, i] = e_q, g1q, g2q, g3q
            # the observers over [t_k, t_k + dt) with the applied torque (forward Euler)
            d1, d2, d3 = eso_rates(ec.b1, ec.b2, ec.b3, g1t, g2t, g3t, om_h, sw_h, r.a2 * tw, 0.0)  # (7)
            zn[0, 0, b, i], zn[1, 0, b, i], zn[2, 0, b, i] = th_h + dt * d1, om_h + dt * d2, sw_h + dt * d3
            d1, d2, d3 = eso_rates(ec.gamma1, ec.gamma2, ec.gamma3, g1q, g2q, g3q, v_h, sv_h, r.a1 * tv,
                                   om_h * lever)  # (15)
            zn[0, 1, b, i], zn[1, 1, b, i], zn[2, 1, b, i] = q_h + dt * d1, v_h + dt * d2, sv_h + dt * d3
            # and the differentiators (z1 = u, z2 = 0 where just initialised)
            for m in range(3):
                u = v_id if m == 0 else (th_id if m == 1 else om_id)
                z1, z2 = (u, 0.0) if new else (tz1[m, b, i], tz2[m, b, i])
                d1, d2 = td_rhs(c.td, z1, z2, u)  # Remark 2
                tdn[0, m, b, i], tdn[1, m, b, i] = z1 + dt * d1, z2 + dt * d2
