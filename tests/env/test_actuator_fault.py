"""The actuator fault (``actuation.fault``): one robot's torques drop to a fraction from a time
drawn per episode; its draws, reproducibility, validation and the API checkers."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

with warnings.catch_warnings():  # pettingzoo.test imports a deprecated classic env at import time
    warnings.simplefilter("ignore")
    from pettingzoo.test import parallel_api_test

import fftenv
from fftenv.config import make_config
from fftenv.gym_env import PathFormationGymEnv
from fftenv.simulator import FormationSim
from fftenv_helpers import FAST, strict_warnings

FAULT = {"fraction": 0.3, "window": [0.2, 0.4]}
KW = dict(FAST, max_cycles=12, actuation={"fault": FAULT})


def _sim(B, actuation, seed=0):
    sim = FormationSim(make_config("paper", **FAST, actuation=actuation), B)
    sim.reset(np.random.default_rng(seed))
    return sim


def test_the_faulty_robot_applies_the_fraction_from_its_fault_time_on():
    act = np.full((16, 4, 2), 0.4)
    healthy, faulty = _sim(16, {"lag": 0.1}), _sim(16, {"lag": 0.1, "fault": FAULT})
    robot, t_f = faulty.actuator.fault_robot.copy(), faulty.actuator.fault_time.copy()
    assert np.all((t_f >= 0.2) & (t_f <= 0.4))
    for _ in range(12):
        t = faulty.t.copy()
        healthy.step(act)
        faulty.step(act)
        # the lag acts on the healthy torque; the fault scales what the faulty robot applies
        want = healthy.tau.copy()
        hit = t >= t_f - 1e-9
        want[hit, robot[hit]] *= 0.3
        np.testing.assert_allclose(faulty.tau, want, rtol=1e-12, atol=1e-12)
    assert hit.all()


def test_fault_robot_and_time_are_uniform_over_the_team_and_the_window():
    n = 4000
    sim = _sim(n, {"fault": {"fraction": 0.5, "window": [5.0, 15.0]}})
    t, robot = sim.actuator.fault_time, sim.actuator.fault_robot
    # uniform on [5, 15]: mean 10, sd 10 / sqrt(12) per draw; each robot's count Binomial(n, 1/4)
    assert abs(t.mean() - 10.0) < 5 * (10.0 / np.sqrt(12)) / np.sqrt(n)
    counts = np.bincount(robot, minlength=4)
    assert np.all(np.abs(counts - n / 4) < 5 * np.sqrt(n * 0.25 * 0.75))


def test_the_fault_is_drawn_from_the_episodes_seed_and_reproducible():
    def roll(seed):
        env = fftenv.parallel_env(**KW)
        obs, _ = env.reset(seed=seed)
        draw = (int(env.sim.actuator.fault_robot[0]), float(env.sim.actuator.fault_time[0]))
        out = []
        while env.agents:
            obs, *_ = env.step({a: np.array([0.3, -0.2], np.float32) for a in env.agents})
            out.append(np.stack(list(obs.values())))
        return draw, np.array(out)

    (d1, a1), (d2, a2) = roll(3), roll(3)
    assert d1 == d2
    np.testing.assert_array_equal(a1, a2)
    draws = {roll(s)[0] for s in range(6)}
    assert len(draws) == 6


def test_the_runner_style_reset_of_one_formation_draws_its_own_fault():
    sim = _sim(3, {"fault": FAULT})
    before = sim.actuator.fault_time.copy()
    sim.reset(np.random.default_rng(9), index=[1])
    assert sim.actuator.fault_time[0] == before[0] and sim.actuator.fault_time[2] == before[2]
    assert sim.actuator.fault_time[1] != before[1]


@pytest.mark.parametrize("fault, match", [
    ({"fraction": 0.3}, r"actuation.fault.window is required"),
    ({"fraction": 1.0, "window": [1, 2]}, r"actuation.fault.fraction must be an effectiveness in \[0, 1\)"),
    ({"fraction": -0.1, "window": [1, 2]}, r"actuation.fault.fraction"),
    ({"fraction": 0.3, "window": [3, 2]}, r"actuation.fault.window must be two times \[t0, t1\] with 0 <= t0 <= t1"),
    ({"fraction": 0.3, "window": [-1, 2]}, r"actuation.fault.window"),
    ({"fraction": 0.3, "window": [1, 2], "robot": 1}, r"actuation.fault: unknown key"),
])
def test_bad_fault_parameters_name_the_parameter_and_rule(fault, match):
    with pytest.raises(ValueError, match=match):
        make_config("paper", actuation={"fault": fault})


def test_a_fault_needs_torque_mode_and_the_spec_round_trips():
    with pytest.raises(ValueError, match="action_mode='torque'"):
        make_config("paper", action_mode="velocity", actuation={"fault": FAULT})
    cfg = make_config("paper", actuation={"fault": FAULT})
    assert make_config(cfg.to_kwargs()).actuation == cfg.actuation


def test_parallel_api_test_with_an_actuator_fault():
    with strict_warnings():
        parallel_api_test(fftenv.parallel_env(**KW), num_cycles=15)


def test_gymnasium_check_env_with_an_actuator_fault():
    with strict_warnings():
        check_env(PathFormationGymEnv(**KW), skip_render_check=True)
