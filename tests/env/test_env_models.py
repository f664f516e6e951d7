"""The env's model pieces on their own (fftenv.sensing, fftenv.termination, fftenv.messages,
fftenv.keywords) and the layout rules (the generated Arguments table, the versioned
module's exports)."""

import ast
import importlib
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import fftenv
from fftenv import path_formation_v1
from fftenv.config import ENV_KWARGS, make_config
from fftenv.graph import make_graph
from fftenv.imperfections import ActuatorModel, CommModel, SensorModel
from fftenv import keywords
from fftenv.keywords import ENV_PARAMETERS, arguments_table
from fftenv.messages import LinkMailbox, Mailbox
from fftenv.observations import neighbour_table
from fftenv.parallel_env import PathFormationEnv
from fftenv.sensing import Actuator, Links, Sensor
from fftenv.simulator import FormationSim
from fftenv.termination import REASON_NAMES, Termination
from fftenv.termination import CODE, FAR, NON_FINITE, SPEED, STATE_BOUND, TERMINATION_REASONS, flag_events, step_checks, \
    record

ROOT = Path(__file__).resolve().parents[2]


# --------------------------------------------------------------------------- Sensor.measure
def _poses(T, B=2, N=3, seed=0):
    return np.random.default_rng(seed).normal(size=(T, B, N, 3))


def test_ideal_sensor_returns_the_true_pose_as_a_copy():
    sen, pose = Sensor(None, 2, 3), _poses(2)
    first = sen.reset(np.random.default_rng(0), pose[0], np.arange(2), full=True)
    np.testing.assert_array_equal(first, pose[0])
    m = sen.measure(pose[1], np.random.default_rng(0))
    np.testing.assert_array_equal(m, pose[1])
    assert m is not pose[1]


def test_sensor_delay_returns_the_pose_of_delay_steps_ago():
    sen, pose = Sensor(SensorModel(delay=2), 2, 3), _poses(6)
    rng = np.random.default_rng(0)
    sen.reset(rng, pose[0], np.arange(2), full=True)
    for k in range(1, 6):
        np.testing.assert_array_equal(sen.measure(pose[k], rng), pose[max(0, k - 2)])


def test_sensor_bias_is_constant_over_an_episode_and_quantization_rounds():
    sen = Sensor(SensorModel(bias=(0.1, 0.05)), 2, 3)
    pose, rng = _poses(4), np.random.default_rng(1)
    first = sen.reset(rng, pose[0], np.arange(2), full=True)
    bias = first - pose[0]
    assert np.all(bias != 0)
    for k in range(1, 4):
        np.testing.assert_allclose(sen.measure(pose[k], rng) - pose[k], bias, atol=1e-12)
    q = Sensor(SensorModel(quantization=(0.5, 0.25)), 2, 3)
    q.reset(rng, pose[0], np.arange(2), full=True)
    m = q.measure(pose[1], rng)
    np.testing.assert_allclose(m[..., :2] / 0.5, np.round(pose[1][..., :2] / 0.5))
    np.testing.assert_allclose(m[..., 2] / 0.25, np.round(pose[1][..., 2] / 0.25))


def test_sensor_noise_has_the_configured_std():
    sen = Sensor(SensorModel(noise=(0.02, 0.01)), 50, 40)
    pose, rng = np.zeros((50, 40, 3)), np.random.default_rng(2)
    sen.reset(rng, pose, np.arange(50), full=True)
    err = sen.measure(pose, rng)
    np.testing.assert_allclose(err[..., :2].std(), 0.02, rtol=0.05)
    np.testing.assert_allclose(err[..., 2].std(), 0.01, rtol=0.05)


# --------------------------------------------------------------------------- Links.deliver
def _links(N=3, B=4, **spec):
    graph = make_graph("chain", N)
    comm = CommModel.from_spec(spec, N, graph)
    union = np.maximum.reduce([graph.adjacency, *(g.adjacency for g in comm.topologies)])
    slots, mask = neighbour_table(union, max(1, int((union > 0).sum(axis=1).max())))
    return Links(comm, graph, slots, mask, B), slots, mask


def test_links_deliver_the_senders_measurement_after_the_edge_delay():
    links, slots, mask = _links(delay=3)
    meas = _poses(8, B=4)
    links.reset(meas[0], np.arange(4), full=True)
    for k in range(1, 8):
        got = links.deliver(meas[k], np.full(4, 0.02 * k), np.random.default_rng(0))
        want = meas[max(0, k - 3)][:, slots]
        np.testing.assert_array_equal(got[:, mask > 0], want[:, mask > 0])
    assert links.delivered[:, mask > 0].all()


