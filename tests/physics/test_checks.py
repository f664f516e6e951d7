"""The step checks (``fftenv.termination.step_checks``) and what ``FormationSim.step`` does with their
flags: states placed by hand at the thresholds (speed, arena, ``STATE_BOUND``, NaN), the path point
and tangent they write against the paths' closed forms and finite differences, a formation that
faults alone in a batch, and mixed events in one batch.

Tolerances. Path values: a few ulp of the terms' magnitudes (libm's ``sin``/``cos`` against
NumPy's, ``cos 2u`` against ``cos^2 u - sin^2 u``). Finite differences: central, step ``d``:
``d^2 |p'''| / 6`` plus ``eps |p| / d``. The formations beside a faulting one: 16x their own
divergence under a 1-ulp nudge of the start (``fftenv_helpers.ulp_tolerances``): the fault sends
its chunk through the general kernel, the same equations rounded in another order.
"""

from __future__ import annotations

import numpy as np
import pytest
from fftenv_helpers import assert_close_within, nudge, ulp_tolerances

from fftenv.config import make_config
from fftenv.numerics import as_record
from fftenv.paths import PATH_NAMES, make_path
from fftenv.simulator import FormationSim
from fftenv.termination import CODE, FAR, NON_FINITE, SPEED, STATE_BOUND, step_checks

EPS = np.finfo(float).eps


def closed_form(path, phi):
    """``(p_r, dp_r/dphi)`` of a built-in path, written out from its docstring; and the magnitude of
    the terms summed (for the rounding tolerance)."""
    n = path.name
    if n == "paper":
        a, k = path.radius, path.k
        u = k * phi
        return (np.array([a * np.sin(u), a * np.cos(u)]), np.array([a * k * np.cos(u), -a * k * np.sin(u)]), a + a * k)
    if n == "circle":
        (cx, cy), a, k = path.center, path.radius, path.k
        u = k * phi
        return (np.array([cx + a * np.cos(u), cy + a * np.sin(u)]), np.array([-a * k * np.sin(u), a * k * np.cos(u)]),
                abs(cx) + abs(cy) + a + a * k)
    if n == "figure_eight":
        (cx, cy), a, k = path.center, path.a, path.k
        u = k * phi
        return (np.array([cx + a * np.sin(u), cy + a * np.sin(u) * np.cos(u)]),
                np.array([a * k * np.cos(u), a * k * np.cos(2 * u)]), abs(cx) + abs(cy) + a + a * k)
    if n == "sine":
        (x0, y0), sp, amp, k = path.start, path.speed, path.amplitude, path.k
        return (np.array([x0 + sp * phi, y0 + amp * np.sin(k * phi)]), np.array([sp, amp * k * np.cos(k * phi)]),
                abs(x0) + abs(y0) + sp * abs(phi) + abs(amp) + abs(amp) * k)
    assert n == "line", n
    (x0, y0), (dx, dy) = path.start, path.direction
    return (np.array([x0 + phi * dx, y0 + phi * dy]), np.array([dx, dy]), abs(x0) + abs(y0) + abs(phi) * (abs(dx) + abs(dy)))


def checks(s, lead, path, p_d, max_speed=2.0, arena2=9.0, bound=STATE_BOUND):
    """``step_checks`` on ``s (B, N, 5)``, ``lead (B, 2)``: ``(n_event, flags, p_r, T)``."""
    B = s.shape[0]
    p_r, T, flags = np.empty((B, 2)), np.empty((B, 2)), np.empty(B, dtype=np.int8)
    n = step_checks(np.ascontiguousarray(s, dtype=float), np.ascontiguousarray(lead, dtype=float),
                    np.ascontiguousarray(p_d, dtype=float), as_record(path.spec()), float(max_speed), float(arena2),
                    float(bound), p_r, T, flags)
    return n, flags, p_r, T


