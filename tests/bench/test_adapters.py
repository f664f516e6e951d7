"""The NumPy adapter of exported BenchMARL and RLlib policies (``benchmarl:DIR``, ``rllib:DIR``): its forward
against the formulas written out, its checks of a folder, its fit rules, and the runner and entry rules
on a tiny folder built here. The equality with the libraries' own policies is in the client tiers
(tests/clients/test_benchmarl_export.py, tests/rl/test_rllib.py)."""

from __future__ import annotations

import io
import json

import numpy as np
import pytest
import yaml

from baselines.bench import adapters, entries, policies
from baselines.bench.runner import run_task
from baselines.bench.tasks import load_task

from fftenv_helpers import Payload

TRAIN_KW = load_task("nominal-v1").env_kwargs("train")


def _write(folder, library="benchmarl", hidden=(5,), obs_dim=29, seed=3, norm=False, scale=1.0, n_agents=4,
           env_kwargs=TRAIN_KW, **spec_over):
    rng = np.random.default_rng(seed)
    sizes = [obs_dim, *hidden, 4]
    arrays = {}
    for k, (i, o) in enumerate(zip(sizes, sizes[1:])):
        arrays[f"w{k}"] = (scale * rng.standard_normal((o, i)) / np.sqrt(i)).astype(np.float32)
        arrays[f"b{k}"] = (0.1 * rng.standard_normal(o)).astype(np.float32)
    obs_norm = None
    if norm:
        arrays["obs_mean"] = rng.standard_normal((n_agents, obs_dim))
        arrays["obs_std"] = rng.uniform(0.5, 2.0, (n_agents, obs_dim))
        obs_norm = {"kind": "per_robot_mean_std", "eps": 1e-6, "clip": 10.0,
                    "agents": [f"robot_{i + 1}" for i in range(n_agents)]}
    head = {"kind": "tanh_normal", "loc": [0, 2], "low": [-1.0, -1.0], "high": [1.0, 1.0], "safe_tanh_eps": 1e-6} \
        if library == "benchmarl" else {"kind": "gaussian_mean_clip", "loc": [0, 2], "low": [-1.0, -1.0], "high": [1.0, 1.0]}
    spec = {"format": "fftenv-mlp-policy", "version": 1, "library": library, "obs_dim": obs_dim, "n_agents": n_agents,
            "layers": [{"in": i, "out": o} for i, o in zip(sizes, sizes[1:])], "activation": "tanh",
            "obs_normalization": obs_norm, "head": head,
            "training": {"seed": seed, "frames": 1000, "robot_transitions": 4000, "wall_s": 1.5, "algorithm": "mappo",
                         "env_kwargs": env_kwargs, "config": {"lr": 3e-4}}}
    spec.update(spec_over)
    folder.mkdir(parents=True, exist_ok=True)
    np.savez(folder / "policy.npz", **arrays)
    (folder / "policy.json").write_text(json.dumps(spec))
    return arrays


def _by_hand(arrays, obs, kind, norm=False):
    x = np.asarray(obs, float)
    if norm:
        x = np.clip((x - arrays["obs_mean"]) / (arrays["obs_std"] + 1e-6), -10, 10)
    n = len([k for k in arrays if k.startswith("w")])
    for k in range(n):
        x = x @ arrays[f"w{k}"].astype(float).T + arrays[f"b{k}"]
        x = np.tanh(x) if k < n - 1 else x
    loc = x[..., :2]
    return np.clip(np.tanh(loc), -1 + 1e-6, 1 - 1e-6) if kind == "benchmarl" else np.clip(loc, -1, 1)


def _obs(seed=0, B=3, N=4, D=29, scale=3.0):
    return np.random.default_rng(seed).standard_normal((B, N, D)) * scale


@pytest.mark.parametrize("library, norm", [("benchmarl", False), ("rllib", True)])
def test_forward_is_the_written_formula(tmp_path, library, norm):
    arrays = _write(tmp_path / "p", library, hidden=(6, 5), norm=norm, scale=4.0)
    pol = adapters.ExportedPolicy(str(tmp_path / "p"), load_task("nominal-v1").config("train"), library=library)
    obs = _obs()
    got = pol.act_batch(obs)
    np.testing.assert_allclose(got, _by_hand(arrays, obs, library, norm), rtol=0, atol=1e-12)
    assert np.abs(got).max() > 0.99 and np.all(np.abs(got) <= 1.0)  # the heads' bounds are reached


def test_the_head_maps_onto_other_bounds(tmp_path):
    arrays = _write(tmp_path / "p", head={"kind": "tanh_normal", "loc": [2, 4], "low": [0.0, -2.0], "high": [1.0, 2.0],
                                          "safe_tanh_eps": 0.0})
    pol = adapters.ExportedPolicy(str(tmp_path / "p"), load_task("nominal-v1").config("train"))
    obs = _obs()
    x = np.tanh(obs @ arrays["w0"].astype(float).T + arrays["b0"]) @ arrays["w1"].astype(float).T + arrays["b1"]
    t = np.tanh(x[..., 2:4])
    np.testing.assert_allclose(pol.act_batch(obs), np.array([0.0, -2.0]) + np.array([1.0, 4.0]) * (t + 1) / 2,
                               atol=1e-12, rtol=0)


