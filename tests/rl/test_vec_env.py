"""The SB3 vector envs of baselines.rl.vec_env: VecEnv contract, slot layout, autoreset, and that
time-limit truncation bootstraps while fault termination does not."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import fftenv  # noqa: E402
from baselines.rl.vec_env import CentralFormationVecEnv, FeatureBuilder, SharedFormationVecEnv  # noqa: E402

FAST = dict(control_dt=0.05, physics_dt=0.01)


def _venv(B=2, features="body", **kw):
    env_kwargs = {**FAST, "max_cycles": kw.pop("max_cycles", 6), **kw.pop("env_kwargs", {})}
    return SharedFormationVecEnv(n_formations=B, env_kwargs=env_kwargs, features=features, seed=0,
                                 desync=kw.pop("desync", False), **kw)


def _actions(venv, k):
    rng = np.random.default_rng(k)
    return rng.uniform(-0.3, 0.3, (venv.num_envs,) + venv.action_space.shape).astype(np.float32)


def test_contract_shapes_dtypes():
    v = _venv(B=3)
    assert v.num_envs == 3 * 4
    assert v.observation_space.shape == (v.features.dim,) and v.action_space.shape == (2,)
    obs = v.reset()
    assert obs.shape == (v.num_envs, v.features.dim) and obs.dtype == np.float32
    assert np.all(np.isfinite(obs))
    v.step_async(_actions(v, 0))
    obs, rew, done, infos = v.step_wait()
    assert obs.shape == (v.num_envs, v.features.dim) and obs.dtype == np.float32
    assert rew.shape == (v.num_envs,) and rew.dtype == np.float32
    assert done.shape == (v.num_envs,) and done.dtype == bool and not done.any()
    assert isinstance(infos, list) and len(infos) == v.num_envs
    assert all(isinstance(i, dict) and i["TimeLimit.truncated"] is False for i in infos)
    assert all(np.isfinite(rew)) and np.all(rew <= 0)


def test_attr_methods_seed():
    v = _venv(B=2, env_kwargs={"init_pose_noise": (0.3, 0.1)})
    assert v.get_attr("formation") == [0, 0, 0, 0, 1, 1, 1, 1]
    assert v.get_attr("robot") == [0, 1, 2, 3] * 2
    assert v.get_attr("agent", indices=[5]) == ["robot_2"]
    assert v.get_attr("render_mode") == [None] * v.num_envs
    assert v.has_attr("formation") and not v.has_attr("no_such_attribute")
    v.set_attr("tag", "x", indices=[1, 2])
    assert v.get_attr("tag", indices=[1, 2]) == ["x", "x"]
    v.reset()
    states = v.env_method("state", indices=[0, 5])
    assert states[0].shape == (5,) and np.allclose(states[1], v.sim.s[1, 1])
    assert v.env_is_wrapped(object) == [False] * v.num_envs
    seeds = v.seed(123)
    assert seeds == [123 + k for k in range(v.num_envs)]
    o1 = v.reset()
    v.seed(123)
    o2 = v.reset()
    v.seed(124)
    o3 = v.reset()
    np.testing.assert_array_equal(o1, o2)
    assert not np.array_equal(o1, o3)


def test_slots_match_parallel_env():
    """slot b * N + i is robot i of formation b; rewards and raw observations are the parallel env's."""
    v = _venv(B=2, features="raw", max_cycles=5)
    par = fftenv.parallel_env(**FAST, max_cycles=5)
    obs_v = v.reset()
    obs_p, _ = par.reset(seed=0)
    N, D = 4, par.observation_space("robot_1").shape[0]
    for b in range(2):
        for i, a in enumerate(par.possible_agents):
            np.testing.assert_allclose(obs_v[b * N + i, :D], obs_p[a], rtol=1e-6)
    for k in range(3):
        act = _actions(v, k)
        obs_v, rew_v, done, _ = v.step(act)
        obs_p, rew_p, *_ = par.step({a: act[i] for i, a in enumerate(par.possible_agents)})
        for i, a in enumerate(par.possible_agents):
            np.testing.assert_allclose(obs_v[i, :D], obs_p[a], rtol=1e-5, atol=1e-6)
            assert rew_v[i] == pytest.approx(rew_p[a], rel=1e-5)
            np.testing.assert_allclose(obs_v[i, D:], act[i], rtol=1e-6)  # last action


