"""Pure physics: the robot model (1)-(2), the lumped disturbances (5)-(6), the batched RK4
simulator against ``scipy.integrate.solve_ivp`` and exact limit cases."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fftenv.config import make_config
from fftenv.dynamics import STATE_DIM, RobotParams, lumped_disturbance, unicycle_rhs
from fftenv.numerics import sig, wrap_angle
from fftenv.simulator import FormationSim

BACKENDS = [None]  # one implementation (compiled by numba, or interpreted without it)


def make_sim(cfg, batch_size=1, backend=None):
    return FormationSim(cfg, batch_size=batch_size)

# ----------------------------------------------------------------------------- references


def paper_disturbance(i, t):
    """Section 4's d_i(t), written out literally (robot index i = 0..3)."""
    return [
        np.array([4 * np.cos(t), 2 * np.sin(t)]),
        np.array([2 + 4 * np.sin(2 * t), 2 * np.cos(2 * t)]),
        np.array([-2 + 3 * np.sin(t), -1 + 2 * np.cos(3 * t)]),
        np.array([2 + 3 * np.sin(4 * t), 1 + 2 * np.cos(4 * t)]),
    ][i % 4]


def reference_rhs(t, y, tau, cfg):
    """Robots (1)-(2) with viscous f_v, f_omega, the paper's d_i(t), and the leader (27), one
    robot at a time in plain Python (independent of fftenv.dynamics and fftenv.leader)."""
    n = cfg.n_robots
    p = cfg.robot
    pick = lambda vals, i: vals[i] if len(vals) > 1 else vals[0]  # noqa: E731
    s = y[:5 * n].reshape(n, 5)
    phi, om = y[5 * n], y[5 * n + 1]
    out = np.zeros_like(y)
    for i in range(n):
        x, yy, th, v, w = s[i]
        m, I, r, R = pick(p.m, i), pick(p.I, i), pick(p.r, i), pick(p.R, i)
        f_v, f_w = -pick(p.c_v, i) * v, -pick(p.c_omega, i) * w
        d = paper_disturbance(i, t)
        out[5 * i:5 * i + 5] = (v * np.cos(th), v * np.sin(th), w,
                                (f_v + r / 2 * tau[i, 0] + d[0]) / m,
                                (f_w + r / (2 * R) * tau[i, 1] + d[1]) / I)
    lp = cfg.leader
    if lp.mode == "fixed":
        out[5 * n:] = (lp.v_s, 0.0)
        return out
    A, a0, pd = cfg.graph.adjacency, cfg.graph.pinning, cfg.formation
    rad, k = cfg.path.radius, cfg.path.k  # PaperPath
    p_r = rad * np.array([np.sin(k * phi), np.cos(k * phi)])
    dp = rad * k * np.array([np.cos(k * phi), -np.sin(k * phi)])
    coupling = 0.0
    for i in range(n):  # (22) in its sum form, then (27)
        e = a0[i] * (s[i, :2] - p_r - pd[i])
        for j in range(n):
            e = e + A[i, j] * (s[i, :2] - s[j, :2] - (pd[i] - pd[j]))
        coupling += a0[i] * dp @ e
    out[5 * n] = lp.v_s - om
    out[5 * n + 1] = -lp.rho1 * (np.sign(om) * np.abs(om) ** lp.beta_s + lp.rho2 * coupling)
    return out


def solve_reference(cfg, s0, lead0, torques):
    """Zero-order hold: one ``solve_ivp`` (RK45, rtol 1e-10) per control interval."""
    y = np.concatenate((s0.reshape(-1), lead0))
    out = []
    for k, tau in enumerate(torques):
        t0 = k * cfg.control_dt
        sol = solve_ivp(reference_rhs, (t0, t0 + cfg.control_dt), y, method="RK45", args=(tau, cfg),
                        rtol=1e-10, atol=1e-12)
        assert sol.success, sol.message
        y = sol.y[:, -1]
        out.append(y.copy())
    return np.array(out)


def open_loop_torques(rng, n_steps, n_robots):
    """A bounded open-loop torque sequence (N m), different at every control step."""
    return rng.uniform(-1.0, 1.0, (n_steps, n_robots, 2)) * np.array([3.0, 1.0])


