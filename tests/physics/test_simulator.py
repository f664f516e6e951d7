"""The simulator's integrator and outputs (``fftenv.kernels``, ``fftenv.outputs``) against independent
references: ``solve_ivp`` on the right-hand side written out from the paper (``test_dynamics.py``'s,
extended here to the velocity loop and any sum of sinusoids), closed forms, and the observation and
reward terms recomputed by hand from the state.

Tolerances. Against ``solve_ivp`` (DOP853, rtol 1e-13): RK4 is fourth order, so halving
``physics_dt`` divides the error by ~16; the errors at ``h`` and ``h/2`` are 100x above the
reference's own, and an error in an equation shows as a ratio of ~1. Outputs: a few ulp of the
terms summed (the reference sums in another order and NumPy's SIMD ``sin``/``cos`` differ from
libm's by up to 4 ulp). Same code on other data (a batch against single runs, the interpreted
path): ``fftenv_helpers.ulp_tolerances``. The same chunks through the same code (threaded,
serial; a subset of the outputs; reruns): bit for bit.
"""

from __future__ import annotations

import copy
import os
import subprocess
import sys

import numpy as np
import pytest
from fftenv_helpers import assert_close_within, nudge, ulp_tolerances
from scipy.integrate import solve_ivp
from test_dynamics import paper_disturbance, reference_rhs

from fftenv import kernels
from fftenv.config import make_config
from fftenv.disturbances import Disturbance, SinusoidCoeffs, evaluate
from fftenv.numerics import numba_enabled
from fftenv.paths import Path
from fftenv.rewards import TERM_NAMES
from fftenv.simulator import FormationSim

EPS = np.finfo(float).eps
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


class Growing(Disturbance):
    """Formation k of a reset gets k + 1 sinusoids per channel (the simulator zero-pads the others)."""

    name = "growing"

    def __init__(self):
        self.k = 0

    def sample(self, rng, n_robots):
        self.k += 1
        ones = np.ones((n_robots, 2, self.k))
        return SinusoidCoeffs(np.full((n_robots, 2), float(self.k)), ones, ones * self.k, ones * 0.1)


def _rollout(cfg, B, n, seed=0, scale=1.0, s0=None):
    """``n`` steps of random actions from ``reset(seed)`` (``s0``: the start state instead);
    the states, leaders, torques and outputs after each step."""
    sim = FormationSim(cfg, B)
    sim.reset(np.random.default_rng(seed))
    if s0 is not None:
        sim.s = np.array(s0)
    rng = np.random.default_rng(seed + 1)
    out = {k: [] for k in ("s", "lead", "tau", "e", "obs", "terms")}
    for _ in range(n):
        sim.step(scale * rng.uniform(-1, 1, (B, cfg.n_robots, 2)))
        for k, v in zip(out, (sim.s, sim.lead, sim.tau) + sim.outputs()):
            out[k].append(v.copy())
    return sim, {k: np.stack(v) for k, v in out.items()}


# ----------------------------------------------------------------------------- against solve_ivp


def _sinusoids(co, b, i, t):
    """``c + sum_k A_k sin(w_k t + phi_k)`` of formation b, robot i (fftenv.disturbances' definition)."""
    return co.c[b, i] + (co.A[b, i] * np.sin(co.w[b, i] * t + co.phi[b, i])).sum(-1)


def _rhs(t, y, cfg, u, co, b):
    """``test_dynamics.reference_rhs`` with the velocity loop's torques ``tau = k_inner (u - v) / a``
    (saturated at tau_max) and formation b's sinusoids in place of the paper's d_i(t) (v' and omega'
    are linear in d, (2): add the difference over m, I)."""
    n = cfg.n_robots
    p = cfg.robot.arrays(n)
    s = y[:5 * n].reshape(n, 5)
    tau = u
    if cfg.action_mode == "velocity":
        lim = np.array(cfg.tau_max)
        tau = np.clip(cfg.inner_loop_gain * (u - s[:, 3:5]) / np.column_stack((p["a1"], p["a2"])), -lim, lim)
    out = reference_rhs(t, y, tau, cfg)
    for i in range(n):
        dd = _sinusoids(co, b, i, t) - paper_disturbance(i, t)
        out[5 * i + 3] += dd[0] / p["m"][i]
        out[5 * i + 4] += dd[1] / p["I"][i]
    return out


INTEGRATOR_CASES = {
    # the general kernel: torques from the state (velocity loop), unsaturated (tau_max far away)
    "velocity": dict(action_mode="velocity", tau_max=(1e3, 1e3)),
    # the vectorized kernel with K = 8 sinusoids per channel and cw = a_0^T H with three nonzero entries
    "fast_random_two_pinned": dict(tau_max=None, disturbance="random", pinned=[1, 3]),
    # the general kernel (damping) with K = 8
    "damped_random": dict(tau_max=None, disturbance="random", robot={"c_v": 0.2, "c_omega": [0.0, 0.1, 0.3, 0.05]}),
    # three formations with 1, 2, 3 sinusoids (zero-padded to 3 in the simulator)
    "different_K": dict(tau_max=None, disturbance=Growing()),
}


