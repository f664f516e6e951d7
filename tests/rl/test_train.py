"""Smoke runs of baselines.rl.train (a few thousand timesteps each, CI time) and the run folder:
checkpoints, resume, corrupt checkpoints, VecNormalize beside the model, the policy wrapper.
The README's real run is opt-in: ``pytest -m slow`` (or ``make train-ppo``)."""

from __future__ import annotations

import dataclasses
import json
import os
import re

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines.rl.train import CheckpointError, load_config, main, train  # noqa: E402

pytestmark = pytest.mark.train

#: short episodes (2.5 s at 50 ms) so evaluation is quick; tiny networks
FAST_SET = ["env_kwargs.control_dt=0.05", "env_kwargs.physics_dt=0.01", "env_kwargs.max_cycles=50"]
SMALL = {
    "ppo": ["algo_kwargs.n_steps=64", "algo_kwargs.batch_size=256", "algo_kwargs.n_epochs=2",
            "algo_kwargs.policy_kwargs.net_arch=[32, 32]"],
    "sac": ["algo_kwargs.learning_starts=256", "algo_kwargs.gradient_steps=1", "algo_kwargs.batch_size=64",
            "algo_kwargs.policy_kwargs.net_arch=[32, 32]", "algo_kwargs.buffer_size=5000"],
    "td3": ["algo_kwargs.learning_starts=256", "algo_kwargs.gradient_steps=1", "algo_kwargs.batch_size=64",
            "algo_kwargs.policy_kwargs.net_arch=[32, 32]", "algo_kwargs.buffer_size=5000"],
}


def _train(tmp_path, algo, name=None, timesteps=2000, **kw):
    out = str(tmp_path / (name or algo))
    res = train(algo=algo, timesteps=timesteps, out=out, overrides=FAST_SET + SMALL[algo] + kw.pop("extra", []),
                n_formations=kw.pop("n_formations", 2), eval_freq=kw.pop("eval_freq", 1000), eval_episodes=1,
                checkpoint_freq=kw.pop("checkpoint_freq", 1000), progress=False, verbose=0, **kw)
    return out, res


def _check_run_dir(out, algo):
    for f in ("model.zip", "vecnormalize.pkl", "vecnormalize.json", "config.json", "evaluations.csv", "evaluations.json",
              "timing.json", "checkpoints/latest.json"):
        assert os.path.exists(os.path.join(out, f)), f
    assert os.listdir(os.path.join(out, "tb"))
    meta = json.load(open(os.path.join(out, "config.json")))
    assert meta["algo"] == algo and meta["scenario"] == "paper" and "env_kwargs" in meta and "seed" in meta
    timing = json.load(open(os.path.join(out, "timing.json")))
    assert 0 < timing["env_share"] < 1 and timing["env_s"] > 0
    _check_timing(timing)
    rows = json.load(open(os.path.join(out, "evaluations.json")))
    assert rows[0]["timesteps"] == 0 and len(rows) >= 2
    assert all(np.isfinite(r["final_formation_error"]) for r in rows)
    assert not any(f.endswith(".tmp") or ".tmp" in f for f in os.listdir(os.path.join(out, "checkpoints")))


def _check_timing(t):
    """The timing report is sane: a share in (0, 1], a rate no faster than the work allows."""
    assert 0 <= t["training_s"] <= t["wall_learn_s"]
    if t["timesteps_per_s"] is not None:
        assert 0 < t["env_share_excluding_eval"] <= 1
        assert t["timesteps_this_run"] / t["wall_learn_s"] <= t["timesteps_per_s"] < 1e6
        assert t["timesteps_per_s"] == pytest.approx(t["timesteps_this_run"] / t["training_s"])


def test_timing_counts_only_the_checkpoints_inside_the_learn_window():
    from baselines.rl.trainer import timing_report as _timing, timing_text as _timing_text
    from baselines.rl.vec_env import Timers

    class Model:
        num_timesteps = 1000

    timers = Timers()
    timers.add("evaluation", 0.7)
    timers.add("checkpoint", 0.5)  # 0.2 s during learning, 0.3 s for the final one after it
    t = _timing(Model(), timers, start=0, learn_s=1.0, wall_total=2.0, env_s=0.05, threads=1, ckpt_in_learn_s=0.2)
    assert t["training_s"] == pytest.approx(0.1) and t["timesteps_per_s"] == pytest.approx(1e4)
    assert t["env_share_excluding_eval"] == pytest.approx(0.5)
    _check_timing(t)
    # a run whose learn window is all evaluation: nothing to time, said so
    t = _timing(Model(), timers, start=0, learn_s=0.9, wall_total=2.0, env_s=0.05, threads=1, ckpt_in_learn_s=0.2)
    assert t["timesteps_per_s"] is None and t["env_share_excluding_eval"] is None
    assert "too short to time" in _timing_text(t)


