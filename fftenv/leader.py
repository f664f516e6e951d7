"""The virtual leader: ``phi``-dot and the path-parameter-updating law (27).

Leader state per formation: ``[phi, omega_s]``. ``phi-dot = v_s - omega_s`` (below (23)).
``fixed``: ``omega_s = 0`` throughout, so ``phi`` advances at ``v_s``.
``adaptive``: (27) ``omega_s-dot = -rho1 (sig^beta_s(omega_s) + rho2 sum_i a_i0 (dp_r/dphi)^T e_i^p)``,
so a team lagging behind the leader slows it down.
Section 4 prints "rho1 = rho3 = 0.3"; there is no rho3: we read rho1 = rho2 = 0.3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .numerics import sig

__all__ = ["LeaderParams", "path_update_rate"]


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
        if not np.isfinite(self.v_s):
            raise ValueError(f"leader: v_s must be finite, got {self.v_s!r}")
        if not (0 < self.rho1 < np.inf and 0 < self.rho2 < np.inf):
            raise ValueError(f"leader: rho1 and rho2 must be finite and > 0 (27), got {self.rho1}, {self.rho2}")
        if not (0 < self.beta_s < 1):
            raise ValueError(f"leader: beta_s must be in (0, 1) (27), got {self.beta_s}")


def path_update_rate(omega_s: np.ndarray, tangent: np.ndarray, e_p: np.ndarray, pinning: np.ndarray,
                     lp: LeaderParams) -> np.ndarray:
    """(27) ``omega_s``-dot for ``omega_s: (B,)``, ``tangent = dp_r/dphi: (B, 2)``, ``e_p: (B, N, 2)``."""
    coupling = np.einsum("n,bnk,bk->b", pinning, e_p, tangent)
    return -lp.rho1 * (sig(omega_s, lp.beta_s) + lp.rho2 * coupling)
