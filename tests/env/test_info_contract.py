"""The contract the MARL libraries rely on, checked without them (the ``clients`` tier runs the
libraries themselves): numeric infos with the same keys and dtypes in the four views (parallel,
AEC, Gymnasium, vector), the termination codes, ``state()`` in ``state_space``, Gymnasium 1.x's
vector env contract, Python's unknown-keyword ``TypeError`` text, loading by module-qualified id
without ``import fftenv``, and the views accepting and rejecting the same seeds, actions and
call orders with the same exception types."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode

import fftenv
from fftenv.gym_env import PathFormationGymEnv, PathFormationVectorEnv
from fftenv.infos import INFO_FIELDS, INFO_KEYS, TerminationCode, termination_reason
from fftenv.simulator import TERMINATION_REASONS
from fftenv_helpers import FAST

KW = dict(FAST, max_cycles=6)
N = 4
SPEC = {k: (shape, dt) for k, shape, dt, _ in INFO_FIELDS}
ROOT = Path(__file__).resolve().parents[2]


def assert_numeric(value, shape, dtype, where):
    arr = np.asarray(value)
    assert isinstance(value, (int, float, np.ndarray, np.number)) and not isinstance(value, bool), where
    assert arr.dtype.kind in "fiu", (where, arr.dtype)
    assert arr.shape == shape and arr.dtype == dtype, (where, arr.shape, arr.dtype, shape, dtype)


def par_infos(env, infos):
    for a in env.possible_agents:
        assert tuple(infos[a]) == INFO_KEYS, a
        for k, (shape, dt) in SPEC.items():
            assert_numeric(infos[a][k], shape, dt, (a, k))


def gym_info(info):
    assert tuple(info) == INFO_KEYS
    for k, (shape, dt) in SPEC.items():
        assert_numeric(info[k], (N, *shape), dt, k)


def vec_infos(infos, B):
    keys = [k for k in infos if not k.startswith("_") and k not in ("final_obs", "final_info")]
    assert keys == list(INFO_KEYS)
    for k, (shape, dt) in SPEC.items():
        assert_numeric(infos[k], (B, N, *shape), dt, k)
        mask = infos["_" + k]
        assert mask.dtype == bool and mask.shape == (B,) and mask.all(), k


# ----------------------------------------------------------------------------- numeric infos


def test_parallel_and_aec_infos_are_numeric_with_fixed_shapes():
    env = fftenv.parallel_env(**KW)
    _, infos = env.reset(seed=0)
    par_infos(env, infos)
    while env.agents:
        *_, infos = env.step({a: np.full(2, 0.3) for a in env.agents})
        par_infos(env, infos)
    aec = fftenv.env(**KW)
    aec.reset(seed=0)
    par_infos(aec, aec.infos)
    for agent in aec.agent_iter():
        *_, term, trunc, info = aec.last()
        assert tuple(info) == INFO_KEYS
        for k, (shape, dt) in SPEC.items():
            assert_numeric(info[k], shape, dt, (agent, k))
        aec.step(None if term or trunc else np.full(2, 0.3))


def test_gym_and_vector_infos_stack_the_parallel_ones():
    """One rule: info[k] of the Gymnasium env is the parallel infos[agent][k] stacked over the
    robots, the vector env's is that stacked over formations (same dtypes, same values)."""
    par, genv, venv = fftenv.parallel_env(**KW), PathFormationGymEnv(**KW), PathFormationVectorEnv(num_envs=2, **KW)
    _, pinf = par.reset(seed=3)
    _, ginf = genv.reset(seed=3)
    _, vinf = venv.reset(seed=3)
    acts = np.random.default_rng(0).uniform(-1.2, 1.2, (KW["max_cycles"], N, 2)).astype(np.float32)
    for k in range(KW["max_cycles"] + 1):
        gym_info(ginf)
        vec_infos(vinf, 2)
        src = vinf if k < KW["max_cycles"] else vinf["final_info"]  # the last step: before the same-step reset
        for key in INFO_KEYS:
            stacked = np.stack([pinf[a][key] for a in par.possible_agents])
            np.testing.assert_array_equal(ginf[key], stacked, err_msg=key)
            np.testing.assert_allclose(src[key][0], stacked, rtol=1e-12, atol=1e-12, err_msg=key)
            assert np.asarray(pinf["robot_1"][key]).dtype == ginf[key].dtype == src[key].dtype
        if k == KW["max_cycles"]:
            break
        *_, pinf = par.step({a: acts[k, i] for i, a in enumerate(par.possible_agents)})
        *_, ginf = genv.step(acts[k].reshape(-1))
        *_, vinf = venv.step(np.tile(acts[k].reshape(1, -1), (2, 1)))
    assert vinf["_final_info"].all() and vinf["final_info"]["_t"].all()
    assert (vinf["t"] == 0).all()  # the infos are those of the reset formations


