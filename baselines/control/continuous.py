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

:func:`loop_rhs` is the right-hand side ``y' = f(t, y)`` of one formation, composed from the
functions of the equations: ``fftenv.paths.path_at``, ``fftenv.formation.formation_error_i`` (22),
``fftenv.leader.leader_rhs`` (27), ``fftenv.disturbances.sinusoids``, ``fftenv.dynamics.plant``
(1)-(2), and the controller's own :mod:`~baselines.control.observers`, :mod:`~baselines.control.laws`
and :mod:`~baselines.control.differentiator` (the same functions the sampled-data step calls).
:class:`ClosedLoop` wraps it for ``scipy.integrate.solve_ivp`` (``benchmarks/bench_reproduce.py``);
:func:`simulate_continuous` integrates it with the classical RK4 at a fixed step ``h`` in one
compiled call (:func:`integrate`). Without numba the same functions run interpreted (slow).

State of one formation (``M = 17 N + 2`` entries): plant ``(N, 5)`` ``[x, y, theta, v, omega]``,
leader ``(2,)`` ``[phi, omega_s]``, ESO ``(6, N)`` ``[theta-hat, omega-hat, sigma_omega-hat,
q-hat, v-hat, sigma_v-hat]``, differentiators ``(6, N)`` ``[z1, z2]`` of ``v_id, theta_id,
omega_id``. ``theta`` is the plant's own (continuous) heading, so no unwrapping of the
measurement is needed; ``theta_id`` (25) is unwrapped against the theta differentiator's state
``z1`` and held at it where ``v_id < v_eps``. Initial state as the sampled-data controller's:
``theta-hat(0) = theta(0)``, ``q-hat(0) = q(0)``, other estimates 0; ``z1(0) = u(0)``, ``z2(0) = 0``.

