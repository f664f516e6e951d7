"""Bad input fails loudly and early: unknown keywords, bad values (the error names the
parameter and the value), bad actions (the error names the agent), scenario files (the error
names the file and the key), config round trips, and numerical faults (the episode ends with
a ``termination_code`` and everything handed back stays finite, without warnings)."""

from __future__ import annotations

import copy
import json
import os

import gymnasium as gym
import numpy as np
import pytest

import fftenv
from fftenv.config import ENV_KWARGS, make_config
from fftenv.gym_env import PathFormationGymEnv, PathFormationVectorEnv
from fftenv.paths import Path
from fftenv.scenarios import SCENARIOS, save_scenario
from fftenv_helpers import FAST, assert_outputs_equal, run_episode, strict_warnings

pytestmark = pytest.mark.robustness

# ----------------------------------------------------------------------------- keywords


@pytest.mark.parametrize("factory, owner", [
    (fftenv.parallel_env, "PathFormationEnv.__init__"), (fftenv.env, "PathFormationEnv.__init__"),
    (make_config, "make_config"), (PathFormationGymEnv, "PathFormationGymEnv.__init__"),
    (PathFormationVectorEnv, "PathFormationVectorEnv.__init__"),
    (lambda **kw: gym.make("fftenv/PathFormation-v1", **kw), "PathFormationGymEnv.__init__"),
    (lambda **kw: gym.make_vec("fftenv/PathFormation-v1", num_envs=2, vectorization_mode="vector_entry_point", **kw),
     "PathFormationVectorEnv.__init__"),
], ids=["parallel_env", "aec_env", "make_config", "gym_env", "vector_env", "gym.make", "gym.make_vec"])
def test_unknown_keyword_is_a_type_error(factory, owner):
    """Python's own wording, which TorchRL's GymEnv parses to drop keywords an env does not take."""
    with pytest.raises(TypeError, match=rf"^{owner}\(\) got an unexpected keyword argument 'contrl_dt'\. Did you mean 'control_dt'\?"):
        factory(contrl_dt=0.05)


def test_the_accepted_keywords_are_listed():
    with pytest.raises(TypeError) as err:
        make_config(bogus=1)
    for name in ENV_KWARGS:
        assert name in str(err.value)