def _integrate(kw, h, B=3, steps=10):
    cfg = make_config("paper", control_dt=0.02, physics_dt=h, init_pose_noise=(0.2, 0.1), **kw)
    if isinstance(cfg.disturbance, Growing):
        cfg.disturbance.k = 0  # make_config made a dry draw
    sim = FormationSim(cfg, B)
    sim.reset(np.random.default_rng(3))
    sim.lead[:, 1] = [0.3, 0.4, 0.5][:B]  # away from the non-Lipschitz point of (27)
    y0 = np.concatenate((sim.s.reshape(B, -1), sim.lead), axis=1)
    acts = np.random.default_rng(4).uniform(-1, 1, (steps, B, cfg.n_robots, 2))
    ys = []
    for a in acts:
        sim.step(a)
        ys.append(np.concatenate((sim.s.reshape(B, -1), sim.lead), axis=1))
    # velocity commands scaled by velocity_limits; raw torques (tau_max=None) as given
    u = acts * np.array(cfg.velocity_limits) if cfg.action_mode == "velocity" else acts
    return cfg, sim.coeffs, y0, u, np.stack(ys)


@pytest.mark.parametrize("case", sorted(INTEGRATOR_CASES))
def test_integrator_converges_to_solve_ivp_at_fourth_order(case):
    kw = INTEGRATOR_CASES[case]
    cfg, co, y0, u, coarse = _integrate(kw, 0.01)
    _, _, _, _, fine = _integrate(kw, 0.005)
    if case == "different_K":
        assert co.A.shape[-1] == 3 and (co.A[0, ..., 1:] == 0).all()
    else:
        assert co.A.shape[-1] == (8 if "random" in case else 1)
    for b in range(y0.shape[0]):
        y, ref = y0[b], []
        for k in range(len(u)):
            sol = solve_ivp(_rhs, (k * cfg.control_dt, (k + 1) * cfg.control_dt), y, method="DOP853", rtol=1e-13,
                            atol=1e-13, args=(cfg, u[k, b], co, b))
            assert sol.success, sol.message
            y = sol.y[:, -1]
            ref.append(y)
        e_h, e_h2 = np.abs(coarse[:, b] - ref).max(), np.abs(fine[:, b] - ref).max()
        # RK4: error ratio 16 when h halves (17.4 for the velocity loop's k_inner h = 0.2, not yet asymptotic)
        assert 16 / 1.5 < e_h / e_h2 < 16 * 1.5, (b, e_h, e_h2)
        assert e_h2 > 1e-11 and e_h < 1e-4, (b, e_h, e_h2)  # above the reference's error, and small


def test_formations_with_different_numbers_of_sinusoids():
    """A draw with more sinusoids than the others grows the arrays, zero-padded: the others'
    disturbances are kept and each formation has its own, written out by hand."""
    cfg = make_config("paper", disturbance=Growing())
    cfg.disturbance.k = 0  # make_config made a dry draw
    sim = FormationSim(cfg, 3)
    sim.reset(np.random.default_rng(0))  # K = 1, 2, 3
    assert sim.coeffs.A.shape == (3, 4, 2, 3)
    t = np.array([0.7, 0.7, 0.7])
    before = evaluate(sim.coeffs, t)
    sim.reset(np.random.default_rng(0), [1])  # K = 4
    assert sim.coeffs.A.shape == (3, 4, 2, 4)
    after = evaluate(sim.coeffs, t)
    np.testing.assert_array_equal(after[[0, 2]], before[[0, 2]])  # zero amplitudes add exact zeros
    # a few ulp of the sum of the terms' magnitudes (libm's sin against NumPy's)
    np.testing.assert_allclose(after[0], 1.0 + np.sin(0.7 + 0.1), rtol=0, atol=8 * EPS * 2)
    np.testing.assert_allclose(after[1], 4.0 + 4 * np.sin(4 * 0.7 + 0.1), rtol=0, atol=8 * EPS * 8)
    np.testing.assert_allclose(after[2], 3.0 + 3 * np.sin(3 * 0.7 + 0.1), rtol=0, atol=8 * EPS * 6)


def _quiet(**kw):
    """No disturbance, a fixed leader that stands still: only the robots' own dynamics act."""
    return make_config("paper", disturbance="none", leader={"mode": "fixed", "v_s": 0.0}, arena_radius=1e6, **kw)


