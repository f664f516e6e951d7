"""Bad input, the env side: nested specs named by their full key path (and the file they came
from), documented size limits checked before allocation, extreme values rejected at construction,
and scenario files (relative bases, cycles, a changed team size, empty and oversized files)."""

from __future__ import annotations

import json

import numpy as np
import pytest
import yaml

import fftenv
from fftenv import scenarios
from fftenv.config import MAX_COORDINATE, MAX_DELAY_STEPS, MAX_GRAPH_WEIGHT, MAX_NEIGHBOUR_SLOTS, MAX_ROBOTS

pytestmark = pytest.mark.robustness

NESTED = [
    (dict(sensing={"delay": float("inf")}), "sensing.delay"),
    (dict(sensing={"delay": "2"}), "sensing.delay"),
    (dict(sensing={"delay": 1.5}), "sensing.delay"),
    (dict(sensing={"noise": "x"}), "sensing.noise"),
    (dict(sensing={"bias": [1, "a"]}), "sensing.bias"),
    (dict(sensing={"quantization": [[1, 2], [3]]}), "sensing.quantization"),
    (dict(comm={"dropout": "x"}), "comm.dropout"),
    (dict(comm={"dropout": [0.1]}), "comm.dropout"),
    (dict(comm={"dropout": float("nan")}), "comm.dropout"),
    (dict(comm={"delay": "x"}), "comm.delay"),
    (dict(comm={"delay": True}), "comm.delay"),
    (dict(comm={"delay": [[0, "a"]]}), "comm.delay"),
    (dict(comm={"delay": float("inf")}), "comm.delay"),
    (dict(comm={"topologies": ["tree"], "switch_period": "x"}), "comm.switch_period"),
    (dict(comm={"topologies": "chain", "switch_period": 1.0}), "comm.topologies"),
    (dict(actuation={"lag": "x"}), "actuation.lag"),
    (dict(actuation={"rate_limit": "fast"}), "actuation.rate_limit"),
    (dict(randomize_robot={"m": [1]}), "randomize_robot.m"),
    (dict(randomize_robot={"I": "x"}), "randomize_robot.I"),
    (dict(randomize_robot={"r": [1, 2, 3]}), "randomize_robot.r"),
]


@pytest.mark.parametrize("kw, path", NESTED, ids=[p + "=" + repr(list(k.values())[0]) for k, p in NESTED])
def test_nested_spec_errors_name_the_key_path(kw, path):
    with pytest.raises((ValueError, TypeError), match=path.replace(".", r"\.")):
        fftenv.make_config(**kw)


def test_nested_errors_from_a_file_name_the_file(tmp_path):
    for i, (kw, path) in enumerate(NESTED[:6] + [(dict(n_robots="four"), "n_robots")]):
        f = tmp_path / f"s{i}.yaml"
        f.write_text(yaml.safe_dump(kw) if "inf" not in repr(kw) else "sensing: {delay: .inf}\n")
        with pytest.raises((ValueError, TypeError)) as exc:
            fftenv.parallel_env(scenario=str(f))
        assert path in str(exc.value) and str(f) in str(exc.value)


SIZES = [
    (dict(n_robots=MAX_ROBOTS + 1), "n_robots"),
    (dict(n_robots=10 ** 12), "n_robots"),
    (dict(neighbour_slots=MAX_NEIGHBOUR_SLOTS + 1), "neighbour_slots"),
    (dict(neighbour_slots=10 ** 12), "neighbour_slots"),
    (dict(sensing={"delay": MAX_DELAY_STEPS + 1}), "sensing.delay"),
    (dict(sensing={"delay": 10 ** 15}), "sensing.delay"),
    (dict(comm={"delay": 10 ** 15}), "comm.delay"),
    (dict(comm={"delay": (np.eye(4, dtype=int) * (MAX_DELAY_STEPS + 1)).tolist()}), "comm.delay"),
]


@pytest.mark.parametrize("kw, name", SIZES, ids=[n + "=" + str(list(k.values())[0])[:12] for k, n in SIZES])
def test_sizes_over_the_documented_limits_fail_before_allocation(kw, name):
    # a raw MemoryError (or the OOM killer) would be the allocation; the error comes first
    with pytest.raises(ValueError, match=rf"{name.replace('.', chr(92) + '.')} must be at most .*documented limit"):
        fftenv.make_config(**kw)


def test_sizes_at_the_limits_are_accepted():
    cfg = fftenv.make_config(sensing={"delay": MAX_DELAY_STEPS}, comm={"delay": 3})
    assert cfg.sensing.delay == MAX_DELAY_STEPS


EXTREME = [
    (dict(init_pose=[[1e30, 0.0, 0.0]] * 4), "init_pose"),
    (dict(init_pose=[[0.0, 0.0, -1e300]] * 4), "init_pose"),
    (dict(formation=[[1e300, 0.0]] * 4), "formation"),
    (dict(init_phi=1e300, path="line"), "init_phi"),
    (dict(init_pose_noise=[1e200, 0.0]), "init_pose_noise"),
    (dict(graph={"adjacency": (np.eye(4, k=-1) * 1e300).tolist(), "pinning": [1, 0, 0, 0]}), "graph"),
    (dict(graph={"adjacency": np.eye(4, k=-1).tolist(), "pinning": [1e30, 0, 0, 0]}), "graph"),
]


