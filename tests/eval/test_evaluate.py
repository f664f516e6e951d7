"""The evaluator (baselines.eval.metrics) and the reproduction CLI (baselines.eval.evaluate)."""

from __future__ import annotations

import importlib
import json
import re

import numpy as np
import pytest

from baselines import PaperController, evaluate_policy
from baselines.eval.evaluate import main
from baselines.eval.metrics import integral_indices, mean_ci, settling_time, summarize_trees


class ZeroPolicy:
    """Any object with reset/act is a policy."""

    def reset(self, seed=None):
        pass

    def act(self, observations, infos):
        return {a: np.zeros(2) for a in observations}


def zero_factory(env):
    return ZeroPolicy()


# ---------------------------------------------------------------- metrics


def test_integral_indices():
    t = np.linspace(0.0, 10.0, 1001)
    r = integral_indices(t, np.full_like(t, -2.0), 0.0, 5.0)
    assert r["IAE"] == pytest.approx(10.0) and r["ISE"] == pytest.approx(20.0)
    assert r["ITAE"] == pytest.approx(2.0 * 12.5) and r["ITSE"] == pytest.approx(4.0 * 12.5)
    assert (r["t0"], r["t1"]) == (0.0, 5.0)
    r = integral_indices(t, t.copy(), 0.0, None)  # e = t over [0, 10]
    assert r["IAE"] == pytest.approx(50.0) and r["ITSE"] == pytest.approx(2500.0, rel=1e-4)
    assert integral_indices(t, np.full_like(t, np.nan))["IAE"] is None


def test_settling_time_and_statistics():
    t = np.arange(6.0)
    assert settling_time(t, np.array([3, 2, 0.5, 0.2, 0.1, 0.0]), 0.6) == 2.0
    assert settling_time(t, np.array([3, 2, 0.5, 0.2, 0.1, 1.0]), 0.6) is None
    s = mean_ci([1.0, 2.0, 3.0])
    assert s["mean"] == 2.0 and s["ci95"] == pytest.approx(4.303 * 1.0 / np.sqrt(3), rel=1e-3)
    assert mean_ci([1.0])["ci95"] is None and mean_ci([1.0, None, np.nan])["n_missing"] == 2
    mean, ci = summarize_trees([{"a": {"x": 1.0, "ok": True}}, {"a": {"x": 3.0, "ok": False}}])
    assert mean == {"a": {"x": 2.0, "ok": 0.5}} and ci["a"]["x"] > 0


def test_evaluate_policy_schema_same_for_any_policy():
    env_kw = dict(scenario="paper", disturbance="random", init_pose_noise=(0.2, 0.05), max_cycles=25)
    res = evaluate_policy(env_kw, lambda env: PaperController("fftESO", "rl", env=env), seeds=[0, 1])
    assert [r["seed"] for r in res["per_seed"]] == [0, 1]
    keys = {"return", "formation_iae", "final_formation_error", "path_speed_error", "control_effort", "failure"}
    assert keys <= set(res["per_seed"][0]) and keys <= set(res["summary"])
    assert res["summary"]["return"]["n"] == 2 and res["summary"]["return"]["ci95"] is not None
    assert res["per_seed"][0]["return"] != res["per_seed"][1]["return"]  # the seeds differ
    zero = evaluate_policy(env_kw, ZeroPolicy(), seeds=[0, 1])
    assert set(zero["summary"]) == set(res["summary"]) and zero["summary"]["control_effort"]["mean"] == 0.0


# ---------------------------------------------------------------- the CLI


def test_cli_reproduction_short_horizon(tmp_path, capsys):
    out = tmp_path / "paper"
    assert main(["--scenario", "paper", "--out", str(out), "--horizon", "0.4", "--no-progress"]) == 0
    m = json.loads((out / "metrics.json").read_text())
    for obs in ("fftESO", "ftESO", "lESO"):
        est = m[obs]["estimation"]
        for sig in ("v_tilde", "omega_tilde", "sigma_v_tilde", "sigma_omega_tilde"):
            w = est[sig]["0-5"]
            assert all(np.isfinite(w[k]) for k in ("IAE", "ISE", "ITAE", "ITSE")) and w["t1"] == pytest.approx(0.4)
        f = m[obs]["formation"]
        assert set(f) == {"robot_1", "robot_2", "robot_3", "robot_4"}
        assert {"final_e_p", "max_e_p_after", "settling_time", "effort", "peak_tau_v", "peak_tau_omega",
                "final_slot_error"} <= set(f["robot_1"])
        assert {"final_path_speed_error", "max_path_speed_error"} <= set(m[obs]["leader"])
    assert m["run"]["tau_max"] is None and m["run"]["control_dt"] == 1e-3  # the paper's setting
    assert m["paper"]["v_tilde"]["fftESO"]["IAE"] == 0.244
    mod, fn = re.search(r"see (baselines\.[\w.]+)\.(\w+) for every key", m["about"]).groups()
    assert callable(getattr(importlib.import_module(mod), fn))  # the schema's reference exists
    tables = (out / "tables.md").read_text()
    for n in (2, 3, 4, 5):
        assert f"## Table {n}" in tables
    assert "0.244" in tables and "this run" in tables  # the paper's numbers beside this run's
    for png in ("trajectories", "formation_errors", "estimates_velocity", "estimates_disturbance",
                "estimation_errors", "states", "torques"):
        assert (out / f"{png}.png").stat().st_size > 1000
    assert str(out) in capsys.readouterr().out  # says where the results are


def test_cli_seeds_any_policy_and_scenario(tmp_path):
    out = tmp_path / "rl"
    args = ["--gains", "rl", "--horizon", "1", "--seeds", "2", "--observers", "fftESO", "--no-figures", "--no-progress",
            "--env-kwargs", json.dumps({"disturbance": "random"}), "--out", str(out)]
    assert main(args) == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["run"]["control_dt"] == 0.02 and m["run"]["tau_max"] == [200.0, 100.0]
    assert len(m["fftESO"]["per_seed"]) == 2 and m["fftESO"]["ci95"]["formation"]["robot_1"]["final_e_p"] is not None
    out2 = tmp_path / "zero"
    assert main(["--policy", "test_evaluate:zero_factory", "--horizon", "0.5", "--gains", "rl", "--no-figures",
                 "--no-progress", "--out", str(out2)]) == 0
    m2 = json.loads((out2 / "metrics.json").read_text())
    assert m2["zero_factory"]["estimation"] == {} and "robot_4" in m2["zero_factory"]["formation"]


def test_cli_gains_auto(tmp_path):
    """``--gains auto`` (the README's recommended set) runs and records what it resolved to."""
    assert main(["--gains", "auto", "--horizon", "0.5", "--observers", "fftESO", "--no-figures", "--no-progress",
                 "--out", str(tmp_path)]) == 0
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["run"]["gains"]["name"] == "auto:tuned_20ms" and m["run"]["control_dt"] == 0.02


def test_cli_control_dt_sweep(tmp_path):
    assert main(["--sweep-control-dt", "0.001,0.02", "--observers", "lESO", "--horizon", "0.3", "--no-progress",
                 "--out", str(tmp_path)]) == 0
    res = json.loads((tmp_path / "dt_sweep.json").read_text())
    assert set(res["lESO"]) >= {"0.001", "0.02", "coarsest_stable_control_dt"}
    assert (tmp_path / "dt_sweep.md").exists()