def test_links_dropout_holds_the_last_message_and_loses_the_configured_share():
    links, slots, mask = _links(B=400, dropout=0.25)
    rng, meas = np.random.default_rng(3), _poses(20, B=400)
    links.reset(meas[0], np.arange(400), full=True)
    share, prev = [], links.recv.copy()
    for k in range(1, 20):
        got = links.deliver(meas[k], np.zeros(400), rng)
        ok = links.delivered[:, mask > 0]
        share.append(ok.mean())
        np.testing.assert_array_equal(got[:, mask > 0][~ok], prev[:, mask > 0][~ok])
        np.testing.assert_array_equal(got[:, mask > 0][ok], meas[k][:, slots][:, mask > 0][ok])
        prev = got.copy()
    assert abs(np.mean(share) - 0.75) < 0.02


def test_links_weights_follow_the_switching_schedule():
    links, slots, mask = _links(N=4, B=3, topologies=["chain", "tree"], switch_period=1.0)
    t = np.array([0.5, 1.5, 2.5])
    w = links.weights(t)
    np.testing.assert_array_equal(w[0], links.schedule[0])
    np.testing.assert_array_equal(w[1], links.schedule[1])
    np.testing.assert_array_equal(w[2], links.schedule[0])


# --------------------------------------------------------------------------- Actuator.apply
def test_actuator_lag_is_a_first_order_step_and_the_rate_limit_clips():
    dt, prev, u = 0.02, np.zeros((1, 2, 2)), np.full((1, 2, 2), 100.0)
    lag = Actuator(ActuatorModel(lag=0.05), dt)
    np.testing.assert_allclose(lag.apply(u, prev), (1 - np.exp(-dt / 0.05)) * u)
    rate = Actuator(ActuatorModel(rate_limit=(500.0, 100.0)), dt)
    np.testing.assert_allclose(rate.apply(u, prev)[..., 0], 10.0)
    np.testing.assert_allclose(rate.apply(u, prev)[..., 1], 2.0)
    np.testing.assert_allclose(rate.apply(-u, prev)[..., 1], -2.0)
    both = Actuator(ActuatorModel(lag=0.05, rate_limit=(500.0, 100.0)), dt)  # lag first, then the limit
    np.testing.assert_allclose(both.apply(u, prev), rate.apply(lag.apply(u, prev), prev))


def test_the_simulator_builds_the_models_its_config_asks_for():
    ideal = FormationSim(make_config("paper"))
    assert ideal.sensor is None and ideal.links_model is None and ideal.actuator is None
    sim = FormationSim(make_config("paper", sensing={"delay": 1}, comm={"dropout": 0.1},
                                   actuation={"lag": 0.05}))
    assert isinstance(sim.sensor, Sensor) and isinstance(sim.links_model, Links)
    assert isinstance(sim.actuator, Actuator)


# --------------------------------------------------------------------------- termination
def test_record_keeps_the_first_reason_of_each_formation():
    term, reason, code = np.array([False, False, True, False]), np.full(4, "", dtype=object), np.zeros(4, np.int64)
    reason[2], code[2] = "speed_limit", CODE["speed_limit"]
    record(term, reason, code, ((np.array([True, False, True, False]), "non_finite_state"),
                                (np.array([True, True, False, False]), "left_arena")))
    assert term.tolist() == [True, True, True, False]
    assert reason.tolist() == ["non_finite_state", "left_arena", "speed_limit", ""]
    assert code.tolist() == [1, 3, 2, 0]
    code2 = np.zeros(4, np.int64)  # the simulator's form: codes only (Termination members), names derived
    record(np.zeros(4, bool), None, code2, ((np.array([False, True, False, False]), Termination.SPEED_LIMIT),))
    assert code2.tolist() == [0, 2, 0, 0] and REASON_NAMES[code2].tolist() == ["", "speed_limit", "", ""]


def test_one_termination_type_gives_codes_names_and_flags():
    assert [(int(c), c.reason, c.flag) for c in Termination] == [
        (0, "", 0), (1, "non_finite_state", 1), (2, "speed_limit", 2), (3, "left_arena", 4), (4, "collision", 8)]
    assert (NON_FINITE, SPEED, FAR) == (1, 2, 4)
    assert TERMINATION_REASONS == ("non_finite_state", "speed_limit", "left_arena", "collision")
    assert CODE == {"non_finite_state": 1, "speed_limit": 2, "left_arena": 3, "collision": 4}
    assert fftenv.TerminationCode is Termination and fftenv.termination_reason(2) == "speed_limit"
    assert fftenv.termination_reason(0) is None