@pytest.mark.parametrize("name", PATH_NAMES)
def test_the_path_it_writes_is_the_closed_form(name):
    path = make_path(name)
    phi = np.array([-37.3, -1.0, 0.0, 0.7, 2.5, 11.0, 1e3])
    lead = np.column_stack((phi, np.full(phi.size, 0.1)))
    n, flags, p_r, T = checks(np.zeros((phi.size, 4, 5)), lead, path, np.zeros((4, 2)), arena2=1e300)
    assert n == 0 and not flags.any()
    for b, ph in enumerate(phi):
        p, t, mag = closed_form(path, ph)
        np.testing.assert_allclose(p_r[b], p, rtol=0, atol=8 * EPS * mag, err_msg=f"phi={ph}")
        np.testing.assert_allclose(T[b], t, rtol=0, atol=8 * EPS * mag, err_msg=f"phi={ph}")
    # the tangent is the derivative of the point it writes: central differences, d = 1e-5
    # (truncation d^2 |p'''| / 6 < 1e-10 for these sizes and k, rounding eps |p| / d < 1e-9)
    d, ph = 1e-5, phi[:-1]
    _, _, p_hi, _ = checks(np.zeros((ph.size, 4, 5)), np.column_stack((ph + d, 0 * ph)), path, np.zeros((4, 2)), arena2=1e300)
    _, _, p_lo, _ = checks(np.zeros((ph.size, 4, 5)), np.column_stack((ph - d, 0 * ph)), path, np.zeros((4, 2)), arena2=1e300)
    np.testing.assert_allclose((p_hi - p_lo) / (2 * d), T[:-1], rtol=0, atol=1e-8)


@pytest.mark.parametrize("name", PATH_NAMES)
def test_step_checks_at_the_thresholds(name):
    """One formation per case, the robots at their slots (p_id + p_r, the closed form) unless moved;
    max_speed 2, an arena radius R placed exactly at robot 1's distance from its slot."""
    path = make_path(name)
    p_d = make_config("paper").formation  # robot 1's offset is (0, 0)
    assert (p_d[0] == 0).all()
    phi, vmax = 2.5, 2.0
    p_r, _, mag = closed_form(path, phi)
    _, _, got, _ = checks(np.zeros((1, 4, 5)), [[phi, 0.0]], path, p_d, arena2=1e300)
    np.testing.assert_allclose(got[0], p_r, rtol=0, atol=8 * EPS * mag)
    p_r = got[0]  # the threshold is placed on the last bits of the point the checks use
    x0 = p_r[0] + 3.0
    R = (x0 - p_d[0, 0]) - p_r[0]  # robot 1's distance from its slot at x0, as the checks compute it
    up = np.nextafter(vmax, np.inf)
    cases = [  # (robot, state entry, value) edits, the lead, the expected flags
        ([], None, 0),
        ([(1, 3, vmax), (2, 4, -vmax)], None, 0),  # exactly at max_speed: inside
        ([(1, 3, -up)], None, SPEED),
        ([(3, 4, up)], None, SPEED),
        ([(0, 0, x0)], None, 0),  # exactly at the arena radius: inside
        ([(0, 0, x0 + 1e-9)], None, FAR),
        ([(2, 1, p_d[2, 1] + p_r[1] - 4.0)], None, FAR),  # a robot with a nonzero offset, 4 > R below its slot
        ([(1, 2, STATE_BOUND)], None, 0),  # at the bound: finite (theta: no other check reads it)
        ([(1, 2, -np.nextafter(STATE_BOUND, np.inf))], None, NON_FINITE),
        ([(2, 0, np.nan)], None, NON_FINITE),
        ([(3, 4, -np.inf)], None, NON_FINITE | SPEED),
        ([], [np.nan, 0.0], NON_FINITE),  # the path at NaN is NaN: no arena flag from it
        ([], [phi, np.nextafter(STATE_BOUND, np.inf)], NON_FINITE),
        ([], [phi, -STATE_BOUND], 0),
        ([(0, 0, x0), (0, 3, up), (1, 1, np.inf)], None, NON_FINITE | SPEED | FAR),  # inf is beyond any radius
        ([(0, 0, x0 + 1.0), (0, 3, up)], None, SPEED | FAR),
    ]
    B = len(cases)
    s = np.zeros((B, 4, 5))
    s[:, :, :2] = p_d + p_r  # at their slots
    s[:, 0, 1] = p_r[1]  # robot 1: (y - 0) - p_r_y = 0 exactly
    lead = np.tile([phi, 0.1], (B, 1))
    for b, (edits, ld, _) in enumerate(cases):
        for i, c, v in edits:
            s[b, i, c] = v
        if ld is not None:
            lead[b] = ld
    expect = np.array([c[2] for c in cases], dtype=np.int8)
    n, flags, _, _ = checks(s, lead, path, p_d, max_speed=vmax, arena2=R * R)
    np.testing.assert_array_equal(flags, expect)
    assert n == np.count_nonzero(expect)
    # one below R^2: the robot at x0 is outside (the comparison is strict)
    _, flags, _, _ = checks(s[4:5], lead[4:5], path, p_d, max_speed=vmax, arena2=np.nextafter(R * R, 0))
    assert flags[0] == FAR


def _quiet(**kw):
    """No disturbance, raw zero torques, a leader that stands still: a step keeps every position of a
    robot at rest, every speed and the path point exactly."""
    return make_config("paper", disturbance="none", tau_max=None, leader={"mode": "fixed", "v_s": 0.0}, **kw)