# ----------------------------------------------------------------------------- solve_ivp


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("leader", ["fixed", "adaptive"])
def test_simulator_matches_solve_ivp_single(leader, backend):
    """B = 1: the RK4 simulator under a held torque sequence agrees with RK45 at rtol 1e-10."""
    cfg = make_config("paper", tau_max=None, leader=leader, control_dt=0.02, physics_dt=1e-3,
                      robot={"c_v": 0.1, "c_omega": [0.0, 0.05, 0.1, 0.2]})
    sim = make_sim(cfg, 1, backend)
    sim.reset(np.random.default_rng(0))
    # (27) is non-Lipschitz at omega_s = 0 (sig^0.5): start away from it so RK4 keeps its order
    sim.lead[0, 1] = 0.3
    torques = open_loop_torques(np.random.default_rng(1), 25, cfg.n_robots)
    ref = solve_reference(cfg, sim.s[0].copy(), sim.lead[0].copy(), torques)
    for k, tau in enumerate(torques):
        sim.step(tau[None])
        got = np.concatenate((sim.s[0].reshape(-1), sim.lead[0]))
        np.testing.assert_allclose(got, ref[k], rtol=0, atol=1e-8, err_msg=f"control step {k}")
        assert sim.t[0] == pytest.approx((k + 1) * cfg.control_dt, abs=1e-15)
    assert not sim.terminated[0]
    # the torques moved the robots: the comparison is not between two resting states
    assert np.max(np.abs(sim.s[0, :, 3])) > 0.1


@pytest.mark.parametrize("backend", BACKENDS)
def test_simulator_matches_solve_ivp_batched(backend):
    """B = 3 formations with different torque sequences: each matches its own RK45 solution."""
    cfg = make_config("paper", tau_max=None, control_dt=0.02, physics_dt=1e-3, init_pose_noise=(0.2, 0.1))
    B, steps = 3, 15
    sim = make_sim(cfg, B, backend)
    sim.reset(np.random.default_rng(3))
    assert not np.allclose(sim.s[0], sim.s[1])  # the noisy starts differ
    sim.lead[:, 1] = [0.3, 0.4, 0.5]  # away from the non-Lipschitz point of (27)
    torques = open_loop_torques(np.random.default_rng(4), steps, B * cfg.n_robots).reshape(steps, B, cfg.n_robots, 2)
    refs = [solve_reference(cfg, sim.s[b].copy(), sim.lead[b].copy(), torques[:, b]) for b in range(B)]
    for k in range(steps):
        sim.step(torques[k])
        for b in range(B):
            got = np.concatenate((sim.s[b].reshape(-1), sim.lead[b]))
            np.testing.assert_allclose(got, refs[b][k], rtol=0, atol=1e-8, err_msg=f"formation {b}, step {k}")


