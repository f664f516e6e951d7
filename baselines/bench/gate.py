"""A residual's gate: the share of its trained correction applied on each task, chosen on training seeds.

    python -m baselines.bench gate --policy baselines/pretrained/ppo_residual_j_2slot_s0 --tasks A

(the selection runs in :func:`baselines.bench.search.select_gate`; this module holds the file and the rule)

A residual ``clip(a_ctrl + alpha * residual_scale * a_policy)`` with ``alpha = 0`` is its base
controller exactly (:class:`~baselines.rl.policies.SB3Policy`'s ``gate``). For each task the gate
scores every share of :data:`ALPHAS` on :data:`SELECTION_SEEDS` of the task's *training* seeds
(never its validation or test seeds) and keeps the best, but a share above 0 only if it beats the
base controller with confidence: its paired per-episode score gain over ``alpha = 0`` must have a
one-sided 95 % lower bound above 0 (mean minus 1.645 standard errors). Otherwise the gate closes
and the entry is the controller on that task. ``DIR/gate.json`` keeps every share's scores, the
choice and the budget (the selection's episodes are tuning: their robot transitions and wall time
join the entry's budget); the spec ``sb3:DIR+gate`` acts with each task's share
(:mod:`baselines.bench.policies`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass

import numpy as np

from baselines.cli import read_json

__all__ = ["ALPHAS", "FORMAT", "GATE_FILE", "SELECTION_SEEDS", "Z_ONE_SIDED_95", "Gate", "choose", "read_gate"]

#: the shares tried on each task (0: the base controller; 1: the model as trained)
ALPHAS = (0.0, 0.25, 0.5, 0.75, 1.0)
#: the selection episodes: the last 32 of every task's training seeds (0-99 999)
SELECTION_SEEDS = (-32, None)
#: the one-sided normal quantile of the lower bound a share above 0 must clear
Z_ONE_SIDED_95 = 1.645
GATE_FILE = "gate.json"
FORMAT = "fftenv-residual-gate"


@dataclass(frozen=True)
class Gate:
    """A model folder's ``gate.json``: ``alphas {task_id: share}``, ``budget``, the whole document."""

    path: str
    alphas: dict
    budget: dict
    doc: dict

    def alpha(self, task_id: str | None) -> float:
        """The share on ``task_id``; an unknown task (or none) is an error naming the file."""
        if task_id not in self.alphas:
            raise ValueError(f"gate {self.path} has no share for task {task_id!r} (it has {sorted(self.alphas)}); "
                             f"run python -m baselines.bench gate --tasks {task_id} on the model first")
        return self.alphas[task_id]


def read_gate(folder: str) -> Gate:
    """``folder/gate.json`` (numbers only); a missing file, a foreign format or a share outside
    ``[0, 1]`` raises an error naming the file."""
    path = os.path.join(folder, GATE_FILE)
    doc = read_json(path, "gate")
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or not isinstance(doc.get("tasks"), dict):
        raise ValueError(f"gate {path}: not a {FORMAT} file (written by python -m baselines.bench gate)")
    alphas = {}
    for tid, row in doc["tasks"].items():
        a = row.get("alpha") if isinstance(row, dict) else None
        if isinstance(a, bool) or not isinstance(a, (int, float)) or not 0.0 <= a <= 1.0:
            raise ValueError(f"gate {path}: task {tid!r} needs an alpha in [0, 1], got {a!r}")
        alphas[str(tid)] = float(a)
    budget = doc.get("budget") if isinstance(doc.get("budget"), dict) else {}
    return Gate(path, alphas, budget, doc)


def choose(scores: dict) -> float:
    """The share kept from ``{alpha: per-episode scores}`` (same episodes): the best mean, if it
    beats ``alpha = 0`` by a paired one-sided 95 % lower bound above 0, else 0."""
    best = max(sorted(scores), key=lambda a: float(np.mean(scores[a])))  # ties: the smaller share
    if best == 0.0:
        return 0.0
    d = np.asarray(scores[best], float) - np.asarray(scores[0.0], float)
    lower = float(np.mean(d)) - Z_ONE_SIDED_95 * float(np.std(d, ddof=1)) / math.sqrt(d.size)
    return best if lower > 0.0 else 0.0
