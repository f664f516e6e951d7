"""Obstacles and the footprint contact test as env options: the keywords, the draws, the collision
termination and the penalty, the nearest-object slots of the observation, rendering, and the
PettingZoo and Gymnasium checkers on a corridor."""

from __future__ import annotations

import json
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

with warnings.catch_warnings():  # pettingzoo.test imports a deprecated classic env at import time
    warnings.simplefilter("ignore")
    from pettingzoo.test import api_test, parallel_api_test

import fftenv
from fftenv.config import make_config
from fftenv.gym_env import PathFormationGymEnv, PathFormationVectorEnv
from fftenv.observations import layout
from fftenv.obstacles import OBJECT_DIM, nearest_objects
from fftenv.simulator import FormationSim
from fftenv.spaces import observation_space
from fftenv.termination import Termination
from fftenv_helpers import FAST, strict_warnings

# the paper's circle (phi 0..10 in 20 s); gates from phi 0.6 on so that a short episode meets the first
CORRIDOR = {"type": "corridor", "gates": 3, "gap": [4.0, 6.5], "radius": 0.75, "phi": [0.6, 9.5]}
KW = dict(FAST, init_pose=None, init_pose_noise=(0.2, 0.05), obstacles=CORRIDOR)


def _run(cfg, seed, steps, B=1, action=0.0):
    sim = FormationSim(cfg, B)
    sim.reset(np.random.default_rng(seed))
    out = []
    for _ in range(steps):
        res = sim.step(np.full((B, cfg.n_robots, 2), action))
        out.append((sim.s.copy(), res.obs, res.rewards, res.code))
    return sim, out


def test_defaults_without_obstacles_and_with():
    cfg = make_config("paper")
    assert (cfg.obstacles, cfg.contact, cfg.object_slots) == (None, None, 0)
    cfg = make_config("paper", **KW)
    assert cfg.contact.radius == (0.75,) * 4 and cfg.contact.robots and cfg.contact.mode == "fail"  # Table 1's R
    assert cfg.object_slots == 4
    assert make_config("paper", contact={}).object_slots == 4  # robots only


@pytest.mark.parametrize("kw, match", [
    ({"object_slots": 2}, "object_slots=2 needs obstacles or contact"),
    ({"object_slots": -1, "contact": {}}, r"object_slots must be an integer in \[0, 64\]"),
    ({"obstacles": [[0, 0, -1]]}, "obstacles: a non-empty"),
    ({"obstacles": {"type": "corridor", "gates": 2}}, r"obstacles\.(gap|radius|phi): required"),
    ({"contact": {"mode": "bounce"}}, "contact.mode: one of"),
])
def test_bad_values_name_the_parameter_and_rule(kw, match):
    with pytest.raises(ValueError, match=match):
        make_config("paper", **kw)


def test_config_round_trips_through_kwargs_and_dict():
    cfg = make_config("paper", **KW, contact={"radius": 0.5, "mode": "penalty", "penalty": 2.0}, object_slots=3)
    back = make_config(cfg.to_kwargs())
    assert (back.obstacles, back.contact, back.object_slots) == (cfg.obstacles, cfg.contact, cfg.object_slots)
    d = json.loads(json.dumps(cfg.to_dict()))
    assert d["obstacles"]["type"] == "corridor" and d["contact"]["mode"] == "penalty" and d["object_slots"] == 3
    assert "obstacles" not in make_config("paper").to_kwargs()  # nothing new without them


def test_obstacles_leave_the_episode_draws_unchanged():
    """The layout is drawn after every other draw of reset: the states and the observation's first
    entries are those of the same seed without obstacles (contact as a zero penalty, no termination)."""
    base = make_config("paper", **{k: v for k, v in KW.items() if k != "obstacles"})
    obst = make_config("paper", **KW, contact={"mode": "penalty", "penalty": 0.0})
    _, a = _run(base, 3, 6, action=0.3)
    sim, b = _run(obst, 3, 6, action=0.3)
    D = sim.obs_builder.base_dim
    for (s0, o0, r0, _), (s1, o1, r1, _) in zip(a, b):
        np.testing.assert_array_equal(s0, s1)
        np.testing.assert_array_equal(o0, o1[..., :D])
        np.testing.assert_array_equal(r0, r1)
    assert o1.shape[-1] == D + 4 * OBJECT_DIM


def test_the_same_seed_draws_the_same_layout():
    cfg = make_config("paper", **KW)
    sims = [FormationSim(cfg, 2) for _ in range(3)]
    for sim, seed in zip(sims, (5, 5, 6)):
        sim.reset(np.random.default_rng(seed))
    assert sims[0].obstacles.shape == (2, 6, 3)
    np.testing.assert_array_equal(sims[0].obstacles, sims[1].obstacles)
    assert not np.array_equal(sims[0].obstacles, sims[2].obstacles)
    assert not np.array_equal(sims[0].obstacles[0], sims[0].obstacles[1])  # per formation


