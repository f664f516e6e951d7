"""The continuous closed loop (baselines/control/continuous.py): the paper's closed loop as one ODE,
integrated by a fixed-step RK4 with the controller evaluated at every stage.

* the right-hand side follows the paper's equations written out in NumPy (tests/control/
  paper_reference.py and (1)-(2), (22), (27) here), for every observer and non-default configs;
  formations of a batch are independent; a run is deterministic;
* it agrees with ``solve_ivp`` DOP853 (tight) on a short horizon, to what RK4 at h gives there;
* convergence in h: the observed order is about 1.5 for positions and headings (the leader's
  ``sig^(1/2)`` of (27) is not Lipschitz at omega_s = 0), higher for the velocities;
* the sampled-data controller starts from the same torques and converges to this loop at first
  order in control_dt;
* bad inputs raise ``ValueError`` naming the parameter.

Measured figures are in the comments (benchmarks/bench_reproduce.py has the 20 s ones).
"""

from __future__ import annotations

import numpy as np
import pytest
from paper_reference import controller_at, sig, td_rates

from baselines.control.continuous import ClosedLoop, simulate_continuous
from fftenv.config import make_config
from fftenv.numerics import numba_enabled
from fftenv.simulator import FormationSim

needs_numba = pytest.mark.skipif(not numba_enabled(), reason="slow interpreted (NUMBA_DISABLE_JIT or FFTENV_DISABLE_NUMBA)")


@pytest.fixture(scope="module")
def paper():
    return make_config("paper", tau_max=None)


def _loop(cfg, observer="fftESO", B=1):
    sim = FormationSim(cfg, B)
    sim.reset(np.random.default_rng(0))
    f = ClosedLoop(cfg, observer, "paper", coeffs=sim.coeffs)
    return f, f.initial(sim.s, sim.lead), sim


def _errs(f, y, y_ref):
    """max |error| of positions/headings, of velocities, and of the whole state scaled by 1 + |y_ref|."""
    s, s_ref = f.unpack(y)[0], f.unpack(y_ref)[0]
    return (np.abs(s[..., :3] - s_ref[..., :3]).max(), np.abs(s[..., 3:] - s_ref[..., 3:]).max(),
            np.max(np.abs(np.ravel(y) - np.ravel(y_ref)) / (1.0 + np.abs(np.ravel(y_ref)))))


# ------------------------------------------------------------------ the right-hand side
def _reference_rhs(f, t, y, u=None):
    """``y'`` of one formation from the paper's formulas (tests/control/paper_reference.py for the
    controller; (1)-(2), (22), (27) and the sinusoids written out here); returns ``(y', controller)``.
    ``u``: the differentiators' inputs ``(3, N)`` (default: the reference's own ``v_id, theta_id, omega_id``)."""
    cfg, N = f.cfg, f.N
    s, lead, eso, td = (a[0] if a.ndim == 3 and a.shape[0] == 1 else a for a in f.unpack(y))
    s, lead, eso, td = s.reshape(N, 5), lead.reshape(2), eso.reshape(6, N), td.reshape(6, N)
    x, yy, th, v, om = s.T
    phi, om_s = lead
    p_r, T = np.asarray(cfg.path.point(phi), float), np.asarray(cfg.path.tangent(phi), float)
    A = np.asarray(cfg.graph.adjacency, float)
    a0 = np.asarray(cfg.graph.pinning, float)
    q = s[:, :2] - cfg.formation
    e_p = (A.sum(1) + a0)[:, None] * q - A @ q - a0[:, None] * p_r  # (22)
    lp = cfg.leader
    dom_s = -lp.rho1 * (sig(om_s, lp.beta_s) + lp.rho2 * np.sum(a0 * (e_p @ T))) if lp.mode == "adaptive" else 0.0
    ff = a0[:, None] * (lp.v_s * T)  # the observed a_i0 (dp_r/dphi) v_s
    c = controller_at(f.obs, f.g, x, yy, th, eso, e_p, ff, td[2], td[[1, 3, 5]], A, a0, f.a1, f.a2, f.tau_max)
    dc = f.dist
    d = dc.c[0] + np.sum(dc.A[0] * np.sin(dc.w[0] * t + dc.phi[0]), axis=-1)  # (N, 2): c + sum_k A sin(w t + phi)
    p = f.p
    tau = c["tau"]
    dv = p["r"] / (2 * p["m"]) * tau[:, 0] + (d[:, 0] - p["c_v"] * v) / p["m"]  # (2)
    dw = p["r"] / (2 * p["I"] * p["R"]) * tau[:, 1] + (d[:, 1] - p["c_omega"] * om) / p["I"]
    ds = np.stack((v * np.cos(th), v * np.sin(th), om, dv, dw), axis=-1)  # (1), (2)
    if u is None:
        u = np.stack((c["v_id"], c["theta_id"], c["omega_id"]))
    d1, d2 = td_rates(f.g.td, td[[0, 2, 4]], td[[1, 3, 5]], u)
    dtd = np.stack((d1[0], d2[0], d1[1], d2[1], d1[2], d2[2]))
    out = f.pack(ds[None], np.array([[lp.v_s - om_s, dom_s]]), c["rates"][:, None], dtd[:, None])
    return out[0], c