def test_velocity_loop_saturates_at_tau_max_and_else_converges_at_k_inner():
    """From rest, a full command (3 m/s, 3 rad/s) saturates both torques over the whole step
    (k (u - v(0.02)) / a is still above tau_max): constant acceleration a tau_max. A small
    command is not saturated: v' = k (u - v), v = u (1 - exp(-k t))."""
    cfg = _quiet(action_mode="velocity")
    p = cfg.robot.arrays(4)
    sim = FormationSim(cfg, 3)
    sim.reset(np.random.default_rng(0))
    a = np.zeros((3, 4, 2))
    a[0], a[1], a[2] = 1.0, -1.0, 0.01
    sim.step(a)
    tau_max, dt = np.array(cfg.tau_max), cfg.control_dt
    for b, sign in ((0, 1.0), (1, -1.0)):
        np.testing.assert_array_equal(sim.tau[b], np.broadcast_to(sign * tau_max, (4, 2)))
        # constant acceleration: RK4 exact up to the rounding of n_sub sums
        np.testing.assert_allclose(sim.s[b, :, 3], sign * p["a1"] * tau_max[0] * dt, rtol=64 * EPS, atol=0)
        np.testing.assert_allclose(sim.s[b, :, 4], sign * p["a2"] * tau_max[1] * dt, rtol=64 * EPS, atol=0)
    k, u = cfg.inner_loop_gain, 0.01 * np.array(cfg.velocity_limits)
    # RK4 on y' = -k y: relative error (k h)^5 / 120 per step, n_sub steps
    tol = 2 * cfg.n_substeps * (k * cfg.physics_dt) ** 5 / 120 * u
    np.testing.assert_allclose(sim.s[2, :, 3], u[0] * (1 - np.exp(-k * dt)), rtol=0, atol=tol[0])
    np.testing.assert_allclose(sim.s[2, :, 4], u[1] * (1 - np.exp(-k * dt)), rtol=0, atol=tol[1])


# ----------------------------------------------------------------------------- fast spin


def test_a_fast_spinning_robot_integrates_like_rk4_on_theta():
    """|omega| h = 0.6 > TRIG_ABOVE: the stage headings come from cos/sin of the stage angles. Under
    zero torque theta is exactly linear, and RK4's x, y update is Simpson's rule on v (cos, sin)
    theta: the circle of radius v / omega, within h^5 v omega^4 / 2880 per step."""
    cfg = _quiet(tau_max=None)
    h = cfg.physics_dt
    omega = 0.6 / h
    assert omega * h > kernels.TRIG_ABOVE and omega < cfg.max_speed
    sim = FormationSim(cfg, 2)
    sim.reset(np.random.default_rng(0))
    sim.s[:, 0, 3], sim.s[:, 0, 4] = 1.5, [omega, -omega]  # robot 1 (pinned: the leader's sums use it too)
    s0 = sim.s.copy()
    n = 5
    for _ in range(n):
        sim.step(np.zeros((2, 4, 2)))
    assert not sim.terminated.any()
    t = n * cfg.control_dt
    v, w = s0[:, 0, 3], s0[:, 0, 4]
    th = s0[:, 0, 2] + w * t
    expect = s0[:, 0, :2] + (v / w)[:, None] * np.column_stack((np.sin(th) - np.sin(s0[:, 0, 2]),
                                                               np.cos(s0[:, 0, 2]) - np.cos(th)))
    tol = n * cfg.n_substeps * h ** 5 * 1.5 * omega ** 4 / 2880
    np.testing.assert_allclose(sim.s[:, 0, :2], expect, rtol=0, atol=tol)
    # theta' = omega constant: RK4 exact up to the rounding of the n * n_sub sums
    np.testing.assert_allclose(sim.s[:, 0, 2], th, rtol=0, atol=n * cfg.n_substeps * 4 * EPS * np.abs(th).max())
    np.testing.assert_array_equal(sim.s[:, 1:], s0[:, 1:])  # the others rest


@pytest.mark.parametrize("kw", [dict(tau_max=None), dict(tau_max=None, robot={"c_v": 0.1})], ids=["fast", "general"])
def test_a_runaway_spin_ends_with_speed_limit_and_bounded_positions(kw):
    """omega = 1e6 rad/s (omega h = 1000, far outside RK4's stability region for the rotation):
    the positions move at most |v| t, the state stays finite, the episode reads speed_limit."""
    cfg = _quiet(**kw)
    sim = FormationSim(cfg, 2)
    sim.reset(np.random.default_rng(0))
    sim.s[0, 2, 3], sim.s[0, 2, 4] = 2.0, 1e6
    s0 = sim.s.copy()
    sim.step(np.zeros((2, 4, 2)))
    assert list(sim.reason) == ["speed_limit", ""]
    assert np.isfinite(sim.s).all()
    moved = np.hypot(*(sim.s[0, 2, :2] - s0[0, 2, :2]))
    assert moved <= 2.0 * cfg.control_dt * (1 + 1e-12)


