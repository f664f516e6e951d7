"""The PettingZoo env: the official test batteries in strict mode, a multi-step seed test over
whole episodes, space identity, episode end, clipping counts, pickling, rendering and
``record_episode``."""

from __future__ import annotations

import copy
import pickle
import warnings

import numpy as np
import pettingzoo
import pytest
from gymnasium.utils.env_checker import data_equivalence

with warnings.catch_warnings():  # pettingzoo.test imports a deprecated classic env at import time
    warnings.simplefilter("ignore", DeprecationWarning)
    from pettingzoo.test import api_test, max_cycles_test, parallel_api_test, parallel_seed_test, render_test, seed_test

import fftenv
from fftenv_helpers import FAST, assert_outputs_equal, run_episode, strict_warnings, zero_policy

RANDOM = dict(FAST, disturbance="random", init_pose_noise=(0.3, 0.1))


# ----------------------------------------------------------------------------- batteries


@pytest.mark.parametrize("kwargs", [
    dict(FAST, max_cycles=25),
    dict(FAST, max_cycles=15, n_robots=3, graph="complete", obs_mode="full", action_mode="velocity"),
    dict(FAST, max_cycles=15, tau_max=None, disturbance="none", n_robots=1),
], ids=["paper", "complete-full-velocity", "raw-torque-N1"])
def test_parallel_api_test(kwargs):
    with strict_warnings():
        parallel_api_test(fftenv.parallel_env(**kwargs), num_cycles=30)


def test_aec_api_test():
    with strict_warnings():
        api_test(fftenv.env(**FAST, max_cycles=10), num_cycles=12)


def test_max_cycles_test():
    with strict_warnings():
        max_cycles_test(fftenv.path_formation_v1)


def test_render_test():
    with strict_warnings():
        render_test(lambda render_mode=None: fftenv.env(render_mode=render_mode, **FAST, max_cycles=10))


def test_pettingzoo_seed_tests():
    with strict_warnings():
        parallel_seed_test(lambda: fftenv.parallel_env(**RANDOM, max_cycles=10), num_cycles=10)
        seed_test(lambda: fftenv.env(**RANDOM, max_cycles=5), num_cycles=5)


def test_pettingzoo_registry():
    par = pettingzoo.make("parallel", "fftenv/PathFormation-v1", max_cycles=5, **FAST)
    assert isinstance(par, fftenv.parallel_env().__class__) and par.config.max_cycles == 5
    aec = pettingzoo.make("aec", "fftenv/PathFormation-v1", max_cycles=5, **FAST)
    assert isinstance(aec, pettingzoo.AECEnv)
    aec.reset(seed=0)
    assert aec.agent_selection == "robot_1"


# ----------------------------------------------------------------------------- seeding


def test_same_seed_same_episode_bit_for_bit():
    """PettingZoo's parallel_seed_test compares one step; this compares every step of a full
    episode, with random disturbances, noisy starts and random actions."""
    kw = dict(RANDOM, max_cycles=30)
    a = run_episode(fftenv.parallel_env(**kw), seed=7)
    b = run_episode(fftenv.parallel_env(**kw), seed=7)
    assert len(a) == 31  # the whole episode ran: reset + 30 steps
    assert all(b[-1][3].values())  # truncated at max_cycles
    assert_outputs_equal(a, b)


def test_reset_seed_after_history_replays_the_episode():
    env = fftenv.parallel_env(**RANDOM, max_cycles=20)
    first = run_episode(env, seed=3)
    run_episode(env, seed=11, max_steps=7)  # some other history, ended mid-episode
    env.reset()
    env.step({a: np.ones(2) for a in env.agents})
    assert_outputs_equal(first, run_episode(env, seed=3))


