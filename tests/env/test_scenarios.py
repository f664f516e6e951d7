"""Research scenarios beyond the paper: each imperfection has its effect asserted here, and the
named registry builds, steps and is reproducible (docs/scenarios.md)."""

from __future__ import annotations

import numpy as np
import pytest

import fftenv
from fftenv.config import make_config
from fftenv.scenarios import SCENARIOS
from fftenv.simulator import FormationSim


def _sim(B=1, seed=0, **kw):
    sim = FormationSim(make_config("paper", **kw), B)
    sim.reset(np.random.default_rng(seed))
    return sim


def _zeros(sim):
    return np.zeros((sim.B, sim.N, 2))


# ---------------------------------------------------------------- registry
@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_every_named_scenario_builds_steps_and_is_seeded(name):
    def roll(seed):
        env = fftenv.parallel_env(scenario=name, max_cycles=5)
        obs, _ = env.reset(seed=seed)
        out = [np.stack(list(obs.values()))]
        while env.agents:
            obs, *_ = env.step({a: env.action_space(a).low * 0 + 0.1 for a in env.agents})
            out.append(np.stack(list(obs.values())))
        return np.array(out)

    a, b = roll(3), roll(3)
    np.testing.assert_array_equal(a, b)
    assert np.all(np.isfinite(a))


def test_scenario_files_yaml_and_toml(tmp_path):
    y = tmp_path / "noisy_delay.yaml"
    y.write_text("base: paper\nsensing: {noise: [0.02, 0.01]}\ncomm: {delay: 1, dropout: 0.1}\n")
    t = tmp_path / "big.toml"
    t.write_text('n_robots = 12\ngraph = "random_tree"\nformation = "circle"\n[randomize_robot]\nm = [0.9, 1.1]\n')
    cy, ct = make_config(str(y)), make_config(str(t))
    assert cy.sensing.noise == (0.02, 0.01) and cy.comm.dropout == 0.1 and cy.comm.max_delay == 1
    assert ct.n_robots == 12 and ct.randomize_robot.ranges == (("m", 0.9, 1.1),)
    again = make_config(cy.to_kwargs())  # round trip keeps the imperfections
    assert again.sensing == cy.sensing and again.comm.dropout == cy.comm.dropout


@pytest.mark.parametrize("kw, match", [
    (dict(sensing={"noise": -1}), "sensing.noise"),
    (dict(sensing={"nois": 0.1}), "unknown key"),
    (dict(comm={"dropout": 1.0}), "comm.dropout"),
    (dict(comm={"delay": 1.5}), "comm.delay"),
    (dict(comm={"topologies": ["chain"]}), "switch_period"),
    (dict(actuation={"lag": 0.1}, action_mode="velocity"), "action_mode"),
    (dict(randomize_robot={"m": [1.2, 0.8]}), "randomize_robot.m"),
    (dict(pinned=[5]), "pinned"),
])
def test_bad_imperfection_values_name_the_parameter(kw, match):
    with pytest.raises((ValueError, TypeError), match=match):
        make_config("paper", **kw)


# ---------------------------------------------------------------- sensing
def test_gaussian_noise_on_the_measurement_has_the_configured_std():
    sim = _sim(B=200, sensing={"noise": [0.05, 0.02]})
    errs = []
    for _ in range(5):
        sim.step(_zeros(sim))
        errs.append(sim.measurement() - sim.s[..., :3])
    e = np.concatenate(errs)
    np.testing.assert_allclose(e[..., :2].std(), 0.05, rtol=0.05)
    np.testing.assert_allclose(e[..., 2].std(), 0.02, rtol=0.05)
    obs = sim.observe()  # the observation is built from the measurement
    np.testing.assert_allclose(obs[..., 0:2], sim.measurement()[..., :2])


def test_bias_is_constant_per_robot_over_an_episode():
    sim = _sim(B=4, sensing={"bias": [0.1, 0.05]})
    b0 = sim.measurement() - sim.s[..., :3]
    for _ in range(3):
        sim.step(_zeros(sim))
        np.testing.assert_allclose(sim.measurement() - sim.s[..., :3], b0, atol=1e-12)
    assert np.all(np.abs(b0) > 0) and np.std(b0[..., 0]) > 0.01


def test_quantization_rounds_to_the_quantum():
    sim = _sim(sensing={"quantization": [0.1, 0.05]})
    sim.step(_zeros(sim))
    m = sim.measurement()
    np.testing.assert_allclose(m[..., :2] / 0.1, np.round(m[..., :2] / 0.1), atol=1e-9)
    np.testing.assert_allclose(m[..., 2] / 0.05, np.round(m[..., 2] / 0.05), atol=1e-9)
    assert np.max(np.abs(m - sim.s[..., :3])) <= 0.05 + 1e-12


def test_measurement_delay_returns_the_pose_d_steps_ago():
    sim = _sim(sensing={"delay": 3})
    poses = [sim.s[..., :3].copy()]
    for k in range(6):
        sim.step(np.full((1, 4, 2), 0.5))
        poses.append(sim.s[..., :3].copy())
        np.testing.assert_array_equal(sim.measurement(), poses[max(0, k + 1 - 3)])


