"""FormationSim.step's compiled checks (numba backend, fftenv/_numba_checks.py): every new state
finite, within max_speed and inside the arena, and the path at the new phi, in one call.

* the path values it caches are NumPy's (``path.point``, ``path.tangent``) to the last bit, for
  every built-in path;
* a run with the compiled checks equals, bit for bit, the same run with step()'s NumPy checks
  (states, leader, time, observations, terminations);
* every fault (non-finite state, speed limit, arena, also for one formation of a batch) is
  reported exactly as by the NumPy checks and by the NumPy backend.
"""

from __future__ import annotations

import numpy as np
import pytest

from fftenv import kernels
from fftenv.config import make_config
from fftenv.simulator import FormationSim

needs_numba = pytest.mark.skipif(not kernels.numba_available(), reason="numba not importable or FFTENV_DISABLE_NUMBA=1")

PATHS = ["paper", "line", "circle", "figure_eight", "sine"]


def _run(cfg, B, n, backend="numba", numpy_checks=False, scale=1.0, seed=0):
    sim = FormationSim(cfg, B, backend=backend)
    if numpy_checks:
        sim._step_flags = lambda s_new, lead_new: None  # step()'s NumPy code decides every step
    sim.reset(np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1)
    out = []
    for _ in range(n):
        sim.step(scale * rng.uniform(-1, 1, (B, cfg.n_robots, 2)))
        out.append((sim.s.copy(), sim.lead.copy(), sim.t.copy(), sim.terminated.copy(), sim.reason.copy(),
                    sim.observe(), sim.reward_terms()))
    return sim, out


def _equal(ra, rb):
    for a, b in zip(ra, rb):
        for x, y in zip(a, b):
            np.testing.assert_array_equal(x, y)


@needs_numba
@pytest.mark.parametrize("path", PATHS)
def test_cached_path_is_numpys_and_runs_equal_the_numpy_checks(path):
    cfg = make_config("paper", control_dt=0.02, path=path, init_pose=None, arena_radius=1e6, max_speed=1e6)
    sim, fast = _run(cfg, 3, 30)
    _, ref = _run(cfg, 3, 30, numpy_checks=True)
    _equal(fast, ref)
    phi, p_r, T = sim._pcache
    np.testing.assert_array_equal(phi, sim.lead[:, 0])
    np.testing.assert_array_equal(p_r, cfg.path.point(sim.lead[:, 0]))
    np.testing.assert_array_equal(T, cfg.path.tangent(sim.lead[:, 0]))


@needs_numba
@pytest.mark.parametrize("kw, scale, reason", [
    (dict(tau_max=None), 1e300, "non_finite_state"),
    (dict(disturbance={"type": "paper", "scale": 1e6}), 0.0, "speed_limit"),
    (dict(max_speed=0.3), 1.0, "speed_limit"),
    (dict(arena_radius=1.0), 1.0, "left_arena"),
], ids=["non_finite", "speed_disturbance", "speed", "arena"])
def test_faults_are_reported_as_by_the_numpy_checks(kw, scale, reason):
    cfg = make_config("paper", control_dt=0.02, **kw)
    sim, fast = _run(cfg, 4, 40, scale=scale)
    _, ref = _run(cfg, 4, 40, numpy_checks=True, scale=scale)
    _equal(fast, ref)
    assert sim.terminated.any() and reason in set(sim.reason)
    ref_np, _ = _run(cfg, 4, 40, backend="numpy", scale=scale)
    np.testing.assert_array_equal(sim.terminated, ref_np.terminated)
    np.testing.assert_array_equal(sim.reason, ref_np.reason)


