"""The controller's step (``baselines/control/step.py``) against the paper's equations written out
in NumPy (``paper_reference.py``), its determinism, its two message routes, and the interpreted
path (``NUMBA_DISABLE_JIT=1``) against the compiled one.

Tolerances. One step against the reference: each output is a few roundings of terms no larger
than the largest gain-times-injection (``scale``); the reference computes ``sig`` with NumPy's
``power`` (1-4 ulp from libm's on AVX-512) and without fused multiply-adds, so 1e-12 of ``scale``
(about 5000 ulp of it) bounds the difference with room, plus what a rounding of the measured
output can do to ``sig^p`` near 0 (not Lipschitz there: ``paper_reference.controller_at``'s
``inj_tol``). An error in an equation shows as O(1).
Interpreted vs compiled over many steps: ``fftenv_helpers.ulp_tolerances`` (16x the compiled
run's own divergence when its inputs are nudged by one ulp).
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest
from fftenv_helpers import assert_close_within, nudge, ulp_tolerances
from paper_reference import controller_at, td_rates

import fftenv
from baselines.control.controller import Mailbox, PaperController
from fftenv.config import make_config
from fftenv.numerics import numba_enabled
from fftenv.simulator import FormationSim

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def _field(ctrl, obs, name):
    sl = ctrl.L[name]
    return obs[..., sl][..., 0] if sl.stop - sl.start == 1 else obs[..., sl]


def _eso6(ctrl):
    """The ESO state as ``(6, N)``: theta-hat, omega-hat, sigma_omega-hat, q-hat, v-hat, sigma_v-hat."""
    return ctrl.eso.z[..., 0, :].transpose(1, 0, 2).reshape(6, -1).copy()


def _keep_state(ctrl):
    """The state the next step starts from (for the reference)."""
    ctrl._before = (_eso6(ctrl), ctrl.td.z1[:, 0].copy(), ctrl.td.z2[:, 0].copy(), ctrl._theta_prev[0].copy(),
                    ctrl._theta_id_prev[0].copy())


def _close(got, ref, atol, what):
    err = np.abs(np.asarray(got) - ref)
    assert np.all(err <= atol), f"{what}: max error {err.max():.3g}, tolerance {np.min(atol):.3g}"


def _check_step_against_the_paper(ctrl, obs):
    """Run one step of ``ctrl`` on ``obs (1, N, D)`` and check it against :func:`controller_at`
    from the state it started from."""
    fresh = not ctrl.eso.initialized
    act = ctrl.act_batch(obs)
    if fresh:  # the state the step started from: the measurement's (theta-hat = theta, q-hat = q)
        th = _field(ctrl, obs, "theta")[0]
        x, y = _field(ctrl, obs, "x")[0], _field(ctrl, obs, "y")[0]
        z0 = np.zeros((6, ctrl.N))
        z0[0], z0[3] = th, x * np.cos(th) + y * np.sin(th)
        td1, td2, th_prev, thid_prev = None, np.zeros((3, ctrl.N)), th, th
    else:
        z0, td1, td2, th_prev, thid_prev = ctrl._before
    raw = _field(ctrl, obs, "theta")[0]
    theta = raw if fresh else th_prev + (raw - th_prev + np.pi) % (2 * np.pi) - np.pi  # unwrapped
    A = np.asarray(ctrl.graph.adjacency, float)
    ref = controller_at(ctrl.observer_name, ctrl.gains, _field(ctrl, obs, "x")[0], _field(ctrl, obs, "y")[0], theta,
                        z0, _field(ctrl, obs, "e_p")[0], _field(ctrl, obs, "leader_ff")[0], thid_prev, td2, A,
                        ctrl.a_i0, ctrl.a1, ctrl.a2, ctrl.tau_max)
    tol = 1e-12 * ref["scale"] + ref["inj_tol"]
    cmd = ctrl.commands()
    for k in ("vartheta_id", "v_id", "theta_id", "omega_id", "e_v", "e_theta", "e_omega", "tau_raw", "tau"):
        _close(cmd[k][0], ref[k], tol, k)
    expect_act = ref["tau"] if ctrl.tau_max is None else ref["tau"] / ctrl.tau_max
    _close(act[0], expect_act, tol, "actions")
    # the observers (7), (15) and the differentiators (Remark 2): one forward-Euler step
    z_new = z0 + ctrl.dt * ref["rates"]
    _close(_eso6(ctrl), z_new, tol * ctrl.dt + 4e-16 * np.abs(z_new), "ESO")
    u = np.stack((ref["v_id"], ref["theta_id"], ref["omega_id"]))
    z1 = u if fresh else td1
    d1, d2 = td_rates(ctrl.gains.td, z1, td2, u)
    # the TD's rate R^2 sig^a1(z1 - u) is steep at z1 = u: the reference's u is off by up to tol
    steep = ctrl.gains.td.R ** 2 * ctrl.dt * tol ** ctrl.gains.td.a1
    _close(ctrl.td.z1[:, 0], z1 + ctrl.dt * d1, tol + 4e-16 * np.abs(z1), "TD z1")
    _close(ctrl.td.z2[:, 0], td2 + ctrl.dt * d2, steep + 4e-16 * np.abs(td2 + ctrl.dt * d2), "TD z2")
    _keep_state(ctrl)
    return act


@pytest.mark.parametrize("observer", ["fftESO", "ftESO", "lESO"])
def test_steps_of_the_paper_loop_follow_the_equations(observer):
    """The paper's loop (1 ms, no limits): the first step (fresh observers) and later ones."""
    cfg = make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None)
    sim = FormationSim(cfg, 1)
    sim.reset(np.random.default_rng(0))
    ctrl = PaperController(observer, gains="paper", config=cfg)
    checked = (0, 1, 2, 50, 299)
    for k in range(300):
        obs = sim.observe()
        act = _check_step_against_the_paper(ctrl, obs) if k in checked else ctrl.act_batch(obs)
        if k + 1 in checked:
            _keep_state(ctrl)
        sim.step(act)


