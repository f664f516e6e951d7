"""The paper's closed loop in continuous time: one ODE, integrated by a fixed-step RK4.

:class:`PaperController` is the *sampled-data* controller a robot would run: observers and
tracking differentiators advanced by forward Euler, torques held over ``control_dt``. Its
distance to the paper's continuous-time closed loop (which the paper integrates with ode45) is
first order in ``control_dt``. This module integrates the continuous closed loop itself:

* the plant (1)-(2) with the disturbances, and the leader (phi-dot = v_s - omega_s, (27));
* both ESO channels (7), (15) (any of the three observers of :mod:`baselines.control.observers`);
* the three tracking differentiators of ``v_id, theta_id, omega_id`` (Remark 2);
* the laws (22), (24)-(26), (30), (33), (35), evaluated at every RK4 stage (as ode45 does),
  not held.

:class:`ClosedLoop` is the right-hand side ``y' = f(t, y)`` built from the project's pure
functions (``baselines.control.observers.eso_rhs``, ``baselines.control.differentiator.td_rhs``,
``baselines.control.laws``, ``fftenv.dynamics.unicycle_rhs``, ``fftenv.leader.path_update_rate``): the
NumPy reference, also what ``benchmarks/bench_reproduce.py`` hands to ``scipy.integrate.solve_ivp``.
:func:`simulate_continuous` integrates it with the classical RK4 at a fixed step ``h``, in
NumPy or, when numba is importable (``fftenv.numerics.compiled_loader``), in one compiled call
(:mod:`baselines.control._numba_continuous`, the same numbers to about 1e-14).

State of one formation (``M = 17 N + 2`` entries): plant ``(N, 5)`` ``[x, y, theta, v, omega]``,
leader ``(2,)`` ``[phi, omega_s]``, ESO ``(6, N)`` ``[theta-hat, omega-hat, sigma_omega-hat,
q-hat, v-hat, sigma_v-hat]``, differentiators ``(6, N)`` ``[z1, z2]`` of ``v_id, theta_id,
omega_id``. ``theta`` is the plant's own (continuous) heading, so no unwrapping of the
measurement is needed; ``theta_id`` (25) is unwrapped against the theta differentiator's state
``z1`` and held at it where ``v_id < v_eps``. Initial state as the sampled-data controller's:
``theta-hat(0) = theta(0)``, ``q-hat(0) = q(0)``, other estimates 0; ``z1(0) = u(0)``, ``z2(0) = 0``.

Supported configs: torque action mode, ideal sensing and links, no robot randomization (what
the paper simulates); torque limits ``tau_max`` are applied (the observers see the clipped
torque, as in the sampled-data loop). The controller's model knowledge is the nominal Table 1
``a1, a2`` (as :class:`PaperController`'s default), the plant simulates ``config.robot``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fftenv.config import make_config
from fftenv.disturbances import SinusoidCoeffs, evaluate
from fftenv.dynamics import RobotParams, unicycle_rhs
from fftenv.formation import formation_error
from fftenv.kernels import path_spec
from fftenv.leader import path_update_rate
from fftenv.numerics import compiled_loader, wrap_angle
from fftenv.observations import neighbour_table
from fftenv.simulator import FormationSim

from baselines.control.controller import make_gains
from baselines.control.differentiator import td_rhs
from baselines.control.laws import guidance, neighbour_velocity_sum, omega_id_law, tau_omega_law, tau_v_law
from baselines.control.observers import canonical_observer, eso_rhs, q_lever, q_output

__all__ = ["ClosedLoop", "ContinuousRun", "simulate_continuous", "numba_available", "BACKENDS"]

BACKENDS = ("auto", "numpy", "numba")



_load_numba = compiled_loader("baselines.control._numba_continuous")  # the module, or False without numba


def numba_available() -> bool:
    """Whether the compiled integrator can be used (numba importable, not disabled by
    ``FFTENV_DISABLE_NUMBA=1``)."""
    return _load_numba() is not False


def _check_config(cfg):
    if cfg.action_mode != "torque":
        raise ValueError(f"config: the continuous closed loop drives torques, got action_mode={cfg.action_mode!r}")
    for k in ("sensing", "comm", "actuation", "randomize_robot"):
        if getattr(cfg, k, None) is not None:
            raise ValueError(f"config: the continuous closed loop models ideal robots and links; {k} must be None")


class ClosedLoop:
    """The continuous closed loop of Section 4 as ``y' = f(t, y)`` for B formations.

    ``coeffs``: the disturbance coefficients batched ``(B, N, 2[, K])`` (e.g. a reset
    :class:`~fftenv.simulator.FormationSim`'s ``coeffs``); default: ``config.disturbance``
    sampled with ``default_rng(0)`` for one formation. :meth:`rhs` works on ``(B, M)`` states;
    calling the object with a flat ``(B * M,)`` state is the ``solve_ivp`` interface.
    """

    def __init__(self, cfg, observer="fftESO", gains="paper", coeffs=None):
        _check_config(cfg)
        self.cfg, self.N = cfg, cfg.n_robots
        self.obs = canonical_observer(observer)
        self.g = make_gains(gains)
        self.g.observer.check(self.obs)
        if self.g.v_max is not None or self.g.omega_max is not None or self.g.q_anchor:
            raise ValueError("simulate_continuous: the command saturation (v_max, omega_max, B20) and q_anchor (B21) "
                             "are sampled-data options; use a gain set without them (e.g. 'paper')")
        self.p = cfg.robot.arrays(self.N)
        nominal = RobotParams().arrays(self.N)
        self.a1, self.a2 = nominal["a1"], nominal["a2"]  # the controller's model knowledge (5)-(6)
        A = np.asarray(cfg.graph.adjacency)
        self.slots, mask = neighbour_table(A, max(1, cfg.graph.max_in_degree))
        self.w = A[np.arange(self.N)[:, None], self.slots] * mask
        self.pin = np.asarray(cfg.graph.pinning, float)
        self.s_i = np.asarray(cfg.graph.s, float)
        self.H = np.asarray(cfg.graph.H)
        self.tau_max = None if cfg.tau_max is None else np.asarray(cfg.tau_max, float)
        if coeffs is None:
            d = cfg.disturbance.sample(np.random.default_rng(0), self.N)
            coeffs = SinusoidCoeffs(*(x[None] for x in (d.c, d.A, d.w, d.phi)))
        self.dist = coeffs
        self.B = coeffs.c.shape[0]
        self.M = 17 * self.N + 2
        self.n_calls = 0

    # ------------------------------------------------------------------ layout
    def unpack(self, y):
        """``(s (B, N, 5), lead (B, 2), eso (6, B, N), td (6, B, N))`` views/copies of ``y (B, M)``
        (or flat ``(B * M,)``)."""
        N = self.N
        y = np.asarray(y).reshape(-1, self.M)
        B = y.shape[0]
        s = y[:, :5 * N].reshape(B, N, 5)
        lead = y[:, 5 * N:5 * N + 2]
        eso = y[:, 5 * N + 2:11 * N + 2].reshape(B, 6, N).transpose(1, 0, 2)
        td = y[:, 11 * N + 2:].reshape(B, 6, N).transpose(1, 0, 2)
        return s, lead, eso, td

    def pack(self, s, lead, eso, td):
        B = s.shape[0]
        return np.concatenate((s.reshape(B, -1), lead.reshape(B, 2), eso.transpose(1, 0, 2).reshape(B, -1),
                               td.transpose(1, 0, 2).reshape(B, -1)), axis=1)

    # ------------------------------------------------------------------ the controller
    def laws(self, s, lead, eso, td):
        """The controller at one instant: ``(v_id, theta_id, omega_id, tau (B, N, 2), e_p, T, ESO rates)``."""

        cfg, og, cg = self.cfg, self.g.observer, self.g.control
        x, y, th = s[..., 0], s[..., 1], s[..., 2]
        phi = lead[:, 0]
        p_r, T = cfg.path.point(phi), cfg.path.tangent(phi)
        e_p = formation_error(s[..., :2], cfg.formation, p_r, self.H, self.pin)  # (22)
        th_h, om_h, sw_h, q_h, v_h, sv_h = eso
        zero = 0.0
        # (7) and (15): rates without the known inputs a2 tau_omega, a1 tau_v (added below)
        d_th, d_om, d_sw, g1t, g2t, _ = eso_rhs(th_h, om_h, sw_h, th, zero, zero, og.b1, og.b2, og.b3, self.obs, og.alpha)
        d_q, d_v, d_sv, g1q, g2q, _ = eso_rhs(q_h, v_h, sv_h, q_output(x, y, th), zero, om_h * q_lever(x, y, th),
                                              og.gamma1, og.gamma2, og.gamma3, self.obs, og.alpha)
        nbr = neighbour_velocity_sum(v_h[:, self.slots] * (self.w > 0), th_h[:, self.slots], self.w)
        # the observation leader_ff = a_i0 (dp_r/dphi) v_s, as the sampled-data controller sees it
        leader_ff = self.pin[:, None] * (cfg.leader.v_s * T[:, None, :])
        vt = guidance(e_p, nbr, leader_ff, self.pin, self.s_i, cg.k_p, cg.beta_p)  # (24)
        v_id = np.hypot(vt[..., 0], vt[..., 1])  # (26)
        z1v, z2v, z1t, z2t, z1w, z2w = td
        th_id = z1t + wrap_angle(np.arctan2(vt[..., 1], vt[..., 0]) - z1t)  # (25), unwrapped
        th_id = np.where(v_id < self.g.v_eps, z1t, th_id)  # (25) held where v_id < v_eps
        e_v = v_h - v_id  # (28)
        tau_v = tau_v_law(e_v, g2q, sv_h, z2v, self.a1, og.gamma2, cg.k_v, cg.beta_v)  # (30)
        e_th = th_h - th_id  # (31)
        om_id = omega_id_law(e_th, g1t, z2t, og.b1, cg.k_theta, cg.beta_theta)  # (33)
        tau_w = tau_omega_law(om_h - om_id, e_th, g2t, sw_h, z2w, self.a2, og.b2, cg.k_omega, cg.beta_omega)  # (35)
        tau = np.stack((tau_v, tau_w), axis=-1)
        if self.tau_max is not None:
            tau = np.clip(tau, -self.tau_max, self.tau_max)
        return v_id, th_id, om_id, tau, e_p, T, (d_th, d_om, d_sw, d_q, d_v, d_sv)

    def initial(self, s0, lead0):
        """The closed loop's initial state ``(B, M)`` for plant ``s0 (B, N, 5)`` and leader ``lead0 (B, 2)``."""

        s0 = np.asarray(s0, float).reshape(-1, self.N, 5)
        lead0 = np.asarray(lead0, float).reshape(-1, 2)
        B = s0.shape[0]
        eso = np.zeros((6, B, self.N))
        eso[0] = s0[..., 2]  # theta-hat(0) = theta(0)
        eso[3] = q_output(s0[..., 0], s0[..., 1], s0[..., 2])  # q-hat(0) = q(0)
        td = np.zeros((6, B, self.N))
        td[2] = s0[..., 2]  # theta_id's branch nearest theta(0)
        v_id, th_id, _, _, _, _, _ = self.laws(s0, lead0, eso, td)
        td[0], td[2] = v_id, th_id
        _, _, om_id, _, _, _, _ = self.laws(s0, lead0, eso, td)
        td[4] = om_id
        return self.pack(s0, lead0, eso, td)

    # ------------------------------------------------------------------ the right-hand side
    def rhs(self, t, y):
        """``y' (B, M)`` at time ``t`` (scalar) for ``y (B, M)``."""

        self.n_calls += 1
        s, lead, eso, td = self.unpack(y)
        B = s.shape[0]
        v_id, th_id, om_id, tau, e_p, T, rates = self.laws(s, lead, eso, td)
        ds = unicycle_rhs(s, tau, evaluate(self.dist, np.full(B, float(t))), self.p)  # (1)-(2)
        dl = np.empty((B, 2))
        dl[:, 0] = self.cfg.leader.v_s - lead[:, 1]  # phi-dot = v_s - omega_s
        dl[:, 1] = path_update_rate(lead[:, 1], T, e_p, self.pin, self.cfg.leader) \
            if self.cfg.leader.mode == "adaptive" else 0.0  # (27)
        d_th, d_om, d_sw, d_q, d_v, d_sv = rates
        deso = np.stack((d_th, d_om + self.a2 * tau[..., 1], d_sw, d_q, d_v + self.a1 * tau[..., 0], d_sv))  # (7), (15)
        p = self.g.td
        dtd = np.stack((*td_rhs(td[0], td[1], v_id, p), *td_rhs(td[2], td[3], th_id, p),
                        *td_rhs(td[4], td[5], om_id, p)))  # Remark 2
        return self.pack(ds, dl, deso, dtd)

    def __call__(self, t, y):
        """``solve_ivp`` interface: flat ``(B * M,)`` in and out."""
        return self.rhs(t, np.asarray(y).reshape(-1, self.M)).ravel()


@dataclass
class ContinuousRun:
    """Result of :func:`simulate_continuous`. ``t (T,)`` the recorded times (0, every
    ``record_every`` steps, and ``t_end``), ``y (T, B, M)`` the closed-loop states there;
    ``s (T, B, N, 5)``, ``lead (T, B, 2)``, ``eso (T, 6, B, N)``, ``td (T, 6, B, N)`` the parts;
    ``backend``; ``n_rhs`` right-hand-side evaluations per formation (``4 * steps``)."""

    t: np.ndarray
    y: np.ndarray
    s: np.ndarray
    lead: np.ndarray
    eso: np.ndarray
    td: np.ndarray
    h: float
    backend: str
    n_rhs: int

    @property
    def final(self) -> dict:
        """The state at ``t_end``: ``{"s": (B, N, 5), "lead": (B, 2), "eso": (6, B, N), "td": (6, B, N)}``."""
        return {"s": self.s[-1], "lead": self.lead[-1], "eso": self.eso[-1], "td": self.td[-1]}


def _positive(name, v):
    try:
        f = float(v)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}") from None
    if not (np.isfinite(f) and f > 0):
        raise ValueError(f"{name} must be a finite number > 0, got {v!r}")
    return f


