"""The controller's classical add-ons of Track B: the delay/loss predictor
(baselines.control.predictor) and the command governor (baselines.control.governor)."""

from __future__ import annotations

import numpy as np
import pytest

from fftenv.config import make_config
from fftenv.dynamics import RobotParams
from fftenv.messages import LinkMailbox
from fftenv.simulator import FormationSim

from baselines.bench.runner import run_task
from baselines.bench.tasks import load_task
from baselines.control.controller import PaperController, auto_gains, leader_speed, make_gains
from baselines.control.governor import GOVERNOR, command_governor
from baselines.control.predictor import PredictorMailbox


class _FakeLinks:
    """A one-slot link whose delay and deliveries the test sets."""

    def __init__(self, delay, dt=0.02):
        self.cfg = type("C", (), {"control_dt": dt})()
        self.obs_builder = type("O", (), {"nbr_idx": np.array([[0], [0]]), "nbr_mask": np.array([[0.0], [1.0]])})()
        self.delay, self.ok = np.array([[0], [delay]]), True

    def links(self):
        return {"delivered": np.array([[[False], [self.ok]]]), "delay": self.delay, "weights": np.array([[[0.0], [1.0]]])}


def test_the_predictor_dead_reckons_the_neighbour_over_its_packets_age():
    v, om, dt, d = 2.0, 0.5, 0.02, 6
    sim = _FakeLinks(d, dt)
    mb = PredictorMailbox(sim)
    theta = lambda k: 0.1 + om * dt * k  # noqa: E731  robot 1's heading estimate at step k (it sends it)
    lost = {20, 21, 22}  # a burst: the slot keeps the last packet and ages
    for k in range(30):
        sim.ok = k not in lost
        mb.deliver({"v_hat": np.full((1, 2), v), "theta_hat": np.full((1, 2), theta(k))})
    age = d + 0  # step 29 delivered the packet sent at 29 - d
    T = age * dt
    th0 = theta(29 - age)
    # the true chord of the arc travelled at speed v and turn rate om over T
    want = v / om * np.array([np.sin(th0 + om * T) - np.sin(th0), np.cos(th0) - np.cos(th0 + om * T)])
    np.testing.assert_allclose(mb.displacement[0, 1, 0], want, rtol=1e-9)
    np.testing.assert_array_equal(mb.displacement[0, 0, 0], 0.0)  # an unused slot
    sim.ok = False  # one more step without a packet: one step older
    mb.deliver({"v_hat": np.full((1, 2), v), "theta_hat": np.full((1, 2), theta(30))})
    T = (age + 1) * dt
    want = v / om * np.array([np.sin(th0 + om * T) - np.sin(th0), np.cos(th0) - np.cos(th0 + om * T)])
    np.testing.assert_allclose(mb.displacement[0, 1, 0], want, rtol=1e-9)


def test_without_delays_or_losses_the_predictor_is_the_plain_link_mailbox():
    cfg = make_config("paper", init_pose_noise=(0.2, 0.05), comm={"topologies": ["chain", "chain"], "switch_period": 1.0})

    def roll(mailbox):
        sim = FormationSim(cfg, 4)
        sim.reset(np.random.default_rng(0))
        ctrl = PaperController("fftESO", gains="auto", config=cfg, mailbox=lambda a: mailbox(sim))
        out = []
        for _ in range(30):
            a = ctrl.act_batch(sim.observe())
            sim.step(a)
            out.append(a)
        return np.array(out)

    np.testing.assert_array_equal(roll(PredictorMailbox), roll(LinkMailbox))


def test_the_predictor_brings_the_observed_formation_error_closer_to_the_true_one():
    task = load_task("bursty-links-v1")
    cfg = task.config()
    sim = FormationSim(cfg, 8)
    sim.reset(np.random.default_rng(1))
    ctrl = PaperController("fftESO", gains="auto", config=cfg, mailbox=lambda a: PredictorMailbox(sim))
    sl = ctrl.L["e_p"]
    raw, fixed = [], []
    for k in range(250):
        obs, true = sim.observe(), sim.formation_error()
        a = ctrl.act_batch(obs)  # delivers this step's packets: the displacements of step k
        if k >= 50:  # after the start transient, in motion along the path
            raw.append(np.abs(obs[..., sl] - true))
            fixed.append(np.abs(ctrl.mailbox.correct_observation(obs, ctrl.L)[..., sl] - true))
        sim.step(a)
    raw, fixed = np.mean(raw), np.mean(fixed)
    assert fixed < 0.5 * raw


# ---------------------------------------------------------------- the command governor
def test_the_governor_bounds_the_commands_by_the_torque_limits_and_only_tightens():
    cfg = load_task("torque-starved-v1").config()
    g = command_governor(auto_gains(cfg), cfg)
    a2 = RobotParams().arrays(4)["a2"][0]
    assert g.v_max == pytest.approx(GOVERNOR["v_margin"] * leader_speed(cfg))
    assert g.omega_max == pytest.approx(GOVERNOR["t_omega"] * a2 * cfg.tau_max[1])
    tight = make_gains({"base": "tuned_20ms", "v_max": 2.0, "omega_max": 0.5})
    kept = command_governor(tight, cfg)
    assert (kept.v_max, kept.omega_max) == (2.0, 0.5)


@pytest.mark.parametrize("kw, match", [
    (dict(v_margin=1.0), r"v_margin > 1 violated"),
    (dict(t_omega=0.0), r"t_omega > 0 s violated"),
])
def test_bad_governor_constants_name_the_rule(kw, match):
    cfg = load_task("torque-starved-v1").config()
    with pytest.raises(ValueError, match=match):
        command_governor(auto_gains(cfg), cfg, **kw)


def test_the_governor_needs_torque_limits():
    cfg = make_config("paper", tau_max=None)
    with pytest.raises(ValueError, match="no torque limits"):
        command_governor(make_gains("paper"), cfg)


def test_the_governor_cuts_saturation_and_cost_on_the_torque_starved_task():
    task = load_task("torque-starved-v1")
    seeds = task.seeds("train")[:8]
    bare = run_task(task, "controller:auto", seeds=seeds)["episodes"]
    gov = run_task(task, "controller:auto+governor", seeds=seeds)["episodes"]
    assert np.mean(gov["saturation_time"]) < 0.7 * np.mean(bare["saturation_time"])
    assert np.exp(np.mean(np.log(gov["J"]))) < 0.7 * np.exp(np.mean(np.log(bare["J"])))
