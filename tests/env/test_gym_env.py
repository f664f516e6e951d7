"""The Gymnasium views: ``check_env`` in strict mode, ``gymnasium.make`` / ``make_vec``, the
batched ``VectorEnv`` (autoreset, agreement with the single env, seeding) and wrappers."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env, data_equivalence
from gymnasium.vector import AutoresetMode

import fftenv  # noqa: F401  (registers fftenv/PathFormation-v1)
from fftenv.gym_env import PathFormationGymEnv, PathFormationVectorEnv
from fftenv_helpers import FAST, strict_warnings

ID = "fftenv/PathFormation-v1"
KW = dict(FAST, max_cycles=12)
RANDOM = dict(KW, disturbance="random", init_pose_noise=(0.3, 0.1))


# ----------------------------------------------------------------------------- checkers


@pytest.mark.parametrize("kwargs", [KW, dict(RANDOM, n_robots=3, graph="tree", obs_mode="full", action_mode="velocity")],
                         ids=["paper", "random-velocity"])
def test_check_env_strict(kwargs):
    with strict_warnings():
        check_env(PathFormationGymEnv(**kwargs), skip_render_check=True)


def test_check_env_with_render_modes():
    """Through gym.make so the checker also tries every render mode of the spec."""
    with strict_warnings():
        check_env(gym.make(ID, render_mode="rgb_array", **KW).unwrapped)


def test_stable_baselines3_check_env_strict():
    sb3_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    with strict_warnings(allow_infinite_bounds=False):  # SB3's checker does not even warn
        sb3_checker.check_env(PathFormationGymEnv(**RANDOM), warn=True)


def test_passive_env_checker_via_make():
    with strict_warnings():
        env = gym.make(ID, **KW)  # wraps the env in PassiveEnvChecker and OrderEnforcing
        env.reset(seed=0)
        for _ in range(3):
            env.step(env.action_space.sample())
        env.close()


# ----------------------------------------------------------------------------- centralized env


def test_centralized_view_matches_the_parallel_env():
    import fftenv as f

    genv = PathFormationGymEnv(**RANDOM)
    penv = f.parallel_env(**RANDOM)
    o, info = genv.reset(seed=4)
    po, pinfos = penv.reset(seed=4)
    assert genv.observation_space.shape == (4 * penv.observation_space("robot_1").shape[0],)
    assert genv.action_space.shape == (8,)
    np.testing.assert_array_equal(o, np.concatenate([po[a] for a in penv.possible_agents]))
    a = np.linspace(-1, 1, 8).astype(np.float32)
    o, r, term, trunc, info = genv.step(a)
    po, prew, *_ , pinfos = penv.step({ag: a[2 * i:2 * i + 2] for i, ag in enumerate(penv.possible_agents)})
    np.testing.assert_array_equal(o, np.concatenate([po[ag] for ag in penv.possible_agents]))
    assert r == pytest.approx(np.mean(list(prew.values())), rel=1e-12)
    assert set(info) == set(pinfos["robot_1"])  # the parallel env's keys, stacked over the robots
    for k in info:
        np.testing.assert_array_equal(info[k], np.stack([pinfos[ag][k] for ag in penv.possible_agents]))
    assert info["n_clipped"][2] == 0


def test_gym_episode_reproducible_and_truncates():
    def rollout(env, seed):
        out = [env.reset(seed=seed)]
        env.action_space.seed(seed)
        while True:
            out.append(env.step(env.action_space.sample()))
            if out[-1][2] or out[-1][3]:
                return out

    a, b = rollout(gym.make(ID, **RANDOM), 9), rollout(gym.make(ID, **RANDOM), 9)
    assert len(a) == 13 and a[-1][3] and not a[-1][2]
    assert data_equivalence(a, b, exact=True)
    env = gym.make(ID, **RANDOM)
    rollout(env, 1)
    assert data_equivalence(rollout(env, 9), a, exact=True)  # reset(seed) after any history


def test_gym_action_shape_is_checked():
    env = PathFormationGymEnv(**KW)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"action must be a real array of shape \(8,\)"):
        env.step(np.zeros(6))
    with pytest.raises(ValueError, match="robot_2"):
        env.step(np.array([0, 0, np.nan, 0, 0, 0, 0, 0]))


def test_gym_unknown_kwarg_is_a_type_error():
    with pytest.raises(TypeError, match="unexpected keyword"):
        gym.make(ID, contrl_dt=0.05)


# ----------------------------------------------------------------------------- vector env


def test_make_vec_modes():
    vec = gym.make_vec(ID, num_envs=3, vectorization_mode="vector_entry_point", **KW)
    assert isinstance(vec, PathFormationVectorEnv)
    sync = gym.make_vec(ID, num_envs=2, vectorization_mode="sync", **KW)
    assert isinstance(sync, gym.vector.SyncVectorEnv)
    for v in (vec, sync):
        obs, _ = v.reset(seed=0)
        assert obs.shape == v.observation_space.shape and obs.dtype == np.float32
        assert v.observation_space.contains(obs)
        obs, rew, term, trunc, info = v.step(v.action_space.sample())
        assert rew.shape == (v.num_envs,) and term.dtype == bool and trunc.dtype == bool
        v.close()


def test_vector_env_agrees_with_single_envs():
    """A deterministic scenario: each formation of the batch equals its own single env."""
    B = 3
    vec = PathFormationVectorEnv(num_envs=B, **KW)
    singles = [PathFormationGymEnv(**KW) for _ in range(B)]
    vo, _ = vec.reset(seed=0)
    for b, env in enumerate(singles):
        np.testing.assert_array_equal(vo[b], env.reset(seed=0)[0])
    acts = np.random.default_rng(0).uniform(-1, 1, (KW["max_cycles"], B, 8)).astype(np.float32)
    for k in range(KW["max_cycles"]):
        vo, vr, vterm, vtrunc, vinfo = vec.step(acts[k])
        for b, env in enumerate(singles):
            o, r, term, trunc, _ = env.step(acts[k, b])
            final = vinfo["final_obs"][b] if vtrunc[b] else vo[b]
            np.testing.assert_allclose(final, o, rtol=1e-6, atol=1e-5)
            assert vr[b] == pytest.approx(r, rel=1e-9, abs=1e-12)
            assert (vterm[b], vtrunc[b]) == (term, trunc)
    assert vtrunc.all()


def test_vector_env_same_step_autoreset():
    vec = PathFormationVectorEnv(num_envs=2, **dict(KW, max_cycles=3))
    assert vec.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP
    first, _ = vec.reset(seed=0)
    for _ in range(2):
        obs, rew, term, trunc, info = vec.step(np.ones((2, 8), np.float32))
        assert "final_obs" not in info
    obs, rew, term, trunc, info = vec.step(np.ones((2, 8), np.float32))
    assert trunc.all() and not term.any()
    np.testing.assert_array_equal(info["_final_obs"], [True, True])
    np.testing.assert_array_equal(obs, first)  # the paper scenario's start, after the same-step reset
    assert not np.array_equal(info["final_obs"], first)
    obs, *_ = vec.step(np.zeros((2, 8), np.float32))  # the next episode runs on
    assert vec.sim.steps.tolist() == [1, 1]


def test_vector_env_terminated_formation_resets_alone():
    vec = PathFormationVectorEnv(num_envs=2, **dict(KW, tau_max=None, max_cycles=50))
    vec.reset(seed=0)
    acts = np.zeros((2, 8))
    acts[1] = 1e20  # formation 1 blows up, formation 0 rests
    obs, rew, term, trunc, info = vec.step(acts)
    assert term.tolist() == [False, True]
    assert info["final_info"]["termination_code"][:, 0].tolist()[1] == fftenv.TerminationCode.NON_FINITE_STATE
    assert info["_final_info"].tolist() == [False, True]
    assert info["termination_code"][:, 0].tolist() == [0, 0]  # formation 1's first infos after its reset
    assert vec.termination_reasons.tolist() == ["", "non_finite_state"]
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew)) and np.all(np.isfinite(info["final_obs"]))
    assert vec.sim.steps.tolist() == [1, 0]
    # the finished formation's rows hold its last outputs, the running one's are zeros (as Gymnasium's)
    assert np.any(info["final_obs"][1] != 0) and not np.any(info["final_obs"][0])
    for k, v in info["final_info"].items():
        if k[0] != "_":
            assert not np.any(v[0]), k
    assert info["final_info"]["termination_code"][1, 0] == fftenv.TerminationCode.NON_FINITE_STATE


def test_vector_env_seeding():
    def roll(seed):
        vec = PathFormationVectorEnv(num_envs=3, **RANDOM)
        out = [vec.reset(seed=seed)[0]]
        vec.action_space.seed(seed)
        for _ in range(15):  # crosses an autoreset
            out.append(vec.step(vec.action_space.sample()))
        return out

    a, b = roll(2), roll(2)
    assert data_equivalence(a, b, exact=True)
    assert not np.array_equal(a[0], roll(3)[0])
    assert not np.array_equal(a[0][0], a[0][1])  # the formations draw different starts


def test_vector_env_rejects_bad_actions():
    vec = PathFormationVectorEnv(num_envs=2, **KW)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must be a real array of shape \(2, 8\)"):
        vec.step(np.zeros((2, 6)))
    bad = np.zeros((2, 8))
    bad[1, 3] = np.inf
    with pytest.raises(ValueError, match=r"actions is not finite for formations \[1\]"):
        vec.step(bad)


# ----------------------------------------------------------------------------- wrappers


def test_single_env_wrappers():
    from gymnasium.wrappers import (
        ClipAction,
        FlattenObservation,
        NormalizeObservation,
        RecordEpisodeStatistics,
        RescaleAction,
        TimeLimit,
    )

    env = gym.make(ID, **KW)
    env = FlattenObservation(env)
    env = NormalizeObservation(env)
    env = RescaleAction(env, np.zeros(8, np.float32), np.ones(8, np.float32))
    env = ClipAction(env)  # ClipAction makes the action space unbounded: after RescaleAction
    env = TimeLimit(env, max_episode_steps=5)
    env = RecordEpisodeStatistics(env)
    with strict_warnings():
        obs, _ = env.reset(seed=0)
        assert obs.shape == env.observation_space.shape
        for k in range(5):
            obs, r, term, trunc, info = env.step(env.action_space.sample())
            assert np.all(np.isfinite(obs))
        assert trunc and "episode" in info
        assert info["episode"]["l"] == 5
        np.testing.assert_allclose(info["episode"]["r"], r, atol=10)  # a float return
        obs, _ = env.reset()
    assert env.unwrapped.__class__ is PathFormationGymEnv


def test_max_episode_steps_from_make():
    env = gym.make(ID, max_episode_steps=3, **KW)
    env.reset(seed=0)
    for _ in range(3):
        *_, trunc, _ = env.step(env.action_space.sample())
    assert trunc


def test_vector_env_next_step_autoreset():
    vec = PathFormationVectorEnv(num_envs=2, autoreset_mode="NextStep", **dict(KW, max_cycles=3))
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert PathFormationVectorEnv.metadata["autoreset_mode"] == AutoresetMode.SAME_STEP  # the class is untouched
    first, _ = vec.reset(seed=0)
    for _ in range(3):
        last, rew, term, trunc, info = vec.step(np.ones((2, 8), np.float32))
    assert trunc.all() and "final_obs" not in info
    assert not np.array_equal(last, first)  # the final observation itself, not a reset one
    obs, rew, term, trunc, info = vec.step(np.ones((2, 8), np.float32))  # the void step: both reset
    np.testing.assert_array_equal(obs, first)
    np.testing.assert_array_equal(rew, 0.0)
    assert not term.any() and not trunc.any()
    assert vec.sim.steps.tolist() == [0, 0]
    obs, *_ = vec.step(np.ones((2, 8), np.float32))
    assert vec.sim.steps.tolist() == [1, 1]


@pytest.mark.parametrize("bad", [dict(num_envs=0), dict(num_envs=2.5), dict(num_envs=True),
                                 dict(autoreset_mode="Disabled"), dict(autoreset_mode="sometimes")])
def test_vector_env_bad_arguments(bad):
    with pytest.raises(ValueError, match=next(iter(bad))):
        PathFormationVectorEnv(**{**KW, **bad})


@pytest.mark.parametrize("mode", ["SameStep", "NextStep"])
def test_vector_wrappers(mode):
    from gymnasium.wrappers.vector import NormalizeObservation, NormalizeReward, RecordEpisodeStatistics

    vec = gym.make_vec(ID, num_envs=2, vectorization_mode="vector_entry_point", autoreset_mode=mode,
                       **dict(KW, max_cycles=4))
    if mode == "NextStep":  # Gymnasium's stateful vector wrappers need NEXT_STEP
        vec = NormalizeReward(NormalizeObservation(vec))
    vec = RecordEpisodeStatistics(vec)
    with strict_warnings():
        vec.reset(seed=0)
        for _ in range(4):
            obs, rew, term, trunc, info = vec.step(vec.action_space.sample())
            assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))
    assert trunc.all() and "episode" in info
    np.testing.assert_array_equal(info["episode"]["l"], [4, 4])
    assert info["n_clipped"].shape == (2, 4)


@pytest.mark.slow
def test_async_vector_env():
    vec = gym.make_vec(ID, num_envs=2, vectorization_mode="async", **KW)
    vec.reset(seed=0)
    obs, *_ = vec.step(vec.action_space.sample())
    assert obs.shape == (2, 88)
    vec.close()


def test_spaces_are_functions_of_the_config(monkeypatch):
    """The vector env builds its spaces from the config alone (no prototype parallel env), and they
    equal the parallel and Gymnasium envs' (unbounded raw torques with ``tau_max=None`` included)."""
    from fftenv import gym_env
    from fftenv.spaces import action_space, central_spaces, observation_space

    for kw in (dict(FAST), dict(FAST, tau_max=None, obs_mode="full", graph="complete")):
        par, genv = fftenv.parallel_env(**kw), PathFormationGymEnv(**kw)
        assert par.observation_space("robot_1") == observation_space(par.config)
        assert par.action_space("robot_1") == action_space(par.config)
        assert (genv.observation_space, genv.action_space) == central_spaces(par.config)
        with monkeypatch.context() as m:
            m.setattr(gym_env, "PathFormationEnv", None)  # building one would fail
            venv = PathFormationVectorEnv(num_envs=2, **kw)
        assert (venv.single_observation_space, venv.single_action_space) == central_spaces(venv.config)