def test_a_contact_terminates_with_collision_or_costs_the_penalty():
    p0 = make_config("paper", **FAST, init_pose=None).init_pose
    disc = [[p0[0, 0] + 1.6, p0[0, 1], 0.75]]  # robot 1 (R = 0.75) 0.1 m from the disc's surface, heading at it
    fail = make_config("paper", **FAST, init_pose=None, disturbance="none", obstacles=disc)
    sim, out = _run(fail, 0, 40, action=1.0)
    codes = [int(c[0]) for *_, c in out]
    assert Termination.COLLISION in codes and sim.reason[0] == "collision"
    k = codes.index(Termination.COLLISION)
    assert np.hypot(*(out[k][0][0, 0, :2] - disc[0][:2])) < 1.5  # the footprints overlap
    assert np.hypot(*(out[k - 1][0][0, 0, :2] - disc[0][:2])) >= 1.5
    pen = make_config("paper", **FAST, init_pose=None, disturbance="none", obstacles=disc,
                      contact={"mode": "penalty", "penalty": 3.0})
    free = make_config("paper", **FAST, init_pose=None, disturbance="none")
    sim, out_p = _run(pen, 0, 40, action=1.0)
    _, out_f = _run(free, 0, 40, action=1.0)
    assert not sim.terminated[0]
    for (_, _, rp, _), (_, _, rf, _), (s, *_) in zip(out_p, out_f, out_p):
        hit = np.hypot(*(s[0, :, :2] - disc[0][:2]).T) < 1.5
        np.testing.assert_allclose(rp[0], rf[0] - FAST["control_dt"] * 3.0 * hit, rtol=0, atol=1e-12)
    assert any(np.any(rp != rf) for (_, _, rp, _), (_, _, rf, _) in zip(out_p, out_f))


def test_the_object_slots_hold_the_nearest_objects_seen_from_the_measurement():
    cfg = make_config("paper", **KW, sensing={"noise": [0.05, 0.01]})
    sim = FormationSim(cfg, 2)
    sim.reset(np.random.default_rng(1))
    res = sim.step(np.zeros((2, 4, 2)))
    L = layout(cfg.neighbour_slots, cfg.obs_mode, cfg.object_slots)
    got = res.obs[..., L["obj0_mask"].start:L["obj3_radius"].stop].reshape(2, 4, 4, OBJECT_DIM)
    want = np.empty((2, 4, 4, OBJECT_DIM))
    nearest_objects(np.ascontiguousarray(sim.measurement()[..., :2]), sim.obstacles, sim.footprint, True, want)
    np.testing.assert_array_equal(got, want)
    assert not np.array_equal(sim.measurement()[..., :2], sim.s[..., :2])  # measured, not true, positions
    assert np.all(got[..., 0] == 1.0)  # 6 discs and 3 robots: every slot is filled
    assert np.all(np.diff(got[..., 3], axis=-1) >= 0)  # nearest first, by clearance
    space = observation_space(cfg)
    assert space.low[L["obj2_mask"]] == 0 and space.high[L["obj2_mask"]] == 1
    assert all(space.contains(o.astype(np.float32)) for o in res.obs.reshape(-1, res.obs.shape[-1]))


def test_rendering_draws_the_obstacles_and_the_footprints():
    env = fftenv.parallel_env(**KW, max_cycles=3, render_mode="rgb_array")
    env.reset(seed=0)
    with_obst = env.render()
    plain = fftenv.parallel_env(**{k: v for k, v in KW.items() if k != "obstacles"}, max_cycles=3,
                                render_mode="rgb_array")
    plain.reset(seed=0)
    assert with_obst.shape == plain.render().shape and not np.array_equal(with_obst, plain.render())
    ep = fftenv.record_episode(env, lambda o, i: {a: np.zeros(2, np.float32) for a in o}, seed=0)
    np.testing.assert_array_equal(ep["obstacles"], env.sim.obstacles[0])
    assert len(ep.frames(every=2)) == 3  # rows 0, 2 and the last, 3
    env.close()
    plain.close()


def test_parallel_api_test_on_a_corridor():
    with strict_warnings():
        parallel_api_test(fftenv.parallel_env(**KW, max_cycles=25), num_cycles=30)


def test_aec_api_test_on_a_corridor():
    with strict_warnings():
        api_test(fftenv.env(**KW, max_cycles=10), num_cycles=12)


def test_gymnasium_check_env_on_a_corridor():
    with strict_warnings():
        check_env(PathFormationGymEnv(**KW, max_cycles=20), skip_render_check=True)


def test_vector_env_on_a_corridor_resets_collided_formations():
    vec = PathFormationVectorEnv(num_envs=3, **KW, max_cycles=60)
    obs, _ = vec.reset(seed=0)
    assert vec.observation_space.contains(obs)
    seen = set()
    for _ in range(60):
        obs, rew, term, trunc, info = vec.step(np.ones(vec.action_space.shape, np.float32))
        assert vec.observation_space.contains(obs) and np.all(np.isfinite(rew))
        seen.update(int(c) for c in info["termination_code"][:, 0])
        if "final_info" in info:
            seen.update(int(c) for c in info["final_info"]["termination_code"][info["_final_info"], 0])
    assert Termination.COLLISION in seen
    vec.close()
