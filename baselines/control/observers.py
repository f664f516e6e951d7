"""Extended state observers of the theta channel (7) and the q channel (15), batch-first.

Each channel is a third-order ESO driven by one measured output ``y`` (``theta_i`` or
``q_i = x_i cos(theta_i) + y_i sin(theta_i)``) with error ``e = y-hat - y`` (estimate minus
measurement, as in (8) and (16)):

    (7)  theta-hat'   = -b1 g1(e) + omega-hat
         omega-hat'   = -b2 g2(e) + sigma_omega-hat + a2 tau_omega
         sigma_omega' = -b3 g3(e)
    (15) q-hat'       = -gamma1 g1(e) + v-hat + omega-hat (-x sin(theta) + y cos(theta))
         v-hat'       = -gamma2 g2(e) + sigma_v-hat + a1 tau_v
         sigma_v'     = -gamma3 g3(e)

The injections ``g1, g2, g3`` distinguish the three observers compared in Section 4:

============ ======================= ================================== ==================================
observer     g1(e)                   g2(e)                              g3(e)
============ ======================= ================================== ==================================
``fftESO``   sig^a(e) + e            sig^(2a-1)(e) + 2 sig^a(e) + e     sig^(2a-1)(e) + 2 sig^a(e) + e
``ftESO``    sig^a(e)                sig^(2a-1)(e)                      sig^(3a-2)(e)      (ref. [26])
``lESO``     e                       e                                  e                  (ref. [29])
============ ======================= ================================== ==================================

The FFTESO's ``g2`` is the one of the error system (8) and the proof (10), which (15) prints
too; (7) drops the last ``+ e`` (docs/paper-notes.md, B3). The velocity and disturbance
estimates are read off the observer states: ``omega-hat, sigma_omega-hat`` from (7),
``v-hat, sigma_v-hat`` from (15); ``theta-hat`` is the filtered heading.

All arrays are ``(B, N)`` (B formations of N robots; a single env is B = 1). The pure
functions below hold the math; :class:`ExtendedStateObserver` keeps the state of both channels
and advances it by forward Euler over the control period.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import NamedTuple

import numpy as np

from fftenv.numerics import elementwise, jit, sig

__all__ = ["OBSERVERS", "OBSERVER_CODES", "FFTESO", "FTESO", "LESO", "ObserverGains", "EsoConsts", "injections",
           "eso_rates", "q_and_lever", "q_output", "q_lever", "INJECTION_NAMES", "ExtendedStateObserver"]

#: the observer names accepted everywhere (case-insensitive aliases in :func:`canonical_observer`)
OBSERVERS = ("fftESO", "ftESO", "lESO")
_ALIASES = {"ffteso": "fftESO", "fteso": "ftESO", "leso": "lESO"}


def canonical_observer(name: str) -> str:
    """``"FFTESO"``, ``"fftESO"``, ``"ffteso"`` -> ``"fftESO"``; unknown names raise ``ValueError``."""
    key = str(name).lower().replace("-", "").replace("_", "")
    if key not in _ALIASES:
        raise ValueError(f"observer must be one of {OBSERVERS}, got {name!r}")
    return _ALIASES[key]


@dataclass(frozen=True)
class ObserverGains:
    """Gains of (7) (``b1, b2, b3``) and (15) (``gamma1, gamma2, gamma3``) and the exponent ``alpha``.

    Defaults are Section 4's: ``b = gamma = (90, 2700, 27000)`` (= ``(3 w0, 3 w0^2, w0^3)``
    with ``w0 = 30`` rad/s), ``alpha = 0.95``. Validation (Theorems 1-2): all gains > 0,
    ``b1 b2 > b3``, ``gamma1 gamma2 > gamma3``, ``1/2 < alpha < 1``; a ``ValueError`` names the
    violated condition. :meth:`check` adds the FTESO's ``3 alpha - 2 > 0``.
    """

    b1: float = 90.0
    b2: float = 2700.0
    b3: float = 27000.0
    gamma1: float = 90.0
    gamma2: float = 2700.0
    gamma3: float = 27000.0
    alpha: float = 0.95

    def __post_init__(self):
        for k, v in asdict(self).items():
            if not np.isfinite(v):
                raise ValueError(f"observer gains: {k} must be finite, got {v!r}")
        for k in ("b1", "b2", "b3", "gamma1", "gamma2", "gamma3"):
            if not getattr(self, k) > 0:
                raise ValueError(f"observer gains: {k} > 0 violated ({k} = {getattr(self, k)!r})")
        if not self.b1 * self.b2 > self.b3:
            raise ValueError(f"observer gains: b1*b2 > b3 violated ({self.b1!r}*{self.b2!r} <= {self.b3!r}) "
                             "(Theorem 1)")
        if not self.gamma1 * self.gamma2 > self.gamma3:
            raise ValueError(f"observer gains: gamma1*gamma2 > gamma3 violated "
                             f"({self.gamma1!r}*{self.gamma2!r} <= {self.gamma3!r}) (Theorem 2)")
        if not 0.5 < self.alpha < 1.0:
            raise ValueError(f"observer gains: alpha must be in (0.5, 1), got {self.alpha!r}")

    @classmethod
    def bandwidth(cls, w0: float, alpha: float = 0.95) -> "ObserverGains":
        """Both channels at ``(3 w0, 3 w0^2, w0^3)`` (a triple pole at ``-w0`` for the LESO)."""
        g = (3.0 * w0, 3.0 * w0 ** 2, float(w0) ** 3)
        return cls(*g, *g, alpha=alpha)

    def consts(self, observer: str) -> "EsoConsts":
        """The gains and the observer's code for compiled code."""
        return EsoConsts(OBSERVER_CODES[canonical_observer(observer)], float(self.alpha), float(self.b1),
                         float(self.b2), float(self.b3), float(self.gamma1), float(self.gamma2), float(self.gamma3))

    def check(self, observer: str) -> "ObserverGains":
        """Validate the gains for a particular observer (the FTESO needs ``alpha > 2/3``)."""
        if canonical_observer(observer) == "ftESO" and not 3.0 * self.alpha - 2.0 > 0:
            raise ValueError(f"observer gains: the FTESO needs 3*alpha - 2 > 0 (sig^(3 alpha - 2)), "
                             f"i.e. alpha in (2/3, 1), got {self.alpha!r}")
        return self


