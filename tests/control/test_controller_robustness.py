"""The controller under bad input: invalid gains raise ``ValueError``/``TypeError`` naming the
violated condition, the controller is deterministic (across instances, resets and batching) and its
actions stay finite and in range (its behaviour tests: test_controller.py, test_observers.py)."""

from __future__ import annotations


import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from hypothesis import given
from hypothesis import strategies as st

import fftenv
from fftenv_helpers import run_episode, strict_warnings

from baselines.control import controller, observers

pytestmark = pytest.mark.robustness

PaperController, make_gains = controller.PaperController, controller.make_gains
ObserverGains = observers.ObserverGains

RL_RATE = dict(control_dt=0.02, physics_dt=0.01, max_cycles=40, disturbance="random", init_pose_noise=(0.2, 0.05))

# ----------------------------------------------------------------------------- gains


@pytest.mark.parametrize("spec, exc, match", [
    ({"b1": 2.0, "b2": 3.0, "b3": 9.0}, ValueError, r"observer gains: b1\*b2 > b3 violated \(2.0\*3.0 <= 9.0\)"),
    ({"gamma1": 2.0, "gamma2": 3.0, "gamma3": 6.0}, ValueError, r"gamma1\*gamma2 > gamma3 violated \(2.0\*3.0 <= 6.0\)"),
    ({"alpha": 1.2}, ValueError, r"alpha must be in \(0.5, 1\), got 1.2"),
    ({"alpha": 0.5}, ValueError, r"alpha must be in \(0.5, 1\), got 0.5"),
    ({"b2": -1.0}, ValueError, r"observer gains: b2 > 0 violated \(b2 = -1.0\)"),
    ({"b3": np.nan}, ValueError, r"observer gains: b3 must be finite"),
    ({"k_p": 0.0}, ValueError, r"control gains: k_p > 0 violated"),
    ({"beta_v": 1.0}, ValueError, r"control gains: beta_v must be in \(0, 1\), got 1.0"),
    ({"k_omega": np.inf}, ValueError, r"control gains: k_omega must be finite"),
    ({"td_R": -5.0}, ValueError, r"tracking differentiator: R > 0 violated \(R = -5.0\)"),
    ({"td_a2": 1.5}, ValueError, r"tracking differentiator: a2 must be in \(0, 1\), got 1.5"),
    ({"v_eps": 0.0}, ValueError, r"gains: v_eps > 0 violated"),
    ({"b1": "x"}, TypeError, r"gains: b1 must be a number, got 'x'"),
    ({"td_R": None}, TypeError, r"gains: td_R must be a number, got None"),
    ({"kp": 1.0}, ValueError, r"gains: unknown gain 'kp'"),
    ({"base": "fast"}, ValueError, r"gains: unknown gain set 'fast'"),
    ("fast", ValueError, r"gains: unknown gain set 'fast'"),
    (3, TypeError, r"gains: expected a name, a dict or BaselineGains"),
])
def test_invalid_gains_name_the_condition(spec, exc, match):
    with pytest.raises(exc, match=match):
        make_gains(spec)
    env = fftenv.parallel_env(**RL_RATE)
    with pytest.raises(exc, match=match):
        PaperController("fftESO", gains=spec, env=env)


def test_ftESO_needs_alpha_above_two_thirds():
    env = fftenv.parallel_env(**RL_RATE)
    PaperController("fftESO", gains={"alpha": 0.6}, env=env)  # fine for the FFTESO
    with pytest.raises(ValueError, match=r"FTESO needs 3\*alpha - 2 > 0"):
        PaperController("ftESO", gains={"alpha": 0.6}, env=env)


@pytest.mark.parametrize("kwargs, match", [
    (dict(observer="kalman"), "observer must be one of"),
    (dict(control_dt=0.0), "control_dt must be > 0"),
    (dict(control_dt=np.nan), "control_dt must be > 0"),
    (dict(observer_init="random"), "observer init must be 'measurement' or 'zero'"),
])
def test_invalid_controller_arguments(kwargs, match):
    with pytest.raises(ValueError, match=match):
        PaperController(env=fftenv.parallel_env(**RL_RATE), **kwargs)


