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

import math
from typing import NamedTuple

import numpy as np

from .numerics import jit, readable

__all__ = ["RobotParams", "STATE_DIM", "ROBOT_DTYPE", "RobotConsts", "InnerLoop", "plant", "lumped", "velocity_loop", "robot_records", "unicycle_rhs", "lumped_disturbance"]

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


#: the per-robot constants the compiled code reads, one record per robot: ``a1 = r/(2m)``,
#: ``a2 = r/(2 I R)`` of (5)-(6), ``1/m``, ``1/I`` and the damping of ``f_v``, ``f_omega``
ROBOT_DTYPE = np.dtype([("a1", "f8"), ("a2", "f8"), ("inv_m", "f8"), ("inv_I", "f8"), ("c_v", "f8"),
                        ("c_omega", "f8")])


class RobotConsts(NamedTuple):
    """One robot's constants in compiled code: the fields of :data:`ROBOT_DTYPE` (a record of it reads the same)."""

    a1: float  # r/(2m), (5)
    a2: float  # r/(2 I R), (6)
    inv_m: float  # [1/kg]
    inv_I: float  # [1/(kg m^2)]
    c_v: float  # [N s/m] f_v = -c_v v
    c_omega: float  # [N m s] f_omega = -c_omega omega


class InnerLoop(NamedTuple):
    """The velocity mode's inner loop (:func:`velocity_loop`) for compiled code."""

    velocity: bool  # action_mode == "velocity"; else the action is the torque itself
    k_inner: float  # [1/s] the loop's bandwidth
    lim_v: float  # [N m] tau_max (inf: none)
    lim_omega: float


def robot_records(p: dict[str, np.ndarray], out: np.ndarray | None = None) -> np.ndarray:
    """The :data:`ROBOT_DTYPE` records of :meth:`RobotParams.arrays` ``p`` (arrays of any shape ``S``)."""
    shape = np.shape(p["m"])
    out = np.empty(shape, ROBOT_DTYPE) if out is None else out
    out["a1"], out["a2"] = p["a1"], p["a2"]
    out["inv_m"], out["inv_I"] = 1.0 / np.asarray(p["m"]), 1.0 / np.asarray(p["I"])
    out["c_v"], out["c_omega"] = p["c_v"], p["c_omega"]
    return readable(out)


@jit(inline=True)
def lumped(v, omega, d_v, d_omega, p):
    """(5)-(6): the lumped disturbances ``sigma_v = (f_v + d_v)/m``, ``sigma_omega = (f_omega + d_omega)/I``
    with ``f_v = -c_v v``, ``f_omega = -c_omega omega``; ``p``: a :class:`RobotConsts` (or a
    :data:`ROBOT_DTYPE` record)."""
    inv_m, inv_I, c_v, c_omega = p.inv_m, p.inv_I, p.c_v, p.c_omega
    return inv_m * (d_v - c_v * v), inv_I * (d_omega - c_omega * omega)


@jit(inline=True)
def plant(c, s, v, omega, tau_v, tau_omega, d_v, d_omega, p):
    """The robot model (1)-(2) at one state: ``(x', y', v', omega')``; ``theta' = omega``; ``p``: a
    :class:`RobotConsts` (or a :data:`ROBOT_DTYPE` record).

    The heading enters as ``c, s = cos theta, sin theta`` (the integrator carries that unit vector,
    ``(c, s)' = omega (-s, c)``, so a step needs no trigonometry). (2) is written as (5)-(6):
    ``v' = a1 tau_v + sigma_v``, ``omega' = a2 tau_omega + sigma_omega``."""
    a1, a2 = p.a1, p.a2
    sigma_v, sigma_omega = lumped(v, omega, d_v, d_omega, p)
    return v * c, v * s, a1 * tau_v + sigma_v, a2 * tau_omega + sigma_omega  # (1), (1), (2), (2)


@jit(inline=True)
def velocity_loop(loop, u_v, u_omega, v, omega, p):
    """The torques ``(tau_v, tau_omega)`` applied: the action itself (``action_mode="torque"``) or, in
    velocity mode, the inner loop on the true velocities ``tau = k_inner (u - v) / a``, saturated at
    ``tau_max`` (``a = a1, a2`` of (5)-(6) from ``p``, so the loop's bandwidth is ``k_inner``).
    ``loop``: an :class:`InnerLoop`."""
    if not loop.velocity:
        return u_v, u_omega
    return (min(max(loop.k_inner * (u_v - v) / p.a1, -loop.lim_v), loop.lim_v),
            min(max(loop.k_inner * (u_omega - omega) / p.a2, -loop.lim_omega), loop.lim_omega))


@jit
def _rhs_rows(S, TAU, D, P, out):
    for r in range(S.shape[0]):
        th, v, om = S[r, 2], S[r, 3], S[r, 4]
        p = P[r]
        xd, yd, vd, wd = plant(math.cos(th), math.sin(th), v, om, TAU[r, 0], TAU[r, 1], D[r, 0], D[r, 1], p)
        out[r, 0], out[r, 1], out[r, 2], out[r, 3], out[r, 4] = xd, yd, om, vd, wd


def _rows(a, shape, width):
    return np.ascontiguousarray(np.broadcast_to(a, shape + (width,)), dtype=float).reshape(-1, width)


def unicycle_rhs(s: np.ndarray, tau: np.ndarray, d: np.ndarray, p: dict[str, np.ndarray],
                 out: np.ndarray | None = None) -> np.ndarray:
    """Time derivative ``(x', y', theta', v', omega')`` of robot states: :func:`plant` per robot.

    s: ``(..., N, 5)`` state; tau: ``(..., N, 2)`` torques; d: ``(..., N, 2)`` external disturbances
    ``(d_v, d_omega)``; p: the arrays of :meth:`RobotParams.arrays` (shape ``(N,)`` or ``(..., N)``).
    """
    shape = np.broadcast_shapes(np.shape(s)[:-1], np.shape(tau)[:-1], np.shape(d)[:-1], np.shape(p["m"]))
    rec = readable(np.ascontiguousarray(np.broadcast_to(robot_records(p), shape)).reshape(-1))
    res = np.empty((rec.size, 5))
    _rhs_rows(_rows(s, shape, 5), _rows(tau, shape, 2), _rows(d, shape, 2), rec, res)
    res = res.reshape(shape + (5,))
    if out is None:
        return res
    out[...] = res
    return out


@jit
def _lumped_rows(S, D, P, out):
    for r in range(S.shape[0]):
        out[r, 0], out[r, 1] = lumped(S[r, 3], S[r, 4], D[r, 0], D[r, 1], P[r])


def lumped_disturbance(s: np.ndarray, d: np.ndarray, p: dict[str, np.ndarray]) -> np.ndarray:
    """:func:`lumped` per robot: ``(sigma_v, sigma_omega)``, shape ``(..., N, 2)``; ``p``: the arrays of
    :meth:`RobotParams.arrays` or their :func:`robot_records`."""
    recs = p if isinstance(p, np.ndarray) else robot_records(p)
    shape = np.broadcast_shapes(np.shape(s)[:-1], np.shape(d)[:-1], recs.shape)
    rec = recs.reshape(-1) if recs.shape == shape and recs.flags.c_contiguous else \
        readable(np.ascontiguousarray(np.broadcast_to(recs, shape)).reshape(-1))
    res = np.empty((rec.size, 2))
    _lumped_rows(_rows(s, shape, 5), _rows(d, shape, 2), rec, res)
    return res.reshape(shape + (2,))