def test_baseline_observers_see_the_noisy_measurement():
    from baselines import PaperController

    env = fftenv.parallel_env(scenario="paper_noisy")
    ctrl = PaperController("fftESO", gains="rl", env=env)
    obs, infos = env.reset(seed=0)
    ctrl.act(obs, infos)
    x, y, th = (float(obs["robot_1"][k]) for k in range(3))
    assert x != pytest.approx(infos["robot_1"]["state"][0], abs=1e-6)
    # the observers start from the noisy output: they differ from those of the ideal env
    ideal = fftenv.parallel_env(scenario="paper", init_pose_noise=[0.2, 0.05])
    ref = PaperController("fftESO", gains="rl", env=ideal)
    o2, i2 = ideal.reset(seed=0)
    np.testing.assert_array_equal(i2["robot_1"]["state"], infos["robot_1"]["state"])  # same true start
    ref.act(o2, i2)
    assert ctrl.eso.q_hat[0, 0] != pytest.approx(ref.eso.q_hat[0, 0], abs=1e-6)


# ---------------------------------------------------------------- communication
def test_comm_delay_delays_the_neighbours_poses_in_the_observation():
    sim = _sim(comm={"delay": 2})
    L = fftenv.observations.layout(sim.obs_builder.K, "output")
    hist = [sim.s.copy()]
    for k in range(5):
        sim.step(np.full((1, 4, 2), 0.5))
        hist.append(sim.s.copy())
        obs = sim.observe()
        j_pose = hist[max(0, k + 1 - 2)][0, 0, :2]  # robot 2's in-neighbour is robot 1
        np.testing.assert_allclose(obs[0, 1, L["nbr0_rel_pos"]], j_pose - sim.s[0, 1, :2], atol=1e-12)


def test_dropout_drops_the_configured_share_and_holds_the_last_message():
    sim = _sim(B=100, comm={"dropout": 0.3})
    delivered, prev = [], sim._recv.copy()
    for _ in range(10):
        sim.step(_zeros(sim))
        ok = sim.links()["delivered"] & (sim.obs_builder.nbr_mask > 0)
        delivered.append(ok[:, 1:, 0].mean())
        held = ~sim.links()["delivered"][:, 1:, 0]
        np.testing.assert_array_equal(sim._recv[:, 1:, 0][held], prev[:, 1:, 0][held])
        prev = sim._recv.copy()
    assert abs(np.mean(delivered) - 0.7) < 0.05


