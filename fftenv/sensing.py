"""The stateful imperfection models of :class:`~fftenv.simulator.FormationSim`, batched over B
formations: what the robots measure (:class:`Sensor`), what reaches them over the links
(:class:`Links`) and what the actuators apply (:class:`Actuator`).

Each holds the per-episode state of one model of :mod:`fftenv.imperfections` and has one job
method (``measure``, ``deliver``, ``apply``), called once per control step by the simulator.
Random draws come from the ``rng`` the simulator passes (its per-episode noise generator), in
a fixed order: sensor noise, then packet losses (with bursty losses: the channels' transitions,
then the losses; at a reset, the reset channels' start states).
"""

from __future__ import annotations

import numpy as np

__all__ = ["Sensor", "Links", "Actuator"]


class Sensor:
    """The pose sensor (``sensing``, a :class:`~fftenv.imperfections.SensorModel` or ``None`` for
    exact poses): ``quantize(pose(t - delay) + bias + noise)`` of every robot, ``(B, N, 3)``.

    ``width=4`` (the env's ``obs_messages``): each record also carries the robot's forward speed v, the one
    it sends its neighbours, measured at the pose's time (the sensor's delay) but otherwise exact: the
    model's noise, bias and quantization are the pose's (m, rad), and no speed sensor error is modelled.
    The random draws are the pose's only, so the option changes no other number."""

    def __init__(self, model, batch_size: int, n_robots: int, width: int = 3):
        self.model, self.B, self.N, self.W = model, batch_size, n_robots, int(width)
        self.delay = model.delay if model is not None else 0
        self._noise_std = None if model is None else np.array([model.noise[0], model.noise[0], model.noise[1]])
        self._bias_std = None if model is None else np.array([model.bias[0], model.bias[0], model.bias[1]])

    def reset(self, rng, pose, idx, full: bool) -> np.ndarray:
        """Start formations ``idx`` at the true ``pose (len(idx), N, width)`` (``full``: all of them,
        which clears the history); draws their biases, returns their first measurement."""
        if full:
            self.bias = np.zeros((self.B, self.N, 3))
            self._hist = np.zeros((self.delay + 1, self.B, self.N, self.W))  # true poses, a ring buffer
            self._head = 0
        m = self.model
        if m is not None and any(m.bias):
            self.bias[idx] = rng.standard_normal((len(idx), self.N, 3)) * self._bias_std
        self._hist[:, idx] = pose
        return self._corrupt(pose, rng, idx)

    def measure(self, pose, rng) -> np.ndarray:
        """After a step: record the true ``pose (B, N, width)``, return the (delayed) measurement."""
        L = self._hist.shape[0]
        self._head += 1
        self._hist[self._head % L] = pose
        return self._corrupt(self._hist[(self._head - self.delay) % L], rng)

    def _corrupt(self, pose, rng, idx=slice(None)):
        """Bias, noise and quantization on a true (delayed) ``pose``."""
        m = self.model
        out = pose.copy()
        if m is None:
            return out
        out[..., :3] += self.bias[idx]
        if any(m.noise):
            out[..., :3] += rng.standard_normal(out.shape[:-1] + (3,)) * self._noise_std
        qp, qh = m.quantization
        if qp > 0:
            out[..., :2] = qp * np.round(out[..., :2] / qp)
        if qh > 0:
            out[..., 2] = qh * np.round(out[..., 2] / qh)
        return out