# ----------------------------------------------------------------------------- batches, determinism


def test_batch_equals_single_runs_and_is_deterministic():
    cfg = make_config("paper", disturbance="random", init_pose_noise=(0.2, 0.1))
    B, n = 4, 8
    batch, out = _rollout(cfg, B, n, seed=3)
    _, again = _rollout(cfg, B, n, seed=3)
    for k in out:  # same process, same seed: the same bits
        np.testing.assert_array_equal(out[k], again[k])
    acts = np.random.default_rng(4).uniform(-1, 1, (n, B, cfg.n_robots, 2))  # _rollout's, drawn at once
    start = FormationSim(cfg, B)
    start.reset(np.random.default_rng(3))

    def single(b, direction):
        sim = FormationSim(cfg, 1)
        sim.reset(np.random.default_rng(0))
        sim.s = nudge(start.s[b:b + 1], direction)
        for name in ("c", "A", "w", "phi"):
            getattr(sim.coeffs, name)[0] = getattr(start.coeffs, name)[b]
        res = {"s": [], "lead": []}
        for a in acts[:, b:b + 1]:
            sim.step(a)
            res["s"].append(sim.s[0].copy())
            res["lead"].append(sim.lead[0].copy())
        return {k: np.stack(v) for k, v in res.items()}

    # a chunk of 4 and chunks of 1: the same code, other vector lanes (FMA contraction may differ)
    for b in range(B):
        ref, tol = ulp_tolerances(lambda d: single(b, d), time_major=("s", "lead"))
        assert_close_within(ref, {"s": out["s"][:, b], "lead": out["lead"][:, b]}, tol)


@pytest.mark.parametrize("disturbance", ["paper", "random"])
def test_partial_reset_equals_a_fresh_formation(disturbance):
    """Resetting some formations gives each the state, coefficients, path point and outputs of a fresh
    reset drawing the same numbers; the others keep theirs."""
    cfg = make_config("paper", disturbance=disturbance, init_pose_noise=(0.1, 0.05))
    sim = FormationSim(cfg, 6)
    sim.reset(np.random.default_rng(0))
    sim.step(np.random.default_rng(1).uniform(-1, 1, (6, 4, 2)))
    kept, p_kept, out_kept = sim.s.copy(), sim.path_point(), sim.outputs()
    mask = np.array([False, True, False, False, True, True])
    sim.reset(np.random.default_rng(5), mask)
    ref = FormationSim(cfg, 3)  # draws the same numbers in the same order (one formation after another)
    ref.reset(np.random.default_rng(5))
    np.testing.assert_array_equal(sim.s[mask], ref.s)
    np.testing.assert_array_equal(sim.s[~mask], kept[~mask])
    for name in ("c", "A", "w", "phi"):
        np.testing.assert_array_equal(getattr(sim.coeffs, name)[mask], getattr(ref.coeffs, name))
    p = sim.path_point()
    np.testing.assert_array_equal(p[~mask], p_kept[~mask])
    np.testing.assert_array_equal(p[mask], ref.path_point())  # both: the path at init_phi
    for a, b, c in zip(sim.outputs(), ref.outputs(), out_kept):
        np.testing.assert_array_equal(a[mask], b)  # the same rows through the same pass
        np.testing.assert_array_equal(a[~mask], c[~mask])
    assert not sim.terminated.any() and (sim.t[mask] == 0).all() and (sim.steps[~mask] == 1).all()


def test_step_hands_out_new_arrays():
    """Arrays read before a step are not changed by it (histories without copies stay valid)."""
    sim = FormationSim(make_config("paper", sensing={"noise": 0.01}), 2)
    sim.reset(np.random.default_rng(0))
    before = (sim.s, sim.lead, sim.tau, sim.t, sim.measurement())
    keep = [a.copy() for a in before]
    sim.step(np.ones((2, 4, 2)))
    for a, b, now in zip(before, keep, (sim.s, sim.lead, sim.tau, sim.t, sim.measurement())):
        assert now is not a
        np.testing.assert_array_equal(a, b)


def _numba_threads():
    if not numba_enabled():
        return 1
    import numba

    return numba.get_num_threads()


@pytest.mark.skipif(_numba_threads() < 2, reason="needs numba with more than one thread")
@pytest.mark.parametrize("kw", [{}, dict(action_mode="velocity", disturbance="random", robot={"c_v": 0.1})],
                         ids=["vectorized", "general"])
