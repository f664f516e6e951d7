"""evaluate_policy says when a scenario is deterministic: a warning, ``deterministic`` in the
result, and no confidence interval of 0 from n copies of one episode."""

import warnings

import pytest

import fftenv
from baselines import PaperController, evaluate_policy
from baselines.eval.metrics import random_sources

SHORT = dict(scenario="paper", max_cycles=10)


def _ctrl(env):
    return PaperController("fftESO", "rl", env=env)


def _sources(**kw):
    return random_sources(fftenv.parallel_env(**{**SHORT, **kw}).config)


def test_random_sources_from_the_config():
    assert _sources() == []
    assert _sources(init_pose_noise=[0.1, 0.05]) == ["init_pose_noise"]
    assert _sources(disturbance="random") == ["disturbance"]
    assert _sources(disturbance={"type": "constant"}) == ["disturbance"]  # drawn when no value is given
    assert _sources(sensing={"noise": 0.01}) == ["sensing"]
    assert _sources(sensing={"quantization": 0.01}) == []  # deterministic imperfection
    assert _sources(comm={"dropout": 0.1}) == ["comm.dropout"]
    assert _sources(randomize_robot={"m": [0.9, 1.1]}) == ["randomize_robot"]


def test_deterministic_scenario_warns_and_has_no_ci():
    with pytest.warns(UserWarning, match="deterministic.*identical episodes"):
        res = evaluate_policy(SHORT, _ctrl, seeds=range(3))
    assert res["deterministic"] is True and res["random_sources"] == []
    s = res["summary"]["final_formation_error"]
    assert s["ci95"] is None and s["std"] is None and s["n"] == 3 and s["mean"] is not None
    assert len({r["final_formation_error"] for r in res["per_seed"]}) == 1


def test_random_scenario_keeps_its_ci_without_a_warning():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = evaluate_policy({**SHORT, "init_pose_noise": [0.2, 0.05]}, _ctrl, seeds=range(3))
    assert res["deterministic"] is False and res["random_sources"] == ["init_pose_noise"]
    s = res["summary"]["final_formation_error"]
    assert s["ci95"] is not None and s["ci95"] > 0


def test_one_seed_does_not_warn():
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        res = evaluate_policy(SHORT, _ctrl, seeds=[0])
    assert res["deterministic"] is True
