"""Aggregate statistics over training runs (rliable's estimators, Agarwal et al. 2021).

Scores are matrices ``(runs, tasks)``: one number per training run and task (the run's mean
score over the task's test episodes). Every aggregate is over runs, never over episodes
(rliable #20): the episodes of one run are not independent samples of the training recipe.
Confidence intervals come from the stratified bootstrap (runs resampled within each task, with
replacement), percentile method, 95 %, from a fixed generator seed so a rerun prints the same
intervals.

The point estimates equal rliable 1.2.0's ``metrics.aggregate_*``, ``probability_of_improvement``
and ``run_score_deviation`` (tests/bench/test_stats.py checks them against numbers computed with
rliable). rliable itself is not imported: 1.2.0's ``rliable.library`` fails to import beside the
current ``arch`` (8.0).
"""

from __future__ import annotations

import numpy as np

__all__ = ["AGGREGATES", "aggregate_mean", "aggregate_median", "aggregate_iqm", "aggregate_optimality_gap",
           "stratified_bootstrap_ci", "probability_of_improvement", "performance_profile", "paired_win_rate",
           "tail_mean", "BOOTSTRAP_SEED", "BOOTSTRAP_REPS"]

BOOTSTRAP_SEED = 0
BOOTSTRAP_REPS = 2000


def _m(scores) -> np.ndarray:
    s = np.asarray(scores, float)
    if s.ndim != 2 or s.size == 0:
        raise ValueError(f"scores must be a non-empty (runs, tasks) matrix, got shape {s.shape}")
    return s


def aggregate_mean(scores) -> float:
    """Mean over tasks of the per-task mean over runs."""
    return float(np.mean(np.mean(_m(scores), axis=0)))


def aggregate_median(scores) -> float:
    """Median over tasks of the per-task mean over runs."""
    return float(np.median(np.mean(_m(scores), axis=0)))


def aggregate_iqm(scores) -> float:
    """Interquartile mean (25 % trimmed mean) over all runs and tasks: ``int(n / 4)`` values cut at
    each end of the sorted scores, as ``scipy.stats.trim_mean`` cuts them."""
    v = np.sort(_m(scores), axis=None)
    cut = int(0.25 * v.size)
    return float(np.mean(v[cut:v.size - cut]))


def aggregate_optimality_gap(scores, gamma: float = 1.0) -> float:
    """``gamma - mean(min(score, gamma))``: how far below the reference (score 1), on average."""
    return float(gamma - np.mean(np.minimum(_m(scores), gamma)))


AGGREGATES = {"iqm": aggregate_iqm, "mean": aggregate_mean, "median": aggregate_median,
              "optimality_gap": aggregate_optimality_gap}


def stratified_bootstrap_ci(scores, fn, reps: int = BOOTSTRAP_REPS, seed: int = BOOTSTRAP_SEED,
                            size: float = 0.95) -> tuple[float | None, float | None]:
    """Percentile interval of ``fn(scores)`` under the stratified bootstrap (runs resampled with
    replacement within each task). ``(None, None)`` with a single run: there is no spread over runs."""
    s = _m(scores)
    R, M = s.shape
    if R < 2:
        return None, None
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, R, size=(reps, R, M))
    cols = np.arange(M)[None, None, :]
    stats = np.array([fn(s[idx[b], cols[0]]) for b in range(reps)])
    lo, hi = np.percentile(stats, [50 * (1 - size), 100 - 50 * (1 - size)])
    return float(lo), float(hi)


def probability_of_improvement(x, y) -> float:
    """``P(X > Y)`` per task (Mann-Whitney U over runs, ties count half), averaged over tasks."""
    x, y = _m(x), _m(y)
    if x.shape[1] != y.shape[1]:
        raise ValueError(f"probability_of_improvement: both need the same tasks, got {x.shape[1]} and {y.shape[1]}")
    out = []
    for m in range(x.shape[1]):
        if np.array_equal(x[:, m], y[:, m]):
            out.append(0.5)
            continue
        a, b = x[:, m][:, None], y[:, m][None, :]  # Mann-Whitney's U of x over y, over all pairs of runs
        out.append(float(np.mean((a > b) + 0.5 * (a == b))))
    return float(np.mean(out))


def performance_profile(scores, taus) -> np.ndarray:
    """Score distribution: the fraction of (run, task) scores above each ``tau``."""
    s = _m(scores)
    return np.array([float(np.mean(s > t)) for t in np.asarray(taus, float)])


def paired_win_rate(j_entry, j_ref) -> float:
    """Fraction of paired episodes (same seed) where the entry's J is below the reference's; ties half."""
    a, b = np.asarray(j_entry, float), np.asarray(j_ref, float)
    if a.shape != b.shape or a.size == 0:
        raise ValueError(f"paired_win_rate: paired episodes needed, got shapes {a.shape} and {b.shape}")
    return float(np.mean((a < b) + 0.5 * (a == b)))


def tail_mean(values, fraction: float = 0.5) -> float:
    """Mean of the worse ``fraction`` of ``values`` (lower is worse: scores)."""
    v = np.sort(np.asarray(values, float))
    k = max(1, int(np.ceil(fraction * v.size)))
    return float(np.mean(v[:k]))