@pytest.mark.parametrize("kw, name", EXTREME, ids=[n for _, n in EXTREME])
def test_extreme_finite_values_are_rejected_at_construction(kw, name):
    with pytest.raises(ValueError, match=rf"^{name}.*(float32 observations)"):
        fftenv.parallel_env(**kw)


def test_values_at_the_magnitude_limits_give_finite_observations():
    w, c = MAX_GRAPH_WEIGHT, MAX_COORDINATE
    env = fftenv.parallel_env(graph={"adjacency": (np.eye(4, k=-1) * w).tolist(), "pinning": [w, 0, 0, 0]},
                              init_pose=[[c, -c, c]] * 4, formation=[[c, -c], [-c, c], [c, c], [-c, -c]],
                              obs_mode="full", max_cycles=3)
    obs, _ = env.reset(seed=0)
    while env.agents:
        assert all(np.all(np.isfinite(o)) for o in obs.values())
        obs, rew, *_ = env.step({a: env.action_space(a).sample() for a in env.agents})
        assert all(np.isfinite(r) for r in rew.values())


# ------------------------------------------------------------------ scenario files
def test_relative_base_resolves_against_the_including_file(tmp_path, monkeypatch):
    (tmp_path / "sub").mkdir()
    (tmp_path / "common.yaml").write_text("base: paper\nmax_cycles: 7\n")
    (tmp_path / "sub" / "child.yaml").write_text("base: ../common.yaml\ncontrol_dt: 0.05\n")
    (tmp_path / "sub" / "common.yaml").write_text("max_cycles: 99\n")  # a decoy next to the cwd-relative path
    monkeypatch.chdir(tmp_path / "sub")
    cfg = fftenv.make_config(str(tmp_path / "sub" / "child.yaml"))
    assert cfg.max_cycles == 7 and cfg.control_dt == 0.05
    (tmp_path / "sub" / "lost.yaml").write_text("base: nowhere.yaml\n")
    with pytest.raises(ValueError, match=r"nowhere\.yaml does not exist \(named as base: in .*lost\.yaml\)"):
        fftenv.make_config(str(tmp_path / "sub" / "lost.yaml"))


def test_base_cycles_are_named_as_cycles(tmp_path, monkeypatch):
    (tmp_path / "a.yaml").write_text("base: b.json\n")
    (tmp_path / "b.json").write_text(json.dumps({"base": "a.yaml"}))
    (tmp_path / "self.toml").write_text('base = "self.toml"\n')
    with pytest.raises(ValueError, match=r"base cycle .*a\.yaml -> .*b\.json -> .*a\.yaml"):
        fftenv.make_config(str(tmp_path / "a.yaml"))
    with pytest.raises(ValueError, match=r"base cycle .*self\.toml -> .*self\.toml"):
        fftenv.make_config(str(tmp_path / "self.toml"))
    monkeypatch.setitem(scenarios.SCENARIOS, "loop_a", {"base": "loop_b"})
    monkeypatch.setitem(scenarios.SCENARIOS, "loop_b", {"base": "loop_a"})
    with pytest.raises(ValueError, match="base cycle loop_a -> loop_b -> loop_a"):
        fftenv.make_config("loop_a")


@pytest.mark.parametrize("n", [2, 6, 9])
def test_a_derived_scenario_with_another_team_size_works_like_the_keyword(tmp_path, n):
    f = tmp_path / "team.yaml"
    f.write_text(f"base: paper\nn_robots: {n}\n")
    a, b = fftenv.make_config(str(f)), fftenv.make_config("paper", n_robots=n)
    for k in ("init_pose", "formation"):
        np.testing.assert_array_equal(getattr(a, k), getattr(b, k))
    np.testing.assert_array_equal(a.graph.adjacency, b.graph.adjacency)
    # an explicit layout of the derived file still wins
    f.write_text(f"base: paper\nn_robots: 2\ninit_pose: [[0, 0, 0], [1, 1, 0]]\n")
    assert fftenv.make_config(str(f)).init_pose.tolist() == [[0, 0, 0], [1, 1, 0]]


@pytest.mark.parametrize("name, text", [("e.yaml", ""), ("e.yml", "\n  \n"), ("e.json", " \n"), ("e.toml", ""),
                                        ("c.yaml", "# only a comment\n"), ("c.toml", "# nothing\n\n")])
def test_empty_files_are_an_error_in_every_format(tmp_path, name, text):
    f = tmp_path / name
    f.write_text(text)
    with pytest.raises(ValueError, match=rf"{name}: the file is empty"):
        fftenv.make_config(str(f))


def test_explicit_empty_mappings_are_the_defaults(tmp_path):
    for name, text in (("d.yaml", "{}\n"), ("d.json", "{}")):
        (tmp_path / name).write_text(text)
        assert fftenv.make_config(str(tmp_path / name)).n_robots == 4


def test_oversized_files_are_refused_before_parsing(tmp_path, monkeypatch):
    f = tmp_path / "big.yaml"
    f.write_text("max_cycles: 5\n" + "#" * scenarios.MAX_SCENARIO_BYTES)

    def no_parse(*_):
        raise AssertionError("parsed")

    monkeypatch.setattr(scenarios.yaml, "safe_load", no_parse)
    with pytest.raises(ValueError, match=r"big\.yaml: \d+ bytes is over the limit of 1048576 bytes"):
        fftenv.make_config(str(f))