#: the observer codes compiled code receives (:attr:`EsoConsts.kind`)
FFTESO, FTESO, LESO = 0, 1, 2
OBSERVER_CODES = {"fftESO": FFTESO, "ftESO": FTESO, "lESO": LESO}


class EsoConsts(NamedTuple):
    """:class:`ObserverGains` and the observer for compiled code (:meth:`ObserverGains.consts`)."""

    kind: int  # FFTESO, FTESO or LESO
    alpha: float
    b1: float  # (7)
    b2: float
    b3: float
    gamma1: float  # (15)
    gamma2: float
    gamma3: float


@jit(inline=True)
def injections(kind, e, alpha):
    """The output-error injections ``(g1, g2, g3)`` of observer ``kind`` (table in the module docstring)."""
    if kind == FFTESO:
        s_a = sig(e, alpha)
        g2 = sig(e, 2.0 * alpha - 1.0) + 2.0 * s_a + e  # (8)/(15), second and third rows
        return s_a + e, g2, g2  # (7)/(15), first row
    if kind == FTESO:  # ref. [26]: the fractional-power chain
        return sig(e, alpha), sig(e, 2.0 * alpha - 1.0), sig(e, 3.0 * alpha - 2.0)
    return e, e, e  # LESO, ref. [29]: the linear terms only


@jit(inline=True)
def eso_rates(k1, k2, k3, g1, g2, g3, z2, z3, u, coupling):
    """One third-order ESO channel (7) or (15) given its injections ``g = g(z1 - y)``:
    ``z1' = -k1 g1 + z2 + coupling``, ``z2' = -k2 g2 + z3 + u``, ``z3' = -k3 g3``. ``u`` is the
    known input (``a2 tau_omega`` or ``a1 tau_v``), ``coupling`` the known extra term of the first
    row (0 for (7); ``omega-hat * lever`` for (15)). The injections come in (rather than ``e``)
    because the control laws (30), (33), (35) reuse them before ``u`` is known."""
    return -k1 * g1 + z2 + coupling, -k2 * g2 + z3 + u, -k3 * g3


@jit(inline=True)
def q_and_lever(x, y, c, s):
    """(15) ``q = x cos(theta) + y sin(theta)`` and its lever ``dq/dtheta = -x sin(theta) + y cos(theta)``
    (``q' = v + omega * lever``); ``c, s = cos theta, sin theta``."""
    return x * c + y * s, y * c - x * s


def _q_output(x, y, theta):
    return q_and_lever(x, y, math.cos(theta), math.sin(theta))[0]


def _q_lever(x, y, theta):
    return q_and_lever(x, y, math.cos(theta), math.sin(theta))[1]


#: (15) ``q = x cos(theta) + y sin(theta)``, elementwise (a ufunc of :func:`q_and_lever`)
q_output = elementwise(_q_output)
#: ``dq/dtheta = -x sin(theta) + y cos(theta)``, elementwise (a ufunc of :func:`q_and_lever`)
q_lever = elementwise(_q_lever)


