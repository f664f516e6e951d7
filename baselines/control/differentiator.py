"""Second-order finite-time tracking differentiator (Remark 2, ref. [34]), batch-first.

The control laws (30), (33), (35) need the derivatives of the virtual commands ``v_id``,
``theta_id`` and ``omega_id``. Remark 2 takes them from "the second-order finite-time tracking
differentiator proposed in [34]"; [34] is not reproduced in the paper, so we use the
homogeneous form of the design notes (section 7):

    z1' = z2
    z2' = -R^2 ( k1 sig^a1(z1 - u) + k2 sig^a2(z2 / R) ),   a1 = a2 / (2 - a2)

with ``k1 = 1, k2 = 2, a2 = 0.9`` (so ``a1 = 0.818``). ``R`` [rad/s] is a pure time scale: for
``|z1 - u| ~ 1`` the pair behaves like a critically damped second-order filter of bandwidth
``R``. ``z1`` tracks ``u`` and ``z2`` estimates ``u'``. Initial state ``z1 = u(0), z2 = 0``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from fftenv.numerics import jit, sig

__all__ = ["TDParams", "TDConsts", "td_rhs", "TrackingDifferentiator"]


class TDConsts(NamedTuple):
    """:class:`TDParams` for compiled code (:meth:`TDParams.consts`)."""

    R: float
    k1: float
    k2: float
    a1: float
    a2: float


@dataclass(frozen=True)
class TDParams:
    """``R`` bandwidth [rad/s]; ``k1, k2 > 0``; ``0 < a2 < 1`` (``a1 = a2 / (2 - a2)``)."""

    R: float = 100.0
    k1: float = 1.0
    k2: float = 2.0
    a2: float = 0.9

    def __post_init__(self):
        for k, v in asdict(self).items():
            if not (np.isfinite(v) and v > 0):
                raise ValueError(f"tracking differentiator: {k} > 0 violated ({k} = {v!r})")
        if not self.a2 < 1.0:
            raise ValueError(f"tracking differentiator: a2 must be in (0, 1), got {self.a2!r}")

    @property
    def a1(self) -> float:
        return self.a2 / (2.0 - self.a2)

    def consts(self) -> TDConsts:
        return TDConsts(float(self.R), float(self.k1), float(self.k2), float(self.a1), float(self.a2))


@jit(inline=True)
def td_rhs(p, z1, z2, u):
    """Remark 2: ``(z1', z2')`` of one tracking differentiator (``p``: :class:`TDConsts`) for the input ``u``."""
    R = p.R
    return z2, -R * R * (p.k1 * sig(z1 - u, p.a1) + p.k2 * sig(z2 / R, p.a2))


@jit
def _advance_rows(p, z1, z2, u, dt, z1n, z2n):
    for r in range(z1.shape[0]):
        d1, d2 = td_rhs(p, z1[r], z2[r], u[r])
        z1n[r], z2n[r] = z1[r] + dt * d1, z2[r] + dt * d2


class TrackingDifferentiator:
    """State ``z1, z2`` of one differentiator per entry of a signal shaped ``(..., B, N)``
    (the controller stacks ``v_id, theta_id, omega_id`` into one ``(3, B, N)`` signal)."""

    def __init__(self, params: TDParams | None = None):
        self.p = params if params is not None else TDParams()
        self.z1 = self.z2 = None

    @property
    def initialized(self) -> bool:
        return self.z1 is not None

    def initialize(self, u, index=None):
        """``z1 = u, z2 = 0`` (for all entries, or the formations in the boolean ``index (B,)``
        of the batch axis, the second to last)."""
        if index is None or not self.initialized:
            self.z1 = np.array(u, dtype=float)
            self.z2 = np.zeros_like(self.z1)
        else:
            self.z1[..., index, :] = u[..., index, :]
            self.z2[..., index, :] = 0.0

    def load_state(self, z1: np.ndarray, z2: np.ndarray) -> None:
        """Take the state ``(z1, z2)`` of a step computed elsewhere (the compiled controller)."""
        self.z1, self.z2 = z1, z2

    @property
    def derivative(self) -> np.ndarray:
        """The current estimate of ``u'`` (``z2``)."""
        return self.z2

    def advance(self, u, dt: float):
        """One forward-Euler step over ``dt`` with the input ``u`` held."""
        c = lambda a: np.ascontiguousarray(a, dtype=float).reshape(-1)  # noqa: E731
        z1n, z2n = np.empty(self.z1.shape), np.empty(self.z2.shape)
        _advance_rows(self.p.consts(), c(self.z1), c(self.z2), c(np.broadcast_to(u, self.z1.shape)), float(dt),
                      z1n.reshape(-1), z2n.reshape(-1))
        self.z1, self.z2 = z1n, z2n
