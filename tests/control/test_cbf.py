"""The CBF safety filter: the exact two-variable QP, the barrier rows, and a robot that drives at
an obstacle and stops short of it."""

import numpy as np
import pytest

from baselines.control.cbf import CBF_PARAMS, cbf_constraints, cbf_filter, qp2
from fftenv.dynamics import RobotParams

BOX = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])


def _grid_qp(u0, A, b):
    """The QP by brute force on a 401 x 401 grid of the box: (best point, its cost) or the least
    common violation when nothing is feasible."""
    g = np.linspace(-1, 1, 401)
    P = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    viol = np.maximum(0.0, b[None, 4:] - P @ A[4:].T).max(1) if len(A) > 4 else np.zeros(len(P))
    ok = viol <= 1e-12
    if ok.any():
        cost = ((P[ok] - u0) ** 2).sum(1)
        return True, cost.min()
    return False, viol.min()


@pytest.mark.parametrize("seed", range(2))
def test_qp2_matches_brute_force(seed):
    rng = np.random.default_rng(seed)
    for _ in range(25):
        k = int(rng.integers(0, 5))
        A = np.vstack([BOX, rng.normal(size=(k, 2))])
        b = np.concatenate([-np.ones(4), 0.7 * rng.normal(size=k)])
        u0 = rng.uniform(-1.5, 1.5, 2)
        out = np.zeros(2)
        relax = qp2(u0, A, b, len(A), 4, out)
        feasible, best = _grid_qp(u0, A, b)
        assert np.all(np.abs(out) <= 1 + 1e-9)                       # the torque limits always hold
        if feasible:
            assert relax == 0.0
            assert np.all(A @ out >= b - 1e-7)
            assert ((out - u0) ** 2).sum() <= best + 1e-9             # no grid point is nearer
        else:
            assert best - 1e-2 <= relax <= best + 1e-8                # the least common violation
            assert np.all(A[4:] @ out >= b[4:] - relax - 1e-7)


def test_qp2_keeps_a_safe_command():
    A = np.vstack([BOX, [[1.0, 0.0]]])
    b = np.array([-1.0, -1.0, -1.0, -1.0, -0.5])
    out = np.zeros(2)
    assert qp2(np.array([0.2, -0.3]), A, b, 5, 4, out) == 0.0
    assert out.tolist() == [0.2, -0.3]


def _robot():
    p = RobotParams().arrays(1)
    return p["a1"][0], p["a2"][0]


def test_barrier_row_matches_its_derivatives():
    """The row's left side is h'' + 2 lam h' + lam^2 h of h = |p_l - o|^2 - rho^2, checked by finite
    differences of the unicycle's motion under a constant torque."""
    a1, a2 = _robot()
    tmax = np.array([200.0, 100.0])
    l, lam, margin, R_b = 0.3, 2.0, 0.1, 0.75
    o = np.array([3.0, 1.0, 0.5])
    x0 = np.array([0.0, 0.0, 0.2, 1.2, 0.4])  # x, y, theta, v, omega
    s = np.array([0.3, -0.2])                 # sigma_v, sigma_omega
    u = np.array([0.4, -0.3])

    def deriv(z):
        x, y, th, v, om = z
        return np.array([v * np.cos(th), v * np.sin(th), om, a1 * tmax[0] * u[0] + s[0], a2 * tmax[1] * u[1] + s[1]])

    def h(z):
        p_l = z[:2] + l * np.array([np.cos(z[2]), np.sin(z[2])])
        return ((p_l - o[:2]) ** 2).sum() - (o[2] + R_b + l + margin) ** 2

    def rk4(z, dt):
        k1 = deriv(z); k2 = deriv(z + dt / 2 * k1); k3 = deriv(z + dt / 2 * k2); k4 = deriv(z + dt * k3)
        return z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    dt = 1e-4
    hm, h0, hp = h(rk4(x0, -dt)), h(x0), h(rk4(x0, dt))
    lhs = (hp - 2 * h0 + hm) / dt ** 2 + 2 * lam * (hp - hm) / (2 * dt) + lam ** 2 * h0
    objs = np.array([[1.0, o[0] - x0[0], o[1] - x0[1], 0.0, o[2]]])
    A, b = np.zeros((5, 2)), np.zeros(5)
    n = cbf_constraints(x0[0], x0[1], x0[2], x0[3], x0[4], s[0], s[1], a1, a2, tmax[0], tmax[1], objs, R_b, l, lam,
                        margin, A, b)
    assert n == 5
    assert A[4] @ u - b[4] == pytest.approx(lhs, rel=1e-5, abs=1e-5)


