"""The aggregate statistics against rliable's own numbers, and the bootstrap's properties."""

import json
import os

import numpy as np
import pytest

from baselines.bench import stats

REF = json.load(open(os.path.join(os.path.dirname(__file__), "rliable_reference.json")))
X, Y = np.array(REF["X"]), np.array(REF["Y"])


@pytest.mark.parametrize("name", ["iqm", "mean", "median", "optimality_gap"])
def test_point_estimates_equal_rliable(name):
    assert stats.AGGREGATES[name](X) == pytest.approx(REF[name], rel=1e-12, abs=1e-15)


def test_probability_of_improvement_equals_rliable():
    assert stats.probability_of_improvement(X, Y) == pytest.approx(REF["probability_of_improvement"], rel=1e-12)
    # without ties, P(X > Y) + P(Y > X) = 1
    assert stats.probability_of_improvement(X, Y) + stats.probability_of_improvement(Y, X) == pytest.approx(1.0)


def test_performance_profile_equals_rliable():
    np.testing.assert_allclose(stats.performance_profile(X, REF["profile_taus"]), REF["profile"], rtol=1e-12)


def test_bootstrap_is_fixed_and_brackets_the_estimate():
    a = stats.stratified_bootstrap_ci(X, stats.aggregate_iqm)
    b = stats.stratified_bootstrap_ci(X, stats.aggregate_iqm)
    assert a == b  # fixed generator seed: a rerun prints the same interval
    assert a[0] < stats.aggregate_iqm(X) < a[1]
    assert stats.stratified_bootstrap_ci(X, stats.aggregate_iqm, seed=1) != a


def test_bootstrap_resamples_runs_within_tasks():
    # one task constant over runs, one varying: resampling within tasks keeps task 0's mean exact
    s = np.column_stack([np.full(6, 0.5), np.arange(6.0)])
    lo, hi = stats.stratified_bootstrap_ci(s[:, :1], stats.aggregate_mean)
    assert lo == hi == 0.5
    lo, hi = stats.stratified_bootstrap_ci(s, stats.aggregate_mean)
    assert lo < hi


def test_single_run_has_no_interval():
    assert stats.stratified_bootstrap_ci(X[:1], stats.aggregate_mean) == (None, None)


def test_paired_win_rate_and_tail():
    assert stats.paired_win_rate([1, 2, 3, 4], [2, 2, 2, 2]) == pytest.approx((1 + 0.5 + 0 + 0) / 4)
    with pytest.raises(ValueError, match="paired"):
        stats.paired_win_rate([1, 2], [1, 2, 3])
    assert stats.tail_mean([0.0, 1.0, 2.0, 3.0]) == pytest.approx(0.5)  # the worse half of the scores


def test_bad_shapes_are_named():
    with pytest.raises(ValueError, match=r"\(runs, tasks\)"):
        stats.aggregate_iqm(np.zeros(3))