def test_mixed_events_in_one_batch_are_read_from_the_flags():
    """Through FormationSim.step: speed in one formation, arena in another, both in a third (speed
    wins: the order of TERMINATION_REASONS), the thresholds themselves inside; the reason stays the
    first one met."""
    phi = 2.5
    cfg0 = _quiet(init_phi=phi)
    p_d = cfg0.formation
    # the checks' own point (the closed form's to a few ulp, test above): the threshold needs its bits
    p_r = checks(np.zeros((1, 4, 5)), [[phi, 0.0]], cfg0.path, p_d, arena2=1e300)[2][0]
    x0 = p_r[0] + 3.0
    R = (x0 - p_d[0, 0]) - p_r[0]
    cfg = _quiet(init_phi=phi, max_speed=2.0, arena_radius=R)
    sim = FormationSim(cfg, 6)
    sim.reset(np.random.default_rng(0))
    s = np.zeros((6, 4, 5))
    s[:, :, :2] = p_d + p_r
    s[:, 0] = (x0, p_r[1], 0.0, 0.0, 0.0)  # robot 1 at the arena radius, at rest
    s[1, 2, 3] = 2.0  # at max_speed (moves along its heading, stays near its slot)
    s[2, 2, 3] = np.nextafter(2.0, 3.0)
    s[3, 0, 0] = x0 + 1.0
    s[4, 3, 4], s[4, 0, 0] = -3.0, x0 + 1.0
    sim.s = s
    sim.step(np.zeros((6, 4, 2)))
    np.testing.assert_array_equal(sim.s[:, 0, :2], s[:, 0, :2])  # the quiet step kept robot 1 where it was
    assert list(sim.reason) == ["", "", "speed_limit", "left_arena", "speed_limit", ""]
    np.testing.assert_array_equal(sim.code, [0, 0, CODE["speed_limit"], CODE["left_arena"], CODE["speed_limit"], 0])
    sim.s = sim.s.copy()
    sim.s[2, 0, 0] = x0 + 1.0  # now also outside: the first reason stays
    sim.s[5, 1, 4] = 5.0
    sim.step(np.zeros((6, 4, 2)))
    assert list(sim.reason) == ["", "", "speed_limit", "left_arena", "speed_limit", "speed_limit"]


def test_a_formation_that_faults_alone_leaves_the_others_untouched():
    """Formation 2 of 3 gets 1e300 N m at step 3: it reads non_finite_state and keeps its last finite
    state; formations 1 and 3 follow the same formations run without it."""
    cfg = make_config("paper", tau_max=None, disturbance="random", init_pose_noise=(0.2, 0.1))
    n, fault = 6, 3
    sim = FormationSim(cfg, 3)
    sim.reset(np.random.default_rng(0))
    start, coeffs = sim.s.copy(), sim.coeffs
    acts = 3.0 * np.random.default_rng(1).uniform(-1, 1, (n, 3, 4, 2))
    acts[fault:, 1] = 1e300
    hist = []
    for k in range(n):
        before = (sim.s[1].copy(), sim.lead[1].copy(), sim.tau[1].copy())
        sim.step(acts[k])
        hist.append((sim.s.copy(), sim.lead.copy()))
        if k == fault:
            np.testing.assert_array_equal(sim.s[1], before[0])  # the last finite state, bit for bit
            np.testing.assert_array_equal(sim.lead[1], before[1])
            np.testing.assert_array_equal(sim.tau[1], before[2])
        assert all(np.isfinite(a).all() for a in (sim.s, sim.lead, sim.tau, *sim.outputs()))
    assert list(sim.terminated) == [False, True, False] and sim.reason[1] == "non_finite_state"
    assert sim.code[1] == CODE["non_finite_state"]

    def without(direction):
        ref = FormationSim(cfg, 2)
        ref.reset(np.random.default_rng(0))
        ref.s = nudge(start[[0, 2]], direction)
        for name in ("c", "A", "w", "phi"):
            getattr(ref.coeffs, name)[:] = getattr(coeffs, name)[[0, 2]]
        out = {"s": [], "lead": []}
        for a in acts[:, [0, 2]]:
            ref.step(a)
            out["s"].append(ref.s.copy())
            out["lead"].append(ref.lead.copy())
        assert not ref.terminated.any()
        return {k: np.stack(v) for k, v in out.items()}

    ref, tol = ulp_tolerances(without, time_major=("s", "lead"))
    got = {"s": np.stack([h[0][[0, 2]] for h in hist]), "lead": np.stack([h[1][[0, 2]] for h in hist])}
    assert_close_within(ref, got, tol)
