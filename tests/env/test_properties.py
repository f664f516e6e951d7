"""Property-based tests (hypothesis) over random valid and invalid configurations.

Valid: N from 1 to 32, random graphs with a directed spanning tree rooted at the leader,
every path, shape, disturbance family, action and observation mode, and several dt's.
Asserted: finite observations and rewards, spaces contain the observations, bit-identical
replays from the same seed over full episodes, and ``reset(seed)`` after any history gives
the same first observation. Invalid: bad values of every parameter raise ``ValueError`` or
``TypeError`` naming the parameter, bad actions name the agent, and the interpreter and the
env survive. Example counts come from the hypothesis profile (tests/conftest.py).
"""

from __future__ import annotations

import copy

import numpy as np
import pytest
from hypothesis import given, note
from hypothesis import strategies as st

import fftenv
from fftenv.formation import FORMATION_NAMES
from fftenv.graph import Graph
from fftenv.paths import PATH_NAMES
from fftenv.scenarios import SCENARIOS
from fftenv_helpers import assert_outputs_equal, run_episode, strict_warnings

pytestmark = pytest.mark.robustness

# ----------------------------------------------------------------------------- valid configs


@st.composite
def spanning_graphs(draw, n):
    """A random directed graph in which every robot is reachable from the leader: a random
    spanning tree (robots in random order, each receiving from an earlier one or the leader),
    plus random extra edges and extra pinned robots, with random weights."""
    order = draw(st.permutations(range(n)))
    A, pin = np.zeros((n, n)), np.zeros(n)
    weight = st.sampled_from([1.0, 0.5, 2.0])
    pin[order[0]] = draw(weight)
    for k in range(1, n):
        parent = draw(st.integers(-1, k - 1))
        if parent < 0:
            pin[order[k]] = draw(weight)
        else:
            A[order[k], order[parent]] = draw(weight)
    for _ in range(draw(st.integers(0, min(n * 2, 12)))):
        i, j = draw(st.integers(0, n - 1)), draw(st.integers(0, n - 1))
        if i != j:
            A[i, j] = draw(weight)
    return {"adjacency": A.tolist(), "pinning": pin.tolist()}


@st.composite
def valid_configs(draw, max_robots=32):
    n = draw(st.integers(1, max_robots))
    physics_dt = draw(st.sampled_from([0.005, 0.01, 0.02]))
    ratio = draw(st.sampled_from([1, 2, 5]))
    graph = draw(st.one_of(st.sampled_from(["chain", "tree", "complete", "random_tree"]), spanning_graphs(n)))
    formation = draw(st.one_of(
        st.sampled_from(FORMATION_NAMES),
        st.builds(lambda seed, sc: (np.random.default_rng(seed).uniform(-1, 1, (n, 2)) * sc).tolist(),
                  st.integers(0, 2**16), st.floats(0.5, 10.0))))
    path = draw(st.one_of(st.sampled_from(PATH_NAMES), st.builds(
        lambda r, k: {"type": "circle", "radius": r, "k": k, "center": (1.0, -2.0)}, st.floats(2.0, 20.0), st.floats(0.05, 1.0))))
    disturbance = draw(st.sampled_from(["none", "paper", "constant", "sinusoid", "random",
                                        {"type": "random", "std": (4.0, 2.0), "bias_std": (0.5, 0.2)}]))
    kw = dict(
        n_robots=n, graph=graph, formation=formation, path=path, disturbance=disturbance,
        physics_dt=physics_dt, control_dt=ratio * physics_dt, max_cycles=draw(st.integers(1, 12)),
        leader=draw(st.sampled_from(["fixed", "adaptive"])), v_s=draw(st.floats(-1.0, 2.0)),
        action_mode=draw(st.sampled_from(["torque", "velocity"])), obs_mode=draw(st.sampled_from(["output", "full"])),
        init_pose_noise=draw(st.sampled_from([(0.0, 0.0), (0.3, 0.1), (1.0, 0.5)])), seed_graph=draw(st.integers(0, 100)),
    )
    if kw["action_mode"] == "torque" and draw(st.booleans()):
        kw["tau_max"] = draw(st.sampled_from([None, (50.0, 20.0), (1000.0, 500.0)]))
    return kw


def rollout_actions(seed, scale):
    """A deterministic random policy, some actions beyond [-1, 1] (clipped and counted)."""
    rng = np.random.default_rng(seed)
    return lambda env, obs, k: {a: (rng.uniform(-1, 1, 2) * scale).astype(np.float32) for a in env.agents}


@given(kw=valid_configs(), seed=st.integers(0, 2**31 - 1), scale=st.sampled_from([0.5, 1.0, 1.5]))
def test_random_valid_configs_are_finite_contained_and_replay_bit_for_bit(kw, seed, scale):
    note(repr(kw))
    with strict_warnings():
        env = fftenv.parallel_env(**kw)
        first = run_episode(env, seed, policy=rollout_actions(seed, scale))
        second = run_episode(fftenv.parallel_env(**kw), seed, policy=rollout_actions(seed, scale))
    assert len(first) >= 2
    for out in first:
        obs, infos = out[0], out[-1]
        for a, o in obs.items():
            assert np.all(np.isfinite(o)), a
            assert env.observation_space(a).contains(o), a
        if len(out) == 5:
            assert all(np.isfinite(r) for r in out[1].values())
            assert all(np.all(np.isfinite(i["state"])) for i in infos.values())
    end = first[-1]
    assert all(end[2].values()) or all(end[3].values())  # the episode ended: terminated or truncated
    assert_outputs_equal(first, second)


