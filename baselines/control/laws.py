"""The kinematic and dynamic control laws of Section 3.2-3.3 as pure, batch-first array functions.

Arrays are ``(B, N)`` per robot (``(B, N, 2)`` for planar vectors); graph weights are ``(N,)``
or ``(N, K)``. Names follow the paper: ``e_p`` (22), ``vartheta_id`` (24), ``theta_id`` (25),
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

from dataclasses import asdict, dataclass

import numpy as np

from fftenv.leader import LeaderParams
from fftenv.leader import path_update_rate as _env_path_update_rate
from fftenv.numerics import sig, wrap_angle

__all__ = ["ControlGains", "neighbour_velocity_sum", "guidance", "limit_speed", "heading_and_speed", "path_update_rate",
           "tau_v_law", "omega_id_law", "tau_omega_law"]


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


def neighbour_velocity_sum(v_hat_j: np.ndarray, theta_hat_j: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``sum_j a_ij v-hat_j [cos theta-hat_j, sin theta-hat_j]`` of (24) from an inbox.

    ``v_hat_j, theta_hat_j: (B, N, K)`` the messages robot i received in its K slots;
    ``weights: (N, K)`` the edge weights ``a_ij`` of those slots (0 for empty slots).
    Returns ``(B, N, 2)``.
    """
    wv = weights * v_hat_j
    out = np.empty(wv.shape[:-1] + (2,))
    out[..., 0] = (wv * np.cos(theta_hat_j)).sum(axis=-1)
    out[..., 1] = (wv * np.sin(theta_hat_j)).sum(axis=-1)
    return out


def guidance(e_p, nbr_sum, leader_ff, a_i0, s, k_p, beta_p):
    """(24) the desired guidance vector ``vartheta_id (B, N, 2)``.

    ``vartheta_id = (1/s_i) (-k_p sig^beta_p(e_i^p) + sum_j a_ij v-hat_j [cos, sin](theta-hat_j)
    + a_i0 (dp_r/dphi) v_s)``. ``leader_ff`` is the observed ``(dp_r/dphi) v_s`` (zero for robots
    that do not hear the leader), ``a_i0, s: (N,)`` the pinning weights and
    ``s_i = sum_j a_ij + a_i0``. ``sig`` acts elementwise (Notation).
    """
    return (-k_p * sig(e_p, beta_p) + nbr_sum + a_i0[:, None] * leader_ff) / s[:, None]


def limit_speed(vartheta_id, v_max):
    """Command saturation of the guidance vector (24) (docs/paper-notes.md, B20): scale
    ``vartheta_id (B, N, 2)`` to norm ``<= v_max`` [m/s], keeping its direction. Bounds ``v_id`` (26)
    to a speed the torque-limited robots can follow, so the chain's feed-forward of the
    neighbours' velocities cannot wind up while the torques saturate."""
    n = np.hypot(vartheta_id[..., 0], vartheta_id[..., 1])
    scale = np.where(n > v_max, v_max / np.where(n > v_max, n, 1.0), 1.0)
    return vartheta_id * scale[..., None]


def heading_and_speed(vartheta_id, theta_id_prev, v_eps: float = 1e-3):
    """(25)-(26): ``v_id = ||vartheta_id||`` and ``theta_id = atan2(...) + 2 k pi`` ``(B, N)``.

    ``k`` is chosen so that ``theta_id`` is the branch nearest ``theta_id_prev`` (continuous in
    time); where ``v_id < v_eps`` the heading is undefined and ``theta_id_prev`` is held.
    """
    vx, vy = vartheta_id[..., 0], vartheta_id[..., 1]
    v_id = np.hypot(vx, vy)  # (26)
    raw = np.arctan2(vy, vx)  # (25)
    theta_id = theta_id_prev + wrap_angle(raw - theta_id_prev)
    return v_id, np.where(v_id < v_eps, theta_id_prev, theta_id)


def path_update_rate(omega_s, tangent, e_p, pinning, rho1=0.3, rho2=0.3, beta_s=0.5):
    """(27) ``omega_s' = -rho1 (sig^beta_s(omega_s) + rho2 sum_i a_i0 (dp_r/dphi)^T e_i^p)``.

    ``omega_s: (B,)``, ``tangent: (B, 2)``, ``e_p: (B, N, 2)``, ``pinning: (N,)``. The env
    integrates this law itself (leader ``"adaptive"``, E9), so the controller does not; it is
    here for completeness and for controllers run against a ``"fixed"`` leader.
    """
    return _env_path_update_rate(np.asarray(omega_s, dtype=float), tangent, e_p, np.asarray(pinning, dtype=float),
                                 LeaderParams(mode="adaptive", rho1=rho1, rho2=rho2, beta_s=beta_s))


def tau_v_law(e_v, g2_q, sigma_v_hat, v_id_dot, a1, gamma2, k_v, beta_v):
    """(30) ``tau_v = (1/a1)(-k_v sig^beta_v(e_v) + gamma2 g2(q~) - sigma_v-hat + v_id')``."""
    return (-k_v * sig(e_v, beta_v) + gamma2 * g2_q - sigma_v_hat + v_id_dot) / a1


def omega_id_law(e_theta, g1_theta, theta_id_dot, b1, k_theta, beta_theta):
    """(33) ``omega_id = -k_theta sig^beta_theta(e_theta) + b1 g1(theta~) + theta_id'``."""
    return -k_theta * sig(e_theta, beta_theta) + b1 * g1_theta + theta_id_dot


def tau_omega_law(e_omega, e_theta, g2_theta, sigma_omega_hat, omega_id_dot, a2, b2, k_omega, beta_omega):
    """(35) ``tau_omega = (1/a2)(-k_omega sig^beta_omega(e_omega) + b2 g2(theta~) - sigma_omega-hat
    + omega_id' - e_theta)`` (the print's last term ``- e_omega`` read as ``- e_theta``, B5)."""
    return (-k_omega * sig(e_omega, beta_omega) + b2 * g2_theta - sigma_omega_hat + omega_id_dot - e_theta) / a2