def test_steps_with_torque_limits_and_command_saturation_follow_the_equations():
    """20 ms, the env's (200, 100) N m and gains="auto" (B20's v_max, omega_max; B21 rewrites the
    observation, which the reference then reads as given)."""
    env = fftenv.parallel_env(scenario="paper", control_dt=0.02, max_cycles=60)
    ctrl = PaperController("fftESO", gains={"base": "rl", "v_max": 2.0, "omega_max": 1.0}, env=env)
    obs, infos = env.reset(seed=0)
    saturated = 0
    for k in range(60):
        o = np.stack([np.asarray(obs[a], float) for a in env.possible_agents])[None]
        act = _check_step_against_the_paper(ctrl, o)
        c = ctrl.commands()
        saturated += int(np.any(np.abs(c["tau_raw"]) > ctrl.tau_max)) + int(np.any(c["v_id"] >= 2.0))
        saturated += int(np.any(np.abs(c["omega_id"]) >= 1.0))
        obs, _, _, _, infos = env.step({a: act[0, i] for i, a in enumerate(env.possible_agents)})
    assert saturated > 10  # the limits acted


def _stream(cfg, steps, B=1, seed=0):
    """Observations of a closed-loop run of the compiled controller (to replay)."""
    sim = FormationSim(cfg, B)
    sim.reset(np.random.default_rng(seed))
    ctrl = PaperController("fftESO", gains="paper", config=cfg)
    out = []
    for _ in range(steps):
        out.append(sim.observe().copy())
        sim.step(ctrl.act_batch(out[-1]))
    return np.stack(out)


def _replay(stream, direction=0, mailbox=None):
    cfg = make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None)
    ctrl = PaperController("fftESO", gains="paper", config=cfg, mailbox=mailbox)
    acts = np.stack([ctrl.act_batch(nudge(o, direction)) for o in stream])
    return {"actions": acts, "z": ctrl.eso.z.copy(), "td": np.stack((ctrl.td.z1, ctrl.td.z2))}


def test_the_step_is_deterministic():
    """Same process, same inputs: the same bits."""
    stream = _stream(make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None), 200, B=2)
    a, b = _replay(stream), _replay(stream)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


class _CopyMailbox(Mailbox):
    """Ideal links, delivered in Python (so the step takes the inbox instead of routing itself)."""

    def deliver(self, messages, t=None):
        return super().deliver(messages, t)


def test_routed_and_delivered_messages_give_the_same_steps():
    """The step routes an ideal Mailbox's messages itself and takes any other mailbox's inbox: the
    same slots summed in the same order, so the same bits."""
    stream = _stream(make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None), 200, B=2)
    a, b = _replay(stream), _replay(stream, mailbox=_CopyMailbox)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k])


_INTERPRETED = r"""
import sys, numpy as np
sys.path.insert(0, sys.argv[1])
from fftenv.numerics import numba_enabled
assert not numba_enabled()
from test_controller_step import _replay
from baselines.control.continuous import simulate_continuous
from fftenv.config import make_config
out = _replay(np.load(sys.argv[2]))
out["continuous"] = simulate_continuous(make_config("paper", tau_max=None), t_end=0.004, h=1e-3, record_every=1).y
np.savez(sys.argv[3], **out)
"""


@pytest.mark.skipif(not numba_enabled(), reason="compares the interpreted path with the compiled one")
def test_the_interpreted_path_agrees_with_the_compiled_one(tmp_path):
    """``NUMBA_DISABLE_JIT=1`` runs the same functions in Python: a 40-step replay of the controller
    and 4 RK4 steps of the continuous loop agree with the compiled runs within 16x their 1-ulp
    sensitivity (the interpreter has no fused multiply-adds and calls libm's pow)."""
    from baselines.control.continuous import simulate_continuous

    stream = _stream(make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None), 40)
    np.save(tmp_path / "stream.npy", stream)
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=os.pathsep.join((REPO, os.path.join(REPO, "tests"))))
    subprocess.run([sys.executable, "-c", _INTERPRETED, os.path.dirname(os.path.abspath(__file__)),
                    str(tmp_path / "stream.npy"), str(tmp_path / "out.npz")], check=True, env=env, cwd=REPO,
                   timeout=600)
    got = dict(np.load(tmp_path / "out.npz"))
    ref, tol = ulp_tolerances(lambda d: _replay(stream, d))
    assert_close_within(ref, {k: got[k] for k in ref}, tol)
    cfg = make_config("paper", tau_max=None)
    sim = FormationSim(cfg, 1)
    sim.reset(np.random.default_rng(0))
    ref, tol = ulp_tolerances(lambda d: {"y": simulate_continuous(cfg, t_end=0.004, h=1e-3, record_every=1,
                                                                  s0=nudge(sim.s, d)).y}, time_major=("y",))
    assert_close_within(ref, {"y": got["continuous"]}, tol)
