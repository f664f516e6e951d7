"""PaperController: the policy interface, batching, the information flow along graph edges,
the RL-rate gain set, and the paper's closed loop (convergence and the observers' ranking)."""

from __future__ import annotations

import numpy as np
import pytest

import fftenv
from baselines import GAIN_SETS, Mailbox, PaperController, make_gains
from baselines.eval.metrics import episode_metrics, rollout
from fftenv.dynamics import RobotParams

PAPER_KW = dict(scenario="paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None)


def _record_obs(env_kwargs, steps, seed=0, policy=None):
    """Observation stream ``(steps, N, D)`` of an env driven by ``policy`` (default: the FFTESO)."""
    env = fftenv.parallel_env(**env_kwargs)
    ctrl = policy or PaperController("fftESO", "paper", env=env)
    obs, infos = env.reset(seed=seed)
    out = []
    for _ in range(steps):
        out.append(np.stack([obs[a] for a in env.possible_agents]))
        obs, *_, infos = env.step(ctrl.act(obs, infos))
    return np.asarray(out, dtype=float), env


# ---------------------------------------------------------------- interface


def test_act_is_dict_in_dict_out_and_normalized_with_torque_limits():
    env = fftenv.parallel_env(scenario="paper")  # RL rate, tau_max = (200, 100)
    ctrl = PaperController("fftESO", gains="rl", env=env)
    obs, infos = env.reset(seed=0)
    ctrl.reset(seed=0)
    for _ in range(5):
        act = ctrl.act(obs, infos)
        assert set(act) == set(env.agents)
        for a in act.values():
            assert a.shape == (2,) and np.all(np.isfinite(a)) and np.all(np.abs(a) <= 1.0)
        obs, _, _, _, infos = env.step(act)
    assert all(infos[a]["n_clipped"] == 0 for a in env.agents)  # the controller saturates itself
    c = ctrl.commands()
    assert np.allclose(c["tau"][0], np.stack([infos[a]["tau"] for a in env.agents]))  # applied = computed
    assert set(ctrl.estimates()) >= {"v_hat", "omega_hat", "sigma_v_hat", "sigma_omega_hat"}
    assert "fftESO" in repr(ctrl)


def test_rejects_velocity_mode_and_bad_arguments():
    with pytest.raises(ValueError, match="torque"):
        PaperController(env=fftenv.parallel_env(action_mode="velocity"))
    env = fftenv.parallel_env(**PAPER_KW)
    with pytest.raises(ValueError, match="observer must be one of"):
        PaperController("ekf", env=env)
    with pytest.raises(ValueError, match=r"unknown gain set 'fast'; known: \['auto' \(the default.*'rl'"):
        PaperController(gains="fast", env=env)
    with pytest.raises(ValueError, match=r"'auto' picks a set for an env"):
        make_gains("auto")
    with pytest.raises(TypeError, match="env="):
        PaperController()


def test_gain_overrides_and_validation():
    g = make_gains({"base": "paper", "b1": 60, "k_p": 5, "td_R": 50})
    assert (g.observer.b1, g.control.k_p, g.td.R, g.observer.b2) == (60, 5, 50, 2700)
    with pytest.raises(ValueError, match=r"b1\*b2 > b3 violated"):
        make_gains({"b1": 1.0})
    with pytest.raises(ValueError, match="unknown gain 'kp'"):
        make_gains({"kp": 1.0})
    assert set(GAIN_SETS) >= {"paper", "rl"}


def test_model_knowledge_is_nominal_unless_overridden():
    env = fftenv.parallel_env(**PAPER_KW, robot={"m": 0.5, "I": 0.5})
    assert np.allclose(PaperController(env=env).a1, 0.15 / (2 * 0.365))  # Table 1, not the env's truth
    ctrl = PaperController(env=env, robot=RobotParams(m=0.5, I=0.5))
    assert np.allclose(ctrl.a1, 0.15 / 1.0) and np.allclose(ctrl.a2, 0.15 / (2 * 0.5 * 0.75))


def test_controller_ignores_infos():
    env = fftenv.parallel_env(**PAPER_KW)
    obs, infos = env.reset(seed=0)
    a = PaperController(env=env).act(obs, infos)
    b = PaperController(env=env).act(obs, None)
    assert all(np.array_equal(a[k], b[k]) for k in a)


def test_a_reused_controller_starts_each_episode_afresh():
    """Two ``record_episode`` runs in a row with one controller (no ``reset`` in between) give
    the same full-length episode: the controller sees the env's time go back and resets."""
    env = fftenv.parallel_env(scenario="paper")
    ctrl = PaperController("fftESO", env=env)
    first = fftenv.record_episode(env, ctrl, seed=0)
    second = fftenv.record_episode(env, ctrl, seed=0)
    assert first["termination_reason"] is None and len(first["t"]) == env.config.max_cycles + 1
    assert np.array_equal(first["state"], second["state"]) and second["termination_reason"] is None
    # without infos the env's own clock is read
    obs, _ = env.reset(seed=0)
    a = ctrl.act(obs, None)
    fresh = PaperController("fftESO", env=env).act(obs, None)
    assert all(np.array_equal(a[k], fresh[k]) for k in a)


# ---------------------------------------------------------------- batching


def test_act_batch_equals_independent_single_formations():
    stream, env = _record_obs(PAPER_KW, 30)
    stream2, _ = _record_obs({**PAPER_KW, "init_pose_noise": (0.2, 0.1)}, 30, seed=3)
    single = [PaperController(env=env), PaperController(env=env)]
    batch = PaperController(env=env)
    for k in range(30):
        obs = np.stack([stream[k], stream2[k]])
        out = batch.act_batch(obs)
        for b in range(2):
            assert np.allclose(out[b], single[b].act_batch(obs[b:b + 1])[0], rtol=1e-12, atol=1e-9)


def test_partial_reset_reinitialises_only_those_formations():
    stream, env = _record_obs(PAPER_KW, 20)
    batch, fresh, cont = PaperController(env=env), PaperController(env=env), PaperController(env=env)
    for k in range(10):
        obs = np.stack([stream[k], stream[k]])
        batch.act_batch(obs)
        cont.act_batch(obs[:1])
    batch.reset(index=[1])
    for k in range(10, 20):
        out = batch.act_batch(np.stack([stream[k], stream[k]]))
        assert np.allclose(out[0], cont.act_batch(stream[k][None])[0])
        assert np.allclose(out[1], fresh.act_batch(stream[k][None])[0])


def test_heading_measurement_is_unwrapped():
    env = fftenv.parallel_env(**PAPER_KW)
    ctrl = PaperController(env=env)
    L = env.obs_layout
    obs, _ = env.reset(seed=0)
    o = np.stack([obs[a] for a in env.possible_agents]).astype(float)[None]
    for th in (3.0, 3.1, -3.1, -3.0):  # wraps across +pi
        o[..., L["theta"]] = th
        ctrl.act_batch(o)
    assert np.allclose(ctrl._theta_prev, 2 * np.pi - 3.0)
    assert np.all(np.abs(ctrl.estimates()["theta_hat"] - 3.1) < 0.5)  # no 2 pi jump in the observer


# ---------------------------------------------------------------- information flow


def test_mailbox_delivers_only_in_neighbour_messages():
    A = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0]], dtype=float)
    mb = Mailbox(A)
    msg = {"v_hat": np.array([[1.0, 2.0, 3.0]])}
    base = mb.deliver(msg)["v_hat"]
    for j in range(3):
        m2 = {"v_hat": msg["v_hat"].copy()}
        m2["v_hat"][0, j] += 10.0
        changed = np.any(mb.deliver(m2)["v_hat"] != base, axis=-1)[0]
        assert np.array_equal(changed, A[:, j] > 0)  # exactly robot j's out-neighbours see it
    assert np.array_equal(mb.weights, [[0, 0], [1, 0], [1, 1]])