# (kwargs, error class, regex the message must match: it names the parameter and the value)
BAD_VALUES = [
    (dict(n_robots=0), ValueError, r"n_robots must be finite and > 0, got 0"),
    (dict(n_robots=2.5), ValueError, r"n_robots must be an integer, got 2.5"),
    (dict(n_robots="four"), TypeError, r"n_robots must be a number, got 'four'"),
    (dict(n_robots=True), TypeError, r"n_robots must be a number, got True"),
    (dict(n_robots=None), TypeError, r"n_robots must be a number"),
    (dict(n_robots=np.nan), ValueError, r"n_robots must be finite"),
    (dict(graph="ring"), ValueError, r"graph: unknown topology 'ring'"),
    (dict(graph=3), TypeError, r"graph: expected a name, a mapping or a Graph, got int"),
    (dict(graph={"adjacency": "ab", "pinning": [1]}, n_robots=1), TypeError, r"graph: adjacency must be a regular numeric array, got 'ab'"),
    (dict(graph={"adjacency": [[0, 0], [1]], "pinning": [1, 0]}, n_robots=2), TypeError, r"graph: adjacency must be a regular"),
    (dict(graph={"adjacency": [[0, 0], [0, 0]], "pinning": [1, 0]}, n_robots=2), ValueError,
     r"graph: robot_2 is not reachable from the leader \(Assumption 1"),
    (dict(graph={"adjacency": [[0, 0], [1, 0]], "pinning": [1, 0]}), ValueError, r"graph: adjacency is 2x2 but n_robots=4"),
    (dict(path="spiral"), ValueError, r"path: unknown path 'spiral'"),
    (dict(path={"type": "circle", "radius": "big"}), TypeError, r"path: bad arguments for 'circle' \{'radius': 'big'\}"),
    (dict(path={"type": "circle", "radius": -2.0}), ValueError, r"path: circle radius and k must be > 0, got -2.0"),
    (dict(path={"type": "line", "start": "ab"}), TypeError, r"path: bad arguments for 'line' \{'start': 'ab'\}"),
    (dict(path={"type": "line", "strat": (0, 0)}), TypeError, r"path: bad arguments for 'line'.*strat"),
    (dict(formation="hex"), ValueError, r"formation: unknown shape 'hex'"),
    (dict(formation=[["a", "b"]] * 4), TypeError, r"formation: expected a shape name or an \(N, 2\) array"),
    (dict(formation=[[0, 0]] * 3), ValueError, r"formation: offsets must have shape \(4, 2\), got \(3, 2\)"),
    (dict(formation=[[0, 0]] * 3 + [[np.nan, 0]]), ValueError, r"formation: offsets must be finite"),
    (dict(disturbance="storm"), ValueError, r"disturbance: unknown family 'storm'"),
    (dict(disturbance={"type": "paper", "scale": "x"}), TypeError, r"disturbance: bad arguments for 'paper' \{'scale': 'x'\}"),
    (dict(disturbance={"type": "paper", "scale": -1}), ValueError, r"disturbance: scale must be finite and >= 0, got -1"),
    (dict(disturbance={"type": "random", "n_components": "a"}), TypeError, r"disturbance: n_components must be an integer"),
    (dict(disturbance={"type": "random", "bias_std": [np.nan, 0]}), ValueError, r"disturbance: bias_std must be two finite"),
    (dict(disturbance={"type": "constant", "value": np.ones((3, 2))}), ValueError, r"disturbance: constant value has 3 rows, n_robots=4"),
    (dict(leader="fast"), ValueError, r"leader: must be 'fixed' or 'adaptive', got 'fast'"),
    (dict(leader=3), TypeError, r"leader: expected 'fixed', 'adaptive', a dict or LeaderParams, got int"),
    (dict(leader={"mode": "fixed", "speed": 1}), ValueError, r"leader: unknown parameters \['speed'\]"),
    (dict(leader={"rho1": "a"}), TypeError, r"leader: rho1 must be a number, got 'a'"),
    (dict(leader={"rho1": -1}), ValueError, r"leader: rho1 and rho2 must be finite and > 0 \(27\), got -1"),
    (dict(leader={"beta_s": 1.5}), ValueError, r"leader: beta_s must be in \(0, 1\) \(27\), got 1.5"),
    (dict(v_s="fast"), TypeError, r"v_s must be a number, got 'fast'"),
    (dict(v_s=np.nan), ValueError, r"leader: v_s must be finite and within \+-1000 \(fftenv.leader.MAX_PATH_SPEED\), got nan"),
    (dict(init_pose=[[0, 0, 0]] * 3), ValueError, r"init_pose must be a finite \(4, 3\) array .* got shape \(3, 3\)"),
    (dict(init_pose="ab"), TypeError, r"init_pose must be numeric .* got 'ab'"),
    (dict(init_pose=[[0, 0, np.inf]] * 4), ValueError, r"init_pose must be a finite \(4, 3\)"),
    (dict(init_pose_noise=(-1, 0)), ValueError, r"init_pose_noise must be two values >= 0 .* got \[-1.0, 0.0\]"),
    (dict(init_pose_noise="a"), TypeError, r"init_pose_noise must be numeric"),
    (dict(init_phi="a"), TypeError, r"init_phi must be a number, got 'a'"),
    (dict(init_phi=np.inf), ValueError, r"init_phi must be finite, got inf"),
    (dict(control_dt=0), ValueError, r"control_dt must be finite and > 0, got 0"),
    (dict(control_dt="a"), TypeError, r"control_dt must be a number, got 'a'"),
    (dict(control_dt=0.015, physics_dt=0.01), ValueError, r"control_dt must be a whole multiple of physics_dt, got 0.015 / 0.01 = 1.5"),
    (dict(control_dt=0.02, physics_dt=0.05), ValueError, r"control_dt must be a whole multiple of physics_dt"),
    (dict(physics_dt=-1e-3), ValueError, r"physics_dt must be finite and > 0, got -0.001"),
    (dict(max_cycles=0), ValueError, r"max_cycles must be finite and > 0, got 0"),
    (dict(max_cycles=2.5), ValueError, r"max_cycles must be an integer, got 2.5"),
    (dict(max_cycles=np.inf), ValueError, r"max_cycles must be finite"),
    (dict(action_mode="force"), ValueError, r"action_mode must be one of \('torque', 'velocity'\), got 'force'"),
    (dict(tau_max=(0, 1)), ValueError, r"tau_max must be one or two finite values > 0, got \(0, 1\)"),
    (dict(tau_max="a"), TypeError, r"tau_max must be numeric"),
    (dict(tau_max=(1, 2, 3)), ValueError, r"tau_max must be one or two finite values > 0, got \(1, 2, 3\)"),
    (dict(tau_max=(np.nan, 1)), ValueError, r"tau_max must be one or two finite values > 0"),
    (dict(action_mode="velocity", tau_max=None), ValueError, r"tau_max: the velocity action mode needs torque limits"),
    (dict(velocity_limits=(-1, 1)), ValueError, r"velocity_limits must be one or two finite values > 0"),
    (dict(inner_loop_gain=0), ValueError, r"inner_loop_gain must be finite and > 0, got 0"),
    (dict(obs_mode="all"), ValueError, r"obs_mode must be one of \('output', 'full'\), got 'all'"),
    (dict(neighbour_slots=0), ValueError, r"neighbour_slots must be finite and > 0, got 0"),
    (dict(neighbour_slots=1, graph="complete"), ValueError, r"neighbour_slots=1 is less than the graph's largest in-degree 3"),
    (dict(reward_weights={"formation": -1}), ValueError, r"reward_weights: formation must be finite and >= 0, got -1"),
    (dict(reward_weights={"form": 1}), ValueError, r"reward_weights: unknown keys \['form'\]"),
    (dict(reward_weights={"formation": "a"}), TypeError, r"reward_weights: formation must be a number, got 'a'"),
    (dict(reward_weights=[1, 2]), TypeError, r"reward_weights: expected a dict or RewardWeights, got list"),
    (dict(arena_radius=np.nan), ValueError, r"arena_radius must be finite and > 0, got nan"),
    (dict(max_speed=-1), ValueError, r"max_speed must be finite and > 0, got -1"),
    (dict(render_trail=1.5), ValueError, r"render_trail must be an integer, got 1.5"),
    (dict(robot={"m": -1}), ValueError, r"robot: m must be > 0, got \(-1.0,\)"),
    (dict(robot={"mass": 1}), ValueError, r"robot: unknown parameters \['mass'\]"),
    (dict(robot={"m": "a"}), TypeError, r"robot: m must be a number or a sequence of numbers, got 'a'"),
    (dict(robot={"m": [1, 2]}), ValueError, r"robot: m has 2 values but n_robots=4 \(give 1 or N\)"),
    (dict(robot={"c_v": -0.1}), ValueError, r"robot: c_v must be >= 0 \(damping\)"),
    (dict(robot=3), TypeError, r"robot: expected a dict or RobotParams, got int"),
    (dict(seed_graph="a", graph="random_tree"), ValueError, r"seed_graph must be an integer >= 0, got 'a'"),
    (dict(seed_graph=-1, graph="random_tree"), ValueError, r"seed_graph must be an integer >= 0, got -1"),
    (dict(render_mode="video"), ValueError, r"render_mode must be one of \['human', 'rgb_array'\] or None, got 'video'"),
    (dict(scenario="nope"), ValueError, r"scenario: unknown scenario 'nope'; known: \['paper'"),
    (dict(scenario="nope.yaml"), ValueError, r"scenario: file nope.yaml does not exist"),
    (dict(scenario=3), ValueError, r"scenario: unknown scenario 3"),
]


