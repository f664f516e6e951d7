"""The sampled-data loop in one compiled call (baselines.control.sampled.run_sampled) takes the steps the
Python loop takes: the same functions on the same inputs, so the same bits, including the steps it
hands back to the Python path (a termination, actions outside [-1, 1])."""

import numpy as np
import pytest

from baselines.control.controller import PaperController
from baselines.control.sampled import compiled_loop_supported, run_sampled
from fftenv.config import make_config
from fftenv.simulator import FormationSim


def _pair(cfg, B, gains):
    out = []
    for _ in range(2):
        sim = FormationSim(cfg, B)
        sim.reset(np.random.default_rng(3))
        ctrl = PaperController("fftESO", gains=gains, config=cfg)
        ctrl.reset()
        out.append((sim, ctrl))
    return out


def _same(a, b):
    for name in ("s", "lead", "tau", "t", "steps", "terminated", "code", "n_clipped"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    for x, y in zip(a.outputs(), b.outputs()):
        np.testing.assert_array_equal(x, y)


@pytest.mark.parametrize("kw, B, gains, n, compiled", [
    (dict(control_dt=1e-3, physics_dt=1e-3, tau_max=None), 1, "paper", 300, True),  # the paper's run
    (dict(disturbance="random", init_pose_noise=(0.2, 0.1)), 3, "rl", 60, True),  # 20 substeps, torque limits
    (dict(control_dt=1e-3, physics_dt=1e-3, tau_max=None, max_speed=1.0), 2, "paper", 300, True),  # speed_limit
    (dict(), 2, "auto", 20, False),  # the anchored q channel (B21): the Python loop
], ids=["paper", "limited", "terminating", "anchored"])
def test_compiled_loop_takes_the_python_loops_steps(kw, B, gains, n, compiled):
    cfg = make_config("paper", **kw)
    (a, ca), (b, cb) = _pair(cfg, B, gains)
    assert compiled_loop_supported(b, cb) == compiled
    for _ in range(n):
        a.step(ca.act_batch(a.observe()))
    run_sampled(b, cb, n // 2)
    run_sampled(b, cb, n - n // 2)  # resumed: the controller's and the simulator's state carried over
    _same(a, b)
    np.testing.assert_array_equal(ca.act_batch(a.observe()), cb.act_batch(b.observe()))
    if "max_speed" in kw:
        assert a.terminated.any()


def test_out_of_range_actions_take_the_python_path():
    """An action outside [-1, 1] is clipped and counted by the simulator, as in the Python loop."""
    cfg = make_config("paper")
    (a, ca), (b, cb) = _pair(cfg, 2, "rl")
    for c in (ca, cb):
        c.tau_max = None  # raw torques [N m] read by the env as normalized actions
    for _ in range(5):
        a.step(ca.act_batch(a.observe()))
    run_sampled(b, cb, 5)
    assert a.n_clipped.any()
    _same(a, b)
