"""Reliability of ``baselines``: invalid gains raise ``ValueError``/``TypeError`` naming the
violated condition, the controller is deterministic (across instances, resets and batching)
and its actions stay finite and in range, and training checkpoints fail loudly when corrupt
or missing while the earlier ones stay intact and usable. (The controller's and the trainer's
own behaviour tests live in test_controller.py, test_observers.py, test_train.py and
test_vec_env.py.)"""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil

import numpy as np
import pytest
from gymnasium.utils.env_checker import data_equivalence
from hypothesis import given
from hypothesis import strategies as st

import fftenv
from fftenv_helpers import run_episode, strict_warnings

from baselines.control import controller, observers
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


# ----------------------------------------------------------------------------- checkpoints

HAVE_SB3 = importlib.util.find_spec("stable_baselines3") is not None  # the train extra
if HAVE_SB3:
    from baselines.rl import train as train_mod  # noqa: E402


def _digest(folder):
    out = {}
    for root, _, files in os.walk(folder):
        for f in files:
            p = os.path.join(root, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, folder)] = hashlib.sha256(fh.read()).hexdigest()
    return out


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    pytest.importorskip("stable_baselines3")
    out = str(tmp_path_factory.mktemp("run") / "ppo")
    train_mod.train(algo="ppo", timesteps=256, out=out, n_formations=2, eval_freq=0, eval_episodes=0,
                    checkpoint_freq=128, progress=False, verbose=0,
                    overrides=["env_kwargs.control_dt=0.05", "env_kwargs.physics_dt=0.01", "env_kwargs.max_cycles=20",
                               "algo_kwargs.n_steps=16", "algo_kwargs.batch_size=64", "algo_kwargs.n_epochs=1",
                               "algo_kwargs.policy_kwargs.net_arch=[8]"])
    return out


@pytest.fixture
def run_copy(tiny_run, tmp_path):
    dst = str(tmp_path / "ppo")
    shutil.copytree(tiny_run, dst)
    return dst


def _resume(out, timesteps=256):
    return train_mod.train(out=out, resume=True, timesteps=timesteps, progress=False, verbose=0)


def _corrupt(path, how):
    data = open(path, "rb").read()
    with open(path, "wb") as fh:
        fh.write(data[: len(data) // 2] if how == "truncate" else b"\x00garbage\xff" * 8)


@pytest.mark.train
@pytest.mark.parametrize("target, how, match", [
    ("latest.json", "truncate", r"checkpoint manifest .*latest.json is corrupt"),
    ("latest.json", "garbage", r"checkpoint manifest .*latest.json is corrupt"),
    ("model", "truncate", r"cannot resume: .*model_256_steps.zip is corrupt"),
    ("model", "garbage", r"cannot resume: .*model_256_steps.zip is corrupt"),
    ("vecnormalize_json", "truncate", r"cannot resume: .*vecnormalize_256_steps.json is corrupt"),
    ("vecnormalize_json", "garbage", r"cannot resume: .*vecnormalize_256_steps.json is corrupt"),
])
def test_corrupt_checkpoints_fail_clearly_and_touch_nothing(run_copy, target, how, match):
    ck = os.path.join(run_copy, "checkpoints")
    latest = json.load(open(os.path.join(ck, "latest.json")))
    assert latest["timesteps"] == 256
    path = os.path.join(ck, target if target == "latest.json" else latest[target])
    _corrupt(path, how)
    before = _digest(run_copy)
    with pytest.raises(train_mod.CheckpointError, match=match):
        _resume(run_copy, timesteps=512)
    after = _digest(run_copy)
    assert {k: v for k, v in after.items() if not k.startswith("tb")} == \
        {k: v for k, v in before.items() if not k.startswith("tb")}


@pytest.mark.train
def test_missing_checkpoint_files_fail_clearly(run_copy):
    ck = os.path.join(run_copy, "checkpoints")
    latest = json.load(open(os.path.join(ck, "latest.json")))
    os.remove(os.path.join(ck, latest["vecnormalize"]))
    with pytest.raises(train_mod.CheckpointError, match=r"vecnormalize file .*vecnormalize_256_steps.pkl is missing"):
        _resume(run_copy)
    os.remove(os.path.join(ck, "latest.json"))
    with pytest.raises(train_mod.CheckpointError, match=r"no checkpoint in .*checkpoints \(missing latest.json\)"):
        _resume(run_copy)
    os.remove(os.path.join(run_copy, "config.json"))
    with pytest.raises(train_mod.CheckpointError, match=r"config.json does not exist"):
        _resume(run_copy)
    with open(os.path.join(ck, "latest.json"), "w") as fh:
        json.dump(["not", "a", "mapping"], fh)
    with pytest.raises(train_mod.CheckpointError, match="corrupt"):
        train_mod.read_latest_checkpoint(run_copy)


@pytest.mark.train
def test_earlier_checkpoint_stays_usable(run_copy):
    """After the newest checkpoint is lost, the earlier one (kept beside it) resumes the run."""
    ck = os.path.join(run_copy, "checkpoints")
    latest = json.load(open(os.path.join(ck, "latest.json")))
    _corrupt(os.path.join(ck, latest["model"]), "truncate")
    with pytest.raises(train_mod.CheckpointError):
        _resume(run_copy)
    assert os.path.exists(os.path.join(ck, "model_128_steps.zip"))
    with open(os.path.join(ck, "latest.json"), "w") as fh:  # point the manifest at the earlier checkpoint
        json.dump({**latest, "timesteps": 128, "model": "model_128_steps.zip",
                   "vecnormalize": "vecnormalize_128_steps.pkl"}, fh)
    res = _resume(run_copy, timesteps=256)
    assert res["timing"]["timesteps"] == 256 and res["timing"]["timesteps_this_run"] == 128


def test_atomic_write_keeps_the_old_file_on_failure(tmp_path):
    pytest.importorskip("stable_baselines3")  # the train extra
    train = train_mod
    path = str(tmp_path / "state.json")
    train.atomic_json(path, {"step": 1})

    def explode(fh):
        fh.write(b'{"step": 2, "half')
        raise KeyboardInterrupt  # an interruption in the middle of the write

    with pytest.raises(KeyboardInterrupt):
        train.atomic_write(path, explode)
    assert json.load(open(path)) == {"step": 1}
    assert os.listdir(tmp_path) == ["state.json"]  # no temporary file left behind