def test_different_seeds_differ_and_unseeded_reset_continues_the_stream():
    env = fftenv.parallel_env(**RANDOM, max_cycles=5)
    o1, _ = env.reset(seed=1)
    o2, _ = env.reset(seed=2)
    o1b, _ = env.reset(seed=1)
    o1c, _ = env.reset()  # no seed: the next draw of the same stream, not a repeat
    assert data_equivalence(o1, o1b, exact=True)
    assert not data_equivalence(o1, o2)
    assert not data_equivalence(o1, o1c)


def test_deterministic_scenario_ignores_the_seed():
    """The paper scenario has nothing random: every seed gives the same start."""
    env = fftenv.parallel_env(**FAST, max_cycles=5)
    assert data_equivalence(env.reset(seed=1)[0], env.reset(seed=99)[0], exact=True)


# ----------------------------------------------------------------------------- spaces


def test_spaces_are_the_same_object_every_call(par_env):
    for agent in par_env.possible_agents:
        o, a = par_env.observation_space(agent), par_env.action_space(agent)
        par_env.reset(seed=0)
        par_env.step({ag: np.zeros(2) for ag in par_env.agents})
        assert par_env.observation_space(agent) is o
        assert par_env.action_space(agent) is a
    assert par_env.observation_space("robot_1").dtype == np.float32
    assert par_env.action_space("robot_1").shape == (2,)


def test_observation_layout_matches_space():
    env = fftenv.parallel_env(**FAST, graph="complete", obs_mode="full")
    dim = env.observation_space("robot_1").shape[0]
    assert dim == 15 + 7 * 3 + 2
    assert max(s.stop for s in env.obs_layout.values()) == dim
    obs, infos = env.reset(seed=0)
    o, info = obs["robot_2"], infos["robot_2"]
    L = env.obs_layout
    np.testing.assert_allclose(o[L["x"]][0], info["state"][0], rtol=1e-6)
    np.testing.assert_allclose(o[L["e_p"]], info["e_p"], rtol=1e-6, atol=1e-6)
    assert o[L["hears_leader"]][0] == 0.0 and obs["robot_1"][L["hears_leader"]][0] == 1.0
    np.testing.assert_array_equal(o[L["leader_slot"]], 0.0)  # robot 2 does not hear the leader
    assert o[L["nbr0_mask"]][0] == 1.0  # robot 2's first in-neighbour is robot 1
    np.testing.assert_allclose(o[L["nbr0_rel_pos"]], infos["robot_1"]["state"][:2] - info["state"][:2], rtol=1e-6)
    np.testing.assert_allclose(o[L["v"]], info["state"][3], atol=1e-7)


def test_observations_are_in_their_spaces_over_an_episode():
    env = fftenv.parallel_env(**RANDOM, max_cycles=20, n_robots=5, graph="tree")
    for obs, *_ in run_episode(env, seed=0):
        for a, o in obs.items():
            assert env.observation_space(a).contains(o), a


# ----------------------------------------------------------------------------- episode end


def test_truncation_at_max_cycles(par_env):
    out = run_episode(par_env, seed=0, policy=lambda env, obs, k: zero_policy(obs))
    assert len(out) == 21
    for obs, rew, term, trunc, infos in out[1:-1]:
        assert not any(term.values()) and not any(trunc.values())
    _, rew, term, trunc, infos = out[-1]
    assert all(trunc.values()) and not any(term.values())
    assert all(i["termination_code"] == 0 for i in infos.values())
    assert par_env.termination_reason is None
    assert infos["robot_1"]["t"] == pytest.approx(20 * 0.05)
    assert par_env.agents == []
    with pytest.raises(RuntimeError, match="call reset"):
        par_env.step({})


def test_step_before_reset_raises():
    with pytest.raises(RuntimeError, match="call reset"):
        fftenv.parallel_env(**FAST).step({"robot_1": np.zeros(2)})


