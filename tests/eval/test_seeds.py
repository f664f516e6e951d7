"""baselines.studies.seeds: the across-training-seed statistics of a recipe."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.stats import trim_mean

from baselines.studies import seeds
from baselines.eval.metrics import mean_ci


def _per_seed(errors):
    return {f"run{k}": {"final_formation_error": e, "formation_iae": 10 * e, "path_speed_error": 0.01,
                        "return_per_agent": -e, "failure": 0.0} for k, e in enumerate(errors)}


def test_across_seeds_mean_ci_median_iqm_and_outliers():
    errors = [0.10, 0.12, 0.11, 0.30, 0.09]  # run3 is more than twice the median (0.11)
    agg = seeds.across_seeds(_per_seed(errors))["final_formation_error"]
    ref = mean_ci(errors)
    assert agg["mean"] == pytest.approx(ref["mean"]) and agg["ci95"] == pytest.approx(ref["ci95"])
    assert agg["median"] == pytest.approx(0.11)
    assert agg["iqm"] == pytest.approx(trim_mean(errors, 0.25))
    assert agg["outliers"] == ["run3"]
    assert (agg["min"], agg["max"]) == (0.09, 0.30)


def test_no_outliers_within_twice_the_median():
    agg = seeds.across_seeds(_per_seed([0.1, 0.15, 0.19]))["final_formation_error"]
    assert agg["outliers"] == []


def test_iqm_interval_brackets_the_estimate():
    v = np.array([0.1, 0.12, 0.11, 0.3, 0.09, 0.13])
    r = seeds.iqm(v)
    assert r["lo"] <= r["iqm"] <= r["hi"]


def test_markdown_lists_every_run_and_the_outliers():
    res = {"runs": ["a", "b"], "seeds": [1, 2], "env_kwargs": {"scenario": "paper"}, "train_seeds": {"a": 0, "b": 1},
           "per_run": {"a": _per_seed([0.1])["run0"], "b": _per_seed([0.5])["run0"]},
           "baselines": {}}
    res["across_seeds"] = seeds.across_seeds(res["per_run"])
    md = seeds.write_markdown(res)
    assert "| a | 0 |" in md and "| b | 1 |" in md
    assert "more than twice the median: none" in md  # the median of two is their mean, 0.3


def test_cli_names_a_missing_run_folder(tmp_path, capsys):
    rc = seeds.main(["--runs", str(tmp_path / "nope"), "--episodes", "1", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err.strip()
    assert rc == 2 and len(err.splitlines()) == 1
    assert "nope" in err and "config.json" in err


def test_cli_names_a_corrupt_run_config(tmp_path, capsys):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.json").write_text("{not json")
    (run / "evaluations.json").write_text(json.dumps([]))
    rc = seeds.main(["--runs", str(run), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 2 and "config.json" in err and "corrupt" in err