def test_threaded_kernels_give_the_serial_numbers(monkeypatch, kw):
    """The threaded integrator and outputs pass run the same chunks through the same code: the same
    bits (150 formations: three chunks of the integrator, the last partial)."""
    cfg = make_config("paper", **kw)
    monkeypatch.setattr(FormationSim, "PARALLEL_MIN_BATCH", 10 ** 12)
    _, serial = _rollout(cfg, 150, 4)
    monkeypatch.setattr(FormationSim, "PARALLEL_MIN_BATCH", 1)
    sim, par = _rollout(cfg, 150, 4)
    assert sim._threaded(150)
    for k in serial:
        np.testing.assert_array_equal(par[k], serial[k])


def test_custom_path_without_spec_is_refused():
    class Spiral(Path):
        def point(self, phi):
            phi = np.asarray(phi, float)
            return np.stack((phi * np.cos(phi), phi * np.sin(phi)), axis=-1)

        def tangent(self, phi):
            phi = np.asarray(phi, float)
            return np.stack((np.cos(phi) - phi * np.sin(phi), np.sin(phi) + phi * np.cos(phi)), axis=-1)

    cfg = make_config("paper", path=Spiral())
    with pytest.raises(ValueError, match="Spiral"):
        FormationSim(cfg, 1)


# ----------------------------------------------------------------------------- outputs by hand


def _wrap(a):
    return (a + np.pi) % (2 * np.pi) - np.pi


def _expected_outputs(sim):
    """(e_p, the observation's fields, reward terms) recomputed from the state and the paper's path
    (closed form), each with an absolute tolerance: ``{name: (value (B, N, w), tol)}``."""
    cfg = sim.cfg
    B, N = sim.B, sim.N
    H, a0, p_d, A = np.asarray(cfg.graph.H), np.asarray(cfg.graph.pinning), cfg.formation, cfg.graph.adjacency
    rad, k = cfg.path.radius, cfg.path.k
    phi, om = sim.lead[:, 0], sim.lead[:, 1]
    p_r = rad * np.column_stack((np.sin(k * phi), np.cos(k * phi)))  # Section 4
    T = rad * k * np.column_stack((np.cos(k * phi), -np.sin(k * phi)))
    v_s = cfg.leader.v_s

    def e_of(pos):  # (22): e = H (p - p_d) - a_0 p_r; tolerance: (N + 2) ulp of the summed magnitudes
        q = pos - p_d
        e = np.einsum("ij,bjc->bic", H, q) - a0[None, :, None] * p_r[:, None, :]
        mag = np.einsum("ij,bjc->bic", np.abs(H), np.abs(q)) + a0[None, :, None] * np.abs(p_r[:, None, :])
        return e, (N + 2) * EPS * mag

    true, meas = sim.s, sim.measurement()
    e, e_tol = e_of(true[..., :2])
    e_obs, eo_tol = e_of(meas[..., :2])
    x, y, th = meas[..., 0], meas[..., 1], meas[..., 2]
    hear = np.broadcast_to((a0 > 0).astype(float), (B, N))
    f = {}  # observation fields: (value, tol)
    f["x"], f["y"] = (x[..., None], 0.0), (y[..., None], 0.0)
    f["theta"] = (_wrap(th)[..., None], 4 * EPS * np.maximum(np.abs(th), np.pi)[..., None])
    f["cos_theta"], f["sin_theta"] = (np.cos(th)[..., None], 4 * EPS), (np.sin(th)[..., None], 4 * EPS)
    f["e_p"] = (e_obs, eo_tol)
    f["hears_leader"] = (hear[..., None], 0.0)
    slot = p_r[:, None, :] + p_d - meas[..., :2]
    f["leader_slot"] = (hear[..., None] * slot, 4 * EPS * (np.abs(p_r[:, None, :]) + np.abs(p_d) + np.abs(meas[..., :2])))
    f["leader_ff"] = (hear[..., None] * v_s * T[:, None, :], 2 * EPS * np.abs(v_s * T[:, None, :]))
    f["omega_s"] = ((hear * om[:, None])[..., None], 0.0)
    f["offset"] = (np.broadcast_to(p_d, (B, N, 2)), 0.0)
    K = cfg.neighbour_slots
    for i in range(N):
        nbrs = np.flatnonzero(A[i] > 0)  # in-neighbours, in index order; the slots after them are zero
        for kk in range(K):
            for name, w in (("mask", 1), ("rel_pos", 2), ("rel_heading", 2), ("rel_offset", 2)):
                f.setdefault(f"nbr{kk}_{name}", (np.zeros((B, N, w)), np.zeros((B, N, w))))
            if kk >= len(nbrs):
                continue
            j = nbrs[kk]
            f[f"nbr{kk}_mask"][0][:, i] = 1.0
            f[f"nbr{kk}_rel_pos"][0][:, i] = meas[:, j, :2] - meas[:, i, :2]
            dth = th[:, j] - th[:, i]  # by angle subtraction in the pass: a few ulp, plus the rounding of dth
            f[f"nbr{kk}_rel_heading"][0][:, i] = np.column_stack((np.cos(dth), np.sin(dth)))
            f[f"nbr{kk}_rel_heading"][1][:, i] = 8 * EPS + EPS * np.abs(dth)[:, None]
            f[f"nbr{kk}_rel_offset"][0][:, i] = p_d[j] - p_d[i]
    if cfg.obs_mode == "full":
        f["v"], f["omega"] = (true[..., 3:4], 0.0), (true[..., 4:5], 0.0)
    # reward terms, from their definitions (fftenv.rewards.RewardWeights), on the true state
    v, c, s = true[..., 3], np.cos(true[..., 2]), np.sin(true[..., 2])
    tn = np.linalg.norm(T, axis=1)[:, None]
    along = v * (c * T[:, None, 0] + s * T[:, None, 1]) / tn - tn * (v_s - om[:, None])
    sl = true[..., :2] - p_r[:, None, :] - p_d
    tr = np.asarray(cfg.tau_ref)
    terms = np.stack((np.linalg.norm(e, axis=-1), np.linalg.norm(sl, axis=-1), np.broadcast_to(np.abs(om)[:, None], (B, N)),
                      np.abs(along), ((sim.tau / tr) ** 2).sum(-1), np.broadcast_to(sim.terminated[:, None], (B, N)) * 1.0), axis=-1)
    t_tol = np.stack((np.linalg.norm(e_tol, axis=-1) + 2 * EPS * terms[..., 0],
                      8 * EPS * (np.abs(true[..., :2]) + np.abs(p_r[:, None, :]) + np.abs(p_d)).sum(-1),
                      np.zeros((B, N)),
                      16 * EPS * (np.abs(v) + tn * (v_s + np.abs(om[:, None]))),
                      8 * EPS * terms[..., 4], np.zeros((B, N))), axis=-1)
    return (e, e_tol), f, (terms, t_tol)


