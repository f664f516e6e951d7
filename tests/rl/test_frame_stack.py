"""``frame_stack``: the config key, SB3's ``VecFrameStack`` in training, and SB3Policy's replica of it
(the stacked, normalized input it feeds the model equals the training's, across episode ends)."""

from __future__ import annotations

import json
import os
import re

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize  # noqa: E402
from stable_baselines3.common.vec_env.stacked_observations import StackedObservations  # noqa: E402
from gymnasium import spaces  # noqa: E402

from baselines.rl.config import RunSpec, TrainConfig, load_config  # noqa: E402
from baselines.rl.features import FrameStack  # noqa: E402
from baselines.rl.policies import SB3Policy  # noqa: E402
from baselines.rl.safe_load import load_norm_stats  # noqa: E402
from baselines.rl.train import train  # noqa: E402
from baselines.rl.vec_env import SharedFormationVecEnv  # noqa: E402

from test_train import FAST_SET, SMALL  # noqa: E402

KW = {"control_dt": 0.05, "physics_dt": 0.01, "max_cycles": 50}


def _train(tmp_path, name, frame_stack, timesteps=512, extra=(), **kw):
    out = str(tmp_path / name)
    extra = ["algo_kwargs.n_steps=128", "algo_kwargs.batch_size=128", f"frame_stack={frame_stack}", *extra]
    res = train(algo="ppo", timesteps=timesteps, out=out, overrides=FAST_SET + SMALL["ppo"] + extra,
                n_formations=kw.pop("n_formations", 1), eval_freq=kw.pop("eval_freq", 256), eval_episodes=1,
                checkpoint_freq=0, progress=False, verbose=0, **kw)
    return out, res


@pytest.mark.parametrize("value", [0, 17, "x", 2.5, True])
def test_a_bad_frame_stack_is_refused_naming_the_key(value):
    with pytest.raises(ValueError, match=r"^frame_stack must be an integer"):
        TrainConfig.from_mapping({"frame_stack": value})
    with pytest.raises(ValueError, match=r"^frame_stack must be an integer"):
        load_config("ppo", overrides=[f"frame_stack={value}"])


def test_frame_stack_round_trips_through_config_json_and_old_files_load_as_one():
    spec = RunSpec(algo="ppo", mode="shared", scenario="paper", seed=0, config=load_config("ppo", overrides=["frame_stack=4"]))
    back = RunSpec.from_meta(json.loads(json.dumps(spec.to_meta())))
    assert back == spec and back.config.frame_stack == 4
    old = {k: v for k, v in spec.to_meta().items() if k != "frame_stack"}  # a config.json from before the key
    assert RunSpec.from_meta(old).config.frame_stack == 1


def test_frame_stack_orders_and_resets_as_sb3_does():
    """FrameStack against SB3's StackedObservations: random frames, random episode ends (SB3 zeroes
    the stack and puts the new episode's first frame last); a partial push leaves the other rows."""
    rows, dim, n = 5, 3, 4
    rng = np.random.default_rng(0)
    space = spaces.Box(-np.inf, np.inf, (dim,), np.float32)
    sb3 = StackedObservations(rows, n, space)
    ours = FrameStack(rows, dim, n)
    x = rng.normal(size=(rows, dim)).astype(np.float32)
    np.testing.assert_array_equal(ours.push(x), sb3.reset(x))
    for k in range(12):
        x = rng.normal(size=(rows, dim)).astype(np.float32)
        dones = rng.random(rows) < 0.3
        infos = [{"terminal_observation": np.zeros(dim, np.float32)} if d else {} for d in dones]
        want, _ = sb3.update(x, dones, infos)
        ours.reset(dones)
        got = ours.push(x)
        np.testing.assert_array_equal(got, want)
        assert got.dtype == np.float32
    np.testing.assert_array_equal(got[0, -dim:], x[0])  # newest last
    before = ours.buf.copy()
    rows_mask = np.array([True, False, True, False, False])
    after = ours.push(np.ones((rows, dim), np.float32), rows_mask)
    np.testing.assert_array_equal(after[~rows_mask], before[~rows_mask])
    np.testing.assert_array_equal(after[rows_mask, :-dim], before[rows_mask, dim:])


class _RawVecEnv(SharedFormationVecEnv):
    """The shared vector env, keeping the raw observation its features came from (the step's, the
    reset formations' replaced by their first one): what a policy outside SB3 would observe."""

    def _backend_reset(self, index, reset_raw=None, reset_mask=None):
        raw = super()._backend_reset(index, reset_raw, reset_mask)
        if index is None:
            self.raw_seen = raw.copy()
        else:
            self.raw_seen[index] = raw[index]
        return raw

    def _backend_step(self, a):
        out = super()._backend_step(a)
        self.raw_seen = out["raw"].copy()
        return out