def test_batched_equals_single():
    """Formation b of a batch evolves exactly like a batch of one under the same actions."""
    cfg = make_config("paper", control_dt=0.05, physics_dt=0.01, init_pose_noise=(0.3, 0.2),
                      disturbance="random")
    B = 4
    batch = FormationSim(cfg, batch_size=B)
    batch.reset(np.random.default_rng(7))
    acts = np.random.default_rng(8).uniform(-1, 1, (10, B, cfg.n_robots, 2))
    singles = []
    for b in range(B):
        sim = FormationSim(cfg, batch_size=1)
        sim.reset(np.random.default_rng(0))
        sim.s[:] = batch.s[b]
        for name in ("c", "A", "w", "phi"):
            getattr(sim.coeffs, name)[0] = getattr(batch.coeffs, name)[b]
        singles.append(sim)
    for k in range(10):
        batch.step(acts[k])
        for b, sim in enumerate(singles):
            sim.step(acts[k, b][None])
            np.testing.assert_allclose(batch.s[b], sim.s[0], rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(batch.lead[b], sim.lead[0], rtol=1e-13, atol=1e-13)
            np.testing.assert_allclose(batch.formation_error()[b], sim.formation_error()[0], rtol=1e-12, atol=1e-12)


# ----------------------------------------------------------------------------- limit cases


@pytest.fixture(params=BACKENDS)
def backend(request):
    return request.param


def free_sim(backend, n=3, batch=1, **kw):
    """A simulator with no disturbance, raw torques, a fixed leader (nothing drives the robots)."""
    cfg = make_config("paper", n_robots=n, disturbance="none", tau_max=None, leader="fixed",
                      control_dt=0.05, physics_dt=0.01, arena_radius=1e6, **kw)
    sim = make_sim(cfg, batch, backend)
    sim.reset(np.random.default_rng(0))
    return cfg, sim


def test_zero_torque_keeps_speed_and_a_straight_line(backend):
    cfg, sim = free_sim(backend)
    v0 = np.array([0.5, -1.0, 2.0])
    sim.s[0, :, 3] = v0
    s0 = sim.s[0].copy()
    for k in range(1, 41):
        sim.step(np.zeros((1, 3, 2)))
        t = k * cfg.control_dt
        np.testing.assert_array_equal(sim.s[0, :, 3], v0)  # v constant, exactly
        np.testing.assert_array_equal(sim.s[0, :, 4], 0.0)
        np.testing.assert_array_equal(sim.s[0, :, 2], s0[:, 2])  # heading constant
        expect = s0[:, :2] + t * v0[:, None] * np.column_stack((np.cos(s0[:, 2]), np.sin(s0[:, 2])))
        np.testing.assert_allclose(sim.s[0, :, :2], expect, rtol=0, atol=1e-12)


def test_pure_rotation_stays_in_place(backend):
    cfg, sim = free_sim(backend)
    w0 = np.array([1.0, -2.0, 0.3])
    sim.s[0, :, 4] = w0
    s0 = sim.s[0].copy()
    for k in range(1, 41):
        sim.step(np.zeros((1, 3, 2)))
        np.testing.assert_array_equal(sim.s[0, :, :2], s0[:, :2])
        np.testing.assert_allclose(sim.s[0, :, 2], s0[:, 2] + k * cfg.control_dt * w0, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(sim.s[0, :, 4], w0)


def test_constant_speeds_trace_a_circle(backend):
    cfg, sim = free_sim(backend)
    v0, w0 = np.array([1.0, 2.0, 0.5]), np.array([0.5, -1.0, 2.0])
    sim.s[0, :, 3], sim.s[0, :, 4] = v0, w0
    s0 = sim.s[0].copy()
    for _ in range(40):
        sim.step(np.zeros((1, 3, 2)))
    t = 40 * cfg.control_dt
    th = s0[:, 2] + w0 * t
    rad = v0 / w0
    expect = s0[:, :2] + np.column_stack((rad * (np.sin(th) - np.sin(s0[:, 2])), -rad * (np.cos(th) - np.cos(s0[:, 2]))))
    np.testing.assert_allclose(sim.s[0, :, :2], expect, atol=1e-7)
    # distance to the circle's centre is the radius v / omega throughout
    centre = s0[:, :2] + np.column_stack((-rad * np.sin(s0[:, 2]), rad * np.cos(s0[:, 2])))
    np.testing.assert_allclose(np.linalg.norm(sim.s[0, :, :2] - centre, axis=1), np.abs(rad), atol=1e-7)


def test_constant_torque_gives_constant_acceleration(backend):
    cfg, sim = free_sim(backend)
    tau = np.array([[2.0, 1.0], [-1.0, 0.5], [0.0, -3.0]])
    a = cfg.robot.arrays(3)
    for k in range(1, 21):
        sim.step(tau[None])
        t = k * cfg.control_dt
        np.testing.assert_allclose(sim.s[0, :, 3], a["a1"] * tau[:, 0] * t, atol=1e-12)  # v-dot = a1 tau_v
        np.testing.assert_allclose(sim.s[0, :, 4], a["a2"] * tau[:, 1] * t, atol=1e-12)  # (6)
        np.testing.assert_allclose(sim.tau[0], tau)


def test_viscous_damping_decays_exponentially(backend):
    cfg, sim = free_sim(backend, robot={"c_v": 0.2, "c_omega": 0.1})
    sim.s[0, :, 3], sim.s[0, :, 4] = 2.0, 1.0
    for _ in range(40):
        sim.step(np.zeros((1, 3, 2)))
    t = 40 * cfg.control_dt
    np.testing.assert_allclose(sim.s[0, :, 3], 2.0 * np.exp(-0.2 / 0.365 * t), rtol=1e-9)
    np.testing.assert_allclose(sim.s[0, :, 4], 1.0 * np.exp(-0.1 / 0.3941 * t), rtol=1e-9)


def test_kinetic_energy_conserved_without_inputs(backend):
    cfg, sim = free_sim(backend)
    sim.s[0, :, 3], sim.s[0, :, 4] = [1.0, 2.0, 3.0], [-1.0, 0.5, 0.2]
    ke = lambda s: 0.5 * 0.365 * s[:, 3] ** 2 + 0.5 * 0.3941 * s[:, 4] ** 2  # noqa: E731
    e0 = ke(sim.s[0])
    for _ in range(20):
        sim.step(np.zeros((1, 3, 2)))
    np.testing.assert_array_equal(ke(sim.s[0]), e0)


def test_work_energy_balance_under_torque(backend):
    """d/dt (m v^2/2 + I omega^2/2) = (r/2) tau_v v + r/(2R) tau_omega omega (zero d, f)."""
    cfg, sim = free_sim(backend, n=2)
    tau = np.array([[1.0, -0.5], [-2.0, 0.3]])
    p = cfg.robot.arrays(2)
    ke = lambda s: 0.5 * p["m"] * s[:, 3] ** 2 + 0.5 * p["I"] * s[:, 4] ** 2  # noqa: E731
    work = np.zeros(2)
    e0 = ke(sim.s[0])
    for _ in range(20):
        v0, w0 = sim.s[0, :, 3].copy(), sim.s[0, :, 4].copy()
        sim.step(tau[None])
        v1, w1 = sim.s[0, :, 3], sim.s[0, :, 4]
        # speeds are linear in time under constant torque: the trapezoid rule is exact
        work += cfg.control_dt * (p["r"] / 2 * tau[:, 0] * (v0 + v1) / 2 + p["r"] / (2 * p["R"]) * tau[:, 1] * (w0 + w1) / 2)
    np.testing.assert_allclose(ke(sim.s[0]) - e0, work, rtol=1e-10)


def test_constant_disturbance_accelerates_like_a_torque():
    cfg = make_config("paper", n_robots=2, disturbance={"type": "constant", "value": [0.73, -0.394]},
                      tau_max=None, leader="fixed", control_dt=0.05, physics_dt=0.01)
    sim = FormationSim(cfg)
    sim.reset(np.random.default_rng(0))
    for _ in range(10):
        sim.step(np.zeros((1, 2, 2)))
    np.testing.assert_allclose(sim.s[0, :, 3], 0.73 / 0.365 * 0.5, atol=1e-12)  # sigma_v = d_v / m
    np.testing.assert_allclose(sim.s[0, :, 4], -0.394 / 0.3941 * 0.5, atol=1e-12)
    np.testing.assert_allclose(sim.lumped_disturbance()[0], [[2.0, -0.394 / 0.3941]] * 2)


def test_fixed_leader_advances_at_v_s(backend):
    cfg, sim = free_sim(backend, v_s=0.7)
    for k in range(1, 11):
        sim.step(np.zeros((1, 3, 2)))
        assert sim.lead[0, 0] == pytest.approx(cfg.init_phi + 0.7 * k * cfg.control_dt, abs=1e-12)
        assert sim.lead[0, 1] == 0.0


def test_adaptive_leader_waits_for_a_lagging_team():
    """(27): with robot 1 behind its slot, omega_s grows and the path parameter slows down."""
    cfg = make_config("paper", disturbance="none", control_dt=0.05, physics_dt=0.01)
    sim = FormationSim(cfg)
    sim.reset(np.random.default_rng(0))
    for _ in range(20):
        sim.step(np.zeros((1, 4, 2)))  # the robots stay put, the leader runs away
    assert sim.lead[0, 1] > 0  # omega_s > 0: phi-dot = v_s - omega_s < v_s
    assert sim.lead[0, 0] < cfg.leader.v_s * 20 * cfg.control_dt


# ----------------------------------------------------------------------------- pure functions


def test_unicycle_rhs_matches_the_equations(rng):
    n = 3
    robot = RobotParams(m=[0.3, 0.4, 0.5], I=0.39, r=[0.1, 0.15, 0.2], R=0.75, c_v=0.1, c_omega=[0.0, 0.1, 0.2])
    p = robot.arrays(n)
    s = rng.normal(size=(2, n, STATE_DIM))
    tau, d = rng.normal(size=(2, n, 2)), rng.normal(size=(2, n, 2))
    ds = unicycle_rhs(s, tau, d, p)
    assert ds.shape == s.shape
    x, y, th, v, w = np.moveaxis(s, -1, 0)
    np.testing.assert_allclose(ds[..., 0], v * np.cos(th))
    np.testing.assert_allclose(ds[..., 1], v * np.sin(th))
    np.testing.assert_allclose(ds[..., 2], w)
    m, I, r, R = (np.array(getattr(robot, k) * (n if len(getattr(robot, k)) == 1 else 1)) for k in "mIrR")
    np.testing.assert_allclose(ds[..., 3], (-0.1 * v + r / 2 * tau[..., 0] + d[..., 0]) / m)
    np.testing.assert_allclose(ds[..., 4], (-np.array([0.0, 0.1, 0.2]) * w + r / (2 * R) * tau[..., 1] + d[..., 1]) / I)
    # the nonholonomic constraint x' sin(theta) - y' cos(theta) = 0
    np.testing.assert_allclose(ds[..., 0] * np.sin(th) - ds[..., 1] * np.cos(th), 0.0, atol=1e-12)
    # lumped disturbance (5)-(6): sigma = (f + d) / (m, I)
    sigma = lumped_disturbance(s, d, p)
    np.testing.assert_allclose(sigma[..., 0], (-0.1 * v + d[..., 0]) / m)
    np.testing.assert_allclose(sigma[..., 1], (-np.array([0.0, 0.1, 0.2]) * w + d[..., 1]) / I)


def test_table1_parameters():
    p = RobotParams().arrays(4)
    np.testing.assert_allclose(p["a1"], 0.15 / (2 * 0.365))
    np.testing.assert_allclose(p["a2"], 0.15 / (2 * 0.3941 * 0.75))
    assert p["a1"][0] == pytest.approx(0.2055, abs=1e-4) and p["a2"][0] == pytest.approx(0.2537, abs=1e-4)


def test_sig_and_wrap_angle(rng):
    x = rng.normal(size=100) * 3
    for a in (0.5, 0.95, 1.0, 1.5):
        np.testing.assert_allclose(sig(x, a), np.sign(x) * np.abs(x) ** a)
        np.testing.assert_allclose(sig(-x, a), -sig(x, a))  # odd
    np.testing.assert_array_equal(sig(x, 1.0), x)
    assert sig(np.array(0.0), 0.5) == 0.0
    w = wrap_angle(x * 10)
    assert np.all((w >= -np.pi) & (w < np.pi))
    np.testing.assert_allclose(np.cos(w), np.cos(x * 10), atol=1e-12)
    np.testing.assert_allclose(np.sin(w), np.sin(x * 10), atol=1e-12)
    # the short cuts on (-3 pi, pi) are Python's floor modulo bit for bit, at their edges too: fmod is exact in
    # IEEE arithmetic and the fix-up one rounded sum, so every correct libm or SIMD remainder gives these bits
    two_pi = 2 * np.pi
    edges = np.array([-np.pi, np.pi, -3 * np.pi, 3 * np.pi, -np.pi - 1e-16, np.pi - 4e-16, -np.pi + 4e-16,
                      -3 * np.pi + 1e-15, -3 * np.pi - 1e-15, np.pi + 1e-15, 0.0, -0.0, 1e300, -1e300, np.inf, np.nan])
    for v in (x, x * 10, edges, np.nextafter(edges, np.inf), np.nextafter(edges, -np.inf)):
        with np.errstate(invalid="ignore"):
            np.testing.assert_array_equal(wrap_angle(v), (v + np.pi) % two_pi - np.pi)


@pytest.mark.parametrize("bad", [dict(m=0.0), dict(I=-1.0), dict(r=[0.1, np.nan]), dict(R=np.inf),
                                 dict(c_v=-0.1), dict(c_omega=[[0.1]])])
def test_robot_params_reject_bad_values(bad):
    name = next(iter(bad))
    with pytest.raises(ValueError, match=f"robot: {name}"):
        RobotParams(**bad)


def test_robot_params_per_robot_length():
    with pytest.raises(ValueError, match="robot: m has 2 values but n_robots=3"):
        RobotParams(m=[0.3, 0.4]).arrays(3)