def test_truncation_autoreset_and_terminal_observation():
    v = _venv(B=2, max_cycles=4)
    first = v.reset()
    for k in range(3):
        _, _, done, infos = v.step(_actions(v, k))
        assert not done.any() and not any("terminal_observation" in i for i in infos)
    obs, _, done, infos = v.step(_actions(v, 3))
    assert done.all()
    for i in infos:
        assert i["TimeLimit.truncated"] is True
        assert i["terminal_observation"].shape == (v.features.dim,)
        assert i["termination_reason"] == ""
        assert set(i["episode_reward_terms"]) >= {"formation", "path_speed"}
    # the returned observation is the first of the next episode (no noise: the same start)
    np.testing.assert_allclose(obs, first, rtol=1e-6, atol=1e-6)
    assert not np.allclose(infos[0]["terminal_observation"], obs[0])
    assert np.all(v.sim.steps == 0)


def test_fault_termination_is_not_truncation():
    v = _venv(B=2, max_cycles=50, env_kwargs={"arena_radius": 2.0})  # robot 4 starts ~5 m from its slot
    v.reset()
    _, _, done, infos = v.step(np.zeros((v.num_envs, 2), np.float32))
    assert done.all()
    assert all(i["TimeLimit.truncated"] is False for i in infos)
    assert all(i["termination_reason"] == "left_arena" for i in infos)
    assert all("terminal_observation" in i for i in infos)


def test_desync_spreads_first_episode():
    v = SharedFormationVecEnv(n_formations=6, env_kwargs={**FAST, "max_cycles": 40}, seed=1, desync=True)
    v.reset()
    ends = {}
    for k in range(40):
        _, _, done, infos = v.step(np.zeros((v.num_envs, 2), np.float32))
        for b in range(6):
            if done[b * 4] and b not in ends:
                ends[b] = k + 1
                assert infos[b * 4]["TimeLimit.truncated"] is True
    assert ends[0] == 40 and len(set(ends.values())) > 1 and min(ends.values()) >= 10


def test_body_features_estimate_velocity():
    """The finite-difference features track the true body-frame velocity."""
    v = _venv(B=1, max_cycles=40, features="body")
    fb = v.features
    v.reset()
    for k in range(10):
        obs, *_ = v.step(np.full((4, 2), 0.2, np.float32))
    L = fb.layout
    vel = np.concatenate((obs[:, L["vel"]], obs[:, L["omega"]]), axis=1)
    s = v.sim.s[0]
    # a difference over one control step lags the true velocity by about half a step
    assert np.allclose(vel[:, 0], s[:, 3], atol=0.2 * np.abs(s[:, 3]).max() + 0.05)
    assert np.allclose(vel[:, 2], s[:, 4], atol=0.2 * np.abs(s[:, 4]).max() + 0.05)
    assert np.all(np.abs(vel[:, 1]) < 0.2 * np.abs(s[:, 3]) + 0.05)


def test_target_velocity_feature():
    """target_vel is the own slot's velocity for robot 1 and the neighbour's for the others."""
    v = _venv(B=1, max_cycles=40, env_kwargs={"control_dt": 0.01, "physics_dt": 0.001})
    L = v.features.layout
    v.reset()
    for k in range(20):
        obs, *_ = v.step(np.full((4, 2), 0.1, np.float32))
    s = v.sim.s[0]
    th = s[:, 2]
    rot = lambda u, t: np.array([np.cos(t) * u[0] + np.sin(t) * u[1], -np.sin(t) * u[0] + np.cos(t) * u[1]])  # noqa: E731
    for i in (1, 2, 3):  # chain: robot i follows robot i - 1
        j = i - 1
        vj = s[j, 3] * np.array([np.cos(th[j]), np.sin(th[j])])
        np.testing.assert_allclose(obs[i, L["target_vel"]], rot(vj, th[i]), atol=0.05 + 0.05 * abs(s[j, 3]))
    cfg = v.cfg
    phi, om = v.sim.lead[0]
    v_slot = cfg.path.tangent(np.array([phi]))[0] * (cfg.leader.v_s - om)
    np.testing.assert_allclose(obs[0, L["target_vel"]], rot(v_slot, th[0]), atol=0.05)


