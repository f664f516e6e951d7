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

from dataclasses import asdict, dataclass

import numpy as np

from fftenv.numerics import sig

__all__ = ["OBSERVERS", "ObserverGains", "injections", "eso_rhs", "q_output", "q_lever",
           "ExtendedStateObserver"]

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

    def check(self, observer: str) -> "ObserverGains":
        """Validate the gains for a particular observer (the FTESO needs ``alpha > 2/3``)."""
        if canonical_observer(observer) == "ftESO" and not 3.0 * self.alpha - 2.0 > 0:
            raise ValueError(f"observer gains: the FTESO needs 3*alpha - 2 > 0 (sig^(3 alpha - 2)), "
                             f"i.e. alpha in (2/3, 1), got {self.alpha!r}")
        return self


def injections(observer: str, e: np.ndarray, alpha: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The output-error injections ``(g1, g2, g3)`` of an observer (table in the module docstring)."""
    if observer == "fftESO":
        s_a = sig(e, alpha)
        g1 = s_a + e  # (7)/(15), first row
        g2 = sig(e, 2.0 * alpha - 1.0) + 2.0 * s_a + e  # (8)/(15), second and third rows
        return g1, g2, g2
    if observer == "ftESO":  # ref. [26]: the fractional-power chain
        return sig(e, alpha), sig(e, 2.0 * alpha - 1.0), sig(e, 3.0 * alpha - 2.0)
    if observer == "lESO":  # ref. [29]: the linear terms only
        return e, e, e
    raise ValueError(f"observer must be one of {OBSERVERS}, got {observer!r}")


def eso_rhs(z1, z2, z3, y, u, coupling, k1, k2, k3, observer, alpha):
    """Right-hand side of one third-order ESO channel, elementwise on ``(B, N)`` arrays.

    ``z1' = -k1 g1(e) + z2 + coupling``, ``z2' = -k2 g2(e) + z3 + u``, ``z3' = -k3 g3(e)``
    with ``e = z1 - y``. ``u`` is the known input (``a2 tau_omega`` or ``a1 tau_v``) and
    ``coupling`` the known extra term of the first row (0 for (7); ``omega-hat * lever`` for (15)).
    Returns ``(dz1, dz2, dz3, g1, g2, g3)``; the injections are reused by the control laws.
    """
    g1, g2, g3 = injections(observer, z1 - y, alpha)
    return -k1 * g1 + z2 + coupling, -k2 * g2 + z3 + u, -k3 * g3, g1, g2, g3


def q_output(x, y, theta):
    """(15) ``q = x cos(theta) + y sin(theta)``."""
    return x * np.cos(theta) + y * np.sin(theta)


def q_lever(x, y, theta):
    """``dq/dtheta = -x sin(theta) + y cos(theta)``: ``q' = v + omega * lever`` (15)."""
    return -x * np.sin(theta) + y * np.cos(theta)


class ExtendedStateObserver:
    """The two ESO channels (7) and (15) of N robots in B formations.

    The state lives in one array ``z (3, 2, B, N)``: rows ``z1, z2, z3`` of the ESO, channel 0 the
    theta channel (7) ``(theta-hat, omega-hat, sigma_omega-hat)``, channel 1 the q channel (15)
    ``(q-hat, v-hat, sigma_v-hat)``; the attributes ``theta_hat, omega_hat, sigma_omega_hat,
    q_hat, v_hat, sigma_v_hat`` are ``(B, N)`` views of it. Both channels share one evaluation
    of the injections (the gains are per-channel arrays).

    Usage per control step (time ``t_k``, measurement ``(x, y, theta)`` with ``theta``
    unwrapped): :meth:`innovate` computes the errors and injections from the current state;
    the estimates and :attr:`inj` are what the control laws use at ``t_k``; then
    :meth:`advance` integrates one forward-Euler step of length ``dt`` with the torque actually
    applied over ``[t_k, t_k + dt)``.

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
        g = self.gains
        # per-channel gains, shape (2, 1, 1): channel 0 = (7) b, channel 1 = (15) gamma
        self._k = tuple(np.array([[[kb]], [[kg]]]) for kb, kg in ((g.b1, g.gamma1), (g.b2, g.gamma2), (g.b3, g.gamma3)))
        self.a1, self.a2 = np.asarray(a1, dtype=float), np.asarray(a2, dtype=float)
        self.z: np.ndarray | None = None
        self.inj: dict[str, np.ndarray] = {}
        self._rates = None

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
        """The errors and injections of the last :meth:`innovate` (see there)."""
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
        builds it on first read of :attr:`inj`); the rates of an earlier :meth:`innovate` are
        dropped."""
        self.z = z
        self._rates = None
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

    def innovate(self, x, y, theta):
        """Errors and injections at the current state for measurement ``(x, y, theta)`` ``(B, N)``.

        Fills :attr:`inj` with ``e_theta, g1_theta, g2_theta, g3_theta, e_q, g1_q, g2_q, g3_q``
        (the ``g`` of (7) and (15)); the control laws (30), (33), (35) reuse them.
        """
        z, (k1, k2, k3) = self.z, self._k
        c, s = np.cos(theta), np.sin(theta)
        meas = np.empty(z.shape[1:])  # (2, B, N): the measured theta and q = x cos(theta) + y sin(theta) of (15)
        meas[0] = theta
        meas[1] = x * c + y * s
        coupling = np.zeros_like(meas)
        coupling[1] = z[1, 0] * (y * c - x * s)  # (15): omega-hat (-x sin(theta) + y cos(theta))
        # (7) and (15) together; the known inputs a2 tau_omega, a1 tau_v are added in advance()
        d1, d2, d3, g1, g2, g3 = eso_rhs(z[0], z[1], z[2], meas, 0.0, coupling, k1, k2, k3, self.observer,
                                         self.gains.alpha)
        e = z[0] - meas
        self.inj = {"e_theta": e[0], "g1_theta": g1[0], "g2_theta": g2[0], "g3_theta": g3[0],
                    "e_q": e[1], "g1_q": g1[1], "g2_q": g2[1], "g3_q": g3[1]}
        r = np.empty_like(z)
        r[0], r[1], r[2] = d1, d2, d3
        self._rates = r
        return self.inj

    def advance(self, tau: np.ndarray, dt: float):
        """One forward-Euler step over ``dt`` with the applied torques ``tau (B, N, 2)``
        (uses the rates of the last :meth:`innovate`)."""
        if self._rates is None:
            raise RuntimeError("advance() needs a preceding innovate() at the same step")
        r = self._rates
        r[1, 0] += self.a2 * tau[..., 1]  # (7): + a2 tau_omega
        r[1, 1] += self.a1 * tau[..., 0]  # (15): + a1 tau_v
        self.z = self.z + dt * r  # a new array: earlier views keep the estimates at t_k
        self._rates = None

    def estimates(self) -> dict[str, np.ndarray]:
        """Copies of the current estimates, each ``(B, N)``."""
        return {k: getattr(self, k).copy() for k in
                ("theta_hat", "omega_hat", "sigma_omega_hat", "q_hat", "v_hat", "sigma_v_hat")}
