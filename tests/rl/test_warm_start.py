"""A warm start (``init_from``, ``python -m baselines.bench train --init``): the new run starts from the
folder's policy weights and observation statistics, records the folder's budget, and refuses a
folder whose policy has other inputs or outputs."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import torch as th  # noqa: E402
from baselines.rl.config import RunSpec, load_config  # noqa: E402
from baselines.rl.run_folder import RunFolder  # noqa: E402
from baselines.rl.safe_load import load_norm_stats, read_policy_state  # noqa: E402
from baselines.rl.train import train  # noqa: E402
from baselines.rl.trainer import Trainer  # noqa: E402

pytestmark = pytest.mark.train

FAST = ["env_kwargs.control_dt=0.05", "env_kwargs.physics_dt=0.01", "env_kwargs.max_cycles=50",
        "algo_kwargs.n_steps=64", "algo_kwargs.batch_size=256", "algo_kwargs.n_epochs=2",
        "algo_kwargs.policy_kwargs.net_arch=[32, 32]", "curriculum=[]"]


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("ws") / "src")
    train(algo="ppo", timesteps=1024, out=out, overrides=FAST, n_formations=2, eval_freq=0, eval_episodes=1,
          checkpoint_freq=0, progress=False, verbose=0)
    return out


def _setup(out, overrides, residual=False):
    settings = {"n_formations": 2, "timesteps": 1024, "residual": True} if residual else \
        {"n_formations": 2, "timesteps": 1024}
    cfg = load_config("ppo", None, "shared", FAST + overrides, settings=settings)
    os.makedirs(out, exist_ok=True)
    trainer = Trainer(RunSpec(algo="ppo", mode="shared", scenario="paper", seed=3, config=cfg), RunFolder(out),
                      progress=False, verbose=0)
    trainer.setup()
    return trainer


def test_starts_from_the_folders_weights_and_statistics(source, tmp_path):
    tr = _setup(str(tmp_path / "ft"), [f"init_from={source}"])
    theirs = read_policy_state(os.path.join(source, "model.zip"))
    ours = tr.model.policy.state_dict()
    assert set(ours) == set(theirs)
    for k in theirs:
        assert np.array_equal(ours[k].numpy(), theirs[k].numpy()), k
    stats = load_norm_stats(os.path.join(source, "vecnormalize.json"))
    vn = tr.model.get_vec_normalize_env()
    assert np.array_equal(vn.obs_rms.mean, stats.mean) and np.array_equal(vn.obs_rms.var, stats.var)
    assert vn.ret_rms.count < 1.0  # the return statistics start afresh (the task's reward may differ)
    tr.close()


def test_records_the_whole_budget_of_a_chain(source, tmp_path):
    mid = str(tmp_path / "mid")
    train(algo="ppo", timesteps=1024, out=mid, overrides=FAST + [f"init_from={source}"], n_formations=2, eval_freq=0,
          eval_episodes=1, checkpoint_freq=0, progress=False, verbose=0)
    rec = json.load(open(os.path.join(mid, "warm_start.json")))
    src_timing = json.load(open(os.path.join(source, "timing.json")))
    assert rec == {"from": source, "timesteps": 1024, "wall_s": src_timing["wall_total_s"]}
    tr = _setup(str(tmp_path / "last"), [f"init_from={mid}"])
    tr.close()
    rec2 = json.load(open(os.path.join(str(tmp_path / "last"), "warm_start.json")))
    mid_wall = json.load(open(os.path.join(mid, "timing.json")))["wall_total_s"]
    assert rec2["timesteps"] == 2048 and rec2["via"] == source
    assert rec2["wall_s"] == pytest.approx(mid_wall + src_timing["wall_total_s"])


@pytest.mark.parametrize("extra, residual, words", [
    ([], True, "its residual is False"),
    (["features=raw"], False, "its features is 'body'"),
    (["algo_kwargs.policy_kwargs.net_arch=[16, 16]"], False, "policy_kwargs differ"),
])
def test_refuses_a_folder_with_another_policy(source, tmp_path, extra, residual, words):
    with pytest.raises(ValueError, match="init_from") as exc:
        _setup(str(tmp_path / "bad"), [f"init_from={source}"] + extra, residual=residual)
    assert words in str(exc.value)


def test_refuses_a_folder_that_is_not_a_run(tmp_path):
    with pytest.raises(ValueError, match="init_from .*config.json"):
        _setup(str(tmp_path / "bad"), [f"init_from={tmp_path}"])


def test_object_slots_extend_the_inputs_with_zero_weights(source, tmp_path):
    """A run with object slots (their features last) starts as the folder's policy: the first layers'
    old columns are the folder's, the new ones zero, the new inputs' statistics SB3's initial ones."""
    obstacles = 'env_kwargs.obstacles={"type": "list", "obstacles": [[3.0, 0.5, 0.3]]}'
    tr = _setup(str(tmp_path / "obj"), [f"init_from={source}", obstacles, "env_kwargs.object_slots=2"])
    theirs = read_policy_state(os.path.join(source, "model.zip"))
    ours = tr.model.policy.state_dict()
    first = "mlp_extractor.policy_net.0.weight"
    f_old = theirs[first].shape[1]
    assert ours[first].shape[1] == f_old + 2 * 5
    for k in ("mlp_extractor.policy_net.0.weight", "mlp_extractor.value_net.0.weight"):
        assert np.array_equal(ours[k][:, :f_old].numpy(), theirs[k].numpy())
        assert not ours[k][:, f_old:].numpy().any()
    vn = tr.model.get_vec_normalize_env()
    stats = load_norm_stats(os.path.join(source, "vecnormalize.json"))
    assert np.array_equal(vn.obs_rms.mean[:f_old], stats.mean)
    assert not vn.obs_rms.mean[f_old:].any() and np.all(vn.obs_rms.var[f_old:] == 1.0)
    tr.close()


