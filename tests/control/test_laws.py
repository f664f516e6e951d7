"""Control laws (24)-(35), the path law (27) and the tracking differentiator (Remark 2): the
scalar functions at hand-computed points of the paper's formulas, and the invariants they exist for.

Hand-computed points use exponents whose powers are exact or known to the last digit (0.5,
0.25 of 4, 0.25...), so the tolerances are a few ulp (``rel=1e-15``) where the formula has a
handful of roundings."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from baselines.control.differentiator import TDParams, TrackingDifferentiator, td_rhs
from baselines.control.laws import (ControlGains, clip, guidance, heading_and_speed, neighbour_term, omega_id_law,
                                    path_update_rate, tau_omega_law, tau_v_law)
from baselines.control.observers import OBSERVER_CODES, ObserverGains, injections
from fftenv.numerics import sig

finite = st.floats(-5, 5, allow_nan=False)


def test_guidance_at_a_hand_computed_point():
    """(24) with k_p = 3, beta_p = 0.5, e_p = (4, -0.25), neighbour sum (1, 2), feed-forward (0.5, -1),
    a_i0 = 1, s_i = 2: ((-3*2 + 1 + 0.5) / 2, (3*0.5 + 2 - 1) / 2) = (-2.25, 1.25)."""
    assert guidance(3.0, 0.5, 4.0, -0.25, 1.0, 2.0, 0.5, -1.0, 1.0, 2.0) == (-2.25, 1.25)
    # on its slot (e_p = 0) the pinned robot moves with the leader, a follower copies its neighbour
    assert guidance(15.0, 0.95, 0.0, 0.0, 0.0, 0.0, 2.5, 0.0, 1.0, 1.0) == (2.5, 0.0)
    assert guidance(15.0, 0.95, 0.0, 0.0, 1.0, 2.0, 0.0, 0.0, 0.0, 1.0) == (1.0, 2.0)


def test_neighbour_term():
    """One term a_ij v-hat_j [cos, sin](theta-hat_j) of (24)."""
    assert neighbour_term(1.0, 2.0, math.pi / 2) == pytest.approx((0.0, 2.0), abs=1e-15)
    assert neighbour_term(0.5, 4.0, 0.0) == (2.0, 0.0)
    assert neighbour_term(0.0, 5.0, 1.0) == (0.0, 0.0)  # an empty slot


def test_heading_is_unwrapped_and_held_at_low_speed():
    """(25)-(26): theta_id is the branch of atan2 nearest the previous theta_id; held when v_id < v_eps."""
    v_id, th = heading_and_speed(-1.0, -0.05, 3.1, 1e-3)  # angle -3.0916, continued across +pi
    assert th == pytest.approx(2 * np.pi + np.arctan2(-0.05, -1.0), rel=1e-15) and v_id == math.hypot(1.0, 0.05)
    assert heading_and_speed(-1.0, 0.05, -3.1, 1e-3)[1] == pytest.approx(-2 * np.pi + np.arctan2(0.05, -1.0), rel=1e-15)
    assert heading_and_speed(3.0, 4.0, 0.0, 1e-3) == pytest.approx((5.0, math.atan2(4.0, 3.0)), rel=1e-15)
    v_id, th = heading_and_speed(1e-6, -1e-6, 0.3, 1e-3)
    assert th == 0.3 and v_id < 1e-3  # the guard


def test_dynamic_laws_at_hand_computed_points():
    """(30), (33), (35) with beta = 0.5 and errors 4 or 0.25 (sig^0.5 = 2, 0.5)."""
    # (30): (-k_v sig(e_v) + gamma2 g2 - sigma_v-hat + v_id') / a1 = (-10*2 + 100*0.5 - 3 + 1) / 0.5
    assert tau_v_law(4.0, 0.5, 3.0, 1.0, 0.5, 100.0, 10.0, 0.5) == 56.0
    # (33): -k_theta sig(e_theta) + b1 g1 + theta_id' = -5*(-0.5) + 90*0.1 + 0.25
    assert omega_id_law(-0.25, 0.1, 0.25, 90.0, 5.0, 0.5) == pytest.approx(11.75, rel=1e-15)
    # (35): (-k_omega sig(e_omega) + b2 g2 - sigma_omega-hat + omega_id' - e_theta) / a2
    #     = (-10*2 + 2700*0.01 - 1 + 0.5 - (-0.25)) / 0.25 = 6.75 / 0.25 (the last term - e_theta, B5)
    assert tau_omega_law(4.0, -0.25, 0.01, 1.0, 0.5, 0.25, 2700.0, 10.0, 0.5) == pytest.approx(27.0, rel=1e-14)


def test_clip():
    assert clip(5.0, 2.0) == 2.0 and clip(-5.0, 2.0) == -2.0 and clip(1.5, 2.0) == 1.5
    assert clip(1e300, np.inf) == 1e300 and math.isnan(clip(math.nan, 2.0))


@given(finite, finite, finite, finite, finite, finite, finite, finite, st.sampled_from(["fftESO", "ftESO", "lESO"]))
def test_dynamic_laws_give_the_error_system_37(e_q, e_th, sv, sw, v_id, vdot, th_id, thdot, observer):
    """Substituting (30), (33), (35) into the observer dynamics gives exactly (37):
    e_v' = -k_v sig(e_v), e_theta' = -k_theta sig(e_theta) + e_omega, e_omega' = -k_omega sig(e_omega) - e_theta."""
    og, cg = ObserverGains(), ControlGains()
    a1, a2 = 0.2055, 0.2537
    v_hat, th_hat, om_hat = 1.3, 0.4, -0.7
    code = OBSERVER_CODES[observer]
    g1q, g2q, _ = injections(code, e_q, og.alpha)
    g1t, g2t, _ = injections(code, e_th, og.alpha)
    e_v = v_hat - v_id
    tau_v = tau_v_law(e_v, g2q, sv, vdot, a1, og.gamma2, cg.k_v, cg.beta_v)
    v_hat_dot = -og.gamma2 * g2q + sv + a1 * tau_v  # (15)
    assert v_hat_dot - vdot == pytest.approx(-cg.k_v * sig(e_v, cg.beta_v), abs=1e-6)
    e_theta = th_hat - th_id
    omega_id = omega_id_law(e_theta, g1t, thdot, og.b1, cg.k_theta, cg.beta_theta)
    e_omega = om_hat - omega_id
    th_hat_dot = -og.b1 * g1t + om_hat  # (7)
    assert th_hat_dot - thdot == pytest.approx(-cg.k_theta * sig(e_theta, cg.beta_theta) + e_omega, abs=1e-6)
    omdot = 0.37  # any omega_id' estimate
    tau_w = tau_omega_law(e_omega, e_theta, g2t, sw, omdot, a2, og.b2, cg.k_omega, cg.beta_omega)
    om_hat_dot = -og.b2 * g2t + sw + a2 * tau_w  # (7)
    assert om_hat_dot - omdot == pytest.approx(-cg.k_omega * sig(e_omega, cg.beta_omega) - e_theta, abs=1e-6)