@pytest.mark.parametrize("mutate, match", [
    (lambda s: s.update(format="other"), "format"),
    (lambda s: s.update(library="tianshou"), "library"),
    (lambda s: s["layers"][0].update(out=7), "chain"),
    (lambda s: s.update(activation="gelu"), "activation"),
    (lambda s: s["head"].update(kind="beta"), "head.kind"),
    (lambda s: s["head"].update(loc=[0, 3]), "head.loc"),
    (lambda s: s["head"].update(low=[1.0, 1.0]), "head.high must be > head.low"),
    (lambda s: s.update(obs_dim=30), "obs_dim"),
])
def test_bad_policy_json_is_refused_naming_the_rule(tmp_path, mutate, match):
    _write(tmp_path / "p")
    spec = json.loads((tmp_path / "p" / "policy.json").read_text())
    mutate(spec)
    (tmp_path / "p" / "policy.json").write_text(json.dumps(spec))
    with pytest.raises(ValueError, match=match):
        adapters.load_exported(str(tmp_path / "p"))


def test_a_pickled_array_is_never_loaded(tmp_path):
    arrays = _write(tmp_path / "p")
    buf = io.BytesIO()
    obj = np.empty(1, dtype=object)
    marker = tmp_path / "ran"
    obj[0] = Payload(marker)
    np.savez(buf, **arrays, extra=obj)
    (tmp_path / "p" / "policy.npz").write_bytes(buf.getvalue())
    with pytest.raises(ValueError, match="policy.npz"):
        adapters.load_exported(str(tmp_path / "p"))
    assert not marker.exists()
    np.load(tmp_path / "p" / "policy.npz", allow_pickle=True)["extra"]  # what a pickle-reading loader would run
    assert marker.exists()


def test_missing_or_misshapen_arrays_are_refused(tmp_path):
    arrays = _write(tmp_path / "p")
    del arrays["b1"]
    np.savez(tmp_path / "p" / "policy.npz", **arrays)
    with pytest.raises(ValueError, match="must hold exactly"):
        adapters.load_exported(str(tmp_path / "p"))
    arrays["b1"] = np.zeros(3)
    np.savez(tmp_path / "p" / "policy.npz", **arrays)
    with pytest.raises(ValueError, match="b1 must be finite of shape"):
        adapters.load_exported(str(tmp_path / "p"))


def test_the_spec_must_name_the_folders_library(tmp_path):
    _write(tmp_path / "p", "benchmarl")
    with pytest.raises(ValueError, match="library must be 'rllib'"):
        policies.make_policy(f"rllib:{tmp_path / 'p'}", load_task("nominal-v1").config(), sim=None)


def test_fit_rules(tmp_path):
    _write(tmp_path / "b", "benchmarl")
    _write(tmp_path / "r", "rllib", norm=True)
    team16 = load_task("team16-v1").config()
    assert adapters.ExportedPolicy(str(tmp_path / "b"), team16).act_batch(_obs(N=16)).shape == (3, 16, 2)
    with pytest.raises(policies.ModelDoesNotFit, match="per robot for n_robots=4.*n_robots=16"):
        adapters.ExportedPolicy(str(tmp_path / "r"), team16)
    _write(tmp_path / "one", env_kwargs={**TRAIN_KW, "neighbour_slots": 1}, obs_dim=22)
    with pytest.raises(policies.ModelDoesNotFit, match="neighbour_slots=1.*neighbour_slots=2"):
        adapters.ExportedPolicy(str(tmp_path / "one"), load_task("switching-graph-v1").config())
    _write(tmp_path / "slow", env_kwargs={**TRAIN_KW, "control_dt": 0.05})
    with pytest.raises(policies.ModelDoesNotFit, match="control_dt"):
        adapters.ExportedPolicy(str(tmp_path / "slow"), load_task("nominal-v1").config())


def test_two_slots_act_on_one_slot_envs_as_on_padded_observations(tmp_path):
    """nominal-v1's env has one neighbour slot, the training env two: the unused slot is zeros."""
    arrays = _write(tmp_path / "p")
    cfg = load_task("nominal-v1").config()
    assert cfg.neighbour_slots == 1
    pol = adapters.ExportedPolicy(str(tmp_path / "p"), cfg)
    obs = _obs(D=22)
    padded = np.concatenate([obs, np.zeros(obs.shape[:-1] + (7,))], axis=-1)
    np.testing.assert_allclose(pol.act_batch(obs), _by_hand(arrays, padded, "benchmarl"), atol=1e-12, rtol=0)


def test_runner_and_entry_rules(tmp_path):
    _write(tmp_path / "p", seed=7)
    spec = f"benchmarl:{tmp_path / 'p'}"
    task = load_task("nominal-v1")
    seeds = task.seeds("test")[:2]
    a, b = run_task(task, spec, seeds=seeds), run_task(task, spec, seeds=seeds)
    assert a["episodes"] == b["episodes"] and len(a["episodes"]["J"]) == 2  # deterministic
    assert policies.describe_spec(spec) == {"kind": "benchmarl", "spec": spec, "folder": str(tmp_path / "p")}
    assert entries.run_name(spec, 0) == "seed_7"
    budget = entries.default_budget(spec, "hw")
    assert budget["env_steps"] == 4000 and budget["wall_s"] == 1.5 and budget["budget_track"] == "3M"
    assert budget["hardware"] == "hw" and "1000 env frames" in budget["how"]
    assert entries.default_information(spec)["messages"] is None
    with pytest.raises(ValueError, match="needs the exported policy's folder"):
        policies.make_policy("benchmarl:", task.config(), sim=None)


def test_nominal_yaml_is_the_task_training_env():
    with open("baselines/configs/benchmarl_nominal_v1.yaml", encoding="utf-8") as f:
        assert yaml.safe_load(f) == TRAIN_KW