def rk4_numpy(f: ClosedLoop, y0, t0, h, n_steps, record_every):
    """The classical RK4 on ``f.rhs`` (NumPy); returns the states at steps ``0, record_every, ..., n_steps``."""
    y = np.array(y0, float)
    out = [y.copy()]
    for n in range(n_steps):
        t = t0 + n * h
        k1 = f.rhs(t, y)
        k2 = f.rhs(t + 0.5 * h, y + (0.5 * h) * k1)
        k3 = f.rhs(t + 0.5 * h, y + (0.5 * h) * k2)
        k4 = f.rhs(t + h, y + h * k3)
        y = y + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if (n + 1) % record_every == 0 or n + 1 == n_steps:
            out.append(y.copy())
    return np.stack(out)


def simulate_continuous(config=None, observer="fftESO", gains="paper", t_end=20.0, h=1e-3, *, batch_size=1,
                        seed=0, record_every=None, backend="auto", s0=None, lead0=None) -> ContinuousRun:
    """Integrate the paper's continuous closed loop with a fixed-step RK4 from ``0`` to ``t_end``.

    ``config``: an :class:`~fftenv.config.EnvConfig` (default: the ``"paper"`` scenario with
    ``tau_max=None``, Section 4). Initial plant and leader state and the disturbance
    coefficients are those of a :class:`~fftenv.simulator.FormationSim` of ``batch_size``
    formations reset with ``default_rng(seed)`` (or ``s0 (B, N, 5)``, ``lead0 (B, 2)``).
    ``h`` [s] must divide ``t_end``; ``record_every`` steps between recorded states (default:
    only ``0`` and ``t_end``). ``backend``: ``"numba"`` (compiled, built-in paths), ``"numpy"``
    (the reference) or ``"auto"`` (numba when usable). Bad values raise ``ValueError`` naming the
    parameter.

    Accuracy: the right-hand side is not smooth where a ``sig^a`` argument crosses 0, and the
    leader's ``sig^(1/2)(omega_s)`` of (27) is not Lipschitz at ``omega_s = 0`` (where it starts
    and, in finite time, ends), so RK4's observed order for the final positions is about 1.5,
    not 4 (velocities: 2-4). Paper run, 20 s: h = 0.5 ms is within RK45 rtol 1e-3's error in
    positions and velocities (benchmarks/bench_reproduce.py).
    """

    h = _positive("h", h)
    t_end = _positive("t_end", t_end)
    n_steps = int(round(t_end / h))
    if n_steps < 1 or abs(n_steps * h - t_end) > 1e-9 * max(1.0, t_end):
        raise ValueError(f"h must divide t_end into a whole number of steps, got h={h!r}, t_end={t_end!r}")
    if record_every is None:
        record_every = n_steps
    if int(record_every) != record_every or record_every < 1:
        raise ValueError(f"record_every must be an integer >= 1, got {record_every!r}")
    record_every = int(record_every)
    if int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
    if backend not in BACKENDS:
        raise ValueError(f"backend must be one of {BACKENDS}, got {backend!r}")
    observer = canonical_observer(observer)
    if config is None:
        config = make_config("paper", tau_max=None)
    _check_config(config)
    spec = path_spec(config.path)
    if backend == "numba" and (spec is None or not numba_available()):
        why = "numba is not installed or disabled" if spec is not None else \
            f"the path {type(config.path).__name__} is not built in"
        raise ValueError(f"backend='numba' cannot be used: {why}")
    use_nb = backend != "numpy" and spec is not None and numba_available()

    sim = FormationSim(config, int(batch_size), backend="numpy")
    sim.reset(np.random.default_rng(seed))
    s_init = sim.s.copy() if s0 is None else np.asarray(s0, float).reshape(sim.s.shape)
    l_init = sim.lead.copy() if lead0 is None else np.asarray(lead0, float).reshape(sim.lead.shape)
    for name, v in (("s0", s_init), ("lead0", l_init)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be finite")
    f = ClosedLoop(config, observer, gains, coeffs=sim.coeffs)
    y0 = f.initial(s_init, l_init)
    if use_nb:
        Y = _load_numba().run(f, spec, y0, 0.0, h, n_steps, record_every)
    else:
        Y = rk4_numpy(f, y0, 0.0, h, n_steps, record_every)
    steps = np.minimum(np.arange(Y.shape[0]) * record_every, n_steps)
    s, lead, eso, td = zip(*(f.unpack(y) for y in Y))
    return ContinuousRun(t=steps * h, y=Y, s=np.stack(s), lead=np.stack(lead), eso=np.stack(eso), td=np.stack(td),
                         h=h, backend="numba" if use_nb else "numpy", n_rhs=4 * n_steps)