def test_controller_needs_torque_mode_and_an_env():
    with pytest.raises(ValueError, match="action_mode='velocity'"):
        PaperController(env=fftenv.parallel_env(action_mode="velocity"))
    with pytest.raises(TypeError, match="needs env="):
        PaperController()


@given(b1=st.floats(0.1, 100), b2=st.floats(0.1, 100), ratio=st.floats(1.0, 10.0))
def test_random_hurwitz_violations_raise(b1, b2, ratio):
    """Theorem 1's b1 b2 > b3: every violating triple raises, every satisfying one is accepted."""
    b3 = b1 * b2 * ratio  # b1 b2 <= b3
    with pytest.raises(ValueError, match=r"b1\*b2 > b3 violated"):
        ObserverGains(b1=b1, b2=b2, b3=b3)
    ok = ObserverGains(b1=b1, b2=b2, b3=b1 * b2 / (ratio + 1e-3))
    assert ok.b1 * ok.b2 > ok.b3


# ----------------------------------------------------------------------------- determinism


def controlled_episode(env, ctrl, seed):
    obs, infos = env.reset(seed=seed)
    ctrl.reset(seed=seed)
    out = [(obs, infos)]
    while env.agents:
        acts = ctrl.act(obs, infos)
        obs, rew, term, trunc, infos = env.step(acts)
        out.append((acts, obs, rew, term, trunc, infos))
    return out


def test_controller_is_deterministic():
    runs = []
    for _ in range(2):
        env = fftenv.parallel_env(**RL_RATE)
        runs.append(controlled_episode(env, PaperController("fftESO", gains="rl", env=env), seed=3))
    assert len(runs[0]) == 41
    assert data_equivalence(runs[0], runs[1], exact=True)
    # it does control the formation: better than doing nothing
    env = fftenv.parallel_env(**RL_RATE)
    idle = run_episode(env, 3, policy=lambda env, obs, k: {a: np.zeros(2) for a in env.agents})
    err = lambda infos: np.mean([np.linalg.norm(i["e_p"]) for i in infos.values()])  # noqa: E731
    assert err(runs[0][-1][-1]) < 0.5 * err(idle[-1][-1])


def test_controller_reset_after_history_replays():
    env = fftenv.parallel_env(**RL_RATE)
    ctrl = PaperController("lESO", gains="rl", env=env)
    first = controlled_episode(env, ctrl, seed=5)
    controlled_episode(env, ctrl, seed=6)
    env.reset(seed=7)
    ctrl.act(*env.reset(seed=7))  # half an interaction, then start over
    assert data_equivalence(controlled_episode(env, ctrl, seed=5), first, exact=True)


def test_batched_controller_equals_single_controllers():
    from fftenv.simulator import FormationSim

    cfg = fftenv.make_config(**RL_RATE)
    B = 3
    sim = FormationSim(cfg, batch_size=B)
    sim.reset(np.random.default_rng(0))
    batch = PaperController("fftESO", gains="rl", config=cfg)
    singles = [PaperController("fftESO", gains="rl", config=cfg) for _ in range(B)]
    for _ in range(15):
        obs = sim.observe()
        a = batch.act_batch(obs)
        for b, c in enumerate(singles):
            np.testing.assert_allclose(a[b], c.act_batch(obs[b:b + 1])[0], rtol=1e-12, atol=1e-12)
        sim.step(a)


@pytest.mark.parametrize("scale", [1e3, 1e8, 1e30])
def test_controller_actions_stay_finite_and_in_range(scale):
    """Absurd but finite observations (a diverging episode's last frame): actions are finite
    and within [-1, 1], without warnings."""
    env = fftenv.parallel_env(**RL_RATE)
    ctrl = PaperController("fftESO", gains="rl", env=env)
    obs, infos = env.reset(seed=0)
    rng = np.random.default_rng(1)
    with strict_warnings(allow_infinite_bounds=False):
        ctrl.act(obs, infos)
        for _ in range(5):
            wild = {a: (o + rng.normal(size=o.shape) * scale).astype(np.float32) for a, o in obs.items()}
            acts = ctrl.act(wild, infos)
            for a, u in acts.items():
                assert np.all(np.isfinite(u)) and np.all(np.abs(u) <= 1.0), (a, u)