def test_removing_an_edge_changes_only_what_flows_along_it():
    """Graph 0->1, 1->2, 1->3, 2->3, 3->4 (robots 1-based). Drop 2->3 in robot 3's controller and
    replay the same observation stream: robots 1 and 2 (not downstream of 3) are bit-identical,
    robot 3's v_id changes at once, robot 4 (downstream) only once robot 3's messages change."""
    A = np.zeros((4, 4))
    A[1, 0] = A[2, 0] = A[2, 1] = A[3, 2] = 1.0
    graph = {"adjacency": A, "pinning": [1, 0, 0, 0]}
    kw = {**PAPER_KW, "graph": graph}
    stream, env = _record_obs(kw, 40)
    A_cut = A.copy()
    A_cut[2, 1] = 0.0
    full = PaperController(env=env)
    cut = PaperController(env=env, graph={"adjacency": A_cut, "pinning": [1, 0, 0, 0]})
    first_diff_4 = None
    for k in range(40):
        a_full, a_cut = full.act_batch(stream[k][None]), cut.act_batch(stream[k][None])
        cf, cc = full.commands(), cut.commands()
        assert np.array_equal(a_full[0, :2], a_cut[0, :2])  # robots 1, 2 bit-identical
        assert np.array_equal(cf["v_id"][0, :2], cc["v_id"][0, :2])
        assert cf["v_id"][0, 2] != cc["v_id"][0, 2]  # robot 3's guidance changes
        if first_diff_4 is None and not np.array_equal(a_full[0, 3], a_cut[0, 3]):
            first_diff_4 = k
    # robot 4 hears robot 3's estimates, which differ only after robot 3's torque did
    assert first_diff_4 is not None and first_diff_4 >= 1


# ---------------------------------------------------------------- the RL-rate gain set