@pytest.mark.parametrize("kw", [{}, dict(obs_mode="full"), dict(n_robots=20, graph="random_tree"),
                                dict(graph="complete", pinned=[1, 3]), dict(sensing={"noise": 0.01, "bias": 0.02})],
                         ids=["output", "full", "random_tree_20", "complete", "sensing"])
def test_outputs_are_the_equations_of_the_state(kw):
    """e_p of (22) from H, every observation field at its layout slice (from the measured poses
    with imperfect sensing), the reward terms from their definitions (on the true state)."""
    cfg = make_config("paper", **kw)
    B = 5
    sim, _ = _rollout(cfg, B, 5)
    sim.lead[:, 1] = np.linspace(-0.3, 0.4, B)  # omega_s != 0 in every field that reads it
    sim.terminated[2] = True
    if cfg.sensing is not None:
        assert np.abs(sim.measurement() - sim.s[..., :3]).max() > 1e-3  # the observation really differs
    e, obs, terms = sim.outputs()
    (e_ref, e_tol), fields, (t_ref, t_tol) = _expected_outputs(sim)
    L = sim.obs_builder.L
    assert set(L) == set(fields) and obs.shape == (B, cfg.n_robots, sim.obs_builder.dim)
    np.testing.assert_array_less(np.abs(e - e_ref), e_tol + 1e-300)
    for name, (ref, tol) in fields.items():
        got = obs[..., L[name]]
        bad = ~(np.abs(got - ref) <= tol)
        assert not bad.any(), (name, got[bad][:3], np.broadcast_to(ref, got.shape)[bad][:3])
    assert terms.shape[-1] == len(TERM_NAMES)
    for m, name in enumerate(TERM_NAMES):
        bad = ~(np.abs(terms[..., m] - t_ref[..., m]) <= t_tol[..., m])
        assert not bad.any(), (name, terms[..., m][bad][:3], t_ref[..., m][bad][:3])


def test_outputs_of_a_subset_are_the_rows_of_the_full_call():
    sim, _ = _rollout(make_config("paper", obs_mode="full"), 6, 1)
    full = sim.outputs()
    mask = np.array([True, False, False, True, False, True])
    for idx in (mask, [1, 4]):
        for a, b in zip(sim.outputs(idx), full):
            np.testing.assert_array_equal(a, b[idx])


def test_float32_observations_are_the_rounded_float64_ones():
    sim, _ = _rollout(make_config("paper", obs_mode="full"), 9, 1)
    e64, o64, t64 = sim.outputs()
    for idx in (None, [2, 7]):
        e32, o32, t32 = sim.outputs(idx, obs_dtype=np.float32)
        sel = slice(None) if idx is None else idx
        assert o32.dtype == np.float32
        np.testing.assert_array_equal(o32, o64[sel].astype(np.float32))
        np.testing.assert_array_equal(e32, e64[sel])
        np.testing.assert_array_equal(t32, t64[sel])


