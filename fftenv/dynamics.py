"""Robot model: unicycle kinematics (1) and torque dynamics (2), batch-first.

State per robot ``s = [x, y, theta, v, omega]`` on arrays shaped ``(B, N, 5)``;
inputs are the torque pair ``tau = [tau_v, tau_omega]`` shaped ``(B, N, 2)``.

The "unknown Coriolis and damping" terms ``f_v(v, omega)``, ``f_omega(v, omega)`` of (2) are
left open by the paper. We model them as viscous damping, ``f_v = -c_v v`` and
``f_omega = -c_omega omega``, with ``c_v = c_omega = 0`` by default (a unicycle whose centre
of mass lies on the wheel axis has no Coriolis term); see docs/paper-notes.md.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["RobotParams", "STATE_DIM", "unicycle_rhs", "model_terms", "lumped_disturbance"]

STATE_DIM = 5  # x, y, theta, v, omega


def _as_tuple(value, name: str) -> tuple[float, ...]:
    try:
        arr = np.atleast_1d(np.asarray(value, dtype=float))
    except (TypeError, ValueError):
        raise TypeError(f"robot: {name} must be a number or a sequence of numbers, got {value!r}") from None
    if arr.ndim != 1:
        raise ValueError(f"robot: {name} must be a scalar or a 1-D sequence, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"robot: {name} must be finite, got {value!r}")
    return tuple(float(a) for a in arr)


@dataclass(frozen=True)
class RobotParams:
    """Physical parameters of (2), Table 1 by default.

    Each entry is a scalar (all robots alike) or a sequence of length N (one per robot).
    Table 1 prints ``m`` in "Kg m^2": a unit typo, ``m`` is a mass in kg.
    """

    m: tuple[float, ...] = (0.365,)  # kg, mass
    I: tuple[float, ...] = (0.3941,)  # kg m^2, moment of inertia  # noqa: E741
    r: tuple[float, ...] = (0.15,)  # m, wheel radius
    R: tuple[float, ...] = (0.75,)  # m, half the axle width (2R is the robot's width)
    c_v: tuple[float, ...] = (0.0,)  # N s/m, viscous damping in f_v = -c_v v
    c_omega: tuple[float, ...] = (0.0,)  # N m s, viscous damping in f_omega = -c_omega omega
    _arrays: dict = field(default=None, init=False, repr=False, compare=False)

    def __post_init__(self):
        for name in ("m", "I", "r", "R", "c_v", "c_omega"):
            vals = _as_tuple(getattr(self, name), name)
            positive = name in ("m", "I", "r", "R")
            if positive and min(vals) <= 0:
                raise ValueError(f"robot: {name} must be > 0, got {vals}")
            if not positive and min(vals) < 0:
                raise ValueError(f"robot: {name} must be >= 0 (damping), got {vals}")
            object.__setattr__(self, name, vals)

    def n_values(self) -> int:
        """The largest per-robot length among the entries (1 if all are scalars)."""
        return max(len(getattr(self, k)) for k in ("m", "I", "r", "R", "c_v", "c_omega"))

    def arrays(self, n_robots: int) -> dict[str, np.ndarray]:
        """Per-robot arrays of shape ``(N,)``, plus ``a1 = r/(2m)`` and ``a2 = r/(2 I R)`` of (5)-(6)."""
        out = {}
        for name in ("m", "I", "r", "R", "c_v", "c_omega"):
            vals = np.asarray(getattr(self, name))
            if vals.size not in (1, n_robots):
                raise ValueError(
                    f"robot: {name} has {vals.size} values but n_robots={n_robots} (give 1 or N)"
                )
            out[name] = np.broadcast_to(vals, (n_robots,)).astype(float).copy()
        out["a1"] = out["r"] / (2.0 * out["m"])  # (5)
        out["a2"] = out["r"] / (2.0 * out["I"] * out["R"])  # (6)
        return out


def model_terms(s: np.ndarray, p: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``f_v(v, omega), f_omega(v, omega)`` of (2): viscous damping (zero by default)."""
    return -p["c_v"] * s[..., 3], -p["c_omega"] * s[..., 4]


def unicycle_rhs(s: np.ndarray, tau: np.ndarray, d: np.ndarray, p: dict[str, np.ndarray],
                 out: np.ndarray | None = None) -> np.ndarray:
    """Time derivative of the robot state.

    s: ``(B, N, 5)`` state; tau: ``(B, N, 2)`` torques; d: ``(B, N, 2)`` external disturbances
    ``(d_v, d_omega)``; p: the arrays of :meth:`RobotParams.arrays` (shape ``(N,)``).
    """
    if out is None:
        out = np.empty_like(s)
    theta, v, omega = s[..., 2], s[..., 3], s[..., 4]
    f_v, f_omega = model_terms(s, p)
    np.multiply(v, np.cos(theta), out=out[..., 0])  # (1) x-dot
    np.multiply(v, np.sin(theta), out=out[..., 1])  # (1) y-dot
    out[..., 2] = omega  # (1) theta-dot
    out[..., 3] = (f_v + 0.5 * p["r"] * tau[..., 0] + d[..., 0]) / p["m"]  # (2) m v-dot
    out[..., 4] = (f_omega + p["r"] / (2.0 * p["R"]) * tau[..., 1] + d[..., 1]) / p["I"]  # (2)
    return out


def lumped_disturbance(s: np.ndarray, d: np.ndarray, p: dict[str, np.ndarray]) -> np.ndarray:
    """The lumped disturbances ``sigma_v = (f_v + d_v)/m``, ``sigma_omega = (f_omega + d_omega)/I`` of (5)-(6)."""
    f_v, f_omega = model_terms(s, p)
    out = np.empty(np.broadcast_shapes(s.shape[:-1], d.shape[:-1]) + (2,))
    np.divide(f_v + d[..., 0], p["m"], out=out[..., 0])
    np.divide(f_omega + d[..., 1], p["I"], out=out[..., 1])
    return out