def test_training_with_a_frame_stack_and_sb3policy_replicates_it(tmp_path):
    import fftenv

    out, res = _train(tmp_path, "stack3", 3)
    meta = json.load(open(os.path.join(out, "config.json")))
    assert meta["frame_stack"] == 3
    rows = json.load(open(os.path.join(out, "evaluations.json")))  # the periodic evaluation acted on stacks
    assert len(rows) >= 2 and all(np.isfinite(r["final_formation_error"]) for r in rows)
    env = fftenv.parallel_env(**KW)
    pol = SB3Policy(out, env=env)
    frame = SharedFormationVecEnv(n_formations=1, env_kwargs=KW).observation_space.shape[0]
    assert pol.obs_dim == 3 * frame
    obs, infos = env.reset(seed=0)
    for _ in range(4):
        acts = pol.act(obs, infos)
        assert all(np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1) for a in acts.values())
        obs, _, _, _, infos = env.step(acts)

    # side by side on the same seed and actions: SB3's VecFrameStack + VecNormalize over the vector env,
    # and SB3Policy fed the raw observations; two formations, the first episodes ending at different steps
    B = 2
    kw = {**KW, "max_cycles": 7}
    core = _RawVecEnv(n_formations=B, env_kwargs=kw, seed=3, desync=True)
    venv = VecNormalize(VecFrameStack(core, n_stack=3), training=False, norm_reward=False)
    load_norm_stats(os.path.join(out, "vecnormalize.json"), 3 * frame).apply_to(venv)
    pol = SB3Policy(out, config=core.cfg)
    fed = []
    predict = pol.model.predict
    pol.model.predict = lambda x, deterministic=True: (fed.append(np.array(x)), predict(x, deterministic))[1]
    obs_v = venv.reset()
    pol.reset()
    n_done = 0
    for k in range(16):
        u = pol.act_batch(core.raw_seen)
        np.testing.assert_array_equal(fed[-1], obs_v)
        obs_v, _, dones, infos = venv.step(u.reshape(B * core.N, 2))
        done = dones.reshape(B, core.N)[:, 0]
        n_done += int(done.sum())
        for i in np.flatnonzero(dones):  # the bootstrap's terminal observation is the stack that ends the episode
            assert infos[i]["terminal_observation"].shape == (3 * frame,)
        pol.reset(index=done)
    assert n_done >= 3  # the comparison crossed episode ends (the desynchronised first ones among them)


def test_a_residual_run_with_a_frame_stack_acts_and_holds(tmp_path):
    import fftenv

    out, _ = _train(tmp_path, "res2", 2, mode="central", residual=True, eval_freq=0)
    pol = SB3Policy(out, env=fftenv.parallel_env(control_dt=0.01, physics_dt=0.01, max_cycles=40))
    assert pol.residual and pol.hold == 5 and pol.frame_stack == 2 and pol.obs_dim == 2 * pol.frame_dim
    env = fftenv.parallel_env(control_dt=0.01, physics_dt=0.01, max_cycles=40)
    obs, infos = env.reset(seed=1)
    stacks = []
    for _ in range(11):
        acts = pol.act(obs, infos)
        stacks.append(pol.last_input.copy())
        assert all(np.all(np.abs(a) <= 1) for a in acts.values())
        obs, _, _, _, infos = env.step(acts)
    # the stack advances at the policy's decisions only (every 5 env steps): the first decision's frame
    # is the second decision's older one
    d = pol.frame_dim
    np.testing.assert_array_equal(stacks[0][:, :d], 0.0)
    np.testing.assert_array_equal(stacks[5][:, :d], stacks[0][:, d:])
    np.testing.assert_array_equal(stacks[10][:, :d], stacks[5][:, d:])


def test_a_warm_start_may_add_frames_but_not_drop_them(tmp_path):
    out, _ = _train(tmp_path, "one", 1, timesteps=256, eval_freq=0)
    two, _ = _train(tmp_path, "two", 2, timesteps=256, eval_freq=0, extra=[f"init_from={out}"])
    with pytest.raises(ValueError, match=re.escape("its frame_stack is 2, this run's 1")):
        _train(tmp_path, "back", 1, timesteps=256, eval_freq=0, extra=[f"init_from={two}"])


def test_a_resumed_run_keeps_its_frame_stack(tmp_path):
    out, res = _train(tmp_path, "resume3", 3, timesteps=512, eval_freq=0)
    res2 = train(out=out, resume=True, timesteps=1024, progress=False, verbose=0)
    assert res2["timing"]["timesteps"] >= 1024 > res["timing"]["timesteps"]
    assert load_norm_stats(os.path.join(out, "vecnormalize.json")).mean.shape == (3 * SB3Policy(out).frame_dim,)


def test_the_benchmark_declares_a_stacked_entry_s_memory(tmp_path):
    from baselines.bench.entries import default_information

    for k in (1, 3):
        run = tmp_path / f"run_{k}"
        run.mkdir()
        meta = {"algo": "ppo", "mode": "shared", "scenario": "paper", "env_kwargs": {}}
        (run / "config.json").write_text(json.dumps({**meta, **({"frame_stack": k} if k > 1 else {})}))
        info = default_information(f"sb3:{run}")
        assert ("last 3 feature vectors stacked" in info["observation"]) is (k == 3)
        assert "stacked" not in info["observation"] or k > 1