@jit
def _advance_rows(ec, z, x, y, theta, tau, a1, a2, dt, out, inj):
    """One forward-Euler step of both channels of every robot: ``(B, N)`` measurements, ``tau (B, N, 2)``."""
    for b in range(z.shape[2]):
        for i in range(z.shape[3]):
            th_h, om_h, sw_h = z[0, 0, b, i], z[1, 0, b, i], z[2, 0, b, i]
            q_h, v_h, sv_h = z[0, 1, b, i], z[1, 1, b, i], z[2, 1, b, i]
            q, lever = q_and_lever(x[b, i], y[b, i], math.cos(theta[b, i]), math.sin(theta[b, i]))
            e_t, e_q = th_h - theta[b, i], q_h - q
            g1t, g2t, g3t = injections(ec.kind, e_t, ec.alpha)
            g1q, g2q, g3q = injections(ec.kind, e_q, ec.alpha)
            d1, d2, d3 = eso_rates(ec.b1, ec.b2, ec.b3, g1t, g2t, g3t, om_h, sw_h, a2[i] * tau[b, i, 1], 0.0)  # (7)
            out[0, 0, b, i], out[1, 0, b, i], out[2, 0, b, i] = th_h + dt * d1, om_h + dt * d2, sw_h + dt * d3
            d1, d2, d3 = eso_rates(ec.gamma1, ec.gamma2, ec.gamma3, g1q, g2q, g3q, v_h, sv_h, a1[i] * tau[b, i, 0],
                                   om_h * lever)  # (15)
            out[0, 1, b, i], out[1, 1, b, i], out[2, 1, b, i] = q_h + dt * d1, v_h + dt * d2, sv_h + dt * d3
            inj[0, b, i], inj[1, b, i], inj[2, b, i], inj[3, b, i] = e_t, g1t, g2t, g3t
            inj[4, b, i], inj[5, b, i], inj[6, b, i], inj[7, b, i] = e_q, g1q, g2q, g3q


#: the names of :attr:`ExtendedStateObserver.inj`, in the order of compiled code's ``inj (8, B, N)``
INJECTION_NAMES = ("e_theta", "g1_theta", "g2_theta", "g3_theta", "e_q", "g1_q", "g2_q", "g3_q")


