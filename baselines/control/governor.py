"""A command governor for torque-starved actuators: the guidance commands bounded to what the
torque limits can follow.

The paper's controller is derived without input limits; under tight limits its guidance (24)
asks for speeds and turn rates that the saturated torques cannot deliver, the inner loops'
errors grow while the torques sit at their limits (windup), and the formation falls behind
or breaks. The governor bounds the commands of (24)-(26) and (33) (the command saturation of
docs/paper-notes.md B20) from the actuators' authority, so the torque demand stays within the
limits:

* the speed command: ``v_max = v_margin * leader_speed`` (enough to close a gap to the slot at
  ``v_margin - 1`` of the leader's speed, and no more);
* the turn-rate command: ``omega_max = t_omega * a2 tau_max_omega``, the turn rate the
  angular torque builds from rest in ``t_omega`` seconds (``a2 = r / (2 I R)`` of (6), the
  nominal model the controller knows).

A limit the gain set already has is only ever tightened. It acts outside the compiled step (it
only sets the step's constants). ``GOVERNOR`` holds the two constants, chosen on
``torque-starved-v1``'s training seeds (docs/benchmark.md, Track B).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from fftenv.dynamics import RobotParams

from baselines.control.controller import BaselineGains, leader_speed

__all__ = ["GOVERNOR", "command_governor"]

#: (v_margin [-], t_omega [s]) of the governor, chosen by a grid on torque-starved-v1's training seeds
GOVERNOR = {"v_margin": 1.1, "t_omega": 0.3}


def command_governor(gains: BaselineGains, config, v_margin: float | None = None, t_omega: float | None = None,
                     robot: RobotParams | None = None) -> BaselineGains:
    """``gains`` with the speed and turn-rate commands bounded by the actuators' authority (module
    docstring). Needs torque limits (``config.tau_max``)."""
    v_margin = GOVERNOR["v_margin"] if v_margin is None else float(v_margin)
    t_omega = GOVERNOR["t_omega"] if t_omega is None else float(t_omega)
    if not (np.isfinite(v_margin) and v_margin > 1.0):
        raise ValueError(f"command_governor: v_margin > 1 violated (the robots must be able to catch up), got {v_margin!r}")
    if not (np.isfinite(t_omega) and t_omega > 0):
        raise ValueError(f"command_governor: t_omega > 0 s violated, got {t_omega!r}")
    if config.tau_max is None:
        raise ValueError("command_governor: the env has no torque limits (tau_max is None); nothing to govern")
    a2 = float(np.min((robot or RobotParams()).arrays(config.n_robots)["a2"]))
    v_max = v_margin * max(leader_speed(config), 1e-3)
    omega_max = t_omega * a2 * float(config.tau_max[1])
    v_max = v_max if gains.v_max is None else min(gains.v_max, v_max)
    omega_max = omega_max if gains.omega_max is None else min(gains.omega_max, omega_max)
    return replace(gains, name=f"{gains.name}+governor", v_max=max(v_max, 1.01 * gains.v_eps), omega_max=omega_max,
                   note=f"{gains.note}; command governor: v_max = {v_max:.3g} m/s, omega_max = {omega_max:.3g} rad/s")