def test_infos_are_fresh_arrays():
    genv = PathFormationGymEnv(**KW)
    _, info = genv.reset(seed=0)
    info["state"][:] = 1e9  # a consumer writing into the infos changes nothing in the env
    info2 = genv.step(np.zeros(2 * N, np.float32))[4]
    assert np.all(np.abs(info2["state"]) < 1e3) and np.all(np.abs(genv.par.sim.s) < 1e3)


# ----------------------------------------------------------------------------- termination codes


def test_termination_code_table():
    assert [c.value for c in TerminationCode] == [0, 1, 2, 3, 4]
    assert [termination_reason(c) for c in TerminationCode] == [None, *TERMINATION_REASONS]
    assert fftenv.TerminationCode is TerminationCode and fftenv.termination_reason is termination_reason
    api = (ROOT / "docs" / "api.md").read_text()
    doc = type(fftenv.parallel_env(**KW)).__doc__
    for c in TerminationCode:
        row = f"| {c.value} | {c.name.lower() if c else 'none'}"
        assert row in doc and row in api, row


@pytest.mark.parametrize("view", ["parallel", "aec", "gym", "vector"])
def test_a_fault_gives_its_code_in_every_view(view):
    kw = dict(KW, arena_radius=2.0)  # robot 4 starts about 3.5 m from its slot: left_arena at step 1
    code = TerminationCode.LEFT_ARENA
    if view == "parallel":
        env = fftenv.parallel_env(**kw)
        env.reset(seed=0)
        *_, infos = env.step({a: np.zeros(2) for a in env.agents})
        assert {i["termination_code"] for i in infos.values()} == {code}
        assert env.termination_reason == "left_arena"
    elif view == "aec":
        env = fftenv.env(**kw)
        env.reset(seed=0)
        for _ in range(N):
            env.step(np.zeros(2))
        assert {i["termination_code"] for i in env.infos.values()} == {code}
    elif view == "gym":
        env = gym.make("fftenv/PathFormation-v1", **kw)
        env.reset(seed=0)
        _, _, term, _, info = env.step(np.zeros(2 * N, np.float32))
        assert term and info["termination_code"].tolist() == [code] * N
        assert env.unwrapped.termination_reason == "left_arena"
    else:
        env = PathFormationVectorEnv(num_envs=2, **kw)
        env.reset(seed=0)
        _, _, term, _, info = env.step(np.zeros((2, 2 * N), np.float32))
        assert term.all() and (info["final_info"]["termination_code"] == code).all()
        assert env.termination_reasons.tolist() == ["left_arena"] * 2


# ----------------------------------------------------------------------------- state