def test_feature_builder_history_reset():
    cfg = fftenv.make_config("paper")
    fb = FeatureBuilder(cfg, 2, "body")
    raw = np.random.default_rng(0).normal(size=(2, 4, fb.D))
    raw[..., 3], raw[..., 4] = np.cos(raw[..., 2]), np.sin(raw[..., 2])
    f0 = fb(raw, np.zeros((2, 4, 2)))
    assert f0.shape == (2, 4, fb.dim)
    assert fb.dim == 23 + 10 * fb.K
    diff = slice(fb.layout["vel"].start, fb.layout["target_vel"].stop)
    assert np.all(f0[..., diff] == 0)  # no history: differences are 0
    f1 = fb(raw + 0.1, np.zeros((2, 4, 2)))
    assert np.any(f1[..., fb.layout["vel"]] != 0)
    fb.reset(np.array([True, False]))
    f2 = fb(raw + 0.2, np.zeros((2, 4, 2)))
    assert np.all(f2[0, :, diff] == 0) and np.any(f2[1, :, fb.layout["vel"]] != 0)


def test_object_features_are_the_nearest_objects_in_the_body_frame():
    """With object slots the features end with each slot's mask, centre - p_i rotated by -theta_i,
    clearance and radius, and the layout without objects is their prefix (a warm start's zero inputs)."""
    cfg = fftenv.make_config("paper", obstacles={"type": "list", "obstacles": [[3.0, 0.5, 0.3], [6.0, -1.0, 0.4]]},
                             object_slots=3)
    fb = FeatureBuilder(cfg, 1, "body")
    plain = FeatureBuilder(fftenv.make_config("paper"), 1, "body")
    assert fb.dim == 23 + 10 * fb.K + 5 * 3 and list(fb.layout)[:len(plain.layout)] == list(plain.layout)
    env = fftenv.parallel_env(scenario="paper", obstacles={"type": "list", "obstacles": [[3.0, 0.5, 0.3],
                                                                                        [6.0, -1.0, 0.4]]},
                              object_slots=3)
    obs, _ = env.reset(seed=0)
    raw = np.stack([obs[a] for a in env.agents])[None].astype(float)
    f = fb(raw, np.zeros((1, 4, 2)))[0]
    L = fb.L
    for i in range(4):
        th = raw[0, i, L["theta"]][0]
        for k in range(3):
            rel = raw[0, i, L[f"obj{k}_rel_pos"]]
            body = [np.cos(th) * rel[0] + np.sin(th) * rel[1], -np.sin(th) * rel[0] + np.cos(th) * rel[1]]
            np.testing.assert_allclose(f[i, fb.layout[f"obj{k}_rel_pos"]], body, rtol=1e-6, atol=1e-6)
            for n in ("mask", "clearance", "radius"):
                np.testing.assert_allclose(f[i, fb.layout[f"obj{k}_{n}"]], raw[0, i, L[f"obj{k}_{n}"]], rtol=1e-6)


def test_sigma_feature_estimates_the_disturbance():
    """accel minus the nominal torque response is about the true lumped disturbance (5)-(6)."""
    v = _venv(B=1, max_cycles=60, env_kwargs={"control_dt": 0.01, "physics_dt": 0.001})
    v.reset()
    rng = np.random.default_rng(0)
    err = []
    for k in range(30):
        obs, *_ = v.step(rng.uniform(-0.2, 0.2, (4, 2)).astype(np.float32))
        if k > 3:
            sig = obs[:, v.features.layout["sigma"]]
            true = v.sim.lumped_disturbance()[0]
            err.append(np.abs(sig - true).max() / (np.abs(true).max() + 1.0))
    assert np.median(err) < 0.25


