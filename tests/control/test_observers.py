"""Observers (7), (15): gain validation, injections, convergence on known plants, batching."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from baselines.control.observers import (OBSERVER_CODES, OBSERVERS, ExtendedStateObserver, ObserverGains,
                                         canonical_observer, eso_rates, injections, q_lever, q_output)

# ---------------------------------------------------------------- gain validation


@pytest.mark.parametrize("kwargs, match", [
    (dict(b1=2.0, b2=3.0, b3=9.0), r"b1\*b2 > b3 violated \(2.0\*3.0 <= 9.0\)"),
    (dict(gamma1=1.0, gamma2=2.0, gamma3=2.0), r"gamma1\*gamma2 > gamma3 violated \(1.0\*2.0 <= 2.0\)"),
    (dict(alpha=1.2), r"alpha must be in \(0.5, 1\), got 1.2"),
    (dict(alpha=0.5), r"alpha must be in \(0.5, 1\)"),
    (dict(b2=-1.0), r"b2 > 0 violated"),
    (dict(gamma3=0.0), r"gamma3 > 0 violated"),
    (dict(b1=float("nan")), r"b1 must be finite"),
])
def test_gain_validation_names_the_condition(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ObserverGains(**kwargs)


def test_ftESO_needs_alpha_above_two_thirds():
    g = ObserverGains(alpha=0.6)
    g.check("fftESO")
    g.check("lESO")
    with pytest.raises(ValueError, match=r"3\*alpha - 2 > 0"):
        g.check("ftESO")
    with pytest.raises(ValueError, match="3"):
        ExtendedStateObserver("ftESO", g)


def test_paper_gains_are_the_default_and_a_bandwidth_triple():
    g = ObserverGains()
    assert (g.b1, g.b2, g.b3, g.gamma1, g.gamma2, g.gamma3, g.alpha) == (90, 2700, 27000, 90, 2700, 27000, 0.95)
    assert ObserverGains.bandwidth(30.0) == g


def test_observer_names():
    assert canonical_observer("FFTESO") == "fftESO"
    assert canonical_observer("ft-eso") == "ftESO"
    assert canonical_observer("LESO") == "lESO"
    with pytest.raises(ValueError, match="observer must be one of"):
        canonical_observer("kalman")


# ---------------------------------------------------------------- injections


def test_injections_at_hand_computed_points():
    """(7)/(8)/(15) at e = 0.25, alpha = 0.75 (so 2 alpha - 1 = 0.5, 3 alpha - 2 = 0.25):
    0.25^0.75 = 0.35355339059327373, 0.25^0.5 = 0.5, 0.25^0.25 = 0.7071067811865476."""
    e, a = 0.25, 0.75
    s_a, s_2, s_3 = 0.35355339059327373, 0.5, 0.7071067811865476
    code = OBSERVER_CODES
    assert injections(code["fftESO"], e, a) == pytest.approx((s_a + e, s_2 + 2 * s_a + e, s_2 + 2 * s_a + e), rel=1e-15)
    assert injections(code["ftESO"], e, a) == pytest.approx((s_a, s_2, s_3), rel=1e-15)
    assert injections(code["lESO"], e, a) == (e, e, e)
    assert injections(code["fftESO"], -e, a) == pytest.approx((-s_a - e, -s_2 - 2 * s_a - e, -s_2 - 2 * s_a - e),
                                                              rel=1e-15)


@given(st.floats(-50, 50, allow_nan=False), st.floats(0.67, 0.99))
def test_injections_are_odd_and_zero_at_zero(e, alpha):
    for obs in OBSERVERS:
        gp, gm = injections(OBSERVER_CODES[obs], e, alpha), injections(OBSERVER_CODES[obs], -e, alpha)
        assert gp == tuple(-x for x in gm)  # sig^a is odd to the bit: |x|^a, then the sign
        assert injections(OBSERVER_CODES[obs], 0.0, alpha) == (0.0, 0.0, 0.0)


def test_eso_rates_are_the_rows_of_7_and_15():
    # z1' = -k1 g1 + z2 + coupling, z2' = -k2 g2 + z3 + u, z3' = -k3 g3 at hand-picked numbers
    assert eso_rates(90.0, 2700.0, 27000.0, 0.5, -0.25, 0.125, 2.0, -3.0, 1.5, 0.75) == (
        -45.0 + 2.0 + 0.75, 675.0 - 3.0 + 1.5, -3375.0)


# ---------------------------------------------------------------- convergence on a known plant


def _simulate_theta_channel(observer, sigma_fn, T=2.0, dt=5e-4, gains=None, B=2, N=3):
    """theta'' = a2 tau + sigma(t) with tau = sin(t), estimated by channel (7)."""
    rng = np.random.default_rng(0)
    a2 = 0.2537
    th = rng.uniform(-1, 1, (B, N))
    om = rng.uniform(-1, 1, (B, N))
    eso = ExtendedStateObserver(observer, gains, a1=0.2, a2=a2)
    zeros = np.zeros((B, N))
    eso.initialize(zeros, zeros, th)
    t = 0.0
    for _ in range(int(round(T / dt))):
        tau = np.stack((zeros, np.full((B, N), np.sin(t))), axis=-1)
        eso.step(zeros, zeros, th, tau, dt)
        sig = sigma_fn(t)
        th, om = th + dt * om, om + dt * (a2 * tau[..., 1] + sig)
        t += dt
    return eso, th, om, sigma_fn(t)


@pytest.mark.parametrize("observer", OBSERVERS)
def test_theta_channel_recovers_velocity_and_disturbance(observer):
    sig = np.array([[1.0, -2.0, 3.0], [0.5, 0.0, -4.0]])
    eso, th, om, s = _simulate_theta_channel(observer, lambda t: sig)
    assert np.allclose(eso.theta_hat, th, atol=1e-4)
    assert np.allclose(eso.omega_hat, om, atol=1e-3)
    assert np.allclose(eso.sigma_omega_hat, s, atol=2e-2)


def test_q_channel_recovers_linear_velocity():
    """A unicycle with constant omega and constant sigma_v: the q-channel (15), with omega-hat
    from (7), recovers v and sigma_v."""
    dt, a1, a2 = 5e-4, 0.2055, 0.2537
    x, y, th = np.array([[-1.3, 5.0]]), np.array([[10.5, 2.0]]), np.array([[0.2, -1.0]])
    v, om = np.array([[1.0, 0.5]]), np.array([[0.3, -0.2]])
    sig_v = np.array([[2.0, -3.0]])
    eso = ExtendedStateObserver("fftESO", None, a1=a1, a2=a2)
    eso.initialize(x, y, th)
    for _ in range(4000):
        eso.step(x, y, th, np.zeros((1, 2, 2)), dt)
        x, y, th = x + dt * v * np.cos(th), y + dt * v * np.sin(th), th + dt * om
        v = v + dt * sig_v
    assert np.allclose(eso.v_hat, v, atol=1e-3)
    assert np.allclose(eso.sigma_v_hat, sig_v, atol=2e-2)
    assert np.allclose(eso.omega_hat, om, atol=1e-3)


def test_q_output_and_lever():
    x, y, th = 2.0, -1.0, 0.7
    assert q_output(x, y, th) == pytest.approx(x * np.cos(th) + y * np.sin(th))
    h = 1e-6
    assert q_lever(x, y, th) == pytest.approx((q_output(x, y, th + h) - q_output(x, y, th - h)) / (2 * h))


def test_batch_entries_are_independent():
    """A batch of formations gives the same estimates as each formation alone."""
    sig = np.array([[1.0, -2.0, 3.0], [0.5, 0.0, -4.0]])
    both, *_ = _simulate_theta_channel("fftESO", lambda t: sig, T=0.3)
    for b in range(2):
        one, *_ = _simulate_theta_channel("fftESO", lambda t: sig, T=0.3)
        assert np.array_equal(one.omega_hat[b], both.omega_hat[b])


def test_initialisation_modes():
    x, y, th = np.array([[1.0]]), np.array([[2.0]]), np.array([[0.5]])
    m = ExtendedStateObserver("fftESO")
    m.initialize(x, y, th)
    assert m.theta_hat[0, 0] == 0.5 and m.q_hat[0, 0] == pytest.approx(q_output(1.0, 2.0, 0.5))
    assert m.v_hat[0, 0] == m.omega_hat[0, 0] == m.sigma_v_hat[0, 0] == m.sigma_omega_hat[0, 0] == 0.0
    z = ExtendedStateObserver("fftESO", init="zero")
    z.initialize(x, y, th)
    assert z.theta_hat[0, 0] == 0.0 and z.q_hat[0, 0] == 0.0
    with pytest.raises(ValueError, match="init"):
        ExtendedStateObserver("fftESO", init="random")


def test_state_components_are_assignable_copy_on_write():
    """Other code (e.g. a residual policy) may correct an estimate; earlier views keep their values."""
    m = ExtendedStateObserver("fftESO")
    m.initialize(np.zeros((1, 2)), np.ones((1, 2)), np.zeros((1, 2)))
    before = m.v_hat
    m.v_hat = m.v_hat + 1.5
    assert np.all(m.v_hat == 1.5) and np.all(before == 0.0)
    assert np.all(m.z[1, 1] == 1.5) and np.all(m.omega_hat == 0.0)