@pytest.mark.parametrize("kwargs, reason", [
    (dict(arena_radius=2.0), "left_arena"),  # robot 4 starts about 3.5 m from its slot
    (dict(max_speed=0.05), "speed_limit"),
])
def test_termination_reasons(kwargs, reason):
    env = fftenv.parallel_env(**FAST, max_cycles=20, **kwargs)
    env.reset(seed=0)
    obs, rew, term, trunc, infos = env.step({a: np.ones(2) for a in env.agents})
    assert all(term.values()) and not any(trunc.values())
    assert {int(i["termination_code"]) for i in infos.values()} == {fftenv.TerminationCode[reason.upper()]}
    assert env.termination_reason == reason == fftenv.termination_reason(infos["robot_1"]["termination_code"])
    assert all(r <= -env.config.reward_weights.failure for r in rew.values())
    assert all(i["reward_failure"] == 1.0 for i in infos.values())
    assert env.agents == []
    assert all(np.all(np.isfinite(o)) for o in obs.values())


def test_clipped_actions_are_counted():
    env = fftenv.parallel_env(**FAST, max_cycles=10)
    env.reset(seed=0)
    acts = {"robot_1": np.array([2.0, 0.0]), "robot_2": np.array([0.5, -1.0]),
            "robot_3": np.array([0.0, -1.5]), "robot_4": np.array([1.0, 1.0])}
    for k in range(1, 4):
        _, _, _, _, infos = env.step(acts)
        assert [infos[a]["n_clipped"] for a in env.possible_agents] == [k, 0, k, 0]
        np.testing.assert_allclose(infos["robot_1"]["tau"], [200.0, 0.0])  # clipped to tau_max
        np.testing.assert_allclose(infos["robot_3"]["tau"], [0.0, -100.0])
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.zeros(2) for a in env.agents})
    assert all(i["n_clipped"] == 0 for i in infos.values())  # reset clears the count


def test_raw_torques_are_not_clipped():
    env = fftenv.parallel_env(**FAST, tau_max=None)
    assert np.isinf(env.action_space("robot_1").high).all()
    env.reset(seed=0)
    _, _, _, _, infos = env.step({a: np.array([500.0, -300.0]) for a in env.agents})
    assert all(i["n_clipped"] == 0 for i in infos.values())
    np.testing.assert_allclose(infos["robot_2"]["tau"], [500.0, -300.0])


def test_infos_and_reward_terms(par_env):
    obs, infos = par_env.reset(seed=0)
    keys = {"t", "state", "disturbance", "sigma", "tau", "e_p", "slot_error", "phi", "omega_s",
            "n_clipped", "reward_formation", "reward_slot", "reward_path_speed", "reward_along_speed",
            "reward_effort", "reward_failure", "termination_code"}
    assert set(infos["robot_1"]) == keys
    _, rew, _, _, infos = par_env.step({a: np.full(2, 0.5) for a in par_env.agents})
    w = par_env.config.reward_weights
    for a, info in infos.items():
        c = {k[7:]: v for k, v in info.items() if k.startswith("reward_")}
        expect = -0.05 * (w.formation * c["formation"] + w.slot * c["slot"] + w.path_speed * c["path_speed"]
                          + w.along_speed * c["along_speed"] + w.effort * c["effort"])
        assert rew[a] == pytest.approx(expect, rel=1e-12)
        assert c["formation"] == pytest.approx(np.linalg.norm(info["e_p"]))
        assert c["effort"] == pytest.approx(0.5)  # (0.5 tau_max / tau_max)^2 summed over 2 channels
        np.testing.assert_allclose(info["sigma"], info["disturbance"] / [0.365, 0.3941])


def test_returned_arrays_are_not_reused(par_env):
    obs0, infos0 = par_env.reset(seed=0)
    keep = {a: o.copy() for a, o in obs0.items()}
    state = infos0["robot_1"]["state"].copy()
    par_env.step({a: np.ones(2) for a in par_env.agents})
    assert data_equivalence(obs0, keep, exact=True)
    np.testing.assert_array_equal(infos0["robot_1"]["state"], state)


# ----------------------------------------------------------------------------- pickling