def test_central_mode_matches_gym_env():
    """Central slots are formations of fftenv/PathFormation-v1; reward is the robots' mean."""
    import gymnasium as gym

    v = CentralFormationVecEnv(n_formations=2, env_kwargs={**FAST, "max_cycles": 3}, features="raw", seed=0,
                               desync=False)
    sh = _venv(B=2, features="raw", max_cycles=3)
    g = gym.make("fftenv/PathFormation-v1", **FAST, max_cycles=3)
    assert v.num_envs == 2 and v.action_space.shape == (8,)
    assert v.observation_space.shape == (4 * sh.features.dim,)
    obs_c, obs_s = v.reset(), sh.reset()
    og, _ = g.reset(seed=0)
    D = 22
    np.testing.assert_allclose(obs_c[0].reshape(4, -1)[:, :D].reshape(-1), og, rtol=1e-6)
    for k in range(3):
        act = _actions(sh, k)
        obs_c, rew_c, done_c, inf_c = v.step(act.reshape(2, 8))
        obs_s, rew_s, done_s, inf_s = sh.step(act)
        og, rg, tg, trg, _ = g.step(act[:4].reshape(-1))
        assert rew_c[0] == pytest.approx(rg, rel=1e-5)
        np.testing.assert_allclose(rew_c, rew_s.reshape(2, 4).mean(axis=1), rtol=1e-5)
    assert done_c.all() and all(i["TimeLimit.truncated"] for i in inf_c)
    assert inf_c[0]["terminal_observation"].shape == (4 * sh.features.dim,)
    np.testing.assert_allclose(inf_c[0]["terminal_observation"], inf_s[0]["terminal_observation"].tolist()
                               + sum((inf_s[i]["terminal_observation"].tolist() for i in (1, 2, 3)), []), rtol=1e-5)


def test_residual_mode_adds_controller():
    v = _venv(B=2, residual=True, residual_scale=0.5, max_cycles=5)
    v.reset()
    ctrl = v._ctrl_action.copy()
    assert ctrl.shape == (2, 4, 2) and np.any(ctrl != 0)
    v.step(np.zeros((8, 2), np.float32))
    np.testing.assert_allclose(v.sim.tau[0] / np.asarray(v.cfg.tau_max), ctrl[0], atol=1e-9)
    ctrl = v._ctrl_action.copy()
    v.step(np.ones((8, 2), np.float32))
    np.testing.assert_allclose(v.sim.tau / np.asarray(v.cfg.tau_max), np.clip(ctrl + 0.5, -1, 1), atol=1e-9)


def test_vecnormalize_and_monitor_wrappers():
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

    v = VecNormalize(VecMonitor(_venv(B=2, max_cycles=3)))
    v.reset()
    for k in range(3):
        obs, rew, done, infos = v.step(_actions(v, k))
    assert done.all() and "episode" in infos[0]
    assert np.all(np.abs(infos[0]["terminal_observation"]) <= v.clip_obs)


def _rollout_rewards(venv, n_steps):
    """PPO.collect_rollouts on ``venv``; returns the buffer rewards, the env rewards and infos."""
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback

    rec = {"rew": [], "infos": []}

    class Rec(BaseCallback):
        def _on_step(self):
            rec["rew"].append(np.array(self.locals["rewards"], copy=True))
            rec["infos"].append(self.locals["infos"])
            return True

    model = PPO("MlpPolicy", venv, n_steps=n_steps, batch_size=n_steps * venv.num_envs, gamma=0.9, seed=0,
                device="cpu", policy_kwargs={"net_arch": [16]})
    cb = Rec()
    model._setup_learn(n_steps * venv.num_envs, cb)
    cb.init_callback(model)
    model.collect_rollouts(model.env, cb, model.rollout_buffer, n_steps)
    return model, model.rollout_buffer.rewards.copy(), np.array(rec["rew"]), rec["infos"]