def _checks(s, lead, max_speed=10.0, arena_radius=5.0):
    from fftenv.numerics import as_record
    from fftenv.paths import LinePath

    B = s.shape[0]
    p_r, T, flags = np.empty((B, 2)), np.empty((B, 2)), np.empty(B, np.int8)
    spec = LinePath(start=(0.0, 0.0), direction=(1.0, 0.0)).spec()
    spec = as_record(spec)
    n = step_checks(s, lead, np.zeros((s.shape[1], 2)), spec, max_speed, arena_radius ** 2, STATE_BOUND, p_r, T, flags)
    return n, flags, p_r


def test_step_checks_flag_speed_and_arena_and_events_follow_the_flags():
    s = np.zeros((4, 2, 5))
    s[1, 0, 3] = s[3, 1, 4] = 11.0  # |v| or |omega| above max_speed = 10
    s[2, 1, 1] = s[3, 0, 1] = 6.0  # 6 m from the slot (the path is at the origin at phi = 0), arena 5 m
    n, flags, p_r = _checks(s, np.zeros((4, 2)))
    assert n == 3 and flags.tolist() == [0, SPEED, FAR, SPEED | FAR]
    np.testing.assert_array_equal(p_r, 0.0)
    (bad, w0), (speed, w1), (far, w2) = flag_events(flags)
    assert (w0.reason, w1.reason, w2.reason) == TERMINATION_REASONS[:3]  # collision: recorded by the simulator
    assert not bad.any()
    assert speed.tolist() == [False, True, False, True] and far.tolist() == [False, False, True, True]
    assert _checks(np.zeros((4, 2, 5)), np.zeros((4, 2)))[0] == 0
    assert NON_FINITE == 1


def test_step_checks_count_blow_ups_and_nan_as_non_finite():
    s, lead = np.zeros((4, 2, 5)), np.zeros((4, 2))
    s[0, 1, 2], s[1, 0, 0], lead[2, 1] = np.nan, STATE_BOUND * 2, np.inf
    n, flags, _ = _checks(s, lead)
    assert ((flags & NON_FINITE) != 0).tolist() == [True, True, True, False]


# --------------------------------------------------------------------------- messages
def test_the_message_interface_is_defined_once():
    from baselines.control.controller import Mailbox as ControllerMailbox

    assert ControllerMailbox is Mailbox
    env = fftenv.parallel_env(comm={"delay": 1})
    env.reset(seed=0)
    mb, ideal = LinkMailbox(env.sim), Mailbox(env.config.graph.adjacency)
    for name in ("slots", "mask", "weights", "reset", "deliver"):
        assert hasattr(mb, name) and hasattr(ideal, name)


# --------------------------------------------------------------------------- documentation and layout
def _table_names(text):
    return re.findall(r"^\s*\| (\w+) \|", text.split("| Parameter | Type | Default | Description |", 1)[1],
                      re.M)[:len(ENV_PARAMETERS) + 2]


def test_the_generated_arguments_table_lists_every_accepted_keyword():
    assert tuple(name for name, *_ in ENV_PARAMETERS) == ENV_KWARGS
    assert len(set(ENV_KWARGS)) == len(ENV_KWARGS) == 35
    for text in (arguments_table(), PathFormationEnv.__doc__, (ROOT / "docs" / "api.md").read_text()):
        names = _table_names(text)
        assert names == ["scenario", *ENV_KWARGS, "render_mode"]


def test_the_defaults_make_config_uses_are_the_registrys():
    """A scenario that sets nothing: every field comes from ``fftenv.keywords.PARAMS``' defaults (the
    scenario-dependent ones by their rule)."""
    from fftenv.dynamics import RobotParams
    from fftenv.leader import LeaderParams
    from fftenv.rewards import RewardWeights

    cfg, d = make_config({}), keywords.DEFAULTS
    for name in ("n_robots", "control_dt", "physics_dt", "action_mode", "tau_max", "velocity_limits", "inner_loop_gain",
                 "obs_mode", "arena_radius", "max_speed", "render_trail", "init_phi", "init_pose_noise",
                 "sensing", "comm", "actuation", "randomize_robot"):
        assert getattr(cfg, name) == d[name], name
    assert cfg.graph.name == d["graph"] and cfg.path.name == d["path"] and cfg.leader.mode == d["leader"]
    assert cfg.leader.v_s == d["v_s"] == LeaderParams().v_s and cfg.tau_ref == d["tau_max"]
    assert cfg.max_cycles == round(keywords.DEFAULT_EPISODE_S / d["control_dt"])
    assert cfg.neighbour_slots == cfg.graph.max_in_degree and cfg.reward_weights == RewardWeights()
    assert cfg.robot == RobotParams() and cfg.graph.pinning.tolist() == [1.0, 0.0, 0.0, 0.0]