def test_path_update_law_at_a_hand_computed_point():
    """(27): -rho1 (sig^beta_s(omega_s) + rho2 sum_i a_i0 (dp_r/dphi)^T e_i^p) with omega_s = 0.25,
    tangent (1, 2), e_1 = (0.5, -1), only robot 1 pinned: -0.3 (0.5 + 0.3 (0.5 - 2)) = -0.015."""
    e = np.zeros((1, 4, 2))
    e[0, 0] = (0.5, -1.0)
    e[0, 1] = (7.0, 7.0)  # not pinned: not in the sum
    out = path_update_rate(np.array([0.25]), np.array([[1.0, 2.0]]), e, np.array([1.0, 0.0, 0.0, 0.0]))
    assert out[0] == pytest.approx(-0.015, rel=1e-14)


@pytest.mark.parametrize("kwargs, match", [
    (dict(k_p=0.0), r"k_p > 0 violated"),
    (dict(beta_v=1.0), r"beta_v must be in \(0, 1\)"),
    (dict(k_omega=-1.0), r"k_omega > 0 violated"),
])
def test_control_gain_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        ControlGains(**kwargs)


@pytest.mark.parametrize("kwargs, match", [(dict(R=0.0), "R > 0"), (dict(a2=1.5), r"a2 must be in \(0, 1\)")])
def test_td_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        TDParams(**kwargs)


def test_td_rhs_at_a_hand_computed_point():
    """Remark 2 with R = 4, k1 = 1, k2 = 2, a2 = 2/3 (so a1 = 0.5): z1 - u = 4, z2 = -4 gives
    z2' = -16 (1 * 2 + 2 * (-1)) = 0; z1 - u = 0.25, z2 = 0: -16 * 0.5 = -8."""
    p = TDParams(R=4.0, k1=1.0, k2=2.0, a2=2.0 / 3.0).consts()
    assert p.a1 == pytest.approx(0.5, rel=1e-15)
    assert td_rhs(p, 5.0, -4.0, 1.0) == pytest.approx((-4.0, 0.0), abs=1e-13)
    assert td_rhs(p, 1.25, 0.0, 1.0) == pytest.approx((0.0, -8.0), rel=1e-14)


def test_tracking_differentiator_estimates_the_derivative():
    """R = 100 at 1 kHz: z2 estimates the derivative after a short transient (z1 lags a ramp by
    about (k2/k1 (u'/R)^a2)^(1/a1), 0.1 for u' = 6: the raw signal, not z1, enters the errors)."""
    td = TrackingDifferentiator(TDParams(R=100.0))
    dt = 1e-3
    u = lambda t: np.array([[np.sin(t), 2.0 * np.sin(3.0 * t)]])  # noqa: E731
    td.initialize(u(0.0))
    t = 0.0
    for _ in range(2000):
        td.advance(u(t), dt)
        t += dt
    assert np.allclose(td.z1, u(t), atol=0.15)
    d = td.derivative[0]
    assert abs(d[0] - np.cos(t)) < 0.02 and abs(d[1] - 6.0 * np.cos(3.0 * t)) < 0.03 * 6.0
    assert TDParams().a1 == pytest.approx(0.9 / 1.1)