@pytest.mark.parametrize("algo", ["ppo", "sac", "td3"])
def test_smoke_shared(tmp_path, algo):
    out, res = _train(tmp_path, algo)
    _check_run_dir(out, algo)
    assert res["timing"]["timesteps"] >= 2000


def test_smoke_central(tmp_path):
    out, res = _train(tmp_path, "ppo", name="central", mode="central", timesteps=1000,
                      extra=["algo_kwargs.n_steps=128", "algo_kwargs.batch_size=128"])
    _check_run_dir(out, "ppo")
    assert json.load(open(os.path.join(out, "config.json")))["mode"] == "central"


def test_smoke_residual_and_policy_wrapper(tmp_path):
    import fftenv
    from baselines.rl.policies import SB3Policy

    out, _ = _train(tmp_path, "ppo", name="res", residual=True, timesteps=1000, eval_freq=0)
    assert json.load(open(os.path.join(out, "config.json")))["residual"] is True
    # the policy object acts on the parallel env; at 1 kHz it holds its correction for 50 steps
    env = fftenv.parallel_env(control_dt=0.01, physics_dt=0.01, max_cycles=120)
    pol = SB3Policy(out, env=env)
    assert pol.hold == 5 and pol.residual
    obs, infos = env.reset(seed=0)
    pol.reset(seed=0)
    held = []
    for _ in range(10):
        acts = pol.act(obs, infos)
        held.append(pol._a.copy())
        obs, _, _, _, infos = env.step(acts)
        assert all(np.all(np.abs(a) <= 1) for a in acts.values())
    assert all(np.array_equal(held[k], held[0]) for k in range(5))
    assert all(np.array_equal(held[k], held[5]) for k in range(5, 10))


def test_policy_features_match_training(tmp_path):
    """SB3Policy on the parallel env computes the features the vector env fed to the model."""
    import fftenv
    from baselines.rl.policies import SB3Policy
    from baselines.rl.vec_env import SharedFormationVecEnv

    out, _ = _train(tmp_path, "ppo", name="feat", timesteps=512, eval_freq=0, n_formations=1,
                    extra=["algo_kwargs.n_steps=128", "algo_kwargs.batch_size=128"])
    kw = {"control_dt": 0.05, "physics_dt": 0.01, "max_cycles": 50}
    env = fftenv.parallel_env(**kw)
    pol = SB3Policy(out, env=env)
    venv = SharedFormationVecEnv(n_formations=1, env_kwargs=kw, seed=0, desync=False)
    obs_v = venv.reset()
    obs, infos = env.reset(seed=0)
    for k in range(8):
        acts = pol.act(obs, infos)
        np.testing.assert_allclose(pol.last_features[0], obs_v, rtol=1e-4, atol=1e-4)
        a = np.stack([acts[ag] for ag in env.possible_agents])
        obs_v, *_ = venv.step(a)
        obs, _, _, _, infos = env.step(acts)


def test_resume_continues_and_bad_checkpoints_fail(tmp_path):
    out, res = _train(tmp_path, "ppo", name="resume", timesteps=1024, eval_freq=512, checkpoint_freq=512)
    n0 = res["timing"]["timesteps"]
    rows0 = json.load(open(os.path.join(out, "evaluations.json")))
    res2 = train(out=out, resume=True, timesteps=2048, progress=False, verbose=0)
    assert res2["timing"]["timesteps"] >= 2048 > n0
    rows = json.load(open(os.path.join(out, "evaluations.json")))
    assert rows[:len(rows0)] == rows0 and rows[-1]["timesteps"] >= 2048
    latest = json.load(open(os.path.join(out, "checkpoints", "latest.json")))
    assert latest["timesteps"] == res2["timing"]["timesteps"]
    # a corrupt checkpoint: clear error
    with open(os.path.join(out, "checkpoints", latest["model"]), "wb") as fh:
        fh.write(b"not a zip file")
    with pytest.raises(CheckpointError, match="corrupt"):
        train(out=out, resume=True, timesteps=4096, progress=False, verbose=0)
    # a missing checkpoint file, and a missing manifest
    os.remove(os.path.join(out, "checkpoints", latest["model"]))
    with pytest.raises(CheckpointError, match="missing"):
        train(out=out, resume=True, timesteps=4096, progress=False, verbose=0)
    os.remove(os.path.join(out, "checkpoints", "latest.json"))
    with pytest.raises(CheckpointError, match="no checkpoint"):
        train(out=out, resume=True, timesteps=4096, progress=False, verbose=0)
    assert main(["--resume", "--out", out, "--no-progress"]) == 2