@pytest.mark.parametrize("name,value", [("arena_radius", 7.0), ("tau_max", (50.0, 20.0)), ("control_dt", 0.04),
                                        ("obs_mode", "full"), ("n_robots", 3)])
def test_make_config_reads_its_defaults_from_the_registry(monkeypatch, name, value):
    import dataclasses

    monkeypatch.setitem(keywords._BY_NAME, name, dataclasses.replace(keywords.param(name), default=value))
    assert getattr(make_config({}), name) == value


def test_the_registry_checks_values_with_the_parameters_name():
    with pytest.raises(ValueError, match="arena_radius must be finite and > 0"):
        make_config(arena_radius=-1.0)
    with pytest.raises(ValueError, match=r"obs_mode must be one of \('output', 'full'\)"):
        make_config(obs_mode="pixels")
    assert all(p.check is None or callable(p.check) for p in keywords.PARAMS)
    assert [p.default_text for p in keywords.PARAMS if p.name in ("tau_max", "max_cycles", "physics_dt")] == \
        ["0.001", "20 s / control_dt", "(200, 100)"]


def test_the_docstring_table_is_generated_from_the_registry():
    doc = PathFormationEnv.__doc__
    for p in keywords.PARAMS:
        assert f"| {p.name} | {p.type} | {p.default_text} | {p.doc} |" in doc, p.name


def test_the_api_doc_table_is_current():
    res = subprocess.run([sys.executable, str(ROOT / "tools" / "api_table.py"), "--check"], capture_output=True, text=True)
    assert res.returncode == 0, res.stderr


def test_the_env_docstring_has_the_metadata_table():
    doc = PathFormationEnv.__doc__
    for row in ("Import", "Actions", "Parallel API", "Manual Control", "Agents", "Action Shape", "Action Values",
                "Observation Shape", "Observation Values", "State Shape", "State Values"):
        assert re.search(rf"^\s*\| {row} +\|", doc, re.M), row
    assert "{" + "arguments_table}" not in doc


def test_help_of_parallel_env_is_the_env_reference_and_the_documented_class_path_works():
    import pydoc

    import fftenv

    text = pydoc.render_doc(fftenv.parallel_env, renderer=pydoc.plaintext)
    for part in ("## Observation Space", "## Rewards", "## Episode End", "| Parameter | Type | Default | Description |",
                 "## Version History"):
        assert part in text, part
    assert fftenv.parallel_env.PathFormationEnv is PathFormationEnv  # the path docs/api.md names
    assert "fftenv.parallel_env.PathFormationEnv" in (ROOT / "docs" / "api.md").read_text()


def test_the_versioned_module_only_reexports():
    assert sorted(path_formation_v1.__all__) == ["env", "parallel_env", "raw_env"]
    tree = ast.parse(Path(path_formation_v1.__file__).read_text())
    assert not [n.name for n in tree.body if isinstance(n, ast.ClassDef)]
    assert {n.name for n in tree.body if isinstance(n, ast.FunctionDef)} <= {"env", "parallel_env", "raw_env"}
    aec = path_formation_v1.env()
    aec.reset(seed=0)
    assert type(aec).__module__ == "fftenv.aec"


@pytest.mark.parametrize("mod", ["fftenv.config", "fftenv.scenarios", "fftenv.simulator", "fftenv.messages",
                                 "fftenv.sensing", "fftenv.termination", "fftenv.keywords", "fftenv.aec"])
def test_fftenv_modules_import_nothing_inside_functions_from_fftenv(mod):
    m = importlib.import_module(mod)
    tree = ast.parse(Path(m.__file__).read_text())
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom):
                    assert not (node.level or (node.module or "").startswith("fftenv")), (mod, fn.name)
                elif isinstance(node, ast.Import):
                    assert not any(a.name.startswith("fftenv") for a in node.names), (mod, fn.name)