def test_truncation_bootstraps_in_ppo():
    """SB3 adds gamma * V(terminal_observation) to the reward of a time-limit step, and nothing
    at other steps."""
    import torch as th

    v = _venv(B=1, max_cycles=3)
    model, buf, env_rew, infos = _rollout_rewards(v, 4)
    assert infos[2][0]["TimeLimit.truncated"]
    for k in range(4):
        if k == 2:
            term = np.stack([i["terminal_observation"] for i in infos[2]])
            with th.no_grad():
                val = model.policy.predict_values(th.as_tensor(term)).numpy()[:, 0]
            np.testing.assert_allclose(buf[k], env_rew[k] + 0.9 * val, rtol=1e-5, atol=1e-6)
            assert np.all(np.abs(0.9 * val) > 0)
        else:
            np.testing.assert_allclose(buf[k], env_rew[k], rtol=1e-6)


def test_fault_termination_does_not_bootstrap_in_ppo():
    v = _venv(B=1, max_cycles=50, env_kwargs={"arena_radius": 2.0})
    _, buf, env_rew, infos = _rollout_rewards(v, 2)
    assert not infos[0][0]["TimeLimit.truncated"] and "terminal_observation" in infos[0][0]
    np.testing.assert_allclose(buf, env_rew, rtol=1e-6)


def test_replay_buffer_marks_timeouts():
    """Off-policy: the replay buffer stores the terminal observation as next_obs and a
    time-limit end as a timeout (done is ignored in the TD target)."""
    from stable_baselines3 import SAC

    v = _venv(B=1, max_cycles=3)
    model = SAC("MlpPolicy", v, learning_starts=100, buffer_size=100, seed=0, device="cpu",
                policy_kwargs={"net_arch": [16]})
    model.learn(12)
    rb = model.replay_buffer
    assert rb.pos == 3
    assert np.all(rb.dones[2] == 1) and np.all(rb.timeouts[2] == 1)
    assert np.all(rb.dones[:2] == 0)
    # next_obs of the last step is the terminal observation, not the reset one
    assert not np.allclose(rb.next_observations[2], rb.observations[0])


def test_a_mixture_steps_its_parts_as_they_step_alone():
    from baselines.rl.vec_env import MixtureVecEnv

    def parts():
        return [_venv(B=2), _venv(B=1, env_kwargs={"n_robots": 6, "neighbour_slots": 1})]

    alone, mix = parts(), MixtureVecEnv(parts())
    assert mix.num_envs == 2 * 4 + 1 * 6 and mix.observation_space == alone[0].observation_space
    assert np.array_equal(mix.reset(), np.concatenate([p.reset() for p in alone]))
    for k in range(8):  # past the 6-step episodes: every part autoresets on its own
        a = _actions(mix, k)
        mix.step_async(a)
        got = mix.step_wait()
        want = []
        for p, lo, hi in zip(alone, mix.bounds[:-1], mix.bounds[1:]):
            p.step_async(a[lo:hi])
            want.append(p.step_wait())
        for j in range(3):
            assert np.array_equal(got[j], np.concatenate([w[j] for w in want]))
        assert [i.get("TimeLimit.truncated") for i in got[3]] == [i.get("TimeLimit.truncated") for w in want for i in w[3]]
    assert mix.get_attr("B", [0, 9]) == [2, 1]
    scaled, alone = MixtureVecEnv(parts(), reward_scales=[1.0, 2.5]), parts()
    scaled.reset(), [p.reset() for p in alone]
    scaled.step_async(_actions(scaled, 0))
    rew = scaled.step_wait()[1]
    for p, lo, hi, c in zip(alone, scaled.bounds[:-1], scaled.bounds[1:], (1.0, 2.5)):
        p.step_async(_actions(scaled, 0)[lo:hi])
        assert np.array_equal(rew[lo:hi], p.step_wait()[1] * np.float32(c))
    with pytest.raises(ValueError, match="one number > 0 per part"):
        MixtureVecEnv(parts(), reward_scales=[1.0, 0.0])
    with pytest.raises(ValueError, match="same features and neighbour_slots"):
        MixtureVecEnv([_venv(B=1), _venv(B=1, env_kwargs={"neighbour_slots": 2})])