def test_rl_gain_set_holds_the_formation_at_the_env_default_rate_with_torque_limits():
    env = fftenv.parallel_env(scenario="paper")  # control_dt = 0.02, tau_max = (200, 100)
    assert env.config.control_dt == 0.02 and env.config.tau_max == (200.0, 100.0)
    traj = rollout(env, PaperController("fftESO", "rl", env=env), seed=0)
    m = episode_metrics(traj)
    assert not m["episode"]["failed"] and m["episode"]["t_end"] == pytest.approx(20.0)
    t, e = traj["t"], np.linalg.norm(traj["e_p"], axis=-1)
    assert np.all(e[-1] < 0.3), e[-1]  # measured about 0.04, 0.19, 0.04, 0.14
    assert np.all(e[t >= 10].max(axis=0) < 0.5)  # measured <= 0.36
    assert np.all(np.abs(traj["tau"][t >= 3.0]) < np.array([200.0, 100.0]) * 0.999)  # saturates only in the first 2.4 s
    assert abs(traj["omega_s"][-1]) < 0.01


# ---------------------------------------------------------------- the paper's closed loop


@pytest.fixture(scope="module")
def paper_runs():
    """Section 4 with each observer: 8 s for the FFTESO (convergence), 5 s for the others (ranking)."""
    runs = {}
    for obs, T in (("fftESO", 8.0), ("ftESO", 5.0), ("lESO", 5.0)):
        env = fftenv.parallel_env(**PAPER_KW, max_cycles=int(round(T / 1e-3)))
        runs[obs] = rollout(env, PaperController(obs, "paper", env=env), seed=0)
    return runs


def test_paper_scenario_converges(paper_runs):
    tr = paper_runs["fftESO"]
    t, e = tr["t"], np.linalg.norm(tr["e_p"], axis=-1)
    assert tr["termination_reason"] is None
    after5 = e[t >= 5.0].max(axis=0)
    assert np.all(after5 < 0.05), after5  # notes: 0.003, 0.012, 0.021, 0.031 over [5, 20] s
    assert np.all(e[-1] < 0.03), e[-1]
    path_speed_err = np.abs(tr["omega_s"])  # |phi' - v_s| = |omega_s|
    assert path_speed_err[t >= 5.0].max() < 1e-3
    assert path_speed_err.max() < 0.1


def test_observer_ranking_on_velocity_estimates(paper_runs):
    """Tables 2-3 over [0, 5] s: FFTESO and FTESO well below LESO; FFTESO no worse than FTESO
    within 10 %. (The paper's sigma-ranking does not follow from its observer form: B13.)"""
    iae = {}
    for obs, tr in paper_runs.items():
        m = episode_metrics(tr, windows=((0.0, 5.0),))["estimation"]
        iae[obs] = {s: m[s]["0-5"]["IAE"] for s in ("v_tilde", "omega_tilde")}
    for s in ("v_tilde", "omega_tilde"):
        assert iae["fftESO"][s] < 0.6 * iae["lESO"][s], (s, iae)
        assert iae["ftESO"][s] < 0.6 * iae["lESO"][s], (s, iae)
        assert iae["fftESO"][s] <= 1.10 * iae["ftESO"][s], (s, iae)
    # the same magnitude as the paper's FFTESO row (0.244 and 2.31e-2)
    assert 0.5 < iae["fftESO"]["v_tilde"] / 0.244 < 2.0
    assert 0.5 < iae["fftESO"]["omega_tilde"] / 2.312e-2 < 2.0


@pytest.mark.slow
@pytest.mark.parametrize("observer", ["fftESO", "ftESO", "lESO"])
def test_paper_scenario_full_horizon(observer):
    env = fftenv.parallel_env(**PAPER_KW)
    m = episode_metrics(rollout(env, PaperController(observer, "paper", env=env), seed=0))
    for r, f in m["formation"].items():
        assert f["final_e_p"] < 0.05 and f["max_e_p_after"] < 0.1, (r, f)
    assert m["leader"]["max_path_speed_error_after"] < 1e-3


def test_act_batch_drives_a_batched_simulator():
    """B formations in one call: the batched controller on a batched FormationSim gives
    every formation the trajectory of a single env driven through the dict interface."""
    from fftenv.simulator import FormationSim

    env = fftenv.parallel_env(scenario="paper", max_cycles=40)  # deterministic: no random draws
    sim = FormationSim(env.config, batch_size=3)
    sim.reset(np.random.default_rng(0))
    ctrl = PaperController("fftESO", "rl", env=env)
    for _ in range(40):
        sim.step(ctrl.act_batch(sim.observe().astype(np.float32)))  # as the env casts them
    single = PaperController("fftESO", "rl", env=env)
    obs, infos = env.reset(seed=0)
    while env.agents:
        obs, *_, infos = env.step(single.act(obs, infos))
    assert not sim.terminated.any()
    for b in range(3):
        assert np.allclose(sim.s[b], env.state_array, rtol=1e-12, atol=1e-12)
