"""Correctness of the optimized simulator paths (speed itself is shown by benchmarks/, not here).

* the compiled (numba) and the pure-NumPy integrators agree to 1e-12 in every mode;
* both agree with the plain coupled RK4 written out directly (the reference definition);
* a batch of B formations equals B single runs; results are bit-identical run to run;
* the sparse (22) equals the dense ``H q`` form.
"""

from __future__ import annotations

import numpy as np
import pytest

from fftenv import kernels
from fftenv.config import make_config
from fftenv.dynamics import unicycle_rhs
from fftenv.formation import formation_error
from fftenv.leader import path_update_rate
from fftenv.simulator import FormationSim, rk4_step

needs_numba = pytest.mark.skipif(not kernels.numba_available(), reason="numba not importable or FFTENV_DISABLE_NUMBA=1")

CASES = {
    "paper": {},
    "velocity": dict(action_mode="velocity"),
    "fixed_leader": dict(leader="fixed"),
    "figure_eight_random": dict(path="figure_eight", disturbance="random"),
    "sine_damped": dict(path="sine", robot={"c_v": 0.3, "c_omega": 0.1}),
    "line_constant": dict(path="line", disturbance="constant", n_robots=6, graph="random_tree"),
    "circle_unsaturated": dict(path="circle", tau_max=None, n_robots=5, graph="tree"),
    # the vectorized path's leaders for the other path codes and beta_s != 1/2
    "figure_eight_beta": dict(path="figure_eight", leader={"beta_s": 0.7}),
    "sine_undamped": dict(path="sine", n_robots=5, graph="tree"),
    "several_cw": dict(pinned=[1, 3]),  # cw = a_0^T H with three nonzero entries (else one)
}


def _rollout(cfg, B, n, backend, seed=0, scale=1.0):
    sim = FormationSim(cfg, B, backend=backend)
    sim.reset(np.random.default_rng(seed))
    rng = np.random.default_rng(seed + 1)
    out = []
    for _ in range(n):
        sim.step(scale * rng.uniform(-1, 1, (B, cfg.n_robots, 2)))
        out.append((sim.s.copy(), sim.lead.copy(), sim.tau.copy()))
    return sim, out


