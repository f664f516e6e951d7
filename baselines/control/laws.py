"""The kinematic and dynamic control laws of Section 3.2-3.3, each written once as a scalar function of
one robot, compiled with :func:`fftenv.numerics.jit` (interpreted without numba). The controller's
step (:mod:`baselines.control.step`) and the continuous closed loop (:mod:`baselines.control.continuous`)
compose them. Names follow the paper: ``e_p`` (22), ``vartheta_id`` (24), ``theta_id`` (25),
``v_id`` (26), ``omega_s`` (27), ``e_v`` (28), ``e_theta`` (31), ``e_omega = omega-hat - omega_id``.

Departures from the print (docs/paper-notes.md, section "Baseline"):

* (24) uses the neighbours' *estimated* velocity vectors ``v-hat_j [cos theta-hat_j, sin theta-hat_j]``
  (the print has ``p-dot_j``, which is not measured) (B6).
* (25) ``theta_id`` is unwrapped against its previous value (the ``2 k pi``), and held when
  ``v_id < v_eps`` (atan2 of a vanishing vector is undefined) (B7, B8).
* (30), (33), (35) inject exactly the observer's own ``g2(q~)``, ``g1(theta~)``, ``g2(theta~)``
  so that the dynamic error system is (37) for every observer (B4).
* (35) ends with ``- e_theta`` (the print has ``- e_omega``): only then does (37) read
  ``e_omega' = -k_omega sig(e_omega) - e_theta`` and the cross terms of (44) cancel (B5).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from fftenv.leader import LeaderParams
from fftenv.leader import path_update_rate as _env_path_update_rate
from fftenv.numerics import jit, sig, wrap_angle

__all__ = ["ControlGains", "ControlConsts", "neighbour_term", "guidance", "limit_speed", "heading_and_speed",
           "path_update_rate", "tau_v_law", "omega_id_law", "tau_omega_law", "clip"]


class ControlConsts(NamedTuple):
    """:class:`ControlGains` for compiled code (:meth:`ControlGains.consts`)."""

    k_p: float
    beta_p: float
    k_v: float
    beta_v: float
    k_theta: float
    beta_theta: float
    k_omega: float
    beta_omega: float


@dataclass(frozen=True)
class ControlGains:
    """Gains of (24) and (30), (33), (35); defaults are Section 4's.

    ``k_* > 0`` and ``0 < beta_* < 1`` (the theorems' conditions); violations raise ``ValueError``.
    """

    k_p: float = 15.0  # (24)
    beta_p: float = 0.95
    k_v: float = 15.0  # (30)
    beta_v: float = 0.95
    k_theta: float = 5.0  # (33)
    beta_theta: float = 0.95
    k_omega: float = 10.0  # (35)
    beta_omega: float = 0.95

    def __post_init__(self):
        for k, v in asdict(self).items():
            if not np.isfinite(v):
                raise ValueError(f"control gains: {k} must be finite, got {v!r}")
            if k.startswith("k_") and not v > 0:
                raise ValueError(f"control gains: {k} > 0 violated ({k} = {v!r})")
            if k.startswith("beta_") and not 0.0 < v < 1.0:
                raise ValueError(f"control gains: {k} must be in (0, 1), got {v!r}")

    def consts(self) -> ControlConsts:
        return ControlConsts(*(float(getattr(self, k)) for k in ControlConsts._fields))



@jit(inline=True)
def neighbour_term(a_ij, v_hat_j, theta_hat_j):
    """One term ``a_ij v-hat_j [cos theta-hat_j, sin theta-hat_j]`` of (24)'s neighbour sum
    (the message ``(v-hat_j, theta-hat_j)`` robot i received from j)."""
    w = a_ij * v_hat_j
    return w * math.cos(theta_hat_j), w * math.sin(theta_hat_j)


@jit(inline=True)
def guidance(k_p, beta_p, e_px, e_py, nbr_x, nbr_y, ff_x, ff_y, a_i0, s_i):
    """(24) the desired guidance vector ``vartheta_id``:
    ``(1/s_i) (-k_p sig^beta_p(e_i^p) + sum_j a_ij v-hat_j [cos, sin](theta-hat_j) + a_i0 (dp_r/dphi) v_s)``.
    ``(nbr_x, nbr_y)`` is the neighbour sum, ``(ff_x, ff_y)`` the observed leader feed-forward
    ``(dp_r/dphi) v_s`` (0 for robots that do not hear the leader), ``s_i = sum_j a_ij + a_i0``;
    ``sig`` acts elementwise (Notation)."""
    return ((-k_p * sig(e_px, beta_p) + nbr_x + a_i0 * ff_x) / s_i,
            (-k_p * sig(e_py, beta_p) + nbr_y + a_i0 * ff_y) / s_i)


@jit(inline=True)
def limit_speed(vx, vy, v_max):
    """Command saturation of the guidance vector (24) (docs/paper-notes.md, B20): ``(vx, vy, v_id)``
    with ``vartheta_id`` scaled to norm ``<= v_max`` [m/s] (``inf``: off), its direction kept, and
    ``v_id`` (26) its norm, exactly ``v_max`` where capped (the differentiator's ``sig^a1`` is steep
    at 0 and would amplify a rounding of the capped norm). Bounds ``v_id`` to a speed the
    torque-limited robots can follow, so the chain's feed-forward of the neighbours' velocities
    cannot wind up while the torques saturate."""
    n = math.hypot(vx, vy)
    if n > v_max:
        sc = v_max / n
        return vx * sc, vy * sc, v_max
    return vx, vy, n  # (26)


@jit(inline=True)
def heading_and_speed(vx, vy, theta_id_prev, v_eps):
    """(25)-(26): ``(v_id, theta_id)`` with ``v_id = ||vartheta_id||`` and ``theta_id = atan2(...) + 2 k pi``,
    ``k`` such that ``theta_id`` is the branch nearest ``theta_id_prev`` (continuous in time); where
    ``v_id < v_eps`` the heading is undefined and ``theta_id_prev`` is held (B7, B8)."""
    v_id = math.hypot(vx, vy)  # (26)
    if v_id < v_eps:
        return v_id, theta_id_prev
    return v_id, theta_id_prev + wrap_angle(math.atan2(vy, vx) - theta_id_prev)  # (25)


@jit(inline=True)
def tau_v_law(e_v, g2_q, sigma_v_hat, v_id_dot, a1, gamma2, k_v, beta_v):
    """(30) ``tau_v = (1/a1)(-k_v sig^beta_v(e_v) + gamma2 g2(q~) - sigma_v-hat + v_id')``."""
    return (-k_v * sig(e_v, beta_v) + gamma2 * g2_q - sigma_v_hat + v_id_dot) / a1


@jit(inline=True)
def omega_id_law(e_theta, g1_theta, theta_id_dot, b1, k_theta, beta_theta):
    """(33) ``omega_id = -k_theta sig^beta_theta(e_theta) + b1 g1(theta~) + theta_id'``."""
    return -k_theta * sig(e_theta, beta_theta) + b1 * g1_theta + theta_id_dot


@jit(inline=True)
def tau_omega_law(e_omega, e_theta, g2_theta, sigma_omega_hat, omega_id_dot, a2, b2, k_omega, beta_omega):
    """(35) ``tau_omega = (1/a2)(-k_omega sig^beta_omega(e_omega) + b2 g2(theta~) - sigma_omega-hat
    + omega_id' - e_theta)`` (the print's last term ``- e_omega`` read as ``- e_theta``, B5)."""
    return (-k_omega * sig(e_omega, beta_omega) + b2 * g2_theta - sigma_omega_hat + omega_id_dot - e_theta) / a2


@jit(inline=True)
def clip(x, lim):
    """``x`` clipped to ``[-lim, lim]`` (``inf``: unchanged; NaN stays NaN): the torque limits and
    the B20 turn-rate limit on (33)."""
    if x > lim:
        return lim
    if x < -lim:
        return -lim
    return x


def path_update_rate(omega_s, tangent, e_p, pinning, rho1=0.3, rho2=0.3, beta_s=0.5):
    """(27) ``omega_s' = -rho1 (sig^beta_s(omega_s) + rho2 sum_i a_i0 (dp_r/dphi)^T e_i^p)``:
    :func:`fftenv.leader.path_update_rate`.

    ``omega_s: (B,)``, ``tangent: (B, 2)``, ``e_p: (B, N, 2)``, ``pinning: (N,)``. The env
    integrates this law itself (leader ``"adaptive"``, E9), so the controller does not; it is
    here for controllers run against a ``"fixed"`` leader.
    """
    return _env_path_update_rate(np.asarray(omega_s, dtype=float), tangent, e_p, np.asarray(pinning, dtype=float),
                                 LeaderParams(mode="adaptive", rho1=rho1, rho2=rho2, beta_s=beta_s))
