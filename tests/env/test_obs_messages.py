"""``obs_messages``: each neighbour slot's ``nbr{k}_v`` is the in-neighbour's measured forward speed,
delivered over the env's links like its pose (delay, losses keeping the last value, switching graphs)."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

with warnings.catch_warnings():  # pettingzoo.test imports a deprecated classic env at import time
    warnings.simplefilter("ignore")
    from pettingzoo.test import parallel_api_test

import fftenv
from fftenv.config import make_config
from fftenv.gym_env import PathFormationGymEnv
from fftenv.observations import layout, reslot_index
from fftenv.simulator import FormationSim
from fftenv_helpers import FAST, strict_warnings


def _sim(B=2, seed=0, **kw):
    sim = FormationSim(make_config("paper", obs_messages=True, **kw), B)
    sim.reset(np.random.default_rng(seed))
    return sim


def _messages(sim, obs):
    """``(B, N, K)`` the ``nbr{k}_v`` fields of ``obs``."""
    L = sim.obs_builder.L
    return np.stack([obs[..., L[f"nbr{k}_v"].start] for k in range(sim.obs_builder.K)], axis=-1)


def _roll(sim, steps, seed=1):
    """Random torques for ``steps`` steps: the true speeds ``(steps + 1, B, N)`` (the start's first) and
    the message fields ``(steps + 1, B, N, K)``, with the links' ``delivered`` of each step."""
    rng = np.random.default_rng(seed)
    v, msg, ok = [sim.s[..., 3].copy()], [_messages(sim, sim.observe())], [None]
    for _ in range(steps):
        r = sim.step(rng.uniform(-1, 1, (sim.B, sim.N, 2)))
        v.append(sim.s[..., 3].copy())
        msg.append(_messages(sim, r.obs))
        ok.append(np.array(sim.links()["delivered"]))
    return np.array(v), np.array(msg), ok


def _sender_speeds(sim, v):
    """``(..., B, N, K)``: the speeds ``v (..., B, N)`` of each slot's sender, 0 in empty slots."""
    return v[..., sim._nbr] * sim.obs_builder.nbr_mask


def test_ideal_links_give_the_neighbours_speed():
    sim = _sim(graph="tree", neighbour_slots=3)
    v, msg, _ = _roll(sim, 20)
    assert np.abs(v[-1]).min() > 0.1  # the robots move: a zero field would not pass
    np.testing.assert_array_equal(msg, _sender_speeds(sim, v))


def test_empty_slots_and_a_robot_without_in_neighbours_hold_zeros():
    sim = _sim(neighbour_slots=3)  # the chain: robot 1 hears no robot, the others one
    _, msg, _ = _roll(sim, 10)
    assert np.all(msg[:, :, 0, :] == 0.0)
    assert np.all(msg[:, :, 1:, 1:] == 0.0)
    assert np.all(msg[1:, :, 1:, 0] != 0.0)


def test_comm_delay_gives_the_speed_d_steps_earlier():
    d = 3
    sim = _sim(comm={"delay": d})
    v, msg, _ = _roll(sim, 15)
    want = _sender_speeds(sim, v)
    np.testing.assert_array_equal(msg[d:], want[:-d])
    np.testing.assert_array_equal(msg[:d], np.broadcast_to(want[0], msg[:d].shape))  # the start's, held
    assert not np.array_equal(msg[d:], want[d:])


def test_a_lost_packet_keeps_the_last_received_speed():
    sim = _sim(comm={"dropout": 0.5})
    v, msg, ok = _roll(sim, 30)
    want = _sender_speeds(sim, v)
    mask = sim.obs_builder.nbr_mask > 0
    n_lost = 0
    for t in range(1, len(msg)):
        fresh, lost = ok[t] & mask, ~ok[t] & mask
        np.testing.assert_array_equal(msg[t][fresh], want[t][fresh])
        np.testing.assert_array_equal(msg[t][lost], msg[t - 1][lost])
        n_lost += lost.sum()
    assert n_lost > 20


def test_the_speed_is_sent_as_measured_at_the_sensors_delay():
    sim = _sim(sensing={"delay": 2, "noise": [0.01, 0.01]})
    v, msg, _ = _roll(sim, 12)
    want = _sender_speeds(sim, v)
    np.testing.assert_array_equal(msg[2:], want[:-2])


def test_an_inactive_edge_of_a_switching_graph_is_an_empty_slot():
    sim = _sim(graph="tree", comm={"topologies": ["tree", "chain"], "switch_period": 0.1})
    v, msg, _ = _roll(sim, 12)
    obs = sim.observe()
    L = sim.obs_builder.L
    for k in range(sim.obs_builder.K):
        np.testing.assert_array_equal(msg[-1][..., k] != 0, obs[..., L[f"nbr{k}_mask"].start] > 0)


def test_the_option_only_appends_fields():
    kw = dict(sensing={"noise": [0.02, 0.01], "bias": [0.01, 0.01]}, comm={"dropout": 0.3, "delay": 1}, obs_mode="full")
    on = _sim(**kw)
    off = FormationSim(make_config("paper", **kw), 2)
    off.reset(np.random.default_rng(0))
    rng = np.random.default_rng(1)
    for _ in range(20):
        u = rng.uniform(-1, 1, (2, 4, 2))
        a, b = on.step(u), off.step(u)
        D = b.obs.shape[-1]
        assert a.obs.shape[-1] == D + on.obs_builder.K
        np.testing.assert_array_equal(a.obs[..., :D], b.obs)
        np.testing.assert_array_equal(a.rewards, b.rewards)
    assert make_config("paper").obs_messages is False
    assert "obs_messages" not in make_config("paper").to_kwargs()
    cfg = make_config("paper", obs_messages=True)
    assert make_config("paper", **{k: v for k, v in cfg.to_kwargs().items() if k != "name"}).obs_messages is True


@pytest.mark.parametrize("bad", ["yes", 1, None, [True]])
def test_bad_values_are_refused_naming_the_keyword(bad):
    with pytest.raises(ValueError, match="obs_messages must be true or false"):
        make_config("paper", obs_messages=bad)


def test_the_layout_and_the_space_put_the_fields_last():
    env = fftenv.parallel_env(obs_messages=True, neighbour_slots=2, obs_mode="full")
    L = env.obs_layout
    D = env.observation_space("robot_1").shape[0]
    assert [L[f"nbr{k}_v"] for k in range(2)] == [slice(D - 2, D - 1), slice(D - 1, D)]
    plain = layout(2, "full")
    assert all(L[name] == sl for name, sl in plain.items())


def test_pettingzoo_and_gymnasium_api_checkers_pass_with_the_option():
    kw = dict(FAST, obs_messages=True, comm={"delay": 1, "dropout": 0.2}, init_pose_noise=(0.2, 0.05))
    with strict_warnings():
        parallel_api_test(fftenv.parallel_env(**kw, max_cycles=25), num_cycles=30)
        check_env(PathFormationGymEnv(**kw, max_cycles=20), skip_render_check=True)


def test_reslot_copies_every_field_by_name_and_zero_fills_the_extra_slots():
    k_env, k_train = 3, 2
    src, dst, d_train = reslot_index(k_env, k_train, "full", 0, True)
    a, b = layout(k_env, "full", 0, True), layout(k_train, "full", 0, True)
    obs = np.arange(max(s.stop for s in a.values()), dtype=float)
    out = np.zeros(d_train)
    out[dst] = obs[src]
    for name, sl in b.items():
        np.testing.assert_array_equal(out[sl], obs[a[name]])
    small = np.arange(1.0, d_train + 1.0)  # no zero entry: a zero-filled field is one the copy left out
    src, dst, d = reslot_index(k_train, k_env, "full", 0, True)
    out = np.zeros(d)
    out[dst] = small[src]
    assert np.all(out[a["nbr2_v"]] == 0) and np.all(out[a["nbr2_rel_pos"]] == 0)
    for name, sl in b.items():
        np.testing.assert_array_equal(out[a[name]], small[sl])


def test_the_body_features_carry_each_slots_speed():
    from baselines.rl.features import FeatureBuilder

    cfg = make_config("paper", obs_messages=True, neighbour_slots=2)
    sim = FormationSim(cfg, 1)
    sim.reset(np.random.default_rng(0))
    obs = sim.step(np.full((1, 4, 2), 0.5)).obs
    fb = FeatureBuilder(cfg, 1)
    f = fb(obs, np.zeros((1, 4, 2)))
    assert fb.dim == 23 + 11 * 2 == f.shape[-1]
    for k in range(2):
        np.testing.assert_array_equal(f[..., fb.layout[f"nbr{k}_v"]], obs[..., sim.obs_builder.L[f"nbr{k}_v"]].astype(np.float32))
    assert FeatureBuilder(make_config("paper", neighbour_slots=2), 1).dim == 23 + 10 * 2


def test_the_benchmark_says_whether_an_sb3_entry_had_the_message_fields(tmp_path):
    from baselines.bench.entries import default_information

    for on in (True, False):
        run = tmp_path / f"run_{on}"
        run.mkdir()
        kw = {"obs_messages": True} if on else {}
        (run / "config.json").write_text(json.dumps({"algo": "ppo", "mode": "shared", "scenario": "paper",
                                                     "env_kwargs": kw}))
        info = default_information(f"sb3:{run}")
        assert ("with the message fields" in info["observation"]) is on
        assert ("without the message fields" in info["observation"]) is not on


def test_the_controller_acts_the_same_with_the_option_on():
    from baselines.control.controller import PaperController

    acts = []
    for on in (False, True):
        env = fftenv.parallel_env(obs_messages=on, max_cycles=40, comm={"delay": 2, "dropout": 0.2},
                                  sensing={"noise": [0.01, 0.01]})
        ctrl = PaperController("fftESO", config=env.config, env=env)
        obs, infos = env.reset(seed=1)
        run = []
        for _ in range(40):
            a = ctrl.act(obs, infos)
            run.append(np.stack([a[ag] for ag in env.possible_agents]))
            obs, _, _, _, infos = env.step(a)
        acts.append(np.array(run))
    np.testing.assert_array_equal(acts[0], acts[1])