Supported configs: torque action mode, ideal sensing and links, no robot randomization (what
the paper simulates), built-in paths (``Path.spec()``); torque limits ``tau_max`` are applied (the observers see the clipped
torque, as in the sampled-data loop). The controller's model knowledge is the nominal Table 1
``a1, a2`` (as :class:`PaperController`'s default), the plant simulates ``config.robot``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import math
import sys

import numpy as np

from fftenv.config import make_config
from fftenv.disturbances import SinusoidCoeffs, sinusoids
from fftenv.dynamics import RobotParams, plant, robot_records
from fftenv.formation import formation_error_i
from fftenv.leader import LeaderConsts, leader_rhs
from fftenv.numerics import compile_notice, jit
from fftenv.observations import neighbour_table
from fftenv.paths import PathSpec, path_at
from fftenv.simulator import FormationSim

from baselines.control.controller import make_gains
from baselines.control.differentiator import TDConsts, td_rhs
from baselines.control.laws import (ControlConsts, clip, guidance, heading_and_speed, neighbour_term, omega_id_law,
                                    tau_omega_law, tau_v_law)
from baselines.control.observers import EsoConsts, canonical_observer, eso_rates, injections, q_and_lever, q_output
from baselines.control.step import CONTROLLER_ROBOT_DTYPE
from baselines.control.step import as_record, readable

__all__ = ["ClosedLoop", "ContinuousRun", "LoopConsts", "loop_rhs", "integrate", "simulate_continuous"]


def _check_config(cfg):
    if cfg.action_mode != "torque":
        raise ValueError(f"config: the continuous closed loop drives torques, got action_mode={cfg.action_mode!r}")
    for k in ("sensing", "comm", "actuation", "randomize_robot"):
        if getattr(cfg, k, None) is not None:
            raise ValueError(f"config: the continuous closed loop models ideal robots and links; {k} must be None")
    if cfg.path.spec() is None:
        raise ValueError(f"config: the continuous closed loop runs built-in paths only; {type(cfg.path).__name__} "
                         "defines no spec()")


class LoopConsts(NamedTuple):
    """Everything constant in :func:`loop_rhs`."""

    eso: EsoConsts  # (7), (15)
    ctl: ControlConsts  # (24), (30), (33), (35)
    td: TDConsts  # Remark 2
    leader: LeaderConsts  # (27)
    path: PathSpec  # p_r(phi)
    v_eps: float  # [m/s] heading guard of (25)
    tau_max_v: float  # [N m] torque limits (inf: none)
    tau_max_omega: float


class Disturbances(NamedTuple):
    """The sinusoid coefficients of every formation: ``c (B, N, 2)``, ``A, w, phi (B, N, 2, K)``."""

    c: np.ndarray
    A: np.ndarray
    w: np.ndarray
    phi: np.ndarray


@jit
def loop_rhs(lcs, plant_rob, ctrl_rob, p_d, slots, w, dist, b, t, y, out, ex, ey, cmd):
    """``out = y'`` of formation ``b`` at time ``t`` (``lcs``: :func:`~baselines.control.step.as_record`
    of a :class:`LoopConsts`).

    ``plant_rob (N,)``: :data:`fftenv.dynamics.ROBOT_DTYPE` (the simulated robots);
    ``ctrl_rob (N,)``: :data:`baselines.control.step.CONTROLLER_ROBOT_DTYPE` (pinning, ``s_i`` and the
    controller's nominal ``a1, a2``); ``p_d (N, 2)`` the formation offsets; ``slots, w (N, K)``
    the in-neighbour table and its weights ``a_ij``; ``dist``: :class:`Disturbances`. ``ex, ey
    (N,)`` scratch; ``cmd (N, 5)`` gets ``v_id, theta_id, omega_id, tau_v, tau_omega``.
    """
    lc = lcs[0]
    N, K = plant_rob.shape[0], slots.shape[1]
    oL, oE, oT = 5 * N, 5 * N + 2, 11 * N + 2
    ec, cg = lc.eso, lc.ctl
    phi, omega_s = y[oL], y[oL + 1]
    px, py, tx, ty = path_at(lc.path, phi)  # p_r, dp_r/dphi
    coupling = 0.0
    for i in range(N):  # (22) and the sum of (27)
        ax, ay = 0.0, 0.0
        for k in range(K):
            j = slots[i, k]
            ax += w[i, k] * (y[5 * j] - p_d[j, 0])
            ay += w[i, k] * (y[5 * j + 1] - p_d[j, 1])
        a_i0 = ctrl_rob[i].a_i0
        ex[i], ey[i] = formation_error_i(ctrl_rob[i].s_i, y[5 * i] - p_d[i, 0], y[5 * i + 1] - p_d[i, 1], ax, ay,
                                         a_i0, px, py)
        coupling += a_i0 * (tx * ex[i] + ty * ey[i])
    out[oL], out[oL + 1] = leader_rhs(lc.leader, omega_s, coupling)  # phi' = v_s - omega_s, (27)
    for i in range(N):
        x, yy, th, v, om = y[5 * i], y[5 * i + 1], y[5 * i + 2], y[5 * i + 3], y[5 * i + 4]
        th_h, om_h, sw_h = y[oE + i], y[oE + N + i], y[oE + 2 * N + i]
        q_h, v_h, sv_h = y[oE + 3 * N + i], y[oE + 4 * N + i], y[oE + 5 * N + i]
        z1v, z2v, z1t = y[oT + i], y[oT + N + i], y[oT + 2 * N + i]
        z2t, z1w, z2w = y[oT + 3 * N + i], y[oT + 4 * N + i], y[oT + 5 * N + i]
        c, s = math.cos(th), math.sin(th)
        q, lever = q_and_lever(x, yy, c, s)  # (15)
        g1t, g2t, g3t = injections(ec.kind, th_h - th, ec.alpha)  # (7)
        g1q, g2q, g3q = injections(ec.kind, q_h - q, ec.alpha)  # (15)
        nx, ny = 0.0, 0.0  # (24): the neighbours' messages (v-hat_j, theta-hat_j)
        for k in range(K):
            j = slots[i, k]
            a_ij = w[i, k]
            tx_k, ty_k = neighbour_term(a_ij, y[oE + 4 * N + j] if a_ij > 0 else 0.0, y[oE + j])
            nx += tx_k
            ny += ty_k
        r = ctrl_rob[i]
        # the observed leader feed-forward a_i0 (dp_r/dphi) v_s, as the sampled-data controller sees it
        vs = lc.leader.v_s
        vx, vy = guidance(cg.k_p, cg.beta_p, ex[i], ey[i], nx, ny, r.a_i0 * (vs * tx), r.a_i0 * (vs * ty), r.a_i0,
                          r.s_i)  # (24)
        v_id, th_id = heading_and_speed(vx, vy, z1t, lc.v_eps)  # (25)-(26), unwrapped against z1 of theta_id's TD
        e_v = v_h - v_id  # (28)
        tau_v = tau_v_law(e_v, g2q, sv_h, z2v, r.a1, ec.gamma2, cg.k_v, cg.beta_v)  # (30)
        e_th = th_h - th_id  # (31)
        om_id = omega_id_law(e_th, g1t, z2t, ec.b1, cg.k_theta, cg.beta_theta)  # (33)
        tau_w = tau_omega_law(om_h - om_id, e_th, g2t, sw_h, z2w, r.a2, ec.b2, cg.k_omega, cg.beta_omega)  # (35)
        tau_v, tau_w = clip(tau_v, lc.tau_max_v), clip(tau_w, lc.tau_max_omega)
        d_v = sinusoids(dist.c[b, i, 0], dist.A[b, i, 0], dist.w[b, i, 0], dist.phi[b, i, 0], t)
        d_w = sinusoids(dist.c[b, i, 1], dist.A[b, i, 1], dist.w[b, i, 1], dist.phi[b, i, 1], t)
        xd, yd, vd, wd = plant(c, s, v, om, tau_v, tau_w, d_v, d_w, plant_rob[i])  # (1)-(2)
        out[5 * i], out[5 * i + 1], out[5 * i + 2], out[5 * i + 3], out[5 * i + 4] = xd, yd, om, vd, wd
        out[oE + i], out[oE + N + i], out[oE + 2 * N + i] = eso_rates(
            ec.b1, ec.b2, ec.b3, g1t, g2t, g3t, om_h, sw_h, r.a2 * tau_w, 0.0)  # (7)
        out[oE + 3 * N + i], out[oE + 4 * N + i], out[oE + 5 * N + i] = eso_rates(
            ec.gamma1, ec.gamma2, ec.gamma3, g1q, g2q, g3q, v_h, sv_h, r.a1 * tau_v, om_h * lever)  # (15)
        out[oT + i], out[oT + N + i] = td_rhs(lc.td, z1v, z2v, v_id)  # Remark 2
        out[oT + 2 * N + i], out[oT + 3 * N + i] = td_rhs(lc.td, z1t, z2t, th_id)
        out[oT + 4 * N + i], out[oT + 5 * N + i] = td_rhs(lc.td, z1w, z2w, om_id)
        cmd[i, 0], cmd[i, 1], cmd[i, 2], cmd[i, 3], cmd[i, 4] = v_id, th_id, om_id, tau_v, tau_w


@jit
def rhs_all(lc, plant_rob, ctrl_rob, p_d, slots, w, dist, t, Y, out, cmd):
    """:func:`loop_rhs` of every formation of ``Y (B, M)`` into ``out (B, M)``, ``cmd (B, N, 5)``."""
    N = plant_rob.shape[0]
    ex, ey = np.empty(N), np.empty(N)
    for b in range(Y.shape[0]):
        loop_rhs(lc, plant_rob, ctrl_rob, p_d, slots, w, dist, b, t, Y[b], out[b], ex, ey, cmd[b])


@jit
def integrate(lc, plant_rob, ctrl_rob, p_d, slots, w, dist, y0, t0, h, n_steps, every, rec):
    """The classical RK4 of :func:`loop_rhs` for every formation of ``y0 (B, M)``; writes the states
    at steps ``0, every, 2 every, ..., n_steps`` into ``rec (n_rec, B, M)``."""
    B, M = y0.shape
    N = plant_rob.shape[0]
    y, yt = np.empty(M), np.empty(M)
    k1, k2, k3, k4 = np.empty(M), np.empty(M), np.empty(M), np.empty(M)
    ex, ey, cmd = np.empty(N), np.empty(N), np.empty((N, 5))
    hh, h6 = 0.5 * h, h / 6.0
    for b in range(B):
        y[:] = y0[b]
        rec[0, b] = y
        r = 1
        for n in range(n_steps):
            t = t0 + n * h
            loop_rhs(lc, plant_rob, ctrl_rob, p_d, slots, w, dist, b, t, y, k1, ex, ey, cmd)
            for m in range(M):
                yt[m] = y[m] + hh * k1[m]
            loop_rhs(lc, plant_rob, ctrl_rob, p_d, slots, w, dist, b, t + hh, yt, k2, ex, ey, cmd)
            for m in range(M):
                yt[m] = y[m] + hh * k2[m]
            loop_rhs(lc, plant_rob, ctrl_rob, p_d, slots, w, dist, b, t + hh, yt, k3, ex, ey, cmd)
            for m in range(M):
                yt[m] = y[m] + h * k3[m]
            loop_rhs(lc, plant_rob, ctrl_rob, p_d, slots, w, dist, b, t + h, yt, k4, ex, ey, cmd)
            for m in range(M):
                y[m] = y[m] + h6 * (k1[m] + 2.0 * k2[m] + 2.0 * k3[m] + k4[m])
            if (n + 1) % every == 0 or n + 1 == n_steps:
                rec[r, b] = y
                r += 1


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
        self.tau_max = None if cfg.tau_max is None else np.asarray(cfg.tau_max, float)
        if coeffs is None:
            d = cfg.disturbance.sample(np.random.default_rng(0), self.N)
            coeffs = SinusoidCoeffs(*(x[None] for x in (d.c, d.A, d.w, d.phi)))
        self.dist = coeffs
        self.B = coeffs.c.shape[0]
        self.M = 17 * self.N + 2
        self.n_calls = 0
        g, tm = self.g, (np.full(2, np.inf) if self.tau_max is None else self.tau_max)
        lc = LoopConsts(eso=g.observer.consts(self.obs), ctl=g.control.consts(), td=g.td.consts(),
                        leader=cfg.leader.consts(), path=cfg.path.spec(), v_eps=float(g.v_eps),
                        tau_max_v=float(tm[0]), tau_max_omega=float(tm[1]))
        ctrl_rob = np.empty(self.N, CONTROLLER_ROBOT_DTYPE)
        ctrl_rob["a_i0"], ctrl_rob["s_i"], ctrl_rob["a1"], ctrl_rob["a2"] = self.pin, self.s_i, self.a1, self.a2
        c = np.ascontiguousarray
        dist = Disturbances(*(c(np.asarray(getattr(coeffs, k), float)) for k in ("c", "A", "w", "phi")))
        #: the arguments of :func:`loop_rhs` before ``b``
        self.args = (as_record(lc), readable(robot_records(self.p)), readable(ctrl_rob), c(cfg.formation, dtype=float), c(self.slots, dtype=np.int64),
                     c(self.w, dtype=float), dist)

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

    # ------------------------------------------------------------------ the right-hand side
    def evaluate(self, t, y):
        """``(y' (B, M), cmd (B, N, 5))`` at time ``t`` for ``y (B, M)``; ``cmd``: the controller's
        ``v_id, theta_id, omega_id, tau_v, tau_omega`` at that instant."""
        Y = np.ascontiguousarray(y, dtype=float).reshape(-1, self.M)
        out, cmd = np.empty_like(Y), np.empty((Y.shape[0], self.N, 5))
        rhs_all(*self.args, float(t), Y, out, cmd)
        return out, cmd

    def rhs(self, t, y):
        """``y' (B, M)`` at time ``t`` (scalar) for ``y (B, M)``."""
        self.n_calls += 1
        return self.evaluate(t, y)[0]

    def __call__(self, t, y):
        """``solve_ivp`` interface: flat ``(B * M,)`` in and out."""
        return self.rhs(t, y).ravel()

    def laws(self, s, lead, eso, td, t=0.0):
        """The controller at one instant: ``(v_id, theta_id, omega_id (B, N), tau (B, N, 2))``."""
        cmd = self.evaluate(t, self.pack(s, lead, eso, td))[1]
        return cmd[..., 0], cmd[..., 1], cmd[..., 2], cmd[..., 3:]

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
        v_id, th_id, _, _ = self.laws(s0, lead0, eso, td)
        td[0], td[2] = v_id, th_id
        td[4] = self.laws(s0, lead0, eso, td)[2]
        return self.pack(s0, lead0, eso, td)


@dataclass
class ContinuousRun:
    """Result of :func:`simulate_continuous`. ``t (T,)`` the recorded times (0, every
    ``record_every`` steps, and ``t_end``), ``y (T, B, M)`` the closed-loop states there;
    ``s (T, B, N, 5)``, ``lead (T, B, 2)``, ``eso (T, 6, B, N)``, ``td (T, 6, B, N)`` the parts;
    ``n_rhs`` right-hand-side evaluations per formation (``4 * steps``)."""

    t: np.ndarray
    y: np.ndarray
    s: np.ndarray
    lead: np.ndarray
    eso: np.ndarray
    td: np.ndarray
    h: float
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


def simulate_continuous(config=None, observer="fftESO", gains="paper", t_end=20.0, h=1e-3, *, batch_size=1,
                        seed=0, record_every=None, s0=None, lead0=None) -> ContinuousRun:
    """Integrate the paper's continuous closed loop with a fixed-step RK4 from ``0`` to ``t_end``.

    ``config``: an :class:`~fftenv.config.EnvConfig` (default: the ``"paper"`` scenario with
    ``tau_max=None``, Section 4). Initial plant and leader state and the disturbance
    coefficients are those of a :class:`~fftenv.simulator.FormationSim` of ``batch_size``
    formations reset with ``default_rng(seed)`` (or ``s0 (B, N, 5)``, ``lead0 (B, 2)``).
    ``h`` [s] must divide ``t_end``; ``record_every`` steps between recorded states (default:
    only ``0`` and ``t_end``). Bad values raise ``ValueError`` naming the parameter.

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
    observer = canonical_observer(observer)
    if config is None:
        config = make_config("paper", tau_max=None)
    _check_config(config)
    compile_notice("the continuous closed loop", "5-20", sys.modules[__name__])
    sim = FormationSim(config, int(batch_size))
    sim.reset(np.random.default_rng(seed))
    s_init = sim.s.copy() if s0 is None else np.asarray(s0, float).reshape(sim.s.shape)
    l_init = sim.lead.copy() if lead0 is None else np.asarray(lead0, float).reshape(sim.lead.shape)
    for name, v in (("s0", s_init), ("lead0", l_init)):
        if not np.all(np.isfinite(v)):
            raise ValueError(f"{name} must be finite")
    f = ClosedLoop(config, observer, gains, coeffs=sim.coeffs)
    y0 = f.initial(s_init, l_init)
    Y = np.empty((1 + (n_steps + record_every - 1) // record_every,) + y0.shape)
    integrate(*f.args, np.ascontiguousarray(y0), 0.0, h, n_steps, record_every, Y)
    steps = np.minimum(np.arange(Y.shape[0]) * record_every, n_steps)
    s, lead, eso, td = zip(*(f.unpack(y) for y in Y))
    return ContinuousRun(t=steps * h, y=Y, s=np.stack(s), lead=np.stack(lead), eso=np.stack(eso), td=np.stack(td),
                         h=h, n_rhs=4 * n_steps)