# ----------------------------------------------------------------------------- the interpreted path

#: the vectorized kernel (paper) and the general one (velocity loop, damping, random disturbance)
SMALL = {"vectorized": {}, "general": dict(action_mode="velocity", disturbance="random", robot={"c_v": 0.1})}


def small_runs(direction=0):
    """B = 2, 6 control steps of each SMALL config, the start state nudged by ``direction`` ulp."""
    out = {}
    for name, kw in SMALL.items():
        cfg = make_config("paper", init_pose_noise=(0.2, 0.1), **kw)
        start = FormationSim(cfg, 2)
        start.reset(np.random.default_rng(0))
        _, res = _rollout(cfg, 2, 6, s0=nudge(start.s, direction))
        out.update({f"{name}_{k}": v for k, v in res.items()})
    return out


_INTERPRETED = r"""
import sys, numpy as np
sys.path.insert(0, sys.argv[1])
from fftenv.numerics import numba_enabled
assert not numba_enabled()
from test_simulator import small_runs
np.savez(sys.argv[2], **small_runs())
"""


@pytest.mark.skipif(not numba_enabled(), reason="compares the interpreted path with the compiled one")
def test_the_interpreted_path_agrees_with_the_compiled_one(tmp_path):
    """``NUMBA_DISABLE_JIT=1`` runs the same functions in Python (no fused multiply-adds, libm's
    functions): states, leaders, torques and outputs within 16x the compiled run's 1-ulp sensitivity."""
    here = os.path.dirname(os.path.abspath(__file__))
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=os.pathsep.join((REPO, os.path.join(REPO, "tests"), here)))
    subprocess.run([sys.executable, "-c", _INTERPRETED, here, str(tmp_path / "out.npz")], check=True, env=env,
                   cwd=REPO, timeout=300)
    got = dict(np.load(tmp_path / "out.npz"))
    ref, tol = ulp_tolerances(small_runs, time_major=tuple(got))
    assert_close_within(ref, got, tol)


def test_carried_unit_vectors_are_part_of_the_state():
    """The integrator's unit vectors pass from step to step with the state: a copied simulator continues
    bit for bit, so does one whose state is assigned again unchanged; a heading set by hand gets its
    vector rebuilt (the same step as a fresh simulator's from that state)."""
    cfg = make_config("paper", disturbance="random", init_pose_noise=(0.2, 0.1))
    acts = np.random.default_rng(2).uniform(-1, 1, (6, 3, cfg.n_robots, 2))
    sim = FormationSim(cfg, 3)
    sim.reset(np.random.default_rng(1))
    for a in acts[:3]:
        sim.step(a)
    twin = copy.deepcopy(sim)
    same = copy.deepcopy(sim)
    same.s, same.lead = same.s.copy(), same.lead.copy()
    for a in acts[3:]:
        for x in (sim, twin, same):
            x.step(a)
    for x in (twin, same):
        np.testing.assert_array_equal(x.s, sim.s)
        np.testing.assert_array_equal(x.lead, sim.lead)
    moved, fresh = copy.deepcopy(sim), FormationSim(cfg, 3)
    fresh.reset(np.random.default_rng(1))
    s = sim.s.copy()
    s[..., 2] += 1.0
    for x in (moved, fresh):
        x.s, x.lead, x.t, x.steps = s.copy(), sim.lead.copy(), sim.t.copy(), sim.steps.copy()
        x.coeffs = sim.coeffs
    for x in (moved, fresh):
        x.step(acts[0])
    np.testing.assert_array_equal(moved.s, fresh.s)


@pytest.mark.parametrize("B", [1, 63, 64, 65, 200])
def test_chunk_rows_are_each_chunks_rows_robot_major(B):
    """``chunk_rows`` numbers every robot once; chunk c's formations b0..b1 hold the rows b0 N .. b1 N,
    robot-major (``b0 N + i F + b - b0``), so a chunk reads its robots' carried rows as contiguous slices."""
    N = 3
    rows = kernels.chunk_rows(B, N)
    assert rows.shape == (B, N)
    np.testing.assert_array_equal(np.sort(rows.ravel()), np.arange(B * N))
    for b0 in range(0, B, kernels.CHUNK):
        F = min(kernels.CHUNK, B - b0)
        block = rows[b0:b0 + F]
        np.testing.assert_array_equal(block.T.ravel(), b0 * N + np.arange(F * N))


