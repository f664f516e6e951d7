"""The continuous closed loop (baselines/continuous.py): the paper's closed loop as one ODE,
integrated by a fixed-step RK4 with the controller evaluated at every stage.

* the compiled integrator (baselines/_numba_continuous.py) agrees with the NumPy path, for every
  observer, batches and non-default configs, within 16 times the NumPy path's own divergence
  when its initial state is nudged by one ulp (``fftenv_helpers.ulp_tolerances``; the two
  differ in the last bits of exp/power/sin, most on AVX-512, and the closed loop amplifies it);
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
from fftenv_helpers import assert_close_within, nudge, ulp_tolerances

from baselines.control.continuous import ClosedLoop, numba_available, simulate_continuous
from fftenv.config import make_config
from fftenv.simulator import FormationSim

needs_numba = pytest.mark.skipif(not numba_available(), reason="numba not importable or FFTENV_DISABLE_NUMBA=1")


@pytest.fixture(scope="module")
def paper():
    return make_config("paper", tau_max=None)


def _loop(cfg, observer="fftESO", B=1):
    sim = FormationSim(cfg, B, backend="numpy")
    sim.reset(np.random.default_rng(0))
    f = ClosedLoop(cfg, observer, "paper", coeffs=sim.coeffs)
    return f, f.initial(sim.s, sim.lead), sim


def _errs(f, y, y_ref):
    """max |error| of positions/headings, of velocities, and of the whole state scaled by 1 + |y_ref|."""
    s, s_ref = f.unpack(y)[0], f.unpack(y_ref)[0]
    return (np.abs(s[..., :3] - s_ref[..., :3]).max(), np.abs(s[..., 3:] - s_ref[..., 3:]).max(),
            np.max(np.abs(np.ravel(y) - np.ravel(y_ref)) / (1.0 + np.abs(np.ravel(y_ref)))))


# ------------------------------------------------------------------ compiled == NumPy
def _backends_agree(cfg, batch_size=1, seed=0, **kw):
    """The compiled run within the 1-ulp sensitivity of the NumPy one (initial state nudged)."""
    sim = FormationSim(cfg, batch_size, backend="numpy")
    sim.reset(np.random.default_rng(seed))  # the initial state simulate_continuous starts from
    args = dict(batch_size=batch_size, seed=seed, **kw)

    def run(backend, d):
        return simulate_continuous(cfg, backend=backend, s0=nudge(sim.s, d), **args)

    ref, tol = ulp_tolerances(lambda d: {"y": run("numpy", d).y}, time_major=("y",))
    got = run("numba", 0)
    assert got.backend == "numba"
    assert_close_within(ref, {"y": got.y}, tol)
    return ref["y"]


@needs_numba
@pytest.mark.parametrize("observer,t_end", [("fftESO", 0.5), ("ftESO", 0.1), ("lESO", 0.1)])
def test_compiled_agrees_with_numpy(paper, observer, t_end):
    y = _backends_agree(paper, observer=observer, t_end=t_end, h=1e-3, record_every=25)
    assert y.shape == (1 + int(round(t_end / 1e-3)) // 25, 1, 17 * 4 + 2)


@needs_numba
def test_compiled_agrees_with_numpy_on_batches_and_other_configs():
    # 2 formations, circle path, fixed leader, torque limits, damping, random multi-sinusoid
    # disturbances, noisy initial poses, 5 robots on a complete graph
    cfg = make_config("paper", n_robots=5, graph="complete", formation="circle", path="circle",
                      leader={"mode": "fixed"}, tau_max=(200.0, 100.0), robot={"c_v": 0.3, "c_omega": 0.1},
                      disturbance="random", init_pose_noise=(0.3, 0.2))
    y = _backends_agree(cfg, batch_size=2, seed=3, t_end=0.1, h=1e-3, record_every=10)
    assert y.shape == (11, 2, 5 * 17 + 2)
    assert not np.allclose(y[-1, 0], y[-1, 1])  # the formations differ


@needs_numba
def test_compiled_rhs_equals_closed_loop(paper):
    from baselines.control._numba_continuous import make_rhs
    from fftenv.kernels import path_spec

    f, y0, _ = _loop(paper)
    fun = make_rhs(f, path_spec(paper.path))
    rng = np.random.default_rng(1)
    for t in (0.0, 0.3, 7.1):
        y = y0 * (1.0 + 0.01 * rng.standard_normal(y0.shape))
        np.testing.assert_allclose(fun(t, y.ravel()), f(t, y.ravel()), rtol=1e-12, atol=1e-12)


# ------------------------------------------------------------------ accuracy
def test_agrees_with_dop853_on_a_short_horizon(paper):
    from scipy.integrate import solve_ivp

    f, y0, _ = _loop(paper)
    if numba_available():  # the compiled RHS (equal to f, above) keeps the tight reference cheap
        from baselines.control._numba_continuous import make_rhs
        from fftenv.kernels import path_spec

        fun, t_end = make_rhs(f, path_spec(paper.path)), 0.5
    else:
        fun, t_end = f, 0.064
    ref = solve_ivp(fun, (0.0, t_end), y0.ravel(), method="DOP853", rtol=1e-10, atol=1e-11)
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
    ctrl = PaperController("fftESO", gains="paper", config=paper, backend="numpy")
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
    r = simulate_continuous(paper, t_end=0.01, h=1e-3, record_every=4, backend="numpy")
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
    (dict(observer="kalman"), "observer"), (dict(backend="gpu"), "backend"),
    (dict(batch_size=0), "batch_size"), (dict(record_every=0), "record_every"),
    (dict(s0=np.full((1, 4, 5), np.nan)), "s0"),
])
def test_bad_inputs_name_the_parameter(paper, kw, name):
    args = dict(t_end=0.01, h=1e-3, backend="numpy")
    args.update(kw)
    with pytest.raises(ValueError, match=name):
        simulate_continuous(paper, **args)


@pytest.mark.parametrize("kw,name", [(dict(action_mode="velocity"), "action_mode"),
                                     (dict(tau_max=None, sensing={"noise": (0.01, 0.01)}), "sensing")])
def test_unsupported_configs_are_refused(kw, name):
    cfg = make_config("paper", **kw)
    with pytest.raises(ValueError, match=name):
        simulate_continuous(cfg, t_end=0.01, h=1e-3)
