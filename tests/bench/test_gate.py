"""A residual's gate: 0 is the base controller, 1 the model, and the per-task choice on training seeds."""

import json
import shutil

import numpy as np
import pytest

from baselines.bench import gate as gate_mod
from baselines.bench.entries import default_budget
from baselines.bench.policies import describe_spec
from baselines.bench.runner import run_task
from baselines.bench.search import select_gate
from baselines.bench.tasks import load_task
from baselines.rl.policies import SB3Policy

RESIDUAL = "baselines/pretrained/ppo_residual_j_2slot_s0"
SHARED = "baselines/pretrained/ppo_shared_2slot_s0"


@pytest.fixture(scope="module")
def nominal():
    task = load_task("nominal-v1")
    return task, task.seeds("train")[:3]


def test_gate_zero_is_the_base_controller_and_one_the_model(nominal):
    task, seeds = nominal
    ctrl = run_task(task, "controller:auto", seeds=seeds)["episodes"]
    model = run_task(task, "sb3:" + RESIDUAL, seeds=seeds)["episodes"]
    assert run_task(task, f"sb3:{RESIDUAL}+gate=0", seeds=seeds)["episodes"] == ctrl
    assert run_task(task, f"sb3:{RESIDUAL}+gate=1", seeds=seeds)["episodes"] == model
    half = run_task(task, f"sb3:{RESIDUAL}+gate=0.5", seeds=seeds)["episodes"]["J"]
    assert half != ctrl["J"] and half != model["J"]


def test_gate_specs_are_checked():
    assert describe_spec(f"sb3:{RESIDUAL}+gate")["gate"] == "file"
    d = describe_spec(f"sb3:{RESIDUAL}+gate=0.25")
    assert d["run_dir"] == RESIDUAL and d["gate"] == 0.25
    assert "gate" not in describe_spec("sb3:" + RESIDUAL)
    for bad in ("1.5", "-0.1", "nan", "half"):
        with pytest.raises(ValueError, match=r"gate must be a share in \[0, 1\]"):
            describe_spec(f"sb3:{RESIDUAL}+gate={bad}")
    with pytest.raises(ValueError, match="residual models only"):
        SB3Policy(SHARED, gate=0.5)
    with pytest.raises(ValueError, match=r"gate must be in \[0, 1\]"):
        SB3Policy(RESIDUAL, gate=float("nan"))


def test_the_rule_keeps_a_share_only_with_a_confident_gain():
    base = np.linspace(0.9, 1.1, 32)
    steady = {0.0: base, 0.5: base + 0.01, 1.0: base + 0.02}
    assert gate_mod.choose(steady) == 1.0
    noisy = {0.0: base, 1.0: base + 0.01 + np.where(np.arange(32) % 2, 0.2, -0.2)}  # a mean gain, no confidence
    assert np.mean(noisy[1.0]) > np.mean(noisy[0.0]) and gate_mod.choose(noisy) == 0.0
    assert gate_mod.choose({0.0: base, 1.0: base - 0.01}) == 0.0
    assert gate_mod.choose({0.0: base, 0.5: base + 0.01, 1.0: base + 0.01}) == 0.5  # a tie: the smaller share


def test_select_writes_the_gate_the_spec_then_acts_with(tmp_path, monkeypatch):
    folder = tmp_path / "model"
    shutil.copytree(RESIDUAL, folder, ignore=shutil.ignore_patterns(gate_mod.GATE_FILE))
    monkeypatch.setattr(gate_mod, "SELECTION_SEEDS", (-3, None))
    doc = select_gate(str(folder), ["nominal-v1"], alphas=(0.0, 1.0), verbose=False)
    task = load_task("nominal-v1")
    assert doc["seeds"] == "each task's training seeds 99997-99999 (the last 3)"
    row = doc["tasks"]["nominal-v1"]
    assert set(row["mean_score"]) == {"0.0", "1.0"} and row["robot_transitions"] == 2 * 3 * 1000 * 4
    assert doc["budget"]["tuning_trials"] == 2 and doc["budget"]["env_steps"] == row["robot_transitions"]
    assert gate_mod.read_gate(str(folder)).alphas == {"nominal-v1": row["alpha"]}
    seeds = task.seeds("test")[:2]
    assert run_task(task, f"sb3:{folder}+gate", seeds=seeds)["episodes"] == \
        run_task(task, f"sb3:{folder}+gate={row['alpha']!r}", seeds=seeds)["episodes"]
    b, plain = default_budget(f"sb3:{folder}+gate", "here"), default_budget(f"sb3:{folder}", "here")
    assert b["env_steps"] == plain["env_steps"] + row["robot_transitions"] and b["tuning_trials"] == 2
    assert "gated per task" in b["how"]
    with pytest.raises(ValueError, match="no share for task 'dropout-v1'"):
        run_task(load_task("dropout-v1"), f"sb3:{folder}+gate", seeds=seeds)


def test_a_gate_file_with_a_share_outside_the_range_is_refused(tmp_path):
    (tmp_path / "gate.json").write_text(json.dumps({"format": gate_mod.FORMAT, "tasks": {"nominal-v1": {"alpha": 2}}}))
    with pytest.raises(ValueError, match=r"task 'nominal-v1' needs an alpha in \[0, 1\], got 2"):
        gate_mod.read_gate(str(tmp_path))
    (tmp_path / "gate.json").write_text(json.dumps({"tasks": {}}))
    with pytest.raises(ValueError, match="not a fftenv-residual-gate file"):
        gate_mod.read_gate(str(tmp_path))


def test_the_shipped_gates_cover_track_a_and_are_the_gated_entries():
    import glob
    import os

    from baselines.bench.results import load_submission
    from baselines.bench.tasks import task_ids

    folders = sorted(os.path.dirname(p) for p in glob.glob("baselines/pretrained/**/gate.json", recursive=True))
    assert folders
    for f in folders:
        g = gate_mod.read_gate(f)
        assert sorted(g.alphas) == sorted(task_ids("A")) and g.budget["tuning_trials"] == 5 * len(g.alphas)
    specs = []
    for entry in ("ppo-residual-j-gated", "ppo-residual-j-mix-gated"):
        meta, _ = load_submission(f"submissions/{entry}")
        specs += [r["policy"]["spec"] for r in meta["runs"].values()]
    assert sorted(specs) == sorted(f"sb3:{f}+gate" for f in folders)