def _check_rhs(f, y, t):
    """:meth:`ClosedLoop.rhs` against :func:`_reference_rhs`: one evaluation, so the controller's
    tolerance of tests/control/test_controller_step.py (terms up to ``scale``, plus the rounding of
    the output errors in ``sig^p`` near 0). The differentiators' ``R^2 sig^a1(z1 - u)`` is steep at
    ``z1 = u``, so the commands ``u`` are checked against the reference, and Remark 2 is
    evaluated on the loop's own ``u`` (then a few roundings of terms up to ``R^2 (k1 + k2)``)."""
    v_id, th_id, om_id, _ = f.laws(*f.unpack(y), t=t)
    u = np.stack((v_id[0], th_id[0], om_id[0]))
    got = f.rhs(t, y)[0]
    ref, c = _reference_rhs(f, t, y, u)
    tol = np.full(got.shape, 1e-12 * c["scale"] + c["inj_tol"]) + 1e-14 * np.abs(ref)
    oT = 11 * f.N + 2
    td = f.g.td
    tol[oT:] = 64 * np.finfo(float).eps * td.R ** 2 * (td.k1 + td.k2) * (1.0 + np.abs(ref[oT:]) / td.R ** 2)
    err = np.abs(got - ref)
    assert np.all(err <= tol), (float(err.max()), int(np.argmax(err)), tol)
    for k, a in (("v_id", v_id), ("theta_id", th_id), ("omega_id", om_id)):
        np.testing.assert_allclose(a[0], c[k], rtol=1e-13, atol=1e-12 * c["scale"] + c["inj_tol"], err_msg=k)
    return got


def test_rhs_follows_the_equations(paper):
    f, y0, _ = _loop(paper)
    rng = np.random.default_rng(1)
    for t in (0.0, 0.3, 7.1):
        y = y0 * (1.0 + 0.01 * rng.standard_normal(y0.shape))
        _check_rhs(f, y, t)


@pytest.mark.parametrize("observer", ["ftESO", "lESO"])
def test_rhs_follows_the_equations_for_every_observer_and_other_configs(observer):
    # circle path, fixed leader, torque limits, damping, random multi-sinusoid disturbances,
    # noisy initial poses, 5 robots on a complete graph
    cfg = make_config("paper", n_robots=5, graph="complete", formation="circle", path="circle",
                      leader={"mode": "fixed"}, tau_max=(200.0, 100.0), robot={"c_v": 0.3, "c_omega": 0.1},
                      disturbance="random", init_pose_noise=(0.3, 0.2))
    f, y0, _ = _loop(cfg, observer)
    rng = np.random.default_rng(2)
    clipped = 0
    for t in (0.0, 1.3):
        y = y0 * (1.0 + 0.01 * rng.standard_normal(y0.shape))
        _check_rhs(f, y, t)
        clipped += int(np.any(np.abs(f.laws(*f.unpack(y), t=t)[3]) >= 100.0))
    assert clipped  # the torque limits acted