def test_filtered_robot_stops_short_of_an_obstacle():
    """Full torque straight at a disc: unfiltered it hits, filtered the footprint stays clear."""
    a1, a2 = _robot()
    tmax = np.array([200.0, 100.0])
    R_b, dt = 0.75, 1e-3
    obst = np.array([6.0, 0.05, 1.0])

    def run(filtered):
        z = np.array([0.0, 0.0, 0.0, 0.0, 0.0])
        clear = np.inf
        for _ in range(6000):
            u = np.array([[[1.0, 0.0]]])
            if filtered:
                objs = np.array([[[[1.0, obst[0] - z[0], obst[1] - z[1], 0.0, obst[2]]]]])
                out, viol = np.zeros((1, 1, 2)), np.zeros((1, 1))
                cbf_filter(u, z[None, None, :3], z[None, None, 3:], np.zeros((1, 1, 2)), np.array([a1]), np.array([a2]),
                           tmax, objs, np.array([R_b]), CBF_PARAMS["lookahead"], CBF_PARAMS["lam"],
                           CBF_PARAMS["margin"], out, viol)
                u = out
            x, y, th, v, om = z
            z = z + dt * np.array([v * np.cos(th), v * np.sin(th), om, a1 * tmax[0] * u[0, 0, 0],
                                   a2 * tmax[1] * u[0, 0, 1]])
            clear = min(clear, np.hypot(*(z[:2] - obst[:2])) - obst[2] - R_b)
        return clear

    assert run(False) < 0
    assert run(True) > 0


def test_the_cbf_add_on_avoids_the_corridor_that_the_bare_controller_hits():
    """``controller:auto+cbf`` on obstacle-corridor-v1's first training seeds: the bare controller
    collides in most episodes, the filtered one in few, and the filter tells the ESO its torque."""
    from baselines.bench.policies import describe_spec, make_policy
    from baselines.bench.runner import run_task
    from baselines.bench.tasks import load_task
    from baselines.control.cbf import CBFController

    task = load_task("obstacle-corridor-v1")
    assert "cbf" in describe_spec("controller:auto+cbf")["add_ons"]
    assert isinstance(make_policy("controller:auto+cbf", task.config(), None), CBFController)
    seeds = task.seeds("train")[:8]
    bare = run_task(task, "controller:auto", "train", seeds=seeds)["termination_reason"]
    cbf = run_task(task, "controller:auto+cbf", "train", seeds=seeds)["termination_reason"]
    assert bare.count("collision") >= 6
    assert cbf.count(None) >= 7


def test_the_cbf_controller_needs_torques_and_passes_through_without_objects():
    from baselines.control.cbf import CBFController
    from baselines.control.controller import PaperController
    from fftenv.config import make_config
    from fftenv.simulator import FormationSim

    cfg = make_config("paper", control_dt=0.02)
    sim = FormationSim(cfg, 2)
    sim.reset(np.random.default_rng(0))
    bare, cbf = PaperController(config=cfg), CBFController(PaperController(config=cfg), cfg)
    for _ in range(3):
        obs = sim.observe()
        a = bare.act_batch(obs)
        np.testing.assert_array_equal(cbf.act_batch(obs), a)
        sim.step(a)
    with pytest.raises(ValueError, match="action_mode 'torque' with tau_max"):
        CBFController(None, make_config("paper", tau_max=None, obstacles=[[0, 0, 1]]))
    with pytest.raises(ValueError, match="lam must be finite and > 0"):
        CBFController(None, make_config("paper", obstacles=[[0, 0, 1]]), lam=0.0)
