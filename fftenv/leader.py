"""The virtual leader: ``phi``-dot and the path-parameter-updating law (27).

Leader state per formation: ``[phi, omega_s]``. ``phi-dot = v_s - omega_s`` (below (23)).
``fixed``: ``omega_s = 0`` throughout, so ``phi`` advances at ``v_s``.
``adaptive``: (27) ``omega_s-dot = -rho1 (sig^beta_s(omega_s) + rho2 sum_i a_i0 (dp_r/dphi)^T e_i^p)``,
so a team lagging behind the leader slows it down.
Section 4 prints "rho1 = rho3 = 0.3"; there is no rho3: we read rho1 = rho2 = 0.3.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .numerics import jit, sig

__all__ = ["LeaderParams", "LeaderConsts", "leader_rhs", "pinned_coupling", "path_update_rate"]


class LeaderConsts(NamedTuple):
    """:class:`LeaderParams` for compiled code."""

    adaptive: bool
    v_s: float
    rho1: float
    rho2: float
    beta_s: float


@jit(inline=True)
def leader_rhs(lc, omega_s, coupling):
    """``(phi', omega_s')`` of the leader (``lc``: :class:`LeaderConsts`): ``phi' = v_s - omega_s``
    and (27) ``omega_s' = -rho1 (sig^beta_s(omega_s) + rho2 coupling)`` with
    ``coupling = sum_i a_i0 (dp_r/dphi)^T e_i^p``; ``fixed``: ``(v_s, 0)``."""
    if not lc.adaptive:  # phi advances at v_s (omega_s is not part of the fixed leader)
        return lc.v_s, 0.0 * omega_s
    return lc.v_s - omega_s, -lc.rho1 * (sig(omega_s, lc.beta_s) + lc.rho2 * coupling)  # (27)


@jit(inline=True)
def pinned_coupling(tx, ty, px, py, Px, Py, cq_x, cq_y, pp):
    """``sum_i a_i0 (dp_r/dphi)^T e_i^p`` of (27) from ``P = sum_j cw_j p_j`` (``tx, ty``: the
    tangent, ``px, py``: ``p_r``). With (22), ``e = H (p - p_d) - a_0 p_r``, so the sum is
    ``T . (P - cq) - pp T . p_r`` with ``cw = a_0^T H``, ``cq = cw^T p_d``, ``pp = a_0^T a_0``
    (:func:`fftenv.kernels.leader_coupling`): the robots enter through one weighted sum."""
    return (tx * (Px - cq_x) + ty * (Py - cq_y)) - pp * (tx * px + ty * py)


#: the commanded path speed's bound (units of ``phi`` per second; the paper uses 0.5)
MAX_PATH_SPEED = 1e3


@dataclass(frozen=True)
class LeaderParams:
    mode: str = "adaptive"  # "fixed" | "adaptive"
    v_s: float = 0.5  # commanded path speed (Section 4)
    rho1: float = 0.3  # (27)
    rho2: float = 0.3  # (27); printed "rho3" in Section 4
    beta_s: float = 0.5  # (27), 0 < beta_s < 1

    def __post_init__(self):
        if self.mode not in ("fixed", "adaptive"):
            raise ValueError(f"leader: must be 'fixed' or 'adaptive', got {self.mode!r}")
        if not (np.isfinite(self.v_s) and abs(self.v_s) <= MAX_PATH_SPEED):
            raise ValueError(f"leader: v_s must be finite and within +-{MAX_PATH_SPEED:g} (fftenv.leader.MAX_PATH_SPEED), "
                             f"got {self.v_s!r}")
        if not (0 < self.rho1 < np.inf and 0 < self.rho2 < np.inf):
            raise ValueError(f"leader: rho1 and rho2 must be finite and > 0 (27), got {self.rho1}, {self.rho2}")
        if not (0 < self.beta_s < 1):
            raise ValueError(f"leader: beta_s must be in (0, 1) (27), got {self.beta_s}")

    def consts(self) -> LeaderConsts:
        return LeaderConsts(self.mode == "adaptive", float(self.v_s), float(self.rho1), float(self.rho2),
                            float(self.beta_s))


def path_update_rate(omega_s: np.ndarray, tangent: np.ndarray, e_p: np.ndarray, pinning: np.ndarray,
                     lp: LeaderParams) -> np.ndarray:
    """(27) ``omega_s``-dot for ``omega_s: (B,)``, ``tangent = dp_r/dphi: (B, 2)``, ``e_p: (B, N, 2)``:
    :func:`leader_rhs` per formation (adaptive mode)."""
    coupling = np.einsum("n,bnk,bk->b", pinning, e_p, tangent)
    lc = LeaderConsts(True, float(lp.v_s), float(lp.rho1), float(lp.rho2), float(lp.beta_s))
    out = np.empty(np.shape(omega_s))
    _rates(lc, np.ascontiguousarray(omega_s, dtype=float).reshape(-1), np.ascontiguousarray(coupling).reshape(-1),
           out.reshape(-1))
    return out


@jit
def _rates(lc, omega_s, coupling, out):
    for b in range(omega_s.shape[0]):
        out[b] = leader_rhs(lc, omega_s[b], coupling[b])[1]
