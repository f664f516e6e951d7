"""Per-robot rewards: formation, path-speed and control-effort terms.

Each term is a non-negative cost; the reward is ``-control_dt * sum_k w_k * term_k`` so an
episode's return is (minus) a time integral, comparable between control rates (the paper's
1 kHz and the RL rate), and a failure adds ``-w_failure`` once.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .numerics import jit

__all__ = ["RewardWeights", "TERM_NAMES", "reward_terms_i"]

TERM_NAMES = ("formation", "slot", "path_speed", "along_speed", "effort", "failure")


@dataclass(frozen=True)
class RewardWeights:
    formation: float = 1.0  # ||e_i^p||, (22)                               [m]
    slot: float = 0.5  # ||p_i - p_r - p_id||                               [m]
    path_speed: float = 1.0  # the leader's |phi-dot - v_s| = |omega_s|      [1/s]
    along_speed: float = 0.2  # |t . p_i-dot - |dp_r/dphi| phi-dot|, t the unit tangent  [m/s]
    effort: float = 0.01  # ||tau / tau_ref||^2 (normalized torques)         [-]
    failure: float = 10.0  # once, when the episode terminates on a fault

    def __post_init__(self):
        for k, v in asdict(self).items():
            if not (np.isfinite(v) and v >= 0):
                raise ValueError(f"reward_weights: {k} must be finite and >= 0, got {v!r}")

    @classmethod
    def from_any(cls, spec) -> "RewardWeights":
        if spec is None:
            return cls()
        if isinstance(spec, cls):
            return spec
        if isinstance(spec, dict):
            unknown = set(spec) - set(TERM_NAMES)
            if unknown:
                raise ValueError(f"reward_weights: unknown keys {sorted(unknown)}; known: {list(TERM_NAMES)}")
            vals = {}
            for k, v in spec.items():
                try:
                    vals[k] = float(v)
                except (TypeError, ValueError):
                    raise TypeError(f"reward_weights: {k} must be a number, got {v!r}") from None
            return cls(**vals)
        raise TypeError(f"reward_weights: expected a dict or RewardWeights, got {type(spec).__name__}")

    def vector(self) -> np.ndarray:
        return np.array([getattr(self, k) for k in TERM_NAMES])


@jit(inline=True)
def reward_terms_i(ex, ey, sx, sy, omega_s, v, c, s, tx, ty, v_s, tau_v, tau_w, tau_ref_v, tau_ref_w, failed):
    """The cost terms of one robot, in the order of :data:`TERM_NAMES`: ``||e_i^p||`` (``ex, ey``, (22));
    ``||p_i - p_r - p_id||`` (``sx, sy``); ``|omega_s|`` (``|phi' - v_s|``); ``|t . p_i' - |dp_r/dphi| phi'|``
    with ``p_i' = v (c, s)`` (1) and ``t`` the unit tangent of ``(tx, ty)``; ``||tau / tau_ref||^2``; 1 on a
    fault (``failed``). The states are within ``STATE_BOUND``: the squares do not overflow."""
    tn = max(math.sqrt(tx * tx + ty * ty), 1e-12)
    along = v * (c * tx + s * ty) / tn
    a0, a1 = tau_v / tau_ref_v, tau_w / tau_ref_w
    return (math.sqrt(ex * ex + ey * ey), math.sqrt(sx * sx + sy * sy), abs(omega_s),
            abs(along - tn * (v_s - omega_s)), a0 * a0 + a1 * a1, 1.0 if failed else 0.0)