def test_config_files_and_overrides():
    from baselines.rl.config import DEFAULT_N_FORMATIONS, TrainConfig
    from baselines.rl.residual import RESIDUAL_SCALE

    for algo in ("ppo", "sac", "td3"):
        cfg = load_config(algo)
        assert cfg.algo_kwargs["gamma"] == 0.99 and cfg.features == "body"
        assert cfg.normalize.obs and "init_pose_noise" in cfg.env_kwargs
        assert cfg.residual_scale == RESIDUAL_SCALE == TrainConfig().residual_scale  # no config file sets it
    assert load_config("sac").n_formations == DEFAULT_N_FORMATIONS == TrainConfig().n_formations
    assert load_config("ppo").n_formations == 32  # ppo.yaml's own
    cfg = load_config("ppo", mode="central", overrides=["algo_kwargs.learning_rate=1e-4", "n_formations=3"])
    assert cfg.algo_kwargs["learning_rate"] == 1e-4 and cfg.n_formations == 3
    assert cfg.algo_kwargs["n_steps"] == 512  # the central section
    # typed values: 1e5 is an integral number of timesteps, a flag must be a bool
    assert load_config("ppo", overrides=["eval.freq=1e5"]).eval.freq == 100_000
    with pytest.raises(ValueError):
        load_config("a2c")
    with pytest.raises(ValueError):
        load_config("ppo", overrides=["no_equals_sign"])


@pytest.mark.parametrize("override, named", [
    ("eval.freqq=10", "unknown config key 'eval.freqq'"),
    ("n_formation=4", "unknown config key 'n_formation'"),
    ("curriculum=[{until: 10, env_kwarg: {}}]", "unknown config key 'curriculum[0].env_kwarg'"),
    ("normalize.obs=yes please", "normalize.obs must be true or false"),
    ("checkpoint.freq=-1", "checkpoint.freq must be an integer >= 0"),
    ("residual_scale=0", "residual_scale must be a number > 0"),
    ("curriculum=[{until: 20}, {until: 10}]", "increasing 'until'"),
    ("curriculum=[{until: 10, learning_rate: -1}]", "learning_rate must be a number > 0"),
    ("mixture=[{env_kwargs: {}}]", "mixture[0].scenario is missing"),
    ("mixture=[{scenario: paper, n_formation: 2}]", "unknown config key 'mixture[0].n_formation'"),
    ("mixture=[{scenario: paper, n_formations: 0}]", "mixture[0].n_formations must be an integer >= 1"),
    ("mixture={scenario: paper}", "mixture must be a list of parts"),
])
def test_bad_config_entries_name_their_key_path(override, named):
    with pytest.raises(ValueError, match=re.escape(named)):
        load_config("ppo", overrides=[override])


def test_curriculum_switches_stages(tmp_path):
    from baselines.rl.config import RunSpec, curriculum_stages

    out, res = _train(tmp_path, "ppo", name="cur", timesteps=1536, eval_freq=0, checkpoint_freq=0,
                      extra=["curriculum=[{until: 512, env_kwargs: {leader: fixed, disturbance: none}}, "
                             "{until: 1024, env_kwargs: {leader: fixed}}]"])
    cfg = RunSpec.from_meta(json.load(open(os.path.join(out, "config.json")))).config
    st = curriculum_stages(cfg)
    assert [u for u, _ in st] == [512, 1024, 1536]
    assert st[0][1]["disturbance"] == "none" and "leader" not in st[2][1]
    assert res["timing"]["timesteps"] >= 1536
    assert curriculum_stages(dataclasses.replace(cfg, timesteps=700)) == [(512, st[0][1]), (700, st[1][1])]
    assert curriculum_stages(dataclasses.replace(cfg, timesteps=300)) == [(300, st[0][1])]
    with pytest.raises(ValueError, match="may not change"):
        load_config("ppo", overrides=["curriculum=[{until: 10, env_kwargs: {control_dt: 0.01}}]"])


