"""The env under attack: limits before allocation, files that are not regular files, YAML bombs
and duplicate keys, values that would make observations non-finite, one call-order error type in
every view, reset options. Each case must be a named ``TypeError``/``ValueError`` (or
:class:`fftenv.ResetNeeded`) at once; nothing here allocates more than a few MB or waits.
"""

from __future__ import annotations

import os
import threading

import gymnasium as gym
import numpy as np
import pytest
from fftenv_helpers import FAST

import fftenv
from fftenv import limits
from fftenv.files import MAX_YAML_NODES, load_yaml, read_regular_file
from fftenv.gym_env import PathFormationGymEnv, PathFormationVectorEnv

pytestmark = pytest.mark.robustness

NAN, BIG = float("nan"), 1e308

#: (kwargs, exception, the message names ...): each would allocate GBs, never return, or overflow
LIMITS = [
    (dict(control_dt=50.0), ValueError, r"control_dt=50.0 is longer than the default episode of 20 s"),
    (dict(control_dt=1e308), ValueError, r"control_dt / physics_dt must be at most 100000 substeps"),
    (dict(control_dt=1.0, physics_dt=1e-9), ValueError, r"must be at most 100000 substeps"),
    (dict(control_dt=1e-300, physics_dt=1e-300), ValueError, r"physics_dt must be at least 1e-09 s"),
    (dict(max_cycles=10 ** 12), ValueError, r"max_cycles must be at most 10000000"),
    (dict(control_dt=1e-6, physics_dt=1e-6), ValueError, r"max_cycles must be at most 10000000"),  # derived: 2e7
    (dict(disturbance={"type": "random", "n_components": 10 ** 9}), ValueError, r"n_components must be at most 10000"),
    (dict(disturbance={"type": "random", "n_components": 2.5}), ValueError, r"n_components must be an integer"),
]


@pytest.mark.parametrize("kwargs, exc, match", LIMITS, ids=[repr(k)[:50] for k, _, _ in LIMITS])
def test_sizes_and_timing_over_the_limits_are_named_before_allocation(kwargs, exc, match):
    with pytest.raises(exc, match=match):
        fftenv.make_config(**kwargs)


def test_values_at_the_timing_limits_are_accepted():
    cfg = fftenv.make_config(control_dt=limits.MAX_SUBSTEPS * 1e-4, physics_dt=1e-4, max_cycles=1)
    assert cfg.n_substeps == limits.MAX_SUBSTEPS
    assert fftenv.make_config(control_dt=20.0, physics_dt=1.0).max_cycles == 1  # 20 s in one step


@pytest.mark.parametrize("num_envs, extra, match", [
    (10 ** 9, {}, r"num_envs must be at most 1048576"),
    (200_000, {"n_robots": 1024}, r"num_envs=200000 with 1024 robots .* over the limit of 268435456"),
])
def test_vector_env_sizes_are_checked_before_the_simulator_allocates(num_envs, extra, match):
    with pytest.raises(ValueError, match=match):
        PathFormationVectorEnv(num_envs=num_envs, **extra)
    with pytest.raises(ValueError, match=match):
        gym.make_vec("fftenv/PathFormation-v1", num_envs=num_envs, **extra)


def test_make_vec_refuses_a_render_mode():
    with pytest.raises(ValueError, match=r"render_mode must be None for the vector env.*'bogus'"):
        gym.make_vec("fftenv/PathFormation-v1", num_envs=2, render_mode="bogus")
    with pytest.raises(ValueError, match=r"render_mode must be one of"):
        fftenv.parallel_env(render_mode="bogus")


def test_cycles_for_names_the_horizon_instead_of_overflowing():
    assert limits.cycles_for(20.0, 0.02) == 1000 and limits.cycles_for(1e-9, 0.02) == 1
    with pytest.raises(ValueError, match=r"--horizon=1e\+306 s at control_dt=0.001 s is inf control steps"):
        limits.cycles_for(1e306, 1e-3, "--horizon")
    with pytest.raises(ValueError, match=r"must be finite and > 0"):
        limits.cycles_for(NAN, 1e-3)


# ------------------------------------------------------------------ files
def _read_soon(fn, timeout=10.0):
    """``fn()`` in a thread: a read that blocks (a FIFO) fails the test instead of hanging it."""
    box = {}
    t = threading.Thread(target=lambda: box.update(r=_call(fn)), daemon=True)
    t.start()
    t.join(timeout)
    assert not t.is_alive(), "the read blocked"
    return box["r"]


def _call(fn):
    try:
        return fn()
    except Exception as exc:  # noqa: BLE001 - returned for the assertion
        return exc