@pytest.mark.parametrize("kwargs, exc, match", BAD_VALUES, ids=[repr(k)[:60] for k, _, _ in BAD_VALUES])
def test_bad_values_name_the_parameter(kwargs, exc, match):
    before = copy.deepcopy(SCENARIOS)
    with pytest.raises(exc, match=match):
        fftenv.parallel_env(**kwargs)
    assert SCENARIOS == before  # a failed construction changes nothing global


def test_inputs_are_not_mutated():
    kwargs = dict(path={"type": "circle", "radius": 5.0}, disturbance={"type": "random", "std": [1.0, 1.0]},
                  leader={"mode": "fixed", "v_s": 0.4}, robot={"m": [0.3, 0.4, 0.5, 0.6]},
                  graph={"adjacency": np.eye(4, k=-1).tolist(), "pinning": [1, 0, 0, 0]}, reward_weights={"slot": 1.0})
    frozen = copy.deepcopy(kwargs)
    env = fftenv.parallel_env(**FAST, **kwargs)
    assert kwargs == frozen
    env.reset(seed=0)
    assert not env.config.init_pose.flags.writeable and not env.config.formation.flags.writeable


# ----------------------------------------------------------------------------- actions


@pytest.fixture
def live_env():
    env = fftenv.parallel_env(**FAST, max_cycles=20, disturbance="random", init_pose_noise=(0.2, 0.1))
    env.reset(seed=1)
    return env