@pytest.mark.parametrize("copier", [lambda e: pickle.loads(pickle.dumps(e)), copy.deepcopy], ids=["pickle", "deepcopy"])
def test_copy_mid_episode_continues_identically(copier):
    env = fftenv.parallel_env(**RANDOM, max_cycles=12, render_mode="rgb_array")
    env.reset(seed=5)
    for _ in range(4):
        env.step({a: np.full(2, 0.3) for a in env.agents})
    env.render()
    twin = copier(env)
    assert twin is not env and twin.sim is not env.sim
    policy = lambda env, obs, k: {a: np.full(2, -0.2) for a in env.agents}  # noqa: E731
    for k in range(8):
        out1, out2 = env.step(policy(env, None, k)), twin.step(policy(twin, None, k))
        assert data_equivalence(out1, out2, exact=True), f"step {k}"
    assert env.agents == twin.agents == []
    assert twin.render().shape == env.render().shape
    # the copy's RNG is independent: resets without a seed still agree
    assert data_equivalence(env.reset()[0], twin.reset()[0], exact=True)


# ----------------------------------------------------------------------------- rendering


def test_render_rgb_array():
    env = fftenv.parallel_env(**FAST, max_cycles=10, render_mode="rgb_array")
    env.reset(seed=0)
    f0 = env.render()
    assert isinstance(f0, np.ndarray) and f0.dtype == np.uint8 and f0.ndim == 3 and f0.shape[2] == 3
    assert f0.shape == (480, 480, 3)  # 6 in x 80 dpi
    for _ in range(5):
        env.step({a: np.ones(2) for a in env.agents})
    f1 = env.render()
    assert f1.shape == f0.shape and not np.array_equal(f0, f1)  # the picture moves
    assert len(np.unique(f1.reshape(-1, 3), axis=0)) > 10  # not a blank canvas
    env.close()
    env.close()  # closing twice is harmless


def test_render_without_mode_warns_and_returns_none(par_env):
    par_env.reset(seed=0)
    with pytest.warns(UserWarning, match="render_mode"):
        assert par_env.render() is None


def test_human_mode_renders_on_reset_and_step():
    env = fftenv.parallel_env(**FAST, max_cycles=3, render_mode="human")
    env.reset(seed=0)
    assert env._renderer is not None
    assert env.render() is None
    env.close()


# ----------------------------------------------------------------------------- record_episode


def test_record_episode():
    env = fftenv.parallel_env(**FAST, max_cycles=15)
    hist = fftenv.record_episode(env, zero_policy, seed=0)
    T, N = 16, 4
    shapes = {"t": (T,), "phi": (T,), "omega_s": (T,), "reward": (T, N), "state": (T, N, 5), "e_p": (T, N, 2),
              "slot_error": (T, N, 2), "tau": (T, N, 2), "disturbance": (T, N, 2), "sigma": (T, N, 2)}
    assert {k: v.shape for k, v in hist.items() if k != "termination_reason"} == shapes
    assert hist["termination_reason"] is None
    np.testing.assert_allclose(hist["t"], 0.05 * np.arange(T))
    np.testing.assert_array_equal(hist["reward"][0], 0.0)  # row 0 is the reset
    np.testing.assert_array_equal(hist["tau"], 0.0)
    # the same episode stepped by hand gives the same series
    out = run_episode(env, seed=0, policy=lambda env, obs, k: zero_policy(obs))
    np.testing.assert_array_equal(hist["state"][-1], np.stack([out[-1][4][a]["state"] for a in env.possible_agents]))
    np.testing.assert_array_equal(hist["reward"][-1], [out[-1][1][a] for a in env.possible_agents])
    short = fftenv.record_episode(env, zero_policy, seed=0, max_steps=4)
    assert short["t"].shape == (5,)
    failed = fftenv.record_episode(fftenv.parallel_env(**FAST, arena_radius=2.0), zero_policy, seed=0)
    assert failed["termination_reason"] == "left_arena" and failed["t"].shape == (2,)