def test_a_fifo_scenario_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "x.yaml"
    os.mkfifo(fifo)
    err = _read_soon(lambda: fftenv.make_config(str(fifo)))
    assert isinstance(err, ValueError) and "is a FIFO; only regular files are read" in str(err)


def test_a_symlink_to_dev_zero_is_refused_before_reading(tmp_path):
    link = tmp_path / "z.yaml"
    os.symlink("/dev/zero", link)
    err = _read_soon(lambda: fftenv.make_config(str(link)))
    assert isinstance(err, ValueError) and "is a device" in str(err)


def test_a_folder_named_like_a_scenario_is_refused(tmp_path):
    (tmp_path / "d.yaml").mkdir()
    with pytest.raises(ValueError, match=r"d\.yaml: is a folder"):
        fftenv.make_config(str(tmp_path / "d.yaml"))


def test_read_regular_file_reads_at_most_the_limit(tmp_path):
    f = tmp_path / "f"
    f.write_bytes(b"x" * 100)
    assert read_regular_file(f, 100) == b"x" * 100
    with pytest.raises(ValueError, match=r"100 bytes is over the limit of 99 bytes"):
        read_regular_file(f, 99)


BOMB = "".join(f"{c}: &{c} [" + ", ".join([f"*{p}"] * 9) + "]\n" for p, c in zip("abcdefgh", "bcdefghi"))


def test_a_yaml_alias_bomb_is_refused_without_expanding_it(tmp_path):
    text = "a: &a [x, x, x, x, x, x, x, x, x]\n" + BOMB  # 463 bytes, 9**9 nodes expanded
    assert len(text) < 600
    with pytest.raises(ValueError, match=r"aliases expand to more than 2000000 nodes"):
        load_yaml(text, "bomb")
    f = tmp_path / "bomb.yaml"
    f.write_text(text)
    with pytest.raises(ValueError, match=r"bomb\.yaml: its aliases expand"):
        fftenv.make_config(str(f))


def test_yaml_aliases_within_the_limit_still_work():
    assert load_yaml("a: &x [1, 2]\nb: *x\n") == {"a": [1, 2], "b": [1, 2]}
    assert load_yaml("base: &b {n_robots: 3}\nother:\n  <<: *b\n  m: 1\n") == {"base": {"n_robots": 3},
                                                                              "other": {"n_robots": 3, "m": 1}}
    assert MAX_YAML_NODES >= 1_000_000


def test_deeply_nested_yaml_is_a_value_error():
    with pytest.raises(ValueError, match="nested too deeply|cannot be read"):
        load_yaml("[" * 5_000, "deep")


@pytest.mark.parametrize("name, text", [("dup.yaml", "n_robots: 4\nn_robots: 5\n"),
                                        ("dup.json", '{"n_robots": 4, "n_robots": 5}'),
                                        ("nested.yaml", "path:\n  type: circle\n  radius: 3\n  radius: 4\n")])
def test_duplicate_keys_in_a_scenario_file_are_refused(tmp_path, name, text):
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(ValueError, match=r"duplicate key '(n_robots|radius)'"):
        fftenv.make_config(str(f))


# ------------------------------------------------------------------ finite in, finite out
NON_FINITE = [
    dict(path={"type": "circle", "center": [NAN, 0.0]}),
    dict(path={"type": "circle", "radius": BIG}),
    dict(path={"type": "line", "start": [BIG, 0.0]}),
    dict(path={"type": "line", "direction": [BIG, 0.0]}),
    dict(path={"type": "sine", "amplitude": BIG}),
    dict(path={"type": "figure_eight", "center": [0.0, -BIG]}),
    dict(path={"type": "paper", "radius": BIG}),
    dict(path={"type": "circle", "k": BIG}),
    dict(sensing={"noise": BIG}),
    dict(sensing={"noise": [1.0, BIG]}),
    dict(sensing={"bias": BIG}),
    dict(leader={"mode": "fixed", "v_s": BIG}),
]


@pytest.mark.parametrize("kwargs", NON_FINITE, ids=[repr(k)[:60] for k in NON_FINITE])
def test_parameters_that_would_make_observations_non_finite_are_named(kwargs):
    key = next(iter(kwargs))
    with pytest.raises(ValueError, match=rf"{key}"):
        fftenv.make_config(**kwargs)