class Links:
    """The communication links (``comm``, a :class:`~fftenv.imperfections.CommModel`): robot i's
    slot k (sender ``slots[i, k]``) receives that robot's measurement after the edge's delay,
    over the edges of the graph active at time t, unless the packet is lost (then the slot keeps
    the last value it received). ``weights`` (the slots' a_ij in each graph of the schedule).
    Losses are independent per step (``dropout``) or bursty (``gilbert_elliott``: ``bad (B, N, K)``
    is each slot's channel state, started from the stationary distribution at a reset)."""

    def __init__(self, model, graph, slots, mask, batch_size: int):
        self.model, self.B, self.slots = model, batch_size, slots
        rows = np.arange(slots.shape[0])[:, None]
        graphs = model.topologies or (graph,)
        # (G, N, K) weights a_ij of the slots in each graph of the schedule
        self.schedule = np.stack([np.asarray(g.adjacency)[rows, slots] * mask for g in graphs])
        self.delay = np.where(mask > 0, model.delay[rows, slots], 0)  # (N, K) control steps
        self._b = np.arange(batch_size)[:, None, None]

    def reset(self, meas, idx, full: bool, rng=None) -> None:
        """Start formations ``idx`` with every slot holding the sender's measurement ``meas``
        (``rng``: the noise stream, for the start states of bursty channels)."""
        if full:
            self._hist = np.zeros((self.model.max_delay + 1, self.B) + meas.shape[1:])  # sent measurements
            self._head = 0
            self.recv = np.zeros((self.B,) + self.slots.shape + meas.shape[2:])
            self.delivered = np.ones((self.B,) + self.slots.shape, dtype=bool)
            self.bad = np.zeros((self.B,) + self.slots.shape, dtype=bool)
        self._hist[:, idx] = meas
        self.recv[idx] = meas[:, self.slots]
        ge = self.model.gilbert_elliott
        if ge is not None:
            if rng is None:
                raise ValueError("Links.reset: rng is required with comm.gilbert_elliott (the channels' start states)")
            self.bad[idx] = rng.random((len(idx),) + self.slots.shape) < ge.stationary_bad

    def weights(self, t) -> np.ndarray:
        """``(B, N, K)`` slot weights a_ij of the graph active at each formation's time ``t (B,)``."""
        w = self.schedule
        if w.shape[0] == 1:
            return np.broadcast_to(w[0], (self.B,) + w.shape[1:])
        g = np.floor(t / self.model.switch_period + 1e-9).astype(np.int64) % w.shape[0]
        return w[g]

    def deliver(self, meas, t, rng) -> np.ndarray:
        """After a step: send every robot's measurement ``meas (B, N, W)`` (W = 3, the pose, or 4 with
        its speed); returns what each slot holds now, ``(B, N, K, W)`` (also ``recv``; ``delivered (B, N,
        K)``: got a fresh one)."""
        L = self._hist.shape[0]
        self._head += 1
        self._hist[self._head % L] = meas
        tslot = (self._head - self.delay) % L  # (N, K)
        cand = self._hist[tslot[None], self._b, self.slots[None]]  # (B, N, K, 3)
        ok = self.weights(t) > 0
        if self.model.dropout > 0:
            ok &= rng.random(ok.shape) >= self.model.dropout
        ge = self.model.gilbert_elliott
        if ge is not None:
            u = rng.random((2,) + ok.shape)
            self.bad = np.where(self.bad, u[0] >= ge.p_bg, u[0] < ge.p_gb)  # the channel's transition
            ok &= u[1] >= np.where(self.bad, ge.loss_bad, ge.loss_good)  # then the loss in its new state
        self.delivered = ok
        self.recv = np.where(ok[..., None], cand, self.recv)
        return self.recv


class Actuator:
    """The actuators (``actuation``, a :class:`~fftenv.imperfections.ActuatorModel`): a
    first-order lag, then a rate limit, at the control rate ``dt``, on the torques; with a fault,
    the faulty robot's torques are then scaled by the fault's fraction from its fault time on
    (the lag and the rate limit act on the healthy actuator's torque, kept in ``healthy``)."""

    def __init__(self, model, dt: float, batch_size: int = 1, n_robots: int = 1):
        self.model, self.dt, self.B, self.N = model, dt, batch_size, n_robots
        self._alpha = (1.0 - np.exp(-dt / model.lag)) if model.lag > 0 else None
        self._lim = None if model.rate_limit is None else dt * np.asarray(model.rate_limit)
        self.fault = model.fault
        if self.fault is not None:
            self.fault_robot = np.zeros(batch_size, dtype=np.int64)  # which robot fails in each formation
            self.fault_time = np.full(batch_size, np.inf)  # [s] from when
            self.healthy = np.zeros((batch_size, n_robots, 2))

    def reset(self, rng, idx) -> None:
        """Start formations ``idx`` (ints): draw their faults from the reset ``rng``."""
        if self.fault is None:
            return
        self.fault_robot[idx], self.fault_time[idx] = self.fault.sample(rng, self.N, len(idx))
        self.healthy[idx] = 0.0

    def effectiveness(self, t) -> np.ndarray:
        """``(B, N)``: the share of its torques each robot applies over the step from time ``t (B,)``."""
        eff = np.ones((self.B, self.N))
        if self.fault is not None:
            hit = np.flatnonzero(np.asarray(t) >= self.fault_time - 1e-9)
            eff[hit, self.fault_robot[hit]] = self.fault.fraction
        return eff

    def apply(self, u, prev, t=None) -> np.ndarray:
        """The torques ``(B, N, 2)`` applied over the next step (from time ``t (B,)``) for the
        command ``u``, given the torques ``prev`` applied over the last one."""
        if self.fault is not None:
            prev = self.healthy
        if self._alpha is not None:
            u = prev + self._alpha * (u - prev)
        if self._lim is not None:
            u = prev + np.clip(u - prev, -self._lim, self._lim)
        if self.fault is not None:
            self.healthy = u
            u = u * self.effectiveness(t)[..., None]
        return u