class ExtendedStateObserver:
    """The two ESO channels (7) and (15) of N robots in B formations.

    The state lives in one array ``z (3, 2, B, N)``: rows ``z1, z2, z3`` of the ESO, channel 0 the
    theta channel (7) ``(theta-hat, omega-hat, sigma_omega-hat)``, channel 1 the q channel (15)
    ``(q-hat, v-hat, sigma_v-hat)``; the attributes ``theta_hat, omega_hat, sigma_omega_hat,
    q_hat, v_hat, sigma_v_hat`` are ``(B, N)`` views of it. Both channels share one evaluation
    of the injections (the gains are per-channel arrays).

    Usage per control step (time ``t_k``, measurement ``(x, y, theta)`` with ``theta``
    unwrapped): the estimates are what the control laws use at ``t_k``; :meth:`step` integrates
    one forward-Euler step of length ``dt`` with the torque actually applied over
    ``[t_k, t_k + dt)`` and leaves the errors and injections at ``t_k`` in :attr:`inj`. The
    controller's compiled step (:mod:`baselines.control.step`) does the same with the same
    functions and hands its result over with :meth:`load_state`.

    ``init="measurement"`` (default) starts ``theta-hat(0) = theta(0)``, ``q-hat(0) = q(0)``,
    all velocity and disturbance estimates 0; ``init="zero"`` starts every estimate at 0.
    """

    def __init__(self, observer: str = "fftESO", gains: ObserverGains | None = None,
                 a1=0.2055, a2=0.2537, init: str = "measurement"):
        self.observer = canonical_observer(observer)
        self.gains = (gains if gains is not None else ObserverGains()).check(self.observer)
        if init not in ("measurement", "zero"):
            raise ValueError(f"observer init must be 'measurement' or 'zero', got {init!r}")
        self.init_mode = init
        self.consts = self.gains.consts(self.observer)
        self.a1, self.a2 = np.asarray(a1, dtype=float), np.asarray(a2, dtype=float)
        self.z: np.ndarray | None = None
        self.inj: dict[str, np.ndarray] = {}

    def _component(row: int, channel: int, doc: str):
        """A ``(B, N)`` view of one state component; assigning replaces it (copy-on-write, so
        views handed out earlier, e.g. the estimates used at ``t_k``, keep their values)."""

        def get(self):
            return None if self.z is None else self.z[row, channel]

        def set(self, value):
            z = self.z.copy()
            z[row, channel] = value
            self.z = z

        return property(get, set, doc=doc)

    theta_hat = _component(0, 0, "(7) theta-hat")
    omega_hat = _component(1, 0, "(7) omega-hat")
    sigma_omega_hat = _component(2, 0, "(7) sigma_omega-hat")
    q_hat = _component(0, 1, "(15) q-hat")
    v_hat = _component(1, 1, "(15) v-hat")
    sigma_v_hat = _component(2, 1, "(15) sigma_v-hat")
    del _component

    @property
    def initialized(self) -> bool:
        return self.z is not None

    @property
    def inj(self) -> dict[str, np.ndarray]:
        """The errors ``e_theta, e_q`` (estimate minus measurement) and injections ``g1_theta, g2_theta,
        g3_theta, g1_q, g2_q, g3_q`` of (7), (15) at the last step's ``t_k`` (``(B, N)`` each)."""
        if callable(self._inj):  # built on demand (PaperController's compiled path)
            self._inj = self._inj()
        return self._inj

    @inj.setter
    def inj(self, value):
        self._inj = value

    #: ``(row, channel)`` of each estimate in :attr:`z`
    COMPONENTS = {"theta_hat": (0, 0), "omega_hat": (1, 0), "sigma_omega_hat": (2, 0),
                  "q_hat": (0, 1), "v_hat": (1, 1), "sigma_v_hat": (2, 1)}

    def load_state(self, z: np.ndarray, injections=None) -> None:
        """Take the state ``z (3, 2, B, N)`` of a step computed elsewhere (the compiled
        controller), with the errors and injections of that step (a dict, or a callable that
        builds it on first read of :attr:`inj`)."""
        self.z = z
        if injections is not None:
            self.set_injections(injections)

    def set_injections(self, injections) -> None:
        """Set what :attr:`inj` returns: a dict, or a callable that builds it on first read."""
        self._inj = injections

    def correct(self, **deltas) -> None:
        """Add ``deltas`` (``(B, N)`` each, keyed by estimate: ``v_hat=..., omega_hat=...``, see
        :data:`COMPONENTS`) to the estimates, e.g. to tell the observers that another torque
        than the one they were advanced with was applied. Copy-on-write, like the attributes:
        views handed out earlier keep their values."""
        unknown = set(deltas) - set(self.COMPONENTS)
        if unknown:
            raise ValueError(f"unknown estimates {sorted(unknown)}; choose from {sorted(self.COMPONENTS)}")
        z = self.z.copy()
        for name, d in deltas.items():
            row, channel = self.COMPONENTS[name]
            z[row, channel] = z[row, channel] + d
        self.z = z

    def initialize(self, x, y, theta, index=None):
        """Set the state from the first measurement (all formations, or the boolean ``index (B,)``)."""
        theta = np.asarray(theta, dtype=float)
        y0 = np.stack((theta, q_output(x, y, theta)))  # (2, B, N)
        if self.init_mode == "zero":
            y0 = np.zeros_like(y0)
        if index is None or not self.initialized:
            self.z = np.zeros((3,) + y0.shape)
            self.z[0] = y0
            return
        self.z[:, :, index] = 0.0
        self.z[0][:, index] = y0[:, index]

    def step(self, x, y, theta, tau, dt: float) -> None:
        """One forward-Euler step over ``dt`` of (7), (15) from the measurement ``(x, y, theta)``
        ``(B, N)`` at ``t_k`` with the applied torques ``tau (B, N, 2)``; :attr:`inj` gets the
        errors and injections at ``t_k``. ``z`` becomes a new array (earlier views keep the
        estimates at ``t_k``)."""
        f = lambda a: np.ascontiguousarray(np.broadcast_to(np.asarray(a, dtype=float), self.z.shape[2:]))  # noqa: E731
        B, N = self.z.shape[2:]
        zn, inj = np.empty_like(self.z), np.empty((8, B, N))
        _advance_rows(self.consts, np.ascontiguousarray(self.z), f(x), f(y), f(theta),
                      np.ascontiguousarray(np.broadcast_to(np.asarray(tau, dtype=float), (B, N, 2))),
                      np.ascontiguousarray(np.broadcast_to(self.a1, (N,)), dtype=float),
                      np.ascontiguousarray(np.broadcast_to(self.a2, (N,)), dtype=float), float(dt), zn, inj)
        self.z = zn
        self.inj = dict(zip(INJECTION_NAMES, inj))

    def estimates(self) -> dict[str, np.ndarray]:
        """Copies of the current estimates, each ``(B, N)``."""
        return {k: getattr(self, k).copy() for k in
                ("theta_hat", "omega_hat", "sigma_omega_hat", "q_hat", "v_hat", "sigma_v_hat")}