def test_batches_are_independent_formations():
    cfg = make_config("paper", n_robots=5, graph="complete", formation="circle", disturbance="random",
                      init_pose_noise=(0.3, 0.2))
    both = simulate_continuous(cfg, batch_size=2, seed=3, t_end=0.05, h=1e-3)
    assert not np.allclose(both.y[-1, 0], both.y[-1, 1])  # the formations differ
    sim = FormationSim(cfg, 2)
    sim.reset(np.random.default_rng(3))
    f = ClosedLoop(cfg, coeffs=sim.coeffs)
    d = f.rhs(0.0, both.y[0])
    for b in range(2):  # formation b's rate depends on formation b alone
        y = both.y[0].copy()
        y[1 - b] *= 1.1
        np.testing.assert_array_equal(f.rhs(0.0, y)[b], d[b])


def test_simulation_is_deterministic(paper):
    a = simulate_continuous(paper, t_end=0.1, h=1e-3, record_every=10)
    b = simulate_continuous(paper, t_end=0.1, h=1e-3, record_every=10)
    np.testing.assert_array_equal(a.y, b.y)


# ------------------------------------------------------------------ accuracy
def test_agrees_with_dop853_on_a_short_horizon(paper):
    from scipy.integrate import solve_ivp

    f, y0, _ = _loop(paper)
    t_end = 0.5 if numba_enabled() else 0.064  # interpreted, the tight reference is slow
    ref = solve_ivp(f, (0.0, t_end), y0.ravel(), method="DOP853", rtol=1e-10, atol=1e-11)
    assert ref.success
    y_ref = ref.y[:, -1]
    # measured at 0.5 s (the violent start: torques ~1e4 N m), h = 0.5 ms: positions/headings
    # 2.7e-5, velocities 7.4e-4, scaled state 1.4e-4; h = 0.25 ms: 3.3e-6, 5.6e-5, 4.5e-5
    e_half = _errs(f, simulate_continuous(paper, t_end=t_end, h=5e-4).y[-1], y_ref)
    assert e_half[0] < 1e-4 and e_half[1] < 3e-3 and e_half[2] < 5e-4, e_half
    e1 = _errs(f, simulate_continuous(paper, t_end=t_end, h=1e-3).y[-1], y_ref)
    e4 = _errs(f, simulate_continuous(paper, t_end=t_end, h=2.5e-4).y[-1], y_ref)
    # two halvings of h cut the error by 17x (positions) and 32x (velocities) at 0.5 s
    assert e1[0] / e4[0] > 5 and e1[1] / e4[1] > 5, (e1, e4)


@needs_numba
def test_observed_order_in_h(paper):
    # final state at 2 s against the same RK4 at h = 1/64 ms. Measured: positions/headings
    # 6.4e-7, 2.5e-7, 8.7e-8 at h = 1, 0.5, 0.25 ms (order about 1.45; the leader's sig^(1/2) in
    # (27) limits it: beta_s = 0.9 gives 3-4), velocities 1.8e-6, 7.2e-8, 1.0e-8 (ratio 175)
    ref = simulate_continuous(paper, t_end=2.0, h=1e-3 / 64).s[-1]
    e = {}
    for h in (1e-3, 5e-4, 2.5e-4):
        s = simulate_continuous(paper, t_end=2.0, h=h).s[-1]
        e[h] = (np.abs(s[..., :3] - ref[..., :3]).max(), np.abs(s[..., 3:] - ref[..., 3:]).max())
    assert e[1e-3][0] > e[5e-4][0] > e[2.5e-4][0]
    assert e[1e-3][0] / e[2.5e-4][0] > 4.0  # order > 1 over two halvings (measured 7.4)
    assert e[1e-3][1] / e[2.5e-4][1] > 16.0  # order > 2 (measured 175)
    assert e[5e-4][0] < 4.4e-6 and e[5e-4][1] < 1.1e-6  # within RK45 rtol 1e-3's error at 2 s


