"""Per-robot rewards: formation, path-speed and control-effort terms.

Each term is a non-negative cost; the reward is ``-control_dt * sum_k w_k * term_k`` so an
episode's return is (minus) a time integral, comparable between control rates (the paper's
1 kHz and the RL rate), and a failure adds ``-w_failure`` once.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

__all__ = ["RewardWeights", "TERM_NAMES"]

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