@needs_numba
@pytest.mark.parametrize("path", PATHS)
def test_checks_decide_as_numpy_at_the_thresholds(path):
    """States placed at the speed and arena thresholds (to 1 ulp) and at the state bound."""
    from fftenv._numba_checks import step_checks
    from fftenv.simulator import STATE_BOUND

    cfg = make_config("paper", control_dt=0.02, path=path, init_pose=None, max_speed=2.0, arena_radius=3.0)
    sim = FormationSim(cfg, 1, backend="numba")
    sim.reset(np.random.default_rng(0))
    sim._step_flags(sim.s, sim.lead)  # builds sim._chk
    _, p_d, code, k, prm, vmax, arena2, bound = sim._chk
    rng = np.random.default_rng(1)
    seen = set()
    for trial in range(300):
        lead = np.array([[rng.uniform(-20, 20), rng.normal()]])
        p_r = cfg.path.point(lead[:, 0])
        s = np.zeros((1, cfg.n_robots, 5))
        ang = rng.uniform(0, 2 * np.pi, cfg.n_robots)
        r = 3.0 * (1.0 + rng.choice([-1, 0, 1], cfg.n_robots) * 2.3e-16)  # the arena radius, +-1 ulp
        s[0, :, 0] = p_d[:, 0] + p_r[0, 0] + r * np.cos(ang)
        s[0, :, 1] = p_d[:, 1] + p_r[0, 1] + r * np.sin(ang)
        s[0, :, 3:] = 2.0 * (1.0 + rng.choice([-1, 0, 1], (cfg.n_robots, 2)) * 2.3e-16)  # the speed limit
        if trial % 7 == 0:
            s[0, rng.integers(cfg.n_robots), rng.integers(5)] = rng.choice([np.nan, np.inf, STATE_BOUND * 1.5])
        if trial % 11 == 0:
            lead[0, rng.integers(2)] = rng.choice([np.nan, -np.inf])
        with np.errstate(invalid="ignore"):
            finite = (np.abs(s).max(axis=(1, 2)) <= STATE_BOUND) & (np.abs(lead).max(axis=1) <= STATE_BOUND)
            speed = np.abs(s[..., 3:]).max(axis=(1, 2)) > cfg.max_speed
            slot = s[..., :2] - cfg.formation - cfg.path.point(lead[:, 0])[:, None, :]
            far = (slot[..., 0] ** 2 + slot[..., 1] ** 2).max(axis=1) > min(cfg.arena_radius, 1e150) ** 2
        out_p, out_t, flags = np.empty((1, 2)), np.empty((1, 2)), np.empty(1, dtype=np.int8)
        event = step_checks(s, lead, p_d, code, k, prm, vmax, arena2, bound, out_p, out_t, flags)
        expect = bool(~finite[0] | speed[0] | far[0])
        assert event == expect, (trial, finite, speed, far)
        assert bool(flags[0] & 1) == (not finite[0]), (trial, flags, finite)
        if finite[0]:  # (the NumPy code tests speed and arena on the last finite state instead)
            assert bool(flags[0] & 2) == speed[0] and bool(flags[0] & 4) == far[0], (trial, flags, speed, far)
        seen.add((bool(finite[0]), bool(speed[0]), bool(far[0])))
    for j in range(3):  # every test came out both ways
        assert {t[j] for t in seen} == {True, False}


@needs_numba
def test_one_formation_of_a_batch_faults_alone():
    cfg = make_config("paper", control_dt=0.02, tau_max=None)
    sim = FormationSim(cfg, 3)
    sim.reset(np.random.default_rng(0))
    a = np.zeros((3, cfg.n_robots, 2))
    a[1] = 1e300
    s0 = sim.s.copy()
    sim.step(a)
    assert list(sim.terminated) == [False, True, False] and sim.reason[1] == "non_finite_state"
    np.testing.assert_array_equal(sim.s[1], s0[1])  # the blown-up formation keeps its last finite state
    assert np.isfinite(sim.s).all()


@needs_numba
def test_mixed_events_in_one_batch_read_from_the_compiled_flags():
    """Speed and arena events in different formations of a batch (no non-finite state, so step()
    takes the reasons from the compiled flags): the same states, terminations and reasons, step by
    step, as step()'s NumPy checks and as the NumPy backend."""
    cfg = make_config("paper", control_dt=0.02, max_speed=0.6, arena_radius=1.2)
    sim, fast = _run(cfg, 8, 40)
    _, ref = _run(cfg, 8, 40, numpy_checks=True)
    _equal(fast, ref)
    assert {"speed_limit", "left_arena"} <= set(sim.reason)
    ref_np, _ = _run(cfg, 8, 40, backend="numpy")
    np.testing.assert_array_equal(sim.reason, ref_np.reason)