@needs_numba
@pytest.mark.parametrize("case", sorted(CASES))
def test_numba_matches_numpy(case):
    cfg = make_config("paper", control_dt=0.02, **CASES[case])
    scale = 20.0 if cfg.tau_max is None else 1.0
    B = kernels.SOA_MIN_BATCH  # the vectorized kernel where it applies (the general one below this)
    a, ra = _rollout(cfg, B, 25, "numpy", scale=scale)
    b, rb = _rollout(cfg, B, 25, "numba", scale=scale)
    assert a.backend == "numpy" and b.backend == "numba"
    for (s1, l1, t1), (s2, l2, t2) in zip(ra, rb):
        np.testing.assert_allclose(s2, s1, rtol=0, atol=1e-12)
        np.testing.assert_allclose(l2, l1, rtol=0, atol=1e-12)
        np.testing.assert_allclose(t2, t1, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(b.formation_error(), a.formation_error(), rtol=0, atol=1e-12)


@needs_numba
@pytest.mark.parametrize("kw, B", [(dict(disturbance="random"), 40), ({}, 150)])
def test_numba_parallel_kernel_matches_serial(monkeypatch, kw, B):
    """Threaded and serial kernels give identical numbers: the general kernel (random disturbances)
    and the vectorized one (paper; 150 formations: three chunks, the last partial)."""
    cfg = make_config("paper", **kw)
    monkeypatch.setattr(FormationSim, "PARALLEL_MIN_BATCH", 10 ** 12)
    _, serial = _rollout(cfg, B, 5, "numba")
    monkeypatch.setattr(FormationSim, "PARALLEL_MIN_BATCH", 1)
    _, par = _rollout(cfg, B, 5, "numba")
    for x, y in zip(serial, par):
        for u, v in zip(x, y):
            np.testing.assert_array_equal(u, v)


@needs_numba
def test_parallel_vectorized_kernel_with_a_declined_chunk():
    """The threaded vectorized kernel hands the same chunk to the general kernel as the serial one."""
    cfg = make_config("paper")
    mod = kernels._load_numba()
    sim = FormationSim(cfg, 150)
    sim.reset(np.random.default_rng(0))
    sim.s[70, 2, 4] = 600.0  # 600 rad/s x 0.5 ms > 0.25 rad: the second chunk is declined
    u = np.random.default_rng(1).uniform(-1, 1, (150, 4, 2)) * np.array(cfg.tau_max)
    sim._integrate(u)  # sets the rotation table
    c = sim.coeffs
    res = []
    for fn in (mod.control_step_soa, mod.control_step_soa_parallel):
        out = (np.empty_like(sim.s), np.empty_like(sim.lead), np.empty((150, 4, 2)))
        assert fn(sim.s, sim.lead, sim.t, u, c.c, c.A, c.w, c.phi, sim._rot[1], sim._k.rob, sim._k.fpar,
                  sim._k.ipar, *out) == 1
        res.append(out)
    for a, b in zip(*res):
        np.testing.assert_array_equal(a, b)


def _reference_step(cfg, s, lead, t, u):
    """The coupled RK4 of robots and leader, written out with the public physics functions."""
    p = cfg.robot.arrays(cfg.n_robots)
    H, pin, p_d, path, lp = np.asarray(cfg.graph.H), np.asarray(cfg.graph.pinning), cfg.formation, cfg.path, cfg.leader
    dist = cfg.disturbance.sample(np.random.default_rng(0), cfg.n_robots)
    from fftenv.disturbances import SinusoidCoeffs, evaluate

    batched = SinusoidCoeffs(*(x[None] for x in (dist.c, dist.A, dist.w, dist.phi)))

    def f(tt, y):
        ss, ll = y
        ds = unicycle_rhs(ss, u, evaluate(batched, tt), p)
        e_p = formation_error(ss[..., :2], p_d, path.point(ll[:, 0]), H, pin)
        dl = np.stack((lp.v_s - ll[:, 1], path_update_rate(ll[:, 1], path.tangent(ll[:, 0]), e_p, pin, lp)), axis=-1)
        return ds, dl

    y = (s, lead)
    for k in range(cfg.n_substeps):
        y = rk4_step(f, t + k * cfg.physics_dt, y, cfg.physics_dt)
    return y


@pytest.mark.parametrize("backend", ["numpy", pytest.param("numba", marks=needs_numba)])
def test_backends_match_the_coupled_rk4(backend):
    cfg = make_config("paper", tau_max=None)
    sim = FormationSim(cfg, 1, backend=backend)
    sim.reset(np.random.default_rng(0))
    sim.lead[0, 1] = 0.2
    rng = np.random.default_rng(5)
    for _ in range(10):
        u = rng.normal(scale=30.0, size=(1, 4, 2))
        s_ref, l_ref = _reference_step(cfg, sim.s.copy(), sim.lead.copy(), sim.t.copy(), u)
        sim.step(u)
        np.testing.assert_allclose(sim.s, s_ref, rtol=0, atol=1e-12)
        np.testing.assert_allclose(sim.lead, l_ref, rtol=0, atol=1e-12)


@pytest.mark.parametrize("backend", ["numpy", pytest.param("numba", marks=needs_numba)])
def test_batch_equals_single_runs_and_is_deterministic(backend):
    cfg = make_config("paper", disturbance="random", init_pose_noise=(0.2, 0.1))
    B = 4
    batch, _ = _rollout(cfg, B, 8, backend, seed=3)
    again, _ = _rollout(cfg, B, 8, backend, seed=3)
    np.testing.assert_array_equal(batch.s, again.s)  # bit-identical run to run
    np.testing.assert_array_equal(batch.lead, again.lead)
    acts = np.random.default_rng(4).uniform(-1, 1, (8, B, cfg.n_robots, 2))
    sims = [FormationSim(cfg, 1, backend=backend) for _ in range(B)]
    batch = FormationSim(cfg, B, backend=backend)
    batch.reset(np.random.default_rng(3))
    for b, sim in enumerate(sims):
        sim.reset(np.random.default_rng(0))
        sim.s[:] = batch.s[b]
        for name in ("c", "A", "w", "phi"):
            getattr(sim.coeffs, name)[0] = getattr(batch.coeffs, name)[b]
    for k in range(8):
        batch.step(acts[k])
        for b, sim in enumerate(sims):
            sim.step(acts[k, b][None])
            np.testing.assert_allclose(batch.s[b], sim.s[0], rtol=0, atol=1e-13)
            np.testing.assert_allclose(batch.lead[b], sim.lead[0], rtol=0, atol=1e-13)


def test_sparse_formation_error_equals_dense():
    cfg = make_config("paper", n_robots=40, graph="random_tree", formation="circle")
    sim = FormationSim(cfg, 3)
    assert not sim._dense_e
    sim.reset(np.random.default_rng(0))
    sim.s[..., :2] += np.random.default_rng(1).normal(size=(3, 40, 2))
    dense = formation_error(sim.s[..., :2], sim.p_d, sim.path_point(), sim.H, sim.pin)
    np.testing.assert_allclose(sim.formation_error(), dense, rtol=0, atol=1e-12)


def test_step_hands_out_new_arrays():
    """Arrays read before a step are not changed by it (histories without copies stay valid)."""
    sim = FormationSim(make_config("paper"), 2)
    sim.reset(np.random.default_rng(0))
    s0, l0 = sim.s, sim.lead
    keep = s0.copy()
    sim.step(np.ones((2, 4, 2)))
    assert sim.s is not s0 and sim.lead is not l0
    np.testing.assert_array_equal(s0, keep)


def test_backend_argument_validated():
    cfg = make_config("paper")
    with pytest.raises(ValueError, match="backend"):
        FormationSim(cfg, 1, backend="fortran")
    assert FormationSim(cfg, 1, backend="numpy").backend == "numpy"


@pytest.mark.parametrize("kw", [{}, dict(obs_mode="full"), dict(n_robots=20, graph="random_tree"),
                                dict(graph="complete"), dict(tau_max=None), dict(sensing={"noise": 0.01})])
def test_outputs_equal_the_separate_methods(kw):
    """``outputs()`` (one compiled pass) equals formation_error / observe / reward_terms."""
    cfg = make_config("paper", **kw)
    sim = FormationSim(cfg, 5)
    sim.reset(np.random.default_rng(0))
    rng = np.random.default_rng(1)
    for _ in range(5):
        sim.step(rng.uniform(-1, 1, (5, cfg.n_robots, 2)) * (30.0 if cfg.tau_max is None else 1.0))
    e1, o1, t1 = sim.outputs()
    e2 = sim.formation_error()
    np.testing.assert_allclose(e1, e2, rtol=0, atol=1e-12)
    np.testing.assert_allclose(o1, sim.observe(e2), rtol=0, atol=1e-12)
    np.testing.assert_allclose(t1, sim.reward_terms(e2), rtol=0, atol=1e-12)


def _soa_step_against_numpy(cfg, B, prepare, expect):
    """One control step of B formations (``prepare(sim)`` edits each fresh sim): the vectorized
    kernel returns ``expect`` (0: served, 1: declined to the general kernel), and both its direct
    output and ``FormationSim.step`` are NumPy's to 1e-12."""
    mod = kernels._load_numba()
    sims = {bk: FormationSim(cfg, B, backend=bk) for bk in ("numpy", "numba")}
    for sim in sims.values():
        sim.reset(np.random.default_rng(0))
        prepare(sim)
    a = np.random.default_rng(1).uniform(-1, 1, (B, 4, 2))
    nb = sims["numba"]
    u = a * np.array(cfg.tau_max)
    nb._integrate(u)  # sets the rotation table
    out = (np.empty_like(nb.s), np.empty_like(nb.lead), np.empty((B, 4, 2)))
    c = nb.coeffs
    assert mod.control_step_soa(nb.s, nb.lead, nb.t, u, c.c, c.A, c.w, c.phi, nb._rot[1], nb._k.rob,
                                nb._k.fpar, nb._k.ipar, *out) == expect
    for sim in sims.values():
        sim.step(a)
    for s_nb in (out[0], sims["numba"].s):
        np.testing.assert_allclose(s_nb, sims["numpy"].s, rtol=0, atol=1e-12)
    for l_nb in (out[1], sims["numba"].lead):
        np.testing.assert_allclose(l_nb, sims["numpy"].lead, rtol=0, atol=1e-12)


@needs_numba
def test_vectorized_fast_path_and_its_fallback():
    """The vectorized kernel serves the paper's case and hands chunks with large angle increments
    to the general kernel; either way the numbers are NumPy's."""
    # |omega| h / 2 within each polynomial's range (_TINY, _MID, _SOA_RANGE); 600 rad/s x 0.5 ms > 0.25 rad: declined
    for omega, expect in ((0.5, 0), (60.0, 0), (400.0, 0), (600.0, 1)):
        def spin(sim, omega=omega):
            sim.s[..., 4] = omega

        _soa_step_against_numpy(make_config("paper"), kernels.SOA_MIN_BATCH, spin, expect)


@pytest.mark.parametrize("backend", ["numpy", pytest.param("numba", marks=needs_numba)])
def test_outputs_of_a_subset(backend):
    sim = FormationSim(make_config("paper"), 6, backend=backend)
    sim.reset(np.random.default_rng(0))
    sim.step(np.random.default_rng(1).uniform(-1, 1, (6, 4, 2)))
    full = sim.outputs()
    mask = np.array([True, False, False, True, False, True])
    for idx in (mask, [1, 4]):
        for a, b in zip(sim.outputs(idx), full):
            np.testing.assert_array_equal(a, b[idx])


@pytest.mark.parametrize("backend", ["numpy", pytest.param("numba", marks=needs_numba)])
def test_float32_observations_are_the_rounded_float64_ones(backend):
    """``outputs(obs_dtype=np.float32)`` (written directly by the compiled pass) is exactly
    ``astype(np.float32)`` of the float64 observation; e_p and the terms are unchanged."""
    sim = FormationSim(make_config("paper", obs_mode="full"), 9, backend=backend)
    sim.reset(np.random.default_rng(0))
    sim.step(np.random.default_rng(1).uniform(-1, 1, (9, 4, 2)))
    e64, o64, t64 = sim.outputs()
    for idx in (None, [2, 7]):
        e32, o32, t32 = sim.outputs(idx, obs_dtype=np.float32)
        sel = slice(None) if idx is None else idx
        assert o32.dtype == np.float32
        np.testing.assert_array_equal(o32, o64[sel].astype(np.float32))
        np.testing.assert_array_equal(e32, e64[sel])
        np.testing.assert_array_equal(t32, t64[sel])


@pytest.mark.parametrize("disturbance", ["paper", "random"])
def test_partial_reset_equals_a_fresh_formation(disturbance):
    """Resetting some formations (one assignment for all, the path cache patched at init_phi) gives
    each the state, coefficients, path point and outputs a fresh reset gives; the others keep theirs."""
    cfg = make_config("paper", disturbance=disturbance, init_pose_noise=(0.1, 0.05))
    sim = FormationSim(cfg, 6)
    sim.reset(np.random.default_rng(0))
    sim.step(np.random.default_rng(1).uniform(-1, 1, (6, 4, 2)))
    kept = sim.s.copy()
    p_kept = sim.path_point()
    mask = np.array([False, True, False, False, True, True])
    sim.reset(np.random.default_rng(5), mask)
    # a fresh sim drawing the same numbers in the same order (one formation after another)
    ref = FormationSim(cfg, 3)
    ref.reset(np.random.default_rng(5))
    np.testing.assert_array_equal(sim.s[mask], ref.s)
    np.testing.assert_array_equal(sim.s[~mask], kept[~mask])
    for name in ("c", "A", "w", "phi"):
        np.testing.assert_array_equal(getattr(sim.coeffs, name)[mask], getattr(ref.coeffs, name))
    p = sim.path_point()
    np.testing.assert_array_equal(p[~mask], p_kept[~mask])
    np.testing.assert_allclose(p[mask], ref.path_point(), rtol=0, atol=1e-15)
    np.testing.assert_allclose(p, cfg.path.point(sim.lead[:, 0]), rtol=0, atol=1e-15)
    for a, b in zip(sim.outputs(mask), ref.outputs()):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_formations_with_different_numbers_of_sinusoids():
    """A disturbance model whose draws have different K: the others' coefficients are kept and a
    formation with fewer sinusoids gets zero-amplitude ones (the same disturbance)."""
    from fftenv.disturbances import Disturbance, SinusoidCoeffs, evaluate

    class Growing(Disturbance):
        name = "growing"
        k = 0

        def sample(self, rng, n_robots):
            self.k += 1
            ones = np.ones((n_robots, 2, self.k))
            return SinusoidCoeffs(np.full((n_robots, 2), float(self.k)), ones, ones * self.k, ones * 0.1)

    cfg = make_config("paper", disturbance=Growing())
    cfg.disturbance.k = 0  # make_config made a dry draw
    sim = FormationSim(cfg, 3)
    sim.reset(np.random.default_rng(0))  # K = 1, 2, 3
    assert sim.coeffs.A.shape == (3, 4, 2, 3)
    t = np.array([0.7, 0.7, 0.7])
    before = evaluate(sim.coeffs, t)
    sim.reset(np.random.default_rng(0), [1])  # K = 4: the arrays grow, zero-padded
    assert sim.coeffs.A.shape == (3, 4, 2, 4)
    after = evaluate(sim.coeffs, t)
    np.testing.assert_allclose(after[[0, 2]], before[[0, 2]], rtol=0, atol=1e-14)
    np.testing.assert_allclose(after[0], 1.0 + np.sin(0.7 + 0.1), rtol=0, atol=1e-14)
    np.testing.assert_allclose(after[1], 4.0 + 4 * np.sin(4 * 0.7 + 0.1), rtol=0, atol=1e-14)


@needs_numba
def test_compiled_wrap_angle_is_numpys_bit_for_bit():
    """The outputs pass wraps headings without fmod; the result is ``wrap_angle``'s exactly, for
    spinning robots (|theta| up to 1e9 rad, beyond the Cody-Waite range too) and at the cut."""
    import numba

    from fftenv.numerics import wrap_angle

    mod = kernels._load_numba()

    @numba.njit
    def wrap(a, out):
        for i in range(a.size):
            out[i] = mod._wrap_angle(a[i])

    rng = np.random.default_rng(0)
    k = np.arange(-10 ** 4, 10 ** 4) * (2 * np.pi)
    for a in (rng.uniform(-10, 10, 10 ** 5), rng.uniform(-1e4, 1e4, 10 ** 5), rng.uniform(-1e9, 1e9, 10 ** 4),
              k, k - np.pi, np.nextafter(k - np.pi, 0), np.nextafter(k + np.pi, 0),
              np.array([0.0, -0.0, np.pi, -np.pi, 1e-300, -1e-300, 3 * np.pi, -3 * np.pi])):
        out = np.empty_like(a)
        wrap(a, out)
        np.testing.assert_array_equal(out, wrap_angle(a))


@needs_numba
def test_vectorized_sincos_matches_libm():
    """The vectorized kernel's sin/cos (chunk start: headings, disturbance phases) are libm's to
    ~1 ulp; beyond its reduction range and for non-finite input it is libm's."""
    mod = kernels._load_numba()
    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(-a, a, 20000) for a in (1.0, 10.0, 1e3, 5e5)]
                       + [np.array([0.0, -0.0, np.pi / 4, np.pi / 2, -np.pi, 1e7, -3e6, np.inf, np.nan])])
    s, c = np.empty_like(x), np.empty_like(x)
    assert mod._sincos(x, s, c) == 4
    with np.errstate(invalid="ignore"):
        np.testing.assert_allclose(s, np.sin(x), rtol=0, atol=2.3e-16)
        np.testing.assert_allclose(c, np.cos(x), rtol=0, atol=2.3e-16)


@needs_numba
def test_vectorized_path_declines_a_fast_leader():
    """A leader whose path angle moves more than the short polynomial covers (k |v_s - omega_s| h
    >= 1/64) sends its chunk to the general kernel; the numbers stay NumPy's."""
    def fast_leader(sim):
        sim.lead[1, 1] = 60.0  # 0.5 x 59.5 x 1 ms = 0.03 > 1/64

    _soa_step_against_numpy(make_config("paper"), kernels.SOA_MIN_BATCH, fast_leader, 1)