def zeros(env):
    return {a: np.zeros(2, np.float32) for a in env.agents}


@pytest.mark.parametrize("mutate, exc, match", [
    (lambda a: [a[k] for k in a], TypeError, r"actions must be a dict"),
    (lambda a: {k: v for k, v in a.items() if k != "robot_3"}, ValueError, r"missing agents \['robot_3'\]"),
    (lambda a: {**a, "robot_9": np.zeros(2)}, ValueError, r"unknown or finished agents \['robot_9'\]"),
    (lambda a: {**a, "robot_2": np.zeros(3)}, ValueError, r"actions\['robot_2'\] must be a real array of shape \(2,\).*shape \(3,\)"),
    (lambda a: {**a, "robot_2": np.zeros((1, 2))}, ValueError, r"actions\['robot_2'\].*shape \(1, 2\)"),
    (lambda a: {**a, "robot_4": 0.5}, ValueError, r"actions\['robot_4'\].*shape \(\)"),
    (lambda a: {**a, "robot_1": np.array(["a", "b"])}, ValueError, r"actions\['robot_1'\] must be a real array"),
    (lambda a: {**a, "robot_1": np.array([True, False])}, ValueError, r"actions\['robot_1'\].*dtype bool"),
    (lambda a: {**a, "robot_1": np.array([1j, 0])}, ValueError, r"actions\['robot_1'\].*dtype complex"),
    (lambda a: {**a, "robot_1": None}, ValueError, r"actions\['robot_1'\].*dtype object"),
    (lambda a: {**a, "robot_3": np.array([np.nan, 0.0])}, ValueError, r"actions\['robot_3'\] is not finite"),
    (lambda a: {**a, "robot_4": np.array([0.0, -np.inf], np.float32)}, ValueError, r"actions\['robot_4'\] is not finite"),
])
def test_bad_actions_name_the_agent_and_leave_the_env_intact(live_env, mutate, exc, match):
    ref = fftenv.parallel_env(**FAST, max_cycles=20, disturbance="random", init_pose_noise=(0.2, 0.1))
    ref.reset(seed=1)
    with pytest.raises(exc, match=match):
        live_env.step(mutate(zeros(live_env)))
    assert live_env.sim.steps[0] == 0  # nothing was simulated
    # the env goes on exactly as if the bad call had never happened
    policy = lambda env, obs, k: {a: np.full(2, 0.4 * (-1) ** k, np.float32) for a in env.agents}  # noqa: E731
    for k in range(3):
        assert fftenv_equal(live_env.step(policy(live_env, None, k)), ref.step(policy(ref, None, k)))


def fftenv_equal(a, b):
    from gymnasium.utils.env_checker import data_equivalence

    return data_equivalence(a, b, exact=True)


def test_actions_for_finished_agents_raise(live_env):
    while live_env.agents:
        live_env.step(zeros(live_env))
    with pytest.raises(RuntimeError, match="call reset"):
        live_env.step({"robot_1": np.zeros(2)})


def test_integer_and_list_actions_are_accepted(live_env):
    acts = {a: [1, -1] for a in live_env.agents}
    _, _, _, _, infos = live_env.step(acts)
    np.testing.assert_allclose(infos["robot_1"]["tau"], [200.0, -100.0])


@pytest.mark.parametrize("act", [np.zeros((2, 9)), np.zeros((3, 8)), np.zeros(16)])
def test_vector_env_action_shapes(act):
    vec = PathFormationVectorEnv(num_envs=2, **FAST)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions must be a real array of shape \(2, 8\)"):
        vec.step(act)


# ----------------------------------------------------------------------------- scenario files


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return str(p)


