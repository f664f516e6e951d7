"""Training checkpoints under faults: corrupt or missing ones fail loudly while the earlier ones stay
intact and usable; an interrupted atomic write keeps the old file (the trainer's behaviour tests:
test_train.py)."""

from __future__ import annotations

import hashlib
import importlib.util
import json
import os
import shutil

import pytest

from baselines import safeio

pytestmark = pytest.mark.robustness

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
    path = str(tmp_path / "state.json")
    safeio.atomic_write_json(path, {"step": 1})

    def explode(fh):
        fh.write(b'{"step": 2, "half')
        raise KeyboardInterrupt  # an interruption in the middle of the write

    with pytest.raises(KeyboardInterrupt):
        safeio.atomic_write(path, explode)
    assert json.load(open(path)) == {"step": 1}
    assert os.listdir(tmp_path) == ["state.json"]  # no temporary file left behind