def test_a_shipped_actor_only_folder_acts_as_its_source_and_warm_starts(source, tmp_path):
    import importlib.util

    import fftenv
    from baselines.rl.policies import SB3Policy

    spec = importlib.util.spec_from_file_location("ship_model", os.path.join(
        os.path.dirname(__file__), "..", "..", "tools", "ship_model.py"))
    ship_model = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ship_model)
    dst = str(tmp_path / "shipped")
    ship_model.ship(source, dst, actor_only=True)
    state = read_policy_state(os.path.join(dst, "model.zip"))
    assert state and not any(k.startswith(("mlp_extractor.value_net.", "value_net.")) for k in state)
    assert not os.path.exists(os.path.join(dst, "vecnormalize.pkl"))
    env_kw = json.load(open(os.path.join(source, "config.json")))["env_kwargs"]
    acts = []
    for d in (source, dst):
        env = fftenv.parallel_env(scenario="paper", **env_kw)
        pol = SB3Policy(d)
        obs, _ = env.reset(seed=5)
        pol.reset()
        seq = []
        for _ in range(5):
            a = pol.act(obs)
            seq.append(np.stack([a[k] for k in env.agents]))
            obs, *_ = env.step(a)
        acts.append(np.stack(seq))
    np.testing.assert_array_equal(acts[0], acts[1])
    tr = _setup(str(tmp_path / "from_shipped"), [f"init_from={dst}"])
    ours = tr.model.policy.state_dict()
    for k in state:
        assert np.array_equal(ours[k].numpy(), state[k].numpy()), k
    tr.close()


def test_more_frames_start_with_zero_weights_on_the_older_ones(source, tmp_path):
    """A run that stacks 3 frames starts as the folder's 1-frame policy: the newest frame (SB3 stacks
    it last) has the folder's first-layer columns, the older ones zeros, and every frame the
    folder's observation statistics; fewer frames than the folder's are refused."""
    tr = _setup(str(tmp_path / "fs"), [f"init_from={source}", "frame_stack=3"])
    theirs = read_policy_state(os.path.join(source, "model.zip"))
    ours = tr.model.policy.state_dict()
    d = theirs["mlp_extractor.policy_net.0.weight"].shape[1]
    for k in ("mlp_extractor.policy_net.0.weight", "mlp_extractor.value_net.0.weight"):
        assert ours[k].shape[1] == 3 * d
        assert np.array_equal(ours[k][:, 2 * d:].numpy(), theirs[k].numpy())
        assert not ours[k][:, :2 * d].numpy().any()
    vn = tr.model.get_vec_normalize_env()
    stats = load_norm_stats(os.path.join(source, "vecnormalize.json"))
    assert np.array_equal(vn.obs_rms.mean, np.tile(stats.mean, 3))
    assert np.array_equal(vn.obs_rms.var, np.tile(stats.var, 3))
    obs = vn.reset()  # the warm-started policy acts on the stack as the folder's on its newest frame
    x = th.as_tensor(obs, dtype=th.float32)
    newest = x[:, 2 * d:]
    tr.close()
    src = _setup(str(tmp_path / "src_again"), [f"init_from={source}"])
    with th.no_grad():
        a_stack = tr.model.policy.get_distribution(x).distribution.mean.numpy()
        a_one = src.model.policy.get_distribution(newest).distribution.mean.numpy()
    src.close()
    np.testing.assert_allclose(a_stack, a_one, rtol=0, atol=1e-6)
    mid = str(tmp_path / "stacked")
    train(algo="ppo", timesteps=1024, out=mid, overrides=FAST + [f"init_from={source}", "frame_stack=3"],
          n_formations=2, eval_freq=0, eval_episodes=1, checkpoint_freq=0, progress=False, verbose=0)
    with pytest.raises(ValueError, match="init_from .*frame_stack is 3, this run's 2"):
        _setup(str(tmp_path / "fewer"), [f"init_from={mid}", "frame_stack=2"])