def test_randomized_robots_reach_the_integrators_rows():
    """Domain randomization writes each reset formation's constants into the integrator's rows
    (``KernelConsts.pr``, in ``chunk_rows`` order), and only those: the rows equal the records of every
    formation after a partial reset, and a formation's trajectory is that of a batch of one with its
    parameters (up to FMA contraction)."""
    cfg = make_config("paper", randomize_robot={"m": [0.7, 1.3], "I": [0.7, 1.3]})
    B = 70
    sim = FormationSim(cfg, B)
    sim.reset(np.random.default_rng(0))
    before = sim._k.pr.copy()
    sim.reset(np.random.default_rng(1), np.array([3, 66]))
    k = sim._k
    for j, name in enumerate(("a1", "a2", "inv_m", "inv_I", "c_v", "c_omega")):
        np.testing.assert_array_equal(k.pr[j, k.rows], k.rob[name])
    changed = np.any(k.pr != before, axis=0)
    assert set(np.flatnonzero(changed)) <= set(k.rows[[3, 66]].ravel()) and changed.any()
    acts = np.random.default_rng(2).uniform(-1, 1, (5, B, cfg.n_robots, 2))
    start = copy.deepcopy(sim)
    got = []
    for a in acts:
        sim.step(a)
        got.append(sim.s[66].copy())

    def one(direction):
        x = FormationSim(cfg, 1)
        x.reset(np.random.default_rng(0))
        x.s, x.lead = nudge(start.s[66:67], direction), start.lead[66:67].copy()
        for name in ("c", "A", "w", "phi"):
            getattr(x.coeffs, name)[0] = getattr(start.coeffs, name)[66]
        x._k.set_robot({n: v[66:67] for n, v in start.p.items()})
        out = []
        for a in acts:
            x.step(a[66:67])
            out.append(x.s[0].copy())
        return {"s": np.stack(out)}

    # a batch of one runs the remainder of a vectorized loop: FMA contraction may differ
    ref, tol = ulp_tolerances(one, time_major=("s",))
    assert_close_within(ref, {"s": np.stack(got)}, tol)


# ----------------------------------------------------------------------------- the step record
def test_step_returns_the_record_of_the_new_state():
    """``step`` returns obs, e_p, reward terms, rewards, terminated, truncated and code of the state it
    leaves: the same numbers as asking the simulator after the step; float32 observations are the
    float64 ones rounded; fresh arrays (the next step changes none of them)."""
    from fftenv.simulator import StepResult

    cfg = make_config("paper", max_cycles=3, disturbance="random", init_pose_noise=(0.1, 0.05))
    sim = FormationSim(cfg, 2)
    sim.reset(np.random.default_rng(0))
    a = np.random.default_rng(1).uniform(-1, 1, (2, cfg.n_robots, 2))
    res = sim.step(a)
    assert isinstance(res, StepResult) and res._fields == ("obs", "e_p", "terms", "rewards", "terminated",
                                                            "truncated", "code")
    e_p, obs, terms = sim.outputs()
    for got, want in ((res.obs, obs), (res.e_p, e_p), (res.terms, terms), (res.rewards, sim.rewards(terms))):
        np.testing.assert_array_equal(got, want)
    assert res.obs.dtype == np.float64 and res.rewards.shape == (2, cfg.n_robots)
    kept = [x.copy() for x in res]
    f32 = sim.result(obs_dtype=np.float32)
    np.testing.assert_array_equal(f32.obs, obs.astype(np.float32))
    assert not res.terminated.any() and not res.truncated.any() and res.code.tolist() == [0, 0]
    sim.step(a)
    last = sim.step(a)  # the third step: max_cycles
    assert last.truncated.tolist() == [True, True] and not last.terminated.any()
    for x, y in zip(res, kept):
        np.testing.assert_array_equal(x, y)


def test_truncation_and_termination_are_decided_in_the_simulator():
    """A shortened limit truncates that formation only; a fault terminates (and is not a truncation);
    reset restores max_cycles; ``result(index)`` is the record of those formations."""
    cfg = make_config("paper", max_cycles=5)
    sim = FormationSim(cfg, 3)
    sim.reset(np.random.default_rng(0))
    sim.limit[1] = 2
    a = np.zeros((3, cfg.n_robots, 2))
    assert sim.step(a).truncated.tolist() == [False, False, False]
    sim.s[2, 0, 3] = 2 * cfg.max_speed  # formation 2 above the speed limit at the next step's check
    res = sim.step(a)
    assert res.truncated.tolist() == [False, True, False]
    assert res.terminated.tolist() == [False, False, True] and res.code.tolist() == [0, 0, 2]
    assert sim.reason.tolist() == ["", "", "speed_limit"]
    sim.reset(np.random.default_rng(0), [1, 2])
    assert sim.limit.tolist() == [5, 5, 5]
    part = sim.result(np.array([False, True, True]))
    assert part.obs.shape[0] == 2 and part.code.tolist() == [0, 0] and not part.truncated.any()
