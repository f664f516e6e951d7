"""The benchmark's one metric: the per-episode cost J, its fixed normalisation and the score.

J (lower is better) is the formation IAE over the task's full horizon,
``J = int_0^T mean_i ||e_i^p(t)|| dt`` [m s] with ``e_i^p`` of (22), plus
``effort_weight * int_0^T sum_i ||tau_i / tau_ref||^2 dt`` where the task prices energy. An episode
that ends on a fault gets ``J = failure_cap`` whatever it had accumulated: a failure never
shortens the accounting.

Two references per task are measured once and frozen in ``baselines/bench/references.json``:
``J0``, the zero-torque policy, and ``J1``, the task's score-1 reference (the tuned controller on
Track A), each the geometric mean of J over the task's 100 test episodes. The score of an episode is

    s = ln(J0 / J) / ln(J0 / J1)

so 0 is doing nothing, 1 is the reference, and equal ratios of J count equally: J spans four
decades across tasks and entries (0.004 m to 5 m final errors), where a linear normalisation
would let the worst task decide every mean. An entry's score on a task is the mean of its
episodes' scores, i.e. the score of the geometric mean of its J; the references score exactly
0 and 1 on their own test episodes.
"""

from __future__ import annotations

import hashlib
import json
import math
import os

import numpy as np

__all__ = ["REFERENCES_PATH", "SUITE_VERSION", "episode_cost", "geometric_mean", "episode_scores", "score_slope",
           "load_references", "references_hash"]

REFERENCES_PATH = os.path.join(os.path.dirname(os.path.abspath(__file__)), "references.json")
#: the version of the frozen references: a new reference is a new suite version, never a rewrite
SUITE_VERSION = "fftenv-bench-1"


def episode_cost(iae, effort_normalized, failed, metric: dict) -> np.ndarray:
    """J per episode from its formation IAE, normalized effort and failure flag (arrays)."""
    j = np.asarray(iae, float) + float(metric["effort_weight"]) * np.asarray(effort_normalized, float)
    return np.where(np.asarray(failed, bool), float(metric["failure_cap"]), j)


def geometric_mean(j) -> float:
    j = np.asarray(j, float)
    if j.size == 0 or not np.all(np.isfinite(j)) or np.any(j <= 0):
        raise ValueError(f"geometric_mean: J must be finite and > 0, got {j.size} values (min {np.min(j, initial=np.nan)})")
    return float(np.exp(np.mean(np.log(j))))


def episode_scores(j, J0: float, J1: float) -> np.ndarray:
    """``ln(J0 / J) / ln(J0 / J1)`` per episode."""
    if not (J0 > 0 and J1 > 0 and J0 != J1):
        raise ValueError(f"references must be > 0 and differ, got J0={J0!r}, J1={J1!r}")
    return np.log(J0 / np.asarray(j, float)) / math.log(J0 / J1)


def score_slope(J0: float, J1: float) -> float:
    """``J1 ln(J0 / J1)``: the score falls by ``dJ / (J1 ln(J0 / J1))`` when J rises by ``dJ`` from J1,
    so a task's score moves per metre-second of J in inverse proportion to this."""
    if not (J0 > 0 and J1 > 0 and J0 != J1):
        raise ValueError(f"references must be > 0 and differ, got J0={J0!r}, J1={J1!r}")
    return J1 * math.log(J0 / J1)


def load_references(path: str = REFERENCES_PATH) -> dict:
    """``{"suite", "tasks": {task_id: {"J0", "J1", ...}}, ...}`` (the frozen references)."""
    with open(path, encoding="utf-8") as f:
        refs = json.load(f)
    if refs.get("suite") != SUITE_VERSION:
        raise ValueError(f"{path}: suite {refs.get('suite')!r} is not this code's {SUITE_VERSION!r}")
    return refs


def references_hash(refs: dict, tasks=None) -> str:
    """sha256 of the suite and the J0/J1 of ``tasks`` (default all): what a submission's scores on
    those tasks depend on, for ``meta.json``. Adding a task's references leaves the hash of the
    others unchanged; changing one is a new suite version."""
    tasks = sorted(refs["tasks"]) if tasks is None else sorted(tasks)
    missing = [t for t in tasks if t not in refs["tasks"]]
    if missing:
        raise ValueError(f"references: no frozen J0/J1 for {missing} in suite {refs['suite']}")
    core = {t: [refs["tasks"][t]["J0"], refs["tasks"][t]["J1"]] for t in tasks}
    return hashlib.sha256(json.dumps({"suite": refs["suite"], "tasks": core}, sort_keys=True).encode()).hexdigest()
