"""The env's Gymnasium spaces, as functions of an :class:`~fftenv.config.EnvConfig` (no env is built for them)."""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from .observations import layout

__all__ = ["observation_space", "action_space", "central_spaces"]


def observation_space(cfg) -> spaces.Box:
    """One robot's ``Box((D,), float32)``: unbounded but for the headings' cos/sin and relative
    headings in [-1, 1], the masks (neighbour and object slots) in [0, 1] and theta in [-pi, pi]."""
    L = layout(cfg.neighbour_slots, cfg.obs_mode, cfg.object_slots, cfg.obs_messages)
    dim = max(s.stop for s in L.values())
    low, high = np.full(dim, -np.inf, np.float32), np.full(dim, np.inf, np.float32)
    for name, sl in L.items():
        base = name.split("_", 1)[1] if name.startswith(("nbr", "obj")) else name
        if base in ("cos_theta", "sin_theta", "rel_heading"):
            low[sl], high[sl] = -1.0, 1.0
        elif base in ("mask", "hears_leader"):
            low[sl], high[sl] = 0.0, 1.0
        elif base == "theta":
            low[sl], high[sl] = -np.pi, np.pi
    return spaces.Box(low, high, (dim,), np.float32)


def action_space(cfg) -> spaces.Box:
    """One robot's ``Box((2,), float32)``: [-1, 1] (normalized), unbounded when ``tau_max is None`` (raw torques)."""
    bound = np.inf if cfg.tau_max is None else 1.0
    return spaces.Box(-bound, bound, (2,), np.float32)


def central_spaces(cfg) -> tuple[spaces.Box, spaces.Box]:
    """The centralized ``(observation, action)`` spaces: the robots' spaces concatenated, robot 1 first."""
    n, o, a = cfg.n_robots, observation_space(cfg), action_space(cfg)
    obs = spaces.Box(np.tile(o.low, n), np.tile(o.high, n), (n * o.shape[0],), np.float32)
    act = spaces.Box(np.tile(a.low, n), np.tile(a.high, n), (n * 2,), np.float32)
    return obs, act