@given(kw=valid_configs(max_robots=12), seed=st.integers(0, 2**31 - 1),
       history=st.lists(st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 15), st.sampled_from([0.5, 1.0, 50.0])),
                        min_size=1, max_size=3))
def test_reset_seed_after_any_history_gives_the_same_first_observation(kw, seed, history):
    env = fftenv.parallel_env(**kw)
    obs0, infos0 = env.reset(seed=seed)
    for h_seed, steps, scale in history:  # other seeds, unseeded resets, partial and full episodes
        run_episode(env, h_seed, policy=rollout_actions(h_seed, scale), max_steps=steps)
        env.reset()
    obs1, infos1 = env.reset(seed=seed)
    from gymnasium.utils.env_checker import data_equivalence

    assert data_equivalence(obs0, obs1, exact=True)
    assert data_equivalence(infos0, infos1, exact=True)


@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 32), data=st.data())
def test_random_spanning_graphs_are_accepted(seed, n, data):
    spec = data.draw(spanning_graphs(n))
    g = Graph(np.array(spec["adjacency"]), np.array(spec["pinning"]))
    assert np.all(np.linalg.eigvals(g.H).real > 0)


# ----------------------------------------------------------------------------- invalid inputs

words = st.text(alphabet="abcxyz_", min_size=1, max_size=6)
not_finite = st.sampled_from([np.nan, np.inf, -np.inf])
non_positive = st.one_of(st.floats(max_value=0.0, allow_nan=False, allow_infinity=False), st.just(0))
junk = st.one_of(words, st.none(), st.just([1, [2]]), st.just({"a": 1}), st.just(object()))
bad_positive = st.one_of(non_positive, not_finite, words, st.none(), st.just(True))


def bad_pairs(entry):
    return st.one_of(st.tuples(entry, st.floats(0.1, 10)), st.tuples(st.floats(0.1, 10), entry),
                     st.just((1.0, 2.0, 3.0)), st.just([]), words, st.just([[1.0, 2.0]] * 2))


@st.composite
def unreachable_graphs(draw):
    """Random graphs in which at least one robot cannot hear the leader, even indirectly."""
    n = draw(st.integers(2, 8))
    cut = draw(st.integers(1, n - 1))  # robots >= cut receive only from each other, never pinned
    A = (np.array(draw(st.lists(st.booleans(), min_size=n * n, max_size=n * n))).reshape(n, n)).astype(float)
    A[:cut, cut:] = A[:cut, cut:]  # the reachable part may listen to the others
    A[cut:, :cut] = 0.0
    np.fill_diagonal(A, 0.0)
    pin = np.zeros(n)
    pin[:cut] = 1.0
    return n, {"adjacency": A.tolist(), "pinning": pin.tolist()}