@pytest.mark.parametrize("name, text, match", [
    ("broken.yaml", "control_dt: [0.05,\n", r"broken.yaml: cannot be read: ParserError"),
    ("broken.json", '{"control_dt": 0.05,', r"broken.json: cannot be read: JSONDecodeError"),
    ("broken.toml", "control_dt = = 0.05", r"broken.toml: cannot be read: TOMLDecodeError"),
    ("list.yaml", "- 1\n- 2\n", r"list.yaml: the file must hold a mapping"),
    ("typo.yaml", "contrl_dt: 0.05\n", r"file .*typo.yaml: unknown key\(s\) \['contrl_dt'\]"),
    ("typo.json", '{"control_dt": 0.05, "grpah": "chain"}', r"file .*typo.json: unknown key\(s\) \['grpah'\]"),
    ("value.yaml", "control_dt: -0.05\n", r"control_dt must be finite and > 0, got -0.05 \(scenario file .*value.yaml\)"),
    ("graph.toml", 'graph = "ring"\n', r"graph: unknown topology 'ring'.*\(scenario file .*graph.toml\)"),
    ("base.yaml", "base: nowhere\n", r"scenario: unknown scenario 'nowhere'"),
    ("scenario.txt", "control_dt: 0.05\n", r"scenario.txt: unknown file type"),
])
def test_bad_scenario_files(tmp_path, name, text, match):
    path = write(tmp_path, name, text)
    with pytest.raises(ValueError, match=match):
        fftenv.parallel_env(scenario=path)


def test_scenario_file_with_base_and_overrides(tmp_path):
    path = write(tmp_path, "mine.yaml", "base: paper\ncontrol_dt: 0.05\nphysics_dt: 0.01\nmax_cycles: 7\n")
    env = fftenv.parallel_env(scenario=path, max_cycles=5)
    assert env.config.scenario == "mine" and env.config.max_cycles == 5 and env.config.control_dt == 0.05
    np.testing.assert_array_equal(env.config.init_pose, SCENARIOS["paper"]["init_pose"])
    with pytest.raises(ValueError, match=r"max_cycles must be an integer.*\(scenario file .*mine.yaml with keyword overrides \['max_cycles'\]\)"):
        fftenv.parallel_env(scenario=path, max_cycles=2.5)


ROUND_TRIP = [
    dict(FAST, max_cycles=15),
    dict(FAST, max_cycles=15, n_robots=6, graph="random_tree", seed_graph=3, formation="wedge",
         path={"type": "line", "start": (1, 2), "direction": (0.3, 0.4)}, init_pose_noise=(0.2, 0.05),
         disturbance={"type": "random", "bias_std": (0.1, 0.2)}, tau_max=None),
    dict(FAST, max_cycles=15, disturbance="sinusoid", path="figure_eight", action_mode="velocity", obs_mode="full",
         leader="fixed", v_s=0.7, reward_weights={"slot": 2.0}, robot={"m": [0.3, 0.35, 0.4, 0.45], "c_v": 0.1}),
    dict(FAST, max_cycles=15, disturbance={"type": "constant"}, path="sine", n_robots=3, graph="complete", neighbour_slots=3),
    dict(FAST, max_cycles=15, disturbance={"type": "constant", "value": [[1, 2], [3, 4]]}, path="circle", n_robots=2),
    dict(FAST, max_cycles=15, disturbance="none", init_phi=2.0, arena_radius=20.0, max_speed=50.0),
]


@pytest.mark.parametrize("kwargs", ROUND_TRIP)
@pytest.mark.parametrize("ext", [".yaml", ".json"])
def test_config_round_trip_gives_the_same_episode(tmp_path, kwargs, ext):
    env = fftenv.parallel_env(**kwargs)
    path = str(tmp_path / f"saved{ext}")
    save_scenario(env.config, path)
    again = fftenv.parallel_env(scenario=path)
    assert again.config.to_kwargs() == {**env.config.to_kwargs(), "name": "saved"}
    assert_outputs_equal(run_episode(env, seed=4), run_episode(again, seed=4))


def test_save_is_atomic_and_rejects_custom_classes(tmp_path):
    path = str(tmp_path / "keep.json")
    save_scenario(make_config(**FAST), path)
    before = open(path).read()
    with pytest.raises(TypeError):  # not JSON-serializable: the existing file stays as it was
        save_scenario({"control_dt": object()}, path)
    assert open(path).read() == before and json.loads(before)["control_dt"] == 0.05
    assert sorted(os.listdir(tmp_path)) == ["keep.json"]  # no temporary file left behind

    class Spiral(Path):
        name = "spiral"

        def point(self, phi):
            return np.stack((phi, phi), axis=-1)

        def tangent(self, phi):
            return np.ones(np.shape(phi) + (2,))

    with pytest.raises(TypeError, match="path: a custom Spiral cannot be written"):
        save_scenario(make_config(path=Spiral(), **FAST), str(tmp_path / "x.yaml"))
    with pytest.raises(ValueError, match="can only save .yaml or .json"):
        save_scenario(make_config(**FAST), str(tmp_path / "x.toml"))


