"""Control laws (24)-(35), the path law (27) and the tracking differentiator (Remark 2)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from baselines.control.differentiator import TDParams, TrackingDifferentiator
from baselines.control.laws import (ControlGains, guidance, heading_and_speed, neighbour_velocity_sum, omega_id_law,
                            path_update_rate, tau_omega_law, tau_v_law)
from baselines.control.observers import ObserverGains, injections
from fftenv.leader import LeaderParams
from fftenv.leader import path_update_rate as env_path_update_rate
from fftenv.numerics import sig

finite = st.floats(-5, 5, allow_nan=False)


def test_guidance_on_the_slot_is_the_leader_feed_forward():
    """(24)-(26): on its slot (e_p = 0) the pinned robot is told to move with the leader."""
    ff = np.array([[[2.5, 0.0], [0.0, 0.0]]])
    nbr = np.array([[[0.0, 0.0], [1.0, 2.0]]])
    vt = guidance(np.zeros((1, 2, 2)), nbr, ff, np.array([1.0, 0.0]), np.array([1.0, 1.0]), 15.0, 0.95)
    assert np.allclose(vt[0, 0], [2.5, 0.0])
    assert np.allclose(vt[0, 1], [1.0, 2.0])  # the follower copies its neighbour's velocity
    v_id, th_id = heading_and_speed(vt, np.zeros((1, 2)))
    assert v_id[0, 0] == pytest.approx(2.5) and th_id[0, 0] == pytest.approx(0.0)
    assert th_id[0, 1] == pytest.approx(np.arctan2(2.0, 1.0))


def test_guidance_scales_by_s_and_uses_elementwise_sig():
    e = np.array([[[4.0, -0.25]]])
    vt = guidance(e, np.zeros((1, 1, 2)), np.zeros((1, 1, 2)), np.array([1.0]), np.array([2.0]), 3.0, 0.5)
    assert np.allclose(vt[0, 0], [-3.0 * 2.0 / 2.0, 3.0 * 0.5 / 2.0])


def test_neighbour_velocity_sum_weights_and_empty_slots():
    v = np.array([[[2.0, 5.0]]])
    th = np.array([[[np.pi / 2, 0.0]]])
    w = np.array([[1.0, 0.0]])  # second slot empty
    assert np.allclose(neighbour_velocity_sum(v, th, w)[0, 0], [0.0, 2.0])


def test_heading_is_unwrapped_and_held_at_low_speed():
    prev = np.array([[3.1, -3.1, 0.3]])
    vt = np.array([[[-1.0, -0.05], [-1.0, 0.05], [1e-6, -1e-6]]])  # angles -3.09, 3.09, (undefined)
    v_id, th = heading_and_speed(vt, prev, v_eps=1e-3)
    assert th[0, 0] == pytest.approx(2 * np.pi + np.arctan2(-0.05, -1.0))  # continuous across +pi
    assert th[0, 1] == pytest.approx(-2 * np.pi + np.arctan2(0.05, -1.0))  # continuous across -pi
    assert th[0, 2] == 0.3  # (25) guard: hold the last theta_id when v_id < eps
    assert v_id[0, 2] < 1e-3


@given(finite, finite, finite, finite, finite, finite, finite, finite, st.sampled_from(["fftESO", "ftESO", "lESO"]))
def test_dynamic_laws_give_the_error_system_37(e_q, e_th, sv, sw, v_id, vdot, th_id, thdot, observer):
    """Substituting (30), (33), (35) into the observer dynamics gives exactly (37):
    e_v' = -k_v sig(e_v), e_theta' = -k_theta sig(e_theta) + e_omega, e_omega' = -k_omega sig(e_omega) - e_theta."""
    og, cg = ObserverGains(), ControlGains()
    a1, a2 = 0.2055, 0.2537
    v_hat, th_hat, om_hat = 1.3, 0.4, -0.7
    g1q, g2q, _ = injections(observer, np.float64(e_q), og.alpha)
    g1t, g2t, _ = injections(observer, np.float64(e_th), og.alpha)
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


def test_path_update_law_matches_the_env():
    rng = np.random.default_rng(1)
    om, tan, e = rng.normal(size=3), rng.normal(size=(3, 2)), rng.normal(size=(3, 4, 2))
    pin = np.array([1.0, 0.0, 0.0, 0.0])
    ours = path_update_rate(om, tan, e, pin)
    assert np.allclose(ours, env_path_update_rate(om, tan, e, pin, LeaderParams()))
    expect = -0.3 * (sig(om, 0.5) + 0.3 * np.einsum("bk,bk->b", e[:, 0], tan))  # (27)
    assert np.allclose(ours, expect)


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