@st.composite
def invalid_kwargs(draw):
    """(kwargs, the parameter name the error must mention)."""
    which = draw(st.sampled_from([
        "n_robots", "control_dt", "physics_dt", "max_cycles", "tau_max", "velocity_limits", "arena_radius",
        "max_speed", "inner_loop_gain", "init_pose_noise", "init_phi", "v_s", "leader", "reward_weights", "robot",
        "formation", "graph", "graph_values", "path", "disturbance", "obs_mode", "action_mode", "neighbour_slots",
        "render_trail", "init_pose", "seed_graph",
    ]))
    if which in ("n_robots", "max_cycles", "neighbour_slots", "render_trail"):
        v = draw(st.one_of(bad_positive, st.floats(1.1, 9.9).filter(lambda x: x != int(x))))
        if v is None and which in ("max_cycles", "neighbour_slots"):  # None means "the default" there
            v = -1
        return {which: v}, which
    if which in ("control_dt", "physics_dt", "arena_radius", "max_speed", "inner_loop_gain"):
        return {which: draw(bad_positive)}, which
    if which in ("tau_max", "velocity_limits"):
        return {which: draw(bad_pairs(st.one_of(non_positive, not_finite)))}, which
    if which == "init_pose_noise":
        return {which: draw(bad_pairs(st.one_of(st.floats(-10, -0.01), not_finite)))}, which
    if which in ("init_phi", "v_s"):
        return {which: draw(st.one_of(not_finite, junk))}, which
    if which == "leader":
        bad = draw(st.sampled_from([
            {"rho1": draw(st.one_of(non_positive, not_finite))}, {"rho2": draw(st.one_of(non_positive, not_finite))},
            {"beta_s": draw(st.one_of(st.floats(1.0, 5.0), non_positive, not_finite))},
            {"mode": draw(words)}, {draw(words): 1.0}, {"rho1": draw(words)}]))
        return {"leader": bad}, "leader"
    if which == "reward_weights":
        key = draw(st.sampled_from(["formation", "slot", "path_speed", "along_speed", "effort", "failure", "formaton"]))
        return {"reward_weights": {key: draw(st.one_of(st.floats(-10, -0.01), not_finite, junk))}}, "reward_weights"
    if which == "robot":
        key = draw(st.sampled_from(["m", "I", "r", "R"]))
        v = draw(st.one_of(non_positive, not_finite, st.just([0.3, 0.4]), st.just([0.3] * 5), words, st.just([[0.3]])))
        return {"robot": {key: v}}, "robot"
    if which == "formation":
        v = draw(st.one_of(words, st.just(np.zeros((3, 2))), st.just(np.zeros((4, 3))),
                           st.just([[0.0, 0.0]] * 3 + [[np.nan, 0.0]]), st.just([["a", "b"]] * 4)))
        return {"formation": v}, "formation"
    if which == "graph":
        n, spec = draw(unreachable_graphs())
        return {"n_robots": n, "graph": spec}, "not reachable from the leader"
    if which == "graph_values":
        A = np.eye(3, k=-1)
        i, j = draw(st.integers(0, 2)), draw(st.integers(0, 2))
        A[i, j] = draw(st.one_of(st.floats(-5, -0.01), not_finite, st.just(1.0) if i == j else st.just(-1.0)))
        return {"n_robots": 3, "graph": {"adjacency": A.tolist(), "pinning": [1, 0, 0]}}, "graph"
    if which == "path":
        kind = draw(st.sampled_from(["paper", "circle", "figure_eight", "sine"]))
        key = {"paper": "radius", "circle": "radius", "figure_eight": "a", "sine": "speed"}[kind]
        return {"path": {"type": kind, draw(st.sampled_from([key, "k"])): draw(st.one_of(non_positive, not_finite, words))}}, "path"
    if which == "disturbance":
        bad = draw(st.sampled_from([
            {"type": "paper", "scale": draw(st.one_of(st.floats(-10, -0.01), not_finite, words))},
            {"type": "random", "std": draw(bad_pairs(st.one_of(st.floats(-10, -0.01), not_finite)))},
            {"type": "random", "f_max": draw(st.one_of(non_positive, not_finite))},
            {"type": "constant", "value": draw(st.one_of(st.just([1.0, np.nan]), st.just(np.ones((3, 2))), st.just([1.0])))},
            {"type": draw(words)}]))
        return {"disturbance": bad}, "disturbance"
    if which in ("obs_mode", "action_mode"):
        return {which: draw(st.one_of(words, st.none(), st.just(3)))}, which
    if which == "init_pose":
        return {which: draw(st.one_of(words, st.just(np.zeros((3, 3))), st.just(np.full((4, 3), np.nan)), st.just(np.zeros(12))))}, which
    if which == "seed_graph":
        return {"seed_graph": draw(st.one_of(st.integers(max_value=-1), words, st.floats(0.5, 3.5)))}, "seed_graph"
    raise AssertionError(which)  # pragma: no cover


@given(case=invalid_kwargs())
def test_random_invalid_inputs_raise_the_documented_error(case):
    kwargs, name = case
    note(repr(kwargs))
    before = copy.deepcopy(SCENARIOS)
    with pytest.raises((ValueError, TypeError)) as err:
        fftenv.parallel_env(**kwargs)
    assert name in str(err.value), f"{err.value!r} does not name {name!r}"
    assert SCENARIOS == before
    # the interpreter and the package are unharmed: a valid env still builds and steps
    env = fftenv.parallel_env(control_dt=0.05, physics_dt=0.05, max_cycles=2)
    env.reset(seed=0)
    env.step({a: np.zeros(2) for a in env.agents})


bad_action = st.one_of(
    st.sampled_from([np.nan, np.inf, -np.inf]).map(lambda x: np.array([0.0, x])),
    st.integers(0, 5).filter(lambda k: k != 2).map(np.zeros),
    st.just(np.zeros((2, 1))), st.just(np.array(["a", "b"])), st.just(np.array([True, True])),
    st.just(None), st.just({"x": 1}), st.just([1.0, [2.0]]),
)


@given(agent=st.integers(0, 3), action=bad_action, seed=st.integers(0, 100))
def test_random_invalid_actions_name_the_agent(agent, action, seed):
    env = fftenv.parallel_env(control_dt=0.05, physics_dt=0.01, max_cycles=5, disturbance="random")
    env.reset(seed=seed)
    acts = {a: np.zeros(2) for a in env.agents}
    name = env.possible_agents[agent]
    acts[name] = action
    with pytest.raises(ValueError) as err:
        env.step(acts)
    assert repr(name) in str(err.value)
    assert env.sim.steps[0] == 0 and env.agents == env.possible_agents
    _, rew, *_ = env.step({a: np.zeros(2) for a in env.agents})
    assert all(np.isfinite(r) for r in rew.values())
