"""Delay and loss compensation of the neighbours' data: dead reckoning over the age of each slot.

Over a delayed, lossy link robot i holds, per in-neighbour j, the pose and the message
``(v-hat_j, theta-hat_j)`` that j sent ``a`` control steps ago (``a`` = the edge's delay plus the
steps since the last delivery; a real link stamps its packets). The observation's ``e_i^p`` (22)
is built from that stale position, so robot i steers to where j was. :class:`PredictorMailbox`
propagates j's position over the age with the unicycle (1) at j's last received speed and a turn
rate estimated from the last two headings received on the slot, and corrects ``e_i^p``:

    e_i^p(t) = e_i^p|obs - sum_j a_ij dp_j,
    dp_j = v-hat_j a dt sinc(omega_j a dt / 2) [cos, sin](theta-hat_j + omega_j a dt / 2)

(the chord of the arc at constant speed and turn rate). The messages of (24) are passed on as
received: extrapolating them with rates differenced from lossy, delayed estimates fed the rates'
noise into the guidance and was worse on long delays with bursty losses (docs/benchmark.md, Track
B). The robot uses nothing beyond what it received and the packets' age; without delays and
losses every age is 0 and it is the plain :class:`~fftenv.messages.LinkMailbox`.
"""

from __future__ import annotations

import numpy as np

from fftenv.messages import LinkMailbox
from fftenv.numerics import wrap_angle

__all__ = ["PredictorMailbox"]

#: bound of the turn rate estimated from two messages [rad/s]: a glitch between two deliveries
#: must not be extrapolated
OMEGA_BOUND = 10.0


class PredictorMailbox(LinkMailbox):
    """:class:`~fftenv.messages.LinkMailbox` that tracks each slot's age and corrects the
    observation's ``e_p`` for the neighbours' motion since their poses were measured
    (:meth:`correct_observation`; :class:`~baselines.control.controller.PaperController` calls it
    after :meth:`deliver`). ``dt``: the control period."""

    def __init__(self, sim, adjacency=None, dt: float | None = None):
        self.dt = float(sim.cfg.control_dt if dt is None else dt)
        super().__init__(sim, adjacency)

    def reset(self) -> None:
        super().reset()
        self._age = self._sent = self._rate = self._held = None  # per slot (B, N, K)
        self._step = 0
        self.displacement = None

    def deliver(self, messages: dict, t=None) -> dict:
        held = super().deliver(messages, t)  # what each slot holds: v-hat_j, theta-hat_j, a steps old
        links = self.sim.links()
        v, th = held["v_hat"], held["theta_hat"]
        if self._age is None or self._age.shape != v.shape:  # the first call: every slot holds j's current message
            self._step = 0
            self._age, self._sent, self._rate = np.zeros(v.shape), np.zeros(v.shape), np.zeros(v.shape)
        else:
            self._step += 1
            fresh = np.asarray(links["delivered"], bool)
            d = np.minimum(links["delay"], self._step)[None]  # the links' history starts at the reset
            age = np.where(fresh, d, self._age + 1.0)
            sent = self._step - age
            gap = (sent - self._sent) * self.dt
            new = fresh & (gap > 0)
            with np.errstate(divide="ignore", invalid="ignore"):
                om = np.clip(wrap_angle(th - self._held) / gap, -OMEGA_BOUND, OMEGA_BOUND)
            self._rate = np.where(new, om, self._rate)
            self._age, self._sent = age, np.where(new, sent, self._sent)
        self._held = th.copy()
        T = self._age * self.dt
        half = 0.5 * self._rate * T
        arc = v * T * np.sinc(half / np.pi)  # chord of the arc at constant speed and turn rate
        self.displacement = np.stack((arc * np.cos(th + half), arc * np.sin(th + half)), axis=-1) * self.mask[..., None]
        return held

    def correct_observation(self, obs: np.ndarray, layout: dict) -> np.ndarray:
        """``obs (B, N, D)`` with ``e_p`` (22) rebuilt for the neighbours' predicted positions."""
        if self.displacement is None:
            return obs
        w = np.asarray(self.weights, float)  # (B, N, K) the active graph's a_ij
        out = obs.copy()
        sl = layout["e_p"]
        out[..., sl] -= np.einsum("bnk,bnkc->bnc", w, self.displacement)
        return out
