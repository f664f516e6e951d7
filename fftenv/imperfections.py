"""Imperfect sensing, communication, models and actuation: validated once, applied batched.

Each model is a frozen dataclass built from an env keyword argument by ``from_spec`` (which
raises ``ValueError``/``TypeError`` naming the parameter) and written back by ``to_spec``.
``None`` (the default of every keyword) means the ideal case of the paper. The simulator
applies them through the stateful models of :mod:`fftenv.sensing`.

* :class:`SensorModel` (``sensing``): the pose measurement ``(x, y, theta)`` that every
  observation is built from (own pose, ``e_p``, neighbours' relative poses) is
  ``quantize(pose(t - delay) + bias + noise)``. The baseline controller reads its measurement
  from the observation, so its observers see the same noisy outputs a real robot's would.
* :class:`CommModel` (``comm``): neighbour data (the in-neighbours' poses in the observation and
  the ``e_p`` built from them, and the controller's messages through
  :class:`fftenv.messages.LinkMailbox`) arrive after a per-edge delay (control steps), are
  lost with a seeded probability (the receiver keeps the last value it received), independently
  per step or in bursts (:class:`GilbertElliott`, a two-state Markov channel per edge), and flow
  only over the edges of the active graph of a switching schedule.
* :class:`ActuatorModel` (``actuation``): torque rate limits and a first-order actuator lag, at
  the control rate (torque action mode), and an actuator fault (:class:`ActuatorFault`): one
  robot's torque effectiveness drops to a fraction at a random time of the episode.
* :class:`RobotRandomization` (``randomize_robot``): per-robot multiplicative factors on m, I, r, R
  drawn uniformly at every reset (domain randomization); controllers keep the nominal model.

Seed semantics: every random quantity is drawn from the env's RNG (``reset(seed)``): the
randomization factors at reset, and a seed for the per-step noise and packet losses (so an
episode is a function of ``reset(seed)`` and the actions). Nothing is drawn when a model is off,
so the ideal scenarios keep their random streams.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .graph import Graph, make_graph

__all__ = ["SensorModel", "CommModel", "GilbertElliott", "ActuatorModel", "ActuatorFault", "RobotRandomization",
           "MAX_DELAY_STEPS"]

#: the largest sensing or communication delay [control steps]; the history buffers hold
#: ``delay + 1`` poses per robot, so the limit is checked before they are allocated
MAX_DELAY_STEPS = 10_000


def _floats(name, value) -> np.ndarray:
    """``value`` as a float array; a non-numeric or ragged value names the parameter."""
    if isinstance(value, (str, bytes)) or value is None:
        raise TypeError(f"{name} must be numeric, got {value!r}")
    try:
        return np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"{name} must be numeric (a number or a regular array of numbers), got {value!r}") from None


def _float(name, value) -> float:
    if isinstance(value, (bool, np.bool_)):
        raise TypeError(f"{name} must be a number, got {value!r}")
    arr = _floats(name, value)
    if arr.ndim != 0:
        raise TypeError(f"{name} must be a single number, got {value!r}")
    return float(arr)


def _nonneg_pair(name, value):
    arr = _floats(name, value).reshape(-1)
    if arr.size == 1:
        arr = np.repeat(arr, 2)
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"{name} must be one or two finite values >= 0, got {value!r}")
    return (float(arr[0]), float(arr[1]))


#: sensor noise and bias standard deviations (m, rad) are bounded so that measured poses and the
#: observations built from them stay finite in float32
MAX_SENSOR_ERROR = 1e3


def _bounded_pair(name, value, limit):
    pair = _nonneg_pair(name, value)
    if max(pair) > limit:
        raise ValueError(f"{name} must be at most {limit:g} (fftenv.imperfections.MAX_SENSOR_ERROR), got {value!r}")
    return pair


def _check_keys(name, spec, known):
    if not isinstance(spec, dict):
        raise TypeError(f"{name}: expected a dict with keys {sorted(known)} (or None), got {type(spec).__name__}")
    unknown = set(spec) - set(known)
    if unknown:
        raise ValueError(f"{name}: unknown key(s) {sorted(unknown)}; known: {sorted(known)}")


def _steps(name, value):
    v = _float(name, value)
    if not np.isfinite(v) or v != int(v) or v < 0:
        raise ValueError(f"{name} must be an integer number of control steps >= 0, got {value!r}")
    if v > MAX_DELAY_STEPS:
        raise ValueError(f"{name} must be at most {MAX_DELAY_STEPS} control steps (the documented limit), got {value!r}")
    return int(v)


@dataclass(frozen=True)
class SensorModel:
    noise: tuple[float, float] = (0.0, 0.0)  # Gaussian std per step: position [m], heading [rad]
    bias: tuple[float, float] = (0.0, 0.0)  # std of a constant bias drawn per robot at reset
    quantization: tuple[float, float] = (0.0, 0.0)  # quantum [m], [rad]; 0: none
    delay: int = 0  # control steps

    KEYS = ("noise", "bias", "quantization", "delay")

    @classmethod
    def from_spec(cls, spec):
        if spec is None or isinstance(spec, cls):
            return spec
        _check_keys("sensing", spec, cls.KEYS)
        m = cls(noise=_bounded_pair("sensing.noise", spec.get("noise", 0.0), MAX_SENSOR_ERROR),
                bias=_bounded_pair("sensing.bias", spec.get("bias", 0.0), MAX_SENSOR_ERROR),
                quantization=_nonneg_pair("sensing.quantization", spec.get("quantization", 0.0)),
                delay=_steps("sensing.delay", spec.get("delay", 0)))
        return m if m.active else None

    @property
    def active(self) -> bool:
        return any(self.noise) or any(self.bias) or any(self.quantization) or self.delay > 0

    @property
    def random(self) -> bool:
        return any(self.noise) or any(self.bias)

    def to_spec(self):
        return {"noise": list(self.noise), "bias": list(self.bias), "quantization": list(self.quantization),
                "delay": self.delay}


@dataclass(frozen=True)
class GilbertElliott:
    """Bursty packet loss (``comm.gilbert_elliott``): a two-state Markov channel per edge.

    Each control step every edge's channel first moves good -> bad with probability ``p_gb`` and
    bad -> good with ``p_bg``; then the step's message is lost with probability ``loss_good`` or
    ``loss_bad`` of the new state. With ``loss_good = 0`` and ``loss_bad = 1`` (Gilbert's channel)
    the lost runs are the bad sojourns: geometric, of mean ``1 / p_bg`` steps.
    """

    p_gb: float  # per step, good -> bad
    p_bg: float  # per step, bad -> good
    loss_good: float = 0.0  # loss probability in the good state
    loss_bad: float = 1.0  # loss probability in the bad state

    KEYS = ("p_gb", "p_bg", "loss_good", "loss_bad")

    @classmethod
    def from_spec(cls, spec):
        if spec is None or isinstance(spec, cls):
            return spec
        _check_keys("comm.gilbert_elliott", spec, cls.KEYS)
        for k in ("p_gb", "p_bg"):
            if k not in spec:
                raise ValueError(f"comm.gilbert_elliott.{k} is required (a transition probability in (0, 1])")
        vals = {k: _float(f"comm.gilbert_elliott.{k}", spec.get(k, d)) for k, d in
                (("p_gb", None), ("p_bg", None), ("loss_good", 0.0), ("loss_bad", 1.0))}
        for k in ("p_gb", "p_bg"):
            if not (0.0 < vals[k] <= 1.0):
                raise ValueError(f"comm.gilbert_elliott.{k} must be a transition probability in (0, 1], got {spec[k]!r}")
        if not (0.0 <= vals["loss_good"] < 1.0):
            raise ValueError(f"comm.gilbert_elliott.loss_good must be a probability in [0, 1), got {spec['loss_good']!r}")
        if not (0.0 <= vals["loss_bad"] <= 1.0):
            raise ValueError(f"comm.gilbert_elliott.loss_bad must be a probability in [0, 1], got {spec['loss_bad']!r}")
        if vals["loss_bad"] < vals["loss_good"]:
            raise ValueError(f"comm.gilbert_elliott: loss_bad >= loss_good violated (the bad state loses more), got "
                             f"loss_good = {vals['loss_good']!r}, loss_bad = {vals['loss_bad']!r}")
        return cls(**vals)

    @property
    def stationary_bad(self) -> float:
        """The long-run share of steps in the bad state, ``p_gb / (p_gb + p_bg)``."""
        return self.p_gb / (self.p_gb + self.p_bg)

    @property
    def loss_rate(self) -> float:
        """The long-run share of lost messages."""
        pb = self.stationary_bad
        return (1.0 - pb) * self.loss_good + pb * self.loss_bad

    def to_spec(self):
        return {k: getattr(self, k) for k in self.KEYS}


@dataclass(frozen=True, eq=False)
class CommModel:
    delay: np.ndarray  # (N, N) int, control steps of the message j -> i (used where a_ij > 0)
    dropout: float = 0.0  # probability that a message is lost, per edge and control step
    topologies: tuple = ()  # Graphs of a switching schedule (each keeps Assumption 1)
    switch_period: float = 0.0  # s; graph k is active on [k T, (k+1) T), cyclically
    gilbert_elliott: GilbertElliott | None = None  # bursty losses instead of dropout's independent ones

    KEYS = ("delay", "dropout", "topologies", "switch_period", "gilbert_elliott")

    @classmethod
    def from_spec(cls, spec, n_robots, base_graph):
        if spec is None or isinstance(spec, cls):
            return spec
        _check_keys("comm", spec, cls.KEYS)
        raw = spec.get("delay", 0)
        if isinstance(raw, (bool, np.bool_)):
            raise TypeError(f"comm.delay must be a number of control steps, got {raw!r}")
        d = _floats("comm.delay", raw)
        if d.ndim == 0:
            d = np.full((n_robots, n_robots), _steps("comm.delay", d.item()))
        elif d.shape != (n_robots, n_robots) or not np.all(np.isfinite(d)) or np.any(d < 0) or np.any(d != np.round(d)):
            raise ValueError(f"comm.delay must be an integer >= 0 or an ({n_robots}, {n_robots}) array of them, got {raw!r}")
        elif d.max(initial=0) > MAX_DELAY_STEPS:
            raise ValueError(f"comm.delay must be at most {MAX_DELAY_STEPS} control steps (the documented limit), "
                             f"got {d.max():g}")
        d = d.astype(np.int64)
        d.setflags(write=False)
        p = _float("comm.dropout", spec.get("dropout", 0.0))
        if not (0.0 <= p < 1.0):
            raise ValueError(f"comm.dropout must be a probability in [0, 1), got {spec.get('dropout')!r}")
        tops = spec.get("topologies") or ()
        if isinstance(tops, (str, dict)) or not hasattr(tops, "__iter__"):
            raise TypeError(f"comm.topologies must be a list of graphs, got {tops!r}")
        graphs = []
        for k, g in enumerate(tops):
            try:
                gr = make_graph(g, n_robots)
                if isinstance(g, str):  # a named topology takes the base graph's pinning
                    gr = Graph(gr.adjacency, base_graph.pinning, name=gr.name)
            except ValueError as exc:  # the documented failure mode: a graph without a spanning tree
                raise ValueError(f"comm.topologies[{k}]: {exc}") from None
            except TypeError as exc:
                raise TypeError(f"comm.topologies[{k}]: {exc}") from None
            if not np.array_equal(gr.pinning, base_graph.pinning):
                raise ValueError(f"comm.topologies[{k}]: the pinning (who hears the leader) must equal the graph's "
                                 f"{base_graph.pinning.tolist()}; switching changes robot-to-robot links only")
            graphs.append(gr)
        T = _float("comm.switch_period", spec.get("switch_period", 0.0))
        if graphs and not (np.isfinite(T) and T > 0):
            raise ValueError(f"comm.switch_period must be > 0 s with topologies, got {spec.get('switch_period')!r}")
        ge = GilbertElliott.from_spec(spec.get("gilbert_elliott"))
        if ge is not None and p > 0:
            raise ValueError("comm: dropout and gilbert_elliott exclude each other (dropout is the memoryless case, "
                             "gilbert_elliott with loss_good = loss_bad = dropout)")
        m = cls(delay=d, dropout=p, topologies=tuple(graphs), switch_period=T, gilbert_elliott=ge)
        return m if m.active else None

    @property
    def active(self) -> bool:
        return bool(np.any(self.delay > 0)) or self.dropout > 0 or bool(self.topologies) or \
            self.gilbert_elliott is not None

    @property
    def max_delay(self) -> int:
        return int(self.delay.max(initial=0))

    def to_spec(self):
        out = {"delay": self.delay.tolist(), "dropout": self.dropout,
               "topologies": [g.to_dict() for g in self.topologies], "switch_period": self.switch_period}
        if self.gilbert_elliott is not None:
            out["gilbert_elliott"] = self.gilbert_elliott.to_spec()
        return out


@dataclass(frozen=True)
class ActuatorFault:
    """A loss of actuator effectiveness (``actuation.fault``): in every episode one robot, drawn
    uniformly, applies ``fraction`` times the torques (both channels) its actuators would apply,
    from a time drawn uniformly in ``window`` [s] to the episode's end. Both are drawn at reset
    from the episode's seed."""

    fraction: float  # torque effectiveness after the fault, in [0, 1)
    window: tuple[float, float]  # s, [earliest, latest] fault time

    KEYS = ("fraction", "window")

    @classmethod
    def from_spec(cls, spec):
        if spec is None or isinstance(spec, cls):
            return spec
        _check_keys("actuation.fault", spec, cls.KEYS)
        for k in cls.KEYS:
            if k not in spec:
                raise ValueError(f"actuation.fault.{k} is required")
        f = _float("actuation.fault.fraction", spec["fraction"])
        if not (0.0 <= f < 1.0):
            raise ValueError(f"actuation.fault.fraction must be an effectiveness in [0, 1), got {spec['fraction']!r}")
        w = _floats("actuation.fault.window", spec["window"]).reshape(-1)
        if w.shape != (2,) or not np.all(np.isfinite(w)) or not (0.0 <= w[0] <= w[1]):
            raise ValueError(f"actuation.fault.window must be two times [t0, t1] with 0 <= t0 <= t1 s, "
                             f"got {spec['window']!r}")
        return cls(fraction=f, window=(float(w[0]), float(w[1])))

    def sample(self, rng, n_robots: int, n_formations: int) -> tuple[np.ndarray, np.ndarray]:
        """``(robot (n,), time (n,))`` of the fault in ``n_formations`` episodes."""
        robot = rng.integers(n_robots, size=n_formations)
        return robot, rng.uniform(self.window[0], self.window[1], size=n_formations)

    def to_spec(self):
        return {"fraction": self.fraction, "window": list(self.window)}


@dataclass(frozen=True)
class ActuatorModel:
    rate_limit: tuple[float, float] | None = None  # N m / s on (tau_v, tau_omega)
    lag: float = 0.0  # s, time constant of tau' = (tau_cmd - tau) / lag
    fault: ActuatorFault | None = None  # one robot's effectiveness drop per episode

    KEYS = ("rate_limit", "lag", "fault")

    @classmethod
    def from_spec(cls, spec, action_mode):
        if spec is None or isinstance(spec, cls):
            return spec
        _check_keys("actuation", spec, cls.KEYS)
        rl = spec.get("rate_limit")
        if rl is not None:
            rl = _nonneg_pair("actuation.rate_limit", rl)
            if min(rl) <= 0:
                raise ValueError(f"actuation.rate_limit must be > 0 N m/s, got {spec['rate_limit']!r}")
        lag = _float("actuation.lag", spec.get("lag", 0.0))
        if not (np.isfinite(lag) and lag >= 0):
            raise ValueError(f"actuation.lag must be a finite time constant >= 0 s, got {spec.get('lag')!r}")
        m = cls(rate_limit=rl, lag=lag, fault=ActuatorFault.from_spec(spec.get("fault")))
        if m.active and action_mode != "torque":
            raise ValueError("actuation: rate limits, lag and faults act on torques; use action_mode='torque'")
        return m if m.active else None

    @property
    def active(self) -> bool:
        return self.rate_limit is not None or self.lag > 0 or self.fault is not None

    def to_spec(self):
        out = {"rate_limit": None if self.rate_limit is None else list(self.rate_limit), "lag": self.lag}
        if self.fault is not None:
            out["fault"] = self.fault.to_spec()
        return out


@dataclass(frozen=True)
class RobotRandomization:
    ranges: tuple  # ((name, lo, hi), ...) multiplicative factors, drawn uniformly per robot at reset

    NAMES = ("m", "I", "r", "R")

    @classmethod
    def from_spec(cls, spec):
        if spec is None or isinstance(spec, cls):
            return spec
        _check_keys("randomize_robot", spec, cls.NAMES)
        out = []
        for k in cls.NAMES:
            if k in spec:
                arr = _floats(f"randomize_robot.{k}", spec[k]).reshape(-1)
                if arr.shape != (2,):
                    raise ValueError(f"randomize_robot.{k} must be two factors [lo, hi], got {spec[k]!r}")
                lo, hi = float(arr[0]), float(arr[1])
                if not (0 < lo <= hi < np.inf):
                    raise ValueError(f"randomize_robot.{k} must be factors [lo, hi] with 0 < lo <= hi, got {spec[k]!r}")
                out.append((k, lo, hi))
        return cls(tuple(out)) if out else None

    def sample(self, rng, base: dict, n_formations: int) -> dict:
        """Per-formation parameter arrays ``(n, N)`` (keys of RobotParams.arrays) with the factors applied."""
        N = base["m"].shape[-1]
        p = {k: np.broadcast_to(v, (n_formations, N)).copy() for k, v in base.items()}
        for k, lo, hi in self.ranges:
            p[k] = p[k] * rng.uniform(lo, hi, size=(n_formations, N))
        p["a1"] = p["r"] / (2.0 * p["m"])  # (5)
        p["a2"] = p["r"] / (2.0 * p["I"] * p["R"])  # (6)
        return p

    def to_spec(self):
        return {k: [lo, hi] for k, lo, hi in self.ranges}