def test_switching_topologies_follow_the_schedule_and_must_keep_assumption_1():
    sim = _sim(graph="tree", comm={"topologies": ["tree", "chain"], "switch_period": 0.1})  # 5 steps each
    chain = make_config("paper").graph.adjacency
    tree = make_config("paper", graph="tree").graph.adjacency
    for k in range(12):
        w = sim.links()["weights"][0]
        A = np.zeros((4, 4))
        np.add.at(A, (np.repeat(np.arange(4), w.shape[1]), sim._nbr.ravel()), w.ravel())
        np.testing.assert_array_equal(A > 0, (tree if (k // 5) % 2 == 0 else chain) > 0)
        sim.step(_zeros(sim))
    bad = {"adjacency": np.zeros((4, 4)).tolist(), "pinning": [1, 0, 0, 0]}
    with pytest.raises(ValueError, match="comm.topologies.*Assumption 1"):
        make_config("paper", comm={"topologies": ["chain", bad], "switch_period": 1.0})


def test_leader_heard_by_the_robots_the_scenario_chooses():
    cfg = make_config("paper", pinned=[1, 3])
    np.testing.assert_array_equal(cfg.graph.pinning, [1, 0, 1, 0])
    obs = _sim(pinned=[1, 3]).observe()
    np.testing.assert_array_equal(obs[0, :, 7], [1, 0, 1, 0])  # hears_leader
    with pytest.raises(ValueError, match="Assumption 1"):
        make_config("paper", pinned=[2])  # robot 1 then hears nobody


def test_controller_routes_messages_over_the_envs_links():
    from baselines import PaperController
    from fftenv.messages import LinkMailbox

    env = fftenv.parallel_env(scenario="comm_delay")
    ctrl = PaperController("fftESO", gains="rl", env=env)
    assert isinstance(ctrl.mailbox, LinkMailbox)
    obs, infos = env.reset(seed=0)
    sent = []
    for _ in range(5):
        act = ctrl.act(obs, infos)
        sent.append(ctrl.eso.v_hat[0].copy())
        obs, _, _, _, infos = env.step(act)
    # the 6th message (v_hat after the 5th step) is delivered now; with the scenario's delay of
    # 2 steps robot 2 hears robot 1's 4th message, the estimate published after the 3rd step
    inbox = ctrl.mailbox.deliver({"v_hat": ctrl.eso.v_hat})["v_hat"]
    assert inbox[0, 1, 0] == pytest.approx(sent[-3][0], rel=1e-12)
    assert inbox[0, 1, 0] != pytest.approx(sent[-1][0], rel=1e-6)


# ---------------------------------------------------------------- model mismatch and actuation
def test_domain_randomization_draws_per_robot_parameters_seeded():
    kw = dict(randomize_robot={"m": [0.5, 1.5], "I": [0.5, 1.5]})
    a, b, c = _sim(B=3, seed=1, **kw), _sim(B=3, seed=1, **kw), _sim(B=3, seed=2, **kw)
    np.testing.assert_array_equal(a.p["m"], b.p["m"])
    assert not np.allclose(a.p["m"], c.p["m"])
    assert np.unique(a.p["m"]).size == 12 and np.all((a.p["m"] >= 0.5 * 0.365) & (a.p["m"] <= 1.5 * 0.365))
    # the plant uses them: the same torque accelerates a lighter robot more
    a.step(np.ones((3, 4, 2)))
    acc = a.s[..., 3] / a.cfg.control_dt
    order = np.argsort(a.p["m"].ravel())
    assert acc.ravel()[order[0]] > acc.ravel()[order[-1]]


def test_actuator_rate_limit_and_lag():
    dt = 0.02
    sim = _sim(actuation={"rate_limit": [100.0, 50.0]})
    sim.step(np.ones((1, 4, 2)))  # a step to full torque (200, 100) is limited to rate * dt
    np.testing.assert_allclose(sim.tau[0], np.tile([100.0 * dt, 50.0 * dt], (4, 1)))
    sim = _sim(actuation={"lag": 0.1})
    sim.step(np.ones((1, 4, 2)))
    alpha = 1.0 - np.exp(-dt / 0.1)
    np.testing.assert_allclose(sim.tau[0], np.tile([200.0 * alpha, 100.0 * alpha], (4, 1)))
    sim.step(np.ones((1, 4, 2)))
    np.testing.assert_allclose(sim.tau[0, 0, 0], 200.0 * (1 - (1 - alpha) ** 2))


# ---------------------------------------------------------------- scale
def test_large_teams_with_generated_shapes_and_random_spanning_trees():
    for n in (16, 64):
        cfg = make_config("paper", n_robots=n, graph="random_tree", formation="circle", seed_graph=n)
        assert cfg.graph.n_edges == n  # a spanning tree plus the leader's edge
        assert len(np.unique(np.round(cfg.formation, 9), axis=0)) == n
    env = fftenv.parallel_env(scenario="team_64", max_cycles=3)
    env.reset(seed=0)
    assert len(env.agents) == 64


# ---------------------------------------------------------------- robustness sweep
def test_sweep_script_smoke(tmp_path):
    import json

    from baselines.studies import sweep

    sweep.main(["--out", str(tmp_path), "--axes", "dropout", "--levels", "0,0.5", "--seeds", "1", "--horizon", "0.2"])
    res = json.loads((tmp_path / "sweep.json").read_text())
    rows = res["axes"]["dropout"]["policies"]["baseline_fftESO"]
    assert [r["level"] for r in rows] == [0.0, 0.5] and all(np.isfinite(r["mean_formation_error"]) for r in rows)
    assert (tmp_path / "sweep.png").stat().st_size > 0
    assert sweep.axis_kwargs("noise", 0.02) == {"sensing": {"noise": [0.02, 0.01]}}


@pytest.mark.parametrize("name", sorted(SCENARIOS))
def test_baseline_and_rl_pipeline_run_on_every_scenario(name):
    from baselines import PaperController, evaluate_policy
    from baselines.rl.vec_env import SharedFormationVecEnv

    res = evaluate_policy(dict(scenario=name, max_cycles=5), lambda env: PaperController("fftESO", gains="rl", env=env),
                          seeds=[0])
    assert np.isfinite(res["summary"]["formation_iae"]["mean"])
    venv = SharedFormationVecEnv(scenario=name, n_formations=2, seed=0)
    obs = venv.reset()
    for _ in range(3):
        obs, rew, done, info = venv.step(np.zeros((venv.num_envs, 2), np.float32))
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))


def test_partial_resets_keep_sensing_and_links_consistent():
    """The VectorEnv's autoreset resets some formations long after the history buffers wrapped."""
    kw = dict(sensing={"delay": 2, "noise": 0.01}, comm={"delay": 1, "dropout": 0.2})
    sim = _sim(B=3, **kw)
    for _ in range(7):
        sim.step(_zeros(sim))
    before = sim.measurement().copy()
    sim.reset(np.random.default_rng(5), index=[1])
    m = sim.measurement()
    np.testing.assert_array_equal(m[[0, 2]], before[[0, 2]])  # untouched formations keep their measurement
    assert np.max(np.abs(m[1] - sim.s[1, :, :3])) < 0.1  # the reset one measures its new start
    for _ in range(5):
        sim.step(_zeros(sim))
        assert np.all(np.isfinite(sim.observe()))