def test_wall_time_of_the_curve_grows_over_stages_and_resumes(tmp_path):
    """evaluations.json's wall_s is the run's clock: it does not restart at a curriculum stage, and
    a resume continues from the wall time stored with the checkpoint."""
    out, _ = _train(tmp_path, "ppo", name="wall", timesteps=1024, eval_freq=256, checkpoint_freq=256,
                    extra=["curriculum=[{until: 512, env_kwargs: {leader: fixed}}]"])
    rows = json.load(open(os.path.join(out, "evaluations.json")))
    assert any(r["timesteps"] > 512 for r in rows) and any(0 < r["timesteps"] <= 512 for r in rows)
    walls = [r["wall_s"] for r in rows]
    assert walls == sorted(walls) and walls[0] > 0
    latest = json.load(open(os.path.join(out, "checkpoints", "latest.json")))
    train(out=out, resume=True, timesteps=1536, progress=False, verbose=0)
    rows2 = json.load(open(os.path.join(out, "evaluations.json")))
    walls2 = [r["wall_s"] for r in rows2]
    assert rows2[:len(rows)] == rows and len(rows2) > len(rows)
    assert walls2 == sorted(walls2) and walls2[len(rows)] > latest["wall_s"]


def test_trainer_lifecycle_step_by_step(tmp_path):
    """The Trainer's steps one by one, as train() runs them: the config.json it writes is the spec's."""
    from baselines.rl.config import RunSpec
    from baselines.rl.run_folder import RunFolder
    from baselines.rl.trainer import Trainer

    cfg = load_config("ppo", overrides=FAST_SET + SMALL["ppo"] + ["curriculum=[]"],
                      settings={"timesteps": 512, "n_formations": 2, "eval": {"freq": 0, "episodes": 1}})
    spec = RunSpec(algo="ppo", mode="shared", scenario="paper", seed=5, config=cfg)
    assert spec.config.checkpoint.replay_buffer is False  # PPO keeps no replay buffer
    out = str(tmp_path / "t")
    os.makedirs(out)
    trainer = Trainer(spec, RunFolder(out), progress=False, verbose=0)
    trainer.setup()
    assert trainer.state.start == 0 and [u for u, _ in trainer.state.stages] == [512]
    assert json.load(open(os.path.join(out, "config.json"))) == spec.to_meta()
    trainer.learn()
    assert trainer.state.done and trainer.model.num_timesteps >= 512
    res = trainer.save()
    trainer.close()
    assert res["status"] == "trained" and res["timing"]["timesteps"] == trainer.model.num_timesteps
    assert json.load(open(os.path.join(out, "checkpoints", "latest.json")))["timesteps"] == res["timing"]["timesteps"]
    assert RunSpec.from_meta(json.load(open(os.path.join(out, "config.json")))) == spec


@pytest.mark.slow
def test_ppo_readme_run(tmp_path):
    """The README's measured run, shortened: PPO (shared) for 300k timesteps must beat its
    untrained start by a wide margin (the full run is ``make train-ppo``)."""
    out = str(tmp_path / "ppo")
    res = train(algo="ppo", timesteps=300_000, out=out, eval_freq=100_000, progress=False, verbose=0)
    rows = json.load(open(os.path.join(out, "evaluations.json")))
    assert rows[-1]["return"] > rows[0]["return"]
    assert res["timing"]["env_share_excluding_eval"] < 0.5


def _residual_trainer(tmp_path, init: str, name: str):
    """A residual PPO run set up but trained for 0 steps: its Trainer (model built, config.json written)."""
    from baselines.rl.config import RunSpec
    from baselines.rl.run_folder import RunFolder
    from baselines.rl.trainer import Trainer

    cfg = load_config("ppo", overrides=FAST_SET + SMALL["ppo"] + ["curriculum=[]", f"residual_init={init}"],
                      settings={"timesteps": 512, "n_formations": 2, "residual": True, "eval": {"freq": 0, "episodes": 1}})
    out = str(tmp_path / name)
    os.makedirs(out)
    trainer = Trainer(RunSpec(algo="ppo", mode="shared", scenario="paper", seed=3, config=cfg), RunFolder(out),
                      progress=False, verbose=0)
    trainer.setup()
    return trainer, out