@pytest.mark.parametrize("kwargs", [
    dict(sensing={"noise": 1e3, "bias": 1e3}),
    dict(path={"type": "circle", "center": [1e6, -1e6], "radius": 1e6, "k": 1e3}),
    dict(leader={"mode": "fixed", "v_s": 1e3}),
], ids=["sensing", "path", "v_s"])
def test_values_at_the_bounds_give_finite_observations_and_rewards(kwargs):
    env = fftenv.parallel_env(**FAST, **kwargs)
    obs, _ = env.reset(seed=0)
    for _ in range(5):
        assert all(np.all(np.isfinite(o)) for o in obs.values())
        if not env.agents:
            break
        obs, rew, *_ = env.step({a: np.zeros(2, np.float32) for a in env.agents})
        assert all(np.isfinite(r) for r in rew.values())
    assert np.all(np.isfinite(env.state()))


# ------------------------------------------------------------------ call order: one type in every view
def _views():
    par = fftenv.parallel_env(**FAST)
    return {
        "parallel": par,
        "parallel_rgb": fftenv.parallel_env(render_mode="rgb_array", **FAST),
        "aec": fftenv.env(**FAST),
        "aec_rgb": fftenv.env(render_mode="rgb_array", **FAST),
        "gym_make": gym.make("fftenv/PathFormation-v1", **FAST),
        "gym_make_rgb": gym.make("fftenv/PathFormation-v1", render_mode="rgb_array", **FAST),
        "gym_class": PathFormationGymEnv(**FAST),
        "vector": PathFormationVectorEnv(num_envs=2, **FAST),
        "make_vec": gym.make_vec("fftenv/PathFormation-v1", num_envs=2, **FAST),
    }


def _step(name, env):
    if name.startswith("parallel"):
        return env.step({a: np.zeros(2, np.float32) for a in env.possible_agents})
    if name.startswith("aec"):
        return env.step(np.zeros(2, np.float32))
    return env.step(env.action_space.sample())


@pytest.mark.parametrize("view", ["parallel", "parallel_rgb", "aec", "aec_rgb", "gym_make", "gym_make_rgb",
                                  "gym_class", "vector", "make_vec"])
def test_step_and_render_before_reset_raise_reset_needed_in_every_view(view):
    env = _views()[view]
    with pytest.raises(fftenv.ResetNeeded, match=r"step\(\) called .*reset\(\)"):
        _step(view, env)
    if view.endswith("_rgb"):
        with pytest.raises(fftenv.ResetNeeded, match=r"render\(\) called before reset\(\)"):
            env.render()
    assert issubclass(fftenv.ResetNeeded, RuntimeError) and issubclass(fftenv.ResetNeeded, gym.error.ResetNeeded)


@pytest.mark.parametrize("view", ["parallel", "aec", "gym_make"])
def test_step_after_the_episode_ended_raises_reset_needed(view):
    env = _views()[view]
    env.reset(seed=0)
    if view == "aec":
        for _ in env.agent_iter():
            _, _, term, trunc, _ = env.last()
            env.step(None if term or trunc else np.zeros(2, np.float32))
    elif view == "parallel":
        while env.agents:
            _step(view, env)
    else:
        done = False
        while not done:
            _, _, term, trunc, _ = _step(view, env)
            done = term or trunc
    with pytest.raises(fftenv.ResetNeeded, match="reset"):
        _step(view, env)


def test_state_before_reset_is_reset_needed():
    with pytest.raises(fftenv.ResetNeeded, match=r"state\(\) called before reset\(\)"):
        fftenv.parallel_env(**FAST).state()
    with pytest.raises(fftenv.ResetNeeded, match=r"state\(\) called before reset\(\)"):
        fftenv.env(**FAST).state()


@pytest.mark.parametrize("view", ["gym_make", "gym_class", "vector", "make_vec"])
def test_gymnasium_views_refuse_reset_options_they_do_not_honour(view):
    env = _views()[view]
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['reset_mask'\]; this env takes no reset options"):
        env.reset(seed=0, options={"reset_mask": np.ones(2, bool)})
    env.reset(seed=0, options={})  # Gymnasium's check_env passes an empty dict


@pytest.mark.parametrize("view", ["parallel", "aec", "gym_make", "vector"])
def test_reset_options_of_another_type_are_a_type_error(view):
    with pytest.raises(TypeError, match=r"options must be None or a dict, got list"):
        _views()[view].reset(seed=0, options=["x"])


def test_pettingzoo_views_accept_a_dict_of_options_as_their_api_requires():
    env = fftenv.parallel_env(**FAST)
    a, _ = env.reset(seed=3)
    b, _ = env.reset(seed=3, options={"options": 1})  # pettingzoo.test.api_test's call
    assert all(np.array_equal(a[k], b[k]) for k in a)