# ------------------------------------------------------------------ the sampled-data controller
def test_sampled_controller_starts_from_the_same_torques(paper):
    from baselines.control.controller import PaperController

    f, y0, sim = _loop(paper)
    ctrl = PaperController("fftESO", gains="paper", config=paper)
    tau_sampled = ctrl.act_batch(sim.observe())
    tau = f.laws(*f.unpack(y0))[3]
    np.testing.assert_allclose(tau, tau_sampled, rtol=1e-12, atol=1e-9)
    assert np.abs(tau).max() > 100.0  # a non-trivial check: the start is violent


@needs_numba  # the NumPy continuous reference at h = 1/16 ms takes ~20 s
def test_sampled_data_loop_converges_to_the_continuous_one_at_first_order(paper):
    from baselines.control.controller import PaperController

    t_end = 0.5
    cont = simulate_continuous(paper, t_end=t_end, h=1e-3 / 16).s[-1]
    d = []
    for dt in (1e-3, 5e-4):
        cfg = make_config("paper", tau_max=None, control_dt=dt, physics_dt=dt)
        sim = FormationSim(cfg, 1)
        sim.reset(np.random.default_rng(0))
        ctrl = PaperController("fftESO", gains="paper", config=cfg)
        for _ in range(int(round(t_end / dt))):
            sim.step(ctrl.act_batch(sim.observe()))
        d.append(np.abs(sim.s[..., :3] - cont[..., :3]).max())
    # measured 0.136 m and 0.068 m: halving control_dt halves the distance
    assert 1.6 < d[0] / d[1] < 2.5, d


# ------------------------------------------------------------------ the result and bad inputs
def test_records_and_final(paper):
    r = simulate_continuous(paper, t_end=0.01, h=1e-3, record_every=4)
    np.testing.assert_allclose(r.t, [0.0, 0.004, 0.008, 0.01])
    assert r.n_rhs == 40 and r.h == 1e-3
    assert r.final["s"].shape == (1, 4, 5) and r.final["eso"].shape == (6, 1, 4)
    np.testing.assert_array_equal(r.final["lead"], r.lead[-1])
    # the initial state: estimates from the measurement, the differentiators on their inputs
    s0 = r.s[0, 0]
    np.testing.assert_array_equal(r.eso[0, 0, 0], s0[:, 2])
    assert np.all(r.eso[0, [1, 2, 4, 5]] == 0.0) and np.all(r.td[0, [1, 3, 5]] == 0.0)


@pytest.mark.parametrize("kw,name", [
    (dict(h=0.0), "h"), (dict(h=-1e-3), "h"), (dict(h=float("nan")), "h"), (dict(h=float("inf")), "h"),
    (dict(h="fast"), "h"), (dict(h=3e-3), "h"),  # does not divide t_end = 0.01
    (dict(t_end=0.0), "t_end"), (dict(t_end=float("nan")), "t_end"), (dict(t_end=-1.0), "t_end"),
    (dict(observer="kalman"), "observer"),
    (dict(batch_size=0), "batch_size"), (dict(record_every=0), "record_every"),
    (dict(s0=np.full((1, 4, 5), np.nan)), "s0"),
])
def test_bad_inputs_name_the_parameter(paper, kw, name):
    args = dict(t_end=0.01, h=1e-3)
    args.update(kw)
    with pytest.raises(ValueError, match=name):
        simulate_continuous(paper, **args)


@pytest.mark.parametrize("kw,name", [(dict(action_mode="velocity"), "action_mode"),
                                     (dict(tau_max=None, sensing={"noise": (0.01, 0.01)}), "sensing")])
def test_unsupported_configs_are_refused(kw, name):
    cfg = make_config("paper", **kw)
    with pytest.raises(ValueError, match=name):
        simulate_continuous(cfg, t_end=0.01, h=1e-3)