def test_state_is_in_state_space_and_follows_its_layout():
    env = fftenv.parallel_env(**KW)
    with pytest.raises(RuntimeError, match="before reset"):
        env.state()
    _, infos = env.reset(seed=0)
    L = env.state_layout
    assert env.state_space.shape == (10 * N + 3,) and env.state_space.dtype == np.float32
    assert sorted(s.start for s in L.values())[0] == 0 and max(s.stop for s in L.values()) == 10 * N + 3
    for _ in range(3):
        s = env.state()
        assert s.dtype == np.float32 and env.state_space.contains(s)
        for i, a in enumerate(env.possible_agents, 1):
            x, y, th, v, om = infos[a]["state"]
            np.testing.assert_allclose(s[L[f"robot{i}_x"]], [x], rtol=1e-6)
            np.testing.assert_allclose(s[L[f"robot{i}_sin_theta"]], [np.sin(th)], atol=1e-6)
            np.testing.assert_allclose(s[L[f"robot{i}_e_p"]], infos[a]["e_p"], rtol=1e-5, atol=1e-6)
            np.testing.assert_allclose(s[L[f"robot{i}_slot_error"]], infos[a]["slot_error"], rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(s[L["phi"]], [infos["robot_1"]["phi"]], rtol=1e-6)
        *_, infos = env.step({a: np.full(2, 0.5) for a in env.agents})
    assert s[L["time_fraction"]][0] == pytest.approx(2 / KW["max_cycles"])


def test_aec_state():
    aec = fftenv.env(**KW)
    assert aec.state_space.shape == (10 * N + 3,)
    with pytest.raises(RuntimeError, match="before reset"):
        aec.state()
    aec.reset(seed=0)
    assert aec.state_space.contains(aec.state())
    np.testing.assert_array_equal(aec.state(), aec.unwrapped.state())


# ----------------------------------------------------------------------------- vector env contract


def test_vector_env_follows_gymnasium_1x():
    venv = gym.make_vec("fftenv/PathFormation-v1", num_envs=3, vectorization_mode="vector_entry_point", **KW)
    assert venv.metadata["autoreset_mode"] is AutoresetMode.SAME_STEP is venv.unwrapped.autoreset_mode
    obs, infos = venv.reset(seed=0)
    vec_infos(infos, 3)
    assert venv.unwrapped.np_random_seed == 0
    for _ in range(KW["max_cycles"] - 1):
        *_, infos = venv.step(venv.action_space.sample())
        assert "final_info" not in infos and "final_obs" not in infos
    _, _, term, trunc, infos = venv.step(venv.action_space.sample())
    assert trunc.all() and not term.any()
    for k in ("final_obs", "final_info"):
        assert infos["_" + k].dtype == bool and infos["_" + k].all()
    assert infos["final_obs"].shape == obs.shape
    vec_infos({k: v for k, v in infos["final_info"].items()}, 3)

    nxt = PathFormationVectorEnv(num_envs=2, autoreset_mode="NextStep", **KW)
    assert nxt.metadata["autoreset_mode"] is AutoresetMode.NEXT_STEP
    nxt.reset(seed=0)
    for _ in range(KW["max_cycles"]):
        *_, infos = nxt.step(np.zeros((2, 2 * N), np.float32))
    _, rew, term, trunc, infos = nxt.step(np.ones((2, 2 * N), np.float32))  # the void step that resets
    assert (rew == 0).all() and not (term | trunc).any() and (infos["t"] == 0).all()
    vec_infos(infos, 2)


def test_vector_env_info_keys_subset():
    venv = PathFormationVectorEnv(num_envs=2, info_keys=("termination_code", "reward_formation"), **KW)
    _, infos = venv.reset(seed=0)
    assert [k for k in infos if not k.startswith("_")] == ["reward_formation", "termination_code"]
    with pytest.raises(ValueError, match="info_keys must be a collection of keys"):
        PathFormationVectorEnv(num_envs=2, info_keys=("bogus",), **KW)


# ----------------------------------------------------------------------------- keywords and loading


@pytest.mark.parametrize("factory, owner", [
    (fftenv.parallel_env, "PathFormationEnv"), (fftenv.env, "PathFormationEnv"),
    (lambda **kw: gym.make("fftenv/PathFormation-v1", **kw), "PathFormationGymEnv"),
    (lambda **kw: gym.make_vec("fftenv/PathFormation-v1", num_envs=2, vectorization_mode="vector_entry_point", **kw),
     "PathFormationVectorEnv"),
])
def test_unknown_keyword_is_pythons_own_type_error(factory, owner):
    """TorchRL's GymEnv drops ``frameskip`` when the error contains Python's standard text."""
    with pytest.raises(TypeError) as err:
        factory(frameskip=4)
    assert str(err.value).startswith(f"{owner}.__init__() got an unexpected keyword argument 'frameskip'")


def test_gym_make_by_module_qualified_id_without_import():
    """Gymnasium 1.x has no plugin entry points any more; ``"fftenv:fftenv/PathFormation-v1"``
    imports the package and makes the env in a fresh interpreter."""
    code = ("import sys, gymnasium as gym; assert 'fftenv' not in sys.modules; "
            "e = gym.make('fftenv:fftenv/PathFormation-v1', control_dt=0.05, physics_dt=0.01); "
            "o, i = e.reset(seed=0); print(o.shape, sorted(i)[0])")
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")])}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["(88,)", "disturbance"]


# ----------------------------------------------------------------------------- the views agree


class View:
    """One interface over the four views: ``reset(seed)``, ``step(actions (N, 2))`` -> n_clipped."""

    def __init__(self, kind):
        self.kind = kind
        self.env = {"parallel": lambda: fftenv.parallel_env(**KW), "aec": lambda: fftenv.env(**KW),
                    "gym": lambda: gym.make("fftenv/PathFormation-v1", **KW).unwrapped,
                    "vector": lambda: PathFormationVectorEnv(num_envs=1, **KW)}[kind]()

    def reset(self, seed):
        return self.env.reset(seed=seed)

    def step(self, a):
        if self.kind == "parallel":
            return np.array([i["n_clipped"] for i in self.env.step(dict(zip(self.env.possible_agents, a)))[4].values()])
        if self.kind == "aec":
            for x in a:
                self.env.step(x)
            return np.array([self.env.infos[ag]["n_clipped"] for ag in self.env.possible_agents])
        flat = np.asarray(a).reshape(-1) if self.kind == "gym" else np.asarray(a).reshape(1, -1)
        info = self.env.step(flat)[4]
        return np.asarray(info["n_clipped"]).reshape(-1)


VIEWS = ["parallel", "aec", "gym", "vector"]


@pytest.mark.parametrize("view", VIEWS)
@pytest.mark.parametrize("seed", [None, 0, 7, np.int64(3), np.uint8(5), 2**40])
def test_the_same_seeds_are_accepted(view, seed):
    View(view).reset(seed)


@pytest.mark.parametrize("view", VIEWS)
@pytest.mark.parametrize("seed, exc", [(-1, ValueError), (np.int64(-3), ValueError), (1.5, TypeError),
                                       ("1", TypeError), (True, TypeError), ([1], TypeError)])
def test_the_same_seeds_are_rejected(view, seed, exc):
    with pytest.raises(exc, match="seed must be None or an integer >= 0"):
        View(view).reset(seed)


def test_the_same_seed_gives_the_same_start_in_every_view():
    firsts = []
    for v in VIEWS:
        view = View(v)
        view.reset(11)
        sim = view.env.par.sim if v == "gym" else view.env.unwrapped.sim
        firsts.append(sim.s[0].copy())
    for s in firsts[1:]:
        np.testing.assert_array_equal(s, firsts[0])


BAD_ACTIONS = [
    ("bool", np.ones((N, 2), bool)),
    ("complex", np.full((N, 2), 1j)),
    ("string", np.full((N, 2), "a")),
    ("object", np.full((N, 2), None, object)),
    ("nan", np.where(np.eye(N, 2) > 0, np.nan, 0.0)),
    ("inf", np.full((N, 2), -np.inf)),
]


@pytest.mark.parametrize("view", VIEWS)
@pytest.mark.parametrize("name, action", BAD_ACTIONS, ids=[b[0] for b in BAD_ACTIONS])
def test_the_same_actions_are_rejected(view, name, action):
    v = View(view)
    v.reset(0)
    with pytest.raises(ValueError, match="not finite" if name in ("nan", "inf") else "must be a real array"):
        v.step(action)


@pytest.mark.parametrize("view", VIEWS)
def test_out_of_range_actions_are_clipped_and_counted(view):
    v = View(view)
    v.reset(0)
    a = np.zeros((N, 2))
    a[0, 0], a[2, 1] = 3.0, -1.5
    assert v.step(a).tolist() == [1, 0, 1, 0]


@pytest.mark.parametrize("view", VIEWS)
def test_step_before_reset_is_a_runtime_error(view):
    with pytest.raises(RuntimeError, match="reset"):
        View(view).step(np.zeros((N, 2)))


@pytest.mark.parametrize("kw", [dict(), dict(disturbance="random", randomize_robot={"m": [0.8, 1.2]}, robot={"c_v": 0.1}),
                                dict(disturbance="none"), dict(disturbance="sinusoid", n_robots=6)])
def test_vector_infos_follow_their_definitions(kw):
    """``sigma`` and ``slot_error`` of the vector env against their definitions, written out here from the
    infos' state and disturbance: (5)-(6) ``sigma = ((d_v - c_v v) / m, (d_omega - c_omega omega) / I)`` and
    ``p_i - p_r(phi) - p_id``."""
    v = PathFormationVectorEnv(num_envs=17, **dict(KW, max_cycles=50), **kw)
    v.reset(seed=1)
    for _ in range(4):
        infos = v.step(np.random.default_rng(0).uniform(-1, 1, v.action_space.shape).astype(np.float32))[4]
    cfg, sim = v.config, v.sim
    s, phi = infos["state"], infos["phi"][:, 0]
    slot = s[..., :2] - cfg.path.point(phi)[:, None, :] - cfg.formation[None]
    np.testing.assert_allclose(infos["slot_error"], slot, rtol=1e-12, atol=1e-12)
    p = {k: np.broadcast_to(x, (v.num_envs, cfg.n_robots)) for k, x in sim.p.items()}
    m, I, c_v, c_om = p["m"], p["I"], p["c_v"], p["c_omega"]
    d = infos["disturbance"]
    sigma = np.stack([(-c_v * s[..., 3] + d[..., 0]) / m, (-c_om * s[..., 4] + d[..., 1]) / I], axis=-1)
    np.testing.assert_allclose(infos["sigma"], sigma, rtol=1e-12, atol=1e-12)
    assert np.abs(d).max() > 0 if kw.get("disturbance") != "none" else np.all(d == 0)