# ----------------------------------------------------------------------------- numerical faults


def assert_finite_outputs(out):
    obs, rew = out[0], out[1] if len(out) == 5 else {}
    for a, o in obs.items():
        assert np.all(np.isfinite(o)), a
    for a, r in rew.items():
        assert np.isfinite(r), a
    infos = out[-1]
    for a, info in infos.items():
        for k in ("state", "disturbance", "sigma", "tau", "e_p", "slot_error"):
            assert np.all(np.isfinite(info[k])), (a, k)
        assert all(np.isfinite(v) for k, v in info.items() if k.startswith("reward_"))


@pytest.mark.parametrize("kwargs, action, reason", [
    (dict(tau_max=None), 1e20, "non_finite_state"),
    (dict(tau_max=None), 3e38, "non_finite_state"),
    (dict(tau_max=None), 1e300, "non_finite_state"),
    (dict(tau_max=None, obs_mode="full", max_speed=1e300, arena_radius=1e300), 1e15, "non_finite_state"),
    (dict(disturbance={"type": "paper", "scale": 1e6}), 0.0, "speed_limit"),
    (dict(disturbance={"type": "paper", "scale": 1e30}), 0.0, "non_finite_state"),
    (dict(disturbance={"type": "paper", "scale": 1e300}), 0.0, "non_finite_state"),
    (dict(disturbance={"type": "constant", "value": [1e300, -1e300]}), 1.0, "non_finite_state"),
    (dict(disturbance={"type": "sinusoid", "amplitudes": [[1e200, 1e200]], "freqs": [[1e6, 1e6]]}), -1.0, "non_finite_state"),
    (dict(action_mode="velocity", disturbance={"type": "paper", "scale": 1e100}), 1.0, "non_finite_state"),
    (dict(robot={"m": 1e-300, "I": 1e-300}), 1.0, "non_finite_state"),
    (dict(arena_radius=1.0), 1.0, "left_arena"),
])
def test_faults_end_the_episode_cleanly(kwargs, action, reason):
    """Adversarial actions and huge disturbances: the episode ends at the first step with a
    reason, no warning is raised, and every number handed back is finite."""
    env = fftenv.parallel_env(**FAST, max_cycles=10, **kwargs)
    with strict_warnings(allow_infinite_bounds=False):
        out = env.reset(seed=0)
        assert_finite_outputs(out)
        out = env.step({a: np.full(2, action) for a in env.agents})
    obs, rew, term, trunc, infos = out
    assert all(term.values()) and not any(trunc.values())
    assert {int(i["termination_code"]) for i in infos.values()} == {fftenv.TerminationCode[reason.upper()]}
    assert env.termination_reason == reason
    assert_finite_outputs(out)
    assert env.agents == []
    # the episode is over, not broken: a reset starts a clean one
    obs, infos = env.reset(seed=0)
    assert all(i["termination_code"] == 0 for i in infos.values()) and env.termination_reason is None


@pytest.mark.parametrize("mode", ["torque", "velocity"])
def test_bang_bang_actions_at_the_limits_stay_finite(mode):
    """Full episodes of the most violent admissible actions (+-1, switching every step)."""
    env = fftenv.parallel_env(**FAST, max_cycles=40, action_mode=mode, disturbance="random", obs_mode="full")
    rng = np.random.default_rng(0)
    policy = lambda env, obs, k: {a: rng.choice([-1.0, 1.0], 2) for a in env.agents}  # noqa: E731
    with strict_warnings(allow_infinite_bounds=False):
        for out in run_episode(env, seed=0, policy=policy):
            assert_finite_outputs(out)
            for a, o in out[0].items():
                assert env.observation_space(a).contains(o)


def test_vector_env_faults_stay_finite():
    vec = PathFormationVectorEnv(num_envs=3, **FAST, max_cycles=5, tau_max=None)
    vec.reset(seed=0)
    acts = np.zeros((3, 8))
    acts[0], acts[2] = 1e300, -1e30
    with strict_warnings(allow_infinite_bounds=False):
        obs, rew, term, trunc, info = vec.step(acts)
    assert term.tolist() == [True, False, True]
    assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew)) and np.all(np.isfinite(info["final_obs"]))
    for k in ("final_info", None):
        src = info[k] if k else info
        assert all(np.all(np.isfinite(src[f])) for f in src if not f.startswith("_") and f != "final_info"), k
