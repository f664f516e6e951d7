"""The batched runner: the same episodes as the sequential evaluator, J's failure cap, determinism."""

import dataclasses

import numpy as np
import pytest

from baselines import PaperController, evaluate_policy
from baselines.bench.runner import run_task
from baselines.bench.tasks import load_task


@pytest.fixture(scope="module")
def nominal():
    return load_task("nominal-v1")


def test_batched_episodes_equal_the_sequential_ones(nominal):
    seeds = nominal.seeds("test")[:3]
    res = run_task(nominal, "controller:auto", seeds=seeds)
    seq = evaluate_policy(nominal.env_kwargs(), lambda env: PaperController("fftESO", gains="auto", env=env), seeds=seeds)
    for k, row in enumerate(seq["per_seed"]):
        # float64 on both sides; only the order of the trapezoid sums differs
        assert res["episodes"]["J"][k] == pytest.approx(row["formation_iae"], rel=1e-12)
        assert res["episodes"]["final_formation_error"][k] == pytest.approx(row["final_formation_error"], rel=1e-9)
        assert res["episodes"]["path_speed_error"][k] == pytest.approx(row["path_speed_error"], rel=1e-9)


def test_failure_costs_the_cap_whatever_was_accumulated(nominal):
    res = run_task(nominal, "zero", seeds=nominal.seeds("test")[:4])
    ep = res["episodes"]
    assert all(f == 1.0 for f in ep["failure"]) and all(r == "left_arena" for r in res["termination_reason"])
    assert all(t < nominal.horizon for t in ep["t_end"])  # the episodes ended early...
    assert ep["J"] == [nominal.metric["failure_cap"]] * 4  # ...and pay the full cap
    assert all(i < nominal.metric["failure_cap"] for i in ep["formation_iae"])


def test_effort_weight_prices_energy(nominal):
    priced = dataclasses.replace(nominal, metric={**nominal.metric, "effort_weight": 0.5})
    a = run_task(nominal, "controller:auto", seeds=[1_000_000])["episodes"]
    b = run_task(priced, "controller:auto", seeds=[1_000_000])["episodes"]
    assert b["J"][0] == pytest.approx(a["J"][0] + 0.5 * a["effort_normalized"][0], rel=1e-12)
    assert a["effort_normalized"][0] > 0 and a["saturation_time"][0] >= 0


def test_same_seeds_same_episodes_bit_for_bit():
    task = load_task("dropout-v1")  # per-step packet losses from the simulator's stream
    seeds = task.seeds("test")[:6]
    a = run_task(task, "random:3", seeds=seeds)
    b = run_task(task, "random:3", seeds=seeds)
    assert a["episodes"] == b["episodes"] and a["termination_reason"] == b["termination_reason"]


class _Bad:
    def __init__(self, value=np.nan, shape=None):
        self.value, self.shape = value, shape

    def act_batch(self, obs):
        return np.full(self.shape or obs.shape[:2] + (2,), self.value)


def test_non_finite_action_raises(nominal):
    with pytest.raises(ValueError, match="non-finite action"):
        run_task(nominal, "mine", seeds=[1_000_000], policy=_Bad())


def test_wrong_action_shape_raises(nominal):
    with pytest.raises(ValueError, match=r"shape \(1, 3, 2\)"):
        run_task(nominal, "mine", seeds=[1_000_000], policy=_Bad(0.0, (1, 3, 2)))


def test_unknown_spec_is_named(nominal):
    with pytest.raises(ValueError, match="not a known spec"):
        run_task(nominal, "ppo", seeds=[1_000_000])