def _residual_and_controller_actions(trainer, out, steps=6):
    import fftenv
    from baselines.control.controller import PaperController
    from baselines.rl.policies import SB3Policy

    kw = {"control_dt": 0.05, "physics_dt": 0.01, "max_cycles": 50}
    env = fftenv.parallel_env(**kw)
    pol = SB3Policy(out, env=env, model=trainer.model, vecnorm=trainer.model.get_vec_normalize_env())
    ctrl = PaperController("fftESO", gains="auto", config=env.config)
    obs, infos = env.reset(seed=0)
    got, want = [], []
    for _ in range(steps):
        a, b = pol.act(obs, infos), ctrl.act(obs, infos)
        got.append(np.stack([a[ag] for ag in env.possible_agents]))
        want.append(np.stack([b[ag] for ag in env.possible_agents]).astype(np.float32))
        obs, _, _, _, infos = env.step(b)
    return np.array(got), np.array(want)


def test_a_zero_initialised_residual_acts_exactly_as_the_controller(tmp_path):
    trainer, out = _residual_trainer(tmp_path, "zero", "zero")
    meta = json.load(open(os.path.join(out, "config.json")))
    assert meta["residual_init"] == "zero" and meta["residual"] is True
    x = np.random.default_rng(0).standard_normal((5, trainer.model.observation_space.shape[0])).astype(np.float32)
    assert np.all(trainer.model.predict(x, deterministic=True)[0] == 0.0)
    got, want = _residual_and_controller_actions(trainer, out)
    assert np.abs(want).max() > 0.05  # the controller acts
    np.testing.assert_array_equal(got, want)
    trainer.close()
    # SB3's initialization puts the mean elsewhere: the equality above is the option's doing
    trainer, out = _residual_trainer(tmp_path, "default", "default")
    got, want = _residual_and_controller_actions(trainer, out, steps=2)
    assert not np.array_equal(got, want)
    trainer.close()


def test_residual_init_round_trips_through_config_json_and_bad_values_are_refused():
    from baselines.rl.config import RunSpec, TrainConfig

    cfg = load_config("ppo", overrides=["residual_init=zero"], settings={"residual": True})
    spec = RunSpec(algo="ppo", mode="shared", scenario="paper", seed=0, config=cfg)
    back = RunSpec.from_meta(json.loads(json.dumps(spec.to_meta())))
    assert back == spec and back.config.residual_init == "zero"
    assert TrainConfig.from_mapping({}).residual_init == "default"  # an older config.json
    with pytest.raises(ValueError, match=re.escape("residual_init must be one of ('default', 'zero'), got 'half'")):
        load_config("ppo", overrides=["residual_init=half"], settings={"residual": True})
    with pytest.raises(ValueError, match="residual_init: 'zero' needs residual: true"):
        load_config("ppo", overrides=["residual_init=zero"])


def test_the_residual_recipe_is_ppo_yaml_with_a_zero_start_a_smaller_scale_and_two_slots():
    from baselines.rl.config import CONFIG_DIR

    rec = load_config("ppo", os.path.join(CONFIG_DIR, "ppo_residual.yaml")).to_dict()
    base = load_config("ppo").to_dict()
    assert (rec["residual"], rec["residual_init"], rec["residual_scale"]) == (True, "zero", 0.1)
    assert rec["env_kwargs"].pop("neighbour_slots") == 2 and "neighbour_slots" not in base["env_kwargs"]
    for k in ("residual", "residual_init", "residual_scale"):
        rec.pop(k), base.pop(k)
    assert rec == base
    central = load_config("ppo", os.path.join(CONFIG_DIR, "ppo_residual.yaml"), "central").algo_kwargs
    assert (central["n_steps"], central["batch_size"]) == (512, 2048)  # ppo.yaml's central section


def test_a_mixture_trains_its_parts_side_by_side_and_records_them(tmp_path):
    part = {"scenario": "figure_eight", "env_kwargs": {"n_robots": 3}, "n_formations": 2, "task": "mine", "reward_scale": 2.0}
    out, res = _train(tmp_path, "ppo", name="mix", timesteps=1000,
                      extra=["algo_kwargs.n_steps=64", "algo_kwargs.batch_size=64", "mixture=" + json.dumps([part])])
    _check_run_dir(out, "ppo")
    cfg = json.load(open(os.path.join(out, "config.json")))
    assert cfg["mixture"] == [part]
    with pytest.raises(ValueError, match="mixture: needs mode 'shared'"):
        _train(tmp_path, "ppo", name="mix_central", mode="central", timesteps=500,
               extra=["mixture=" + json.dumps([part])])
