"""The small helpers every CLI and study shares: one list parser, one number check, one paired
difference, one progress bar and one step rate."""

from __future__ import annotations

import os
import re

import pytest

from baselines import cli
from baselines.cli import CLIError, parse_list
from baselines.eval.metrics import mean_ci, paired_difference
from fftenv.validation import check_number, check_pair, check_positive

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def test_parse_list_converts_strips_and_names_the_argument():
    assert parse_list(" fftESO, lESO ,", "--observers") == ["fftESO", "lESO"]
    assert parse_list("0.001,0.02", "--sweep-control-dt", float) == [0.001, 0.02]
    assert parse_list("", "--baseline-gains", allow_empty=True) == []
    with pytest.raises(CLIError, match=r"--levels must be comma-separated numbers, got '0,a'"):
        parse_list("0,a", "--levels", float)
    with pytest.raises(CLIError, match=r"--observers must list at least one name, got ' , '"):
        parse_list(" , ", "--observers")
    with pytest.raises(CLIError, match=r"--axes: unknown 'noize'; choose from \['delay', 'noise'\]"):
        parse_list("noise,noize", "--axes", choices=["delay", "noise"])


def test_number_checks_name_the_parameter_and_the_rule():
    assert check_positive("--seeds", 2, integer=True) == 2 and isinstance(check_positive("x", 2), float)
    for bad in (0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ValueError, match=r"^--horizon must be finite and > 0, got "):
            check_positive("--horizon", bad)
    with pytest.raises(ValueError, match=r"--seeds must be an integer, got 1.5"):
        check_positive("--seeds", 1.5, integer=True)
    with pytest.raises(TypeError, match=r"v_s must be a number, got True"):
        check_number("v_s", True)
    assert check_pair("tau", 0.5) == (0.5, 0.5) and check_pair("--init-noise", [0, 0.1], strict=False) == (0.0, 0.1)
    with pytest.raises(ValueError, match=r"--init-noise must be one or two finite values >= 0, got \[-1, 0\]"):
        check_pair("--init-noise", [-1, 0], strict=False)
    with pytest.raises(ValueError, match=r"tau must be one or two finite values > 0"):
        check_pair("tau", [1, 2, 3])


def test_paired_difference_matches_seeds_and_skips_missing_scores():
    a = [{"seed": 0, "x": 3.0}, {"seed": 1, "x": 5.0}, {"seed": 2, "x": None}, {"seed": 7, "x": 1.0}]
    b = [{"seed": 1, "x": 1.0}, {"seed": 0, "x": 2.0}, {"seed": 2, "x": 4.0}]  # another order, no seed 7
    assert paired_difference(a, b, "x") == mean_ci([1.0, 4.0])


def test_one_step_rate_and_one_comma_parser_in_the_clis():
    """STEPS_PER_S is defined once (baselines.cli) and no CLI splits a comma list by hand."""
    defined, split = [], []
    for d in ("baselines/eval", "baselines/studies", "baselines/bench"):
        for f in os.listdir(os.path.join(ROOT, d)):
            if f.endswith(".py") and f != "tune.py":
                src = open(os.path.join(ROOT, d, f), encoding="utf-8").read()
                if re.search(r"^STEPS_PER_S\s*=", src, re.M):
                    defined.append(f)
                if re.search(r"\.split\(\s*[\"'],[\"']\s*\)", src):
                    split.append(f)
    assert defined == [] and split == [] and cli.STEPS_PER_S > 0


def test_a_reused_part_is_announced_beside_the_progress_bar(tmp_path, capsys):
    from baselines.cli import ResultParts
    from baselines.control.controller import PaperController
    from baselines.eval.paper import env_kwargs_for, run_evaluation

    kw = env_kwargs_for("paper", 0.02, None, 0.2, "env")
    pols = {"fftESO": lambda env: PaperController("fftESO", "rl", env=env)}
    parts = ResultParts(str(tmp_path))
    first, _ = run_evaluation(pols, kw, progress=True, parts=parts, keep_trajectories=False)
    again, _ = run_evaluation(pols, kw, progress=True, parts=parts, keep_trajectories=False)
    assert again == first and "fftESO: reused the finished part" in capsys.readouterr().err
