"""Track B's tasks: their files, their env features, their references' specs and budgets."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.bench import policies
from baselines.bench.entries import default_budget, default_information
from baselines.bench.runner import run_task
from baselines.bench.scoring import load_references
from baselines.bench.tasks import load_task, task_ids

TRACK_B = {"bursty-links-v1", "torque-starved-v1", "energy-aware-v1", "actuator-fault-v1", "obstacle-corridor-v1"}


def test_track_b_holds_the_tasks_beyond_the_controllers_design():
    assert set(task_ids("B")) == TRACK_B


@pytest.mark.parametrize("tid", sorted(TRACK_B))
def test_a_track_b_task_keeps_track_a_s_protocol_and_names_its_add_on(tid):
    task, nominal = load_task(tid), load_task("nominal-v1")
    assert task.track == "B"
    assert task.seed_ranges == nominal.seed_ranges and task.horizon == nominal.horizon
    assert task.env["control_dt"] == nominal.env["control_dt"] and task.env["n_robots"] == nominal.env["n_robots"]
    ref = task.reference
    assert ref["policy"] != "controller:auto" and ref["add_on"] and ref["tuning_budget"]
    policies.describe_spec(ref["policy"])  # a valid spec


def test_the_task_files_switch_on_the_env_features():
    assert load_task("bursty-links-v1").config().comm.gilbert_elliott.loss_rate == pytest.approx(1 / 6, abs=1e-3)
    assert load_task("bursty-links-v1").config().comm.delay.max() == 10
    assert load_task("actuator-fault-v1").config().actuation.fault.window == (5.0, 15.0)
    starved = load_task("torque-starved-v1").config()
    assert starved.tau_max == (60.0, 30.0) and starved.actuation.lag > 0 and starved.actuation.rate_limit
    assert load_task("energy-aware-v1").metric["effort_weight"] == 0.25
    corridor = load_task("obstacle-corridor-v1").config()
    assert corridor.obstacles.kind == "corridor" and corridor.obstacles.n_obstacles == 6
    assert corridor.contact.mode == "fail" and corridor.object_slots == 4


def test_the_energy_aware_cost_adds_the_priced_effort():
    task = load_task("energy-aware-v1")
    e = run_task(task, "controller:auto", seeds=task.seeds("train")[:2])["episodes"]
    np.testing.assert_allclose(e["J"], np.add(e["formation_iae"], 0.25 * np.asarray(e["effort_normalized"])))


def test_add_on_specs_parse_and_declare_their_budget_and_information():
    d = policies.describe_spec("controller:auto+predictor:fftESO")
    assert d["gains"] == "auto" and d["observer"] == "fftESO" and set(d["add_ons"]) == {"predictor"}
    assert "age" in default_information("controller:auto+predictor")["messages"]
    b = default_budget("controller:auto+governor", "x")
    assert b["tuning_trials"] == 908 + 16 and "grid" in b["how"]
    assert default_budget("controller:tuned_fault_20ms", "x")["tuning_trials"] == 110
    assert default_budget("controller:auto+cbf", "x")["tuning_trials"] == 908 + 109
    assert "nearest-object" in default_information("controller:auto+cbf")["observation"]
    for bad in ("controller:auto+smith", "controller:auto+governor+governor"):
        with pytest.raises(ValueError, match="add-ons must be distinct names"):
            policies.describe_spec(bad)


def test_every_track_b_task_has_frozen_references():
    refs = load_references()["tasks"]
    for tid in TRACK_B:
        assert refs[tid]["J1_policy"] == load_task(tid).reference["policy"]
        assert refs[tid]["J0"] > refs[tid]["J1"] > 0