def test_vector_env_truncate_at_ends_those_episodes_only():
    venv = PathFormationVectorEnv(num_envs=3, **dict(FAST, max_cycles=5))
    venv.reset(seed=0)
    venv.truncate_at(np.array([5, 1, 2]))
    a = np.zeros(venv.action_space.shape, np.float32)
    assert venv.step(a)[3].tolist() == [False, True, False]  # formation 1 restarts with max_cycles
    assert venv.step(a)[3].tolist() == [False, False, True]
    for bad in (np.array([0, 1, 1]), np.array([6, 1, 1]), np.array([1.0, 1.0, 1.0]), np.array([1, 1])):
        with pytest.raises(ValueError, match="steps must be"):
            venv.truncate_at(bad)


def test_no_view_reads_another_objects_private_attributes():
    """The views (parallel, AEC, Gymnasium, vector, SB3) touch only their own private attributes:
    ``obj._name`` for an ``obj`` other than ``self`` does not occur in them."""
    import ast
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    for rel in ("fftenv/parallel_env.py", "fftenv/aec.py", "fftenv/gym_env.py", "baselines/rl/vec_env.py"):
        tree = ast.parse((root / rel).read_text())
        bad = [f"{rel}:{n.lineno} {ast.unparse(n)}" for n in ast.walk(tree)
               if isinstance(n, ast.Attribute) and n.attr.startswith("_") and not n.attr.startswith("__")
               and not (isinstance(n.value, ast.Name) and n.value.id in ("self", "cls"))]
        assert not bad, bad
