"""A learner's hyper-parameter search on a task, selected on the task's validation seeds, and a
residual's gate, selected on the task's training seeds (:func:`select_gate`, :mod:`baselines.bench.gate`).

    python -m baselines.bench search --task torque-starved-v1 --init baselines/pretrained/ppo_residual_2slot_s0 \\
        --residual --trials 8 --trial-steps 100000 --out results/search/torque-starved_residual

Optuna's TPE (sampler seed 0) proposes the fine-tuning's learning rate and PPO epochs; each trial
trains a warm start on the task's training settings (:func:`baselines.rl.train.train`, the same
settings as ``bench train``) for ``--trial-steps`` robot transitions and scores it on the task's
32 validation seeds (never the test seeds): the objective is the mean validation score against the
frozen references. ``OUT/search.json`` holds every trial, the best parameters as ``--set`` entries for
the final runs, and the budget (trials, robot transitions, wall time), which goes in the entries'
meta beside the reference's tuning budget. Trial folders are ``OUT/trial_K`` (delete them after).
"""

from __future__ import annotations

import os
import time

import numpy as np

from baselines.bench import gate as gate_mod
from baselines.bench.runner import run_task
from baselines.bench.scoring import episode_scores, load_references
from baselines.bench.tasks import load_task
from baselines.safeio import atomic_write_json

__all__ = ["search", "select_gate", "SPACE"]

#: the searched fine-tuning settings: (config key, kind, low, high)
SPACE = (("algo_kwargs.learning_rate", "log", 3e-5, 1e-3), ("algo_kwargs.n_epochs", "int", 2, 10))


def _suggest(trial) -> dict:
    out = {}
    for key, kind, lo, hi in SPACE:
        out[key] = trial.suggest_float(key, lo, hi, log=True) if kind == "log" else trial.suggest_int(key, lo, hi)
    return out


def search(task_id: str, init: str, out: str, *, residual: bool = False, trials: int = 8, trial_steps: int = 100_000,
           extra_sets=(), seed: int = 0, verbose: bool = True) -> dict:
    """Run the search and write ``OUT/search.json``; returns its content."""
    import optuna

    from baselines.rl.train import train

    task, refs = load_task(task_id), load_references()
    r = refs["tasks"][task.id]
    scenario, sets = task.training_overrides(init)
    os.makedirs(out, exist_ok=True)
    rows, t0 = [], time.perf_counter()

    def objective(trial):
        params = _suggest(trial)
        folder = os.path.join(out, f"trial_{trial.number}")
        over = sets + ["curriculum=[]", "eval.freq=0", "eval.episodes=0", "checkpoint.freq=0"] + list(extra_sets) + \
            [f"{k}={v}" for k, v in params.items()]
        res = train(scenario=scenario, timesteps=trial_steps, seed=seed, out=folder, overrides=over, residual=residual,
                    progress=False, verbose=0, overwrite=True)
        val = run_task(task, folder, split="validation")
        score = float(np.mean(episode_scores(val["episodes"]["J"], r["J0"], r["J1"])))
        rows.append({"trial": trial.number, "params": params, "validation_score": score,
                     "timesteps": int(res["timing"]["timesteps"]), "wall_s": float(res["timing"]["wall_total_s"])})
        if verbose:
            print(f"[search] {task.id} trial {trial.number}: {params} -> validation score {score:.4f}", flush=True)
        return score

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=0))
    study.optimize(objective, n_trials=int(trials))
    best = max(rows, key=lambda x: x["validation_score"])
    doc = {"task": task.id, "init": init, "residual": bool(residual), "space": [list(s) for s in SPACE],
           "sampler": "optuna TPESampler(seed=0)", "selection": f"mean score on the {len(task.seeds('validation'))} "
           "validation seeds", "trials": rows, "best": best, "best_sets": [f"{k}={v}" for k, v in best["params"].items()],
           "budget": {"tuning_trials": len(rows), "env_steps": int(sum(x["timesteps"] for x in rows)),
                      "wall_s": time.perf_counter() - t0}}
    atomic_write_json(os.path.join(out, "search.json"), doc)
    return doc


def select_gate(folder: str, tasks, alphas=gate_mod.ALPHAS, verbose: bool = True) -> dict:
    """Score every share of ``alphas`` on each task's selection seeds; write ``folder/gate.json``
    (tasks already in it are kept unless selected again) and return its document."""
    tasks = list(tasks)
    if not tasks:
        raise ValueError("tasks: name at least one task")
    alphas = sorted({float(a) for a in alphas})
    if not alphas or alphas[0] != 0.0 or alphas[-1] > 1.0:
        raise ValueError(f"alphas must include 0 (the base controller) and lie in [0, 1], got {alphas}")
    refs = load_references()
    path = os.path.join(folder, gate_mod.GATE_FILE)
    old = gate_mod.read_gate(folder).doc if os.path.exists(path) else {}
    rows = dict(old.get("tasks", {}))
    lo, hi = gate_mod.SELECTION_SEEDS
    for tid in tasks:
        task, r = load_task(tid), refs["tasks"][tid]
        seeds, n_robots = task.seeds("train")[lo:hi], int(task.env["n_robots"])
        scores, steps, t0 = {}, 0, time.perf_counter()
        for a in alphas:
            res = run_task(task, f"sb3:{folder}+gate={a!r}", seeds=seeds)
            scores[a] = episode_scores(res["episodes"]["J"], r["J0"], r["J1"])
            steps += res["env_steps"] * n_robots
        alpha = gate_mod.choose(scores)
        rows[tid] = {"alpha": alpha, "mean_score": {repr(a): float(np.mean(s)) for a, s in scores.items()},
                     "trials": len(alphas), "robot_transitions": int(steps), "wall_s": time.perf_counter() - t0}
        if verbose:
            means = ", ".join(f"{a:g}: {np.mean(s):.4f}" for a, s in scores.items())
            print(f"[gate] {folder} {tid}: alpha {alpha:g} ({means})", flush=True)
    doc = {"format": gate_mod.FORMAT, "version": 1, "model": os.path.basename(os.path.normpath(folder)),
           "alphas": alphas, "seeds": f"each task's training seeds {seeds[0]}-{seeds[-1]} (the last {len(seeds)})",
           "rule": f"the best mean score; a share above 0 only if its paired per-episode gain over 0 has a one-sided "
                   f"95 % lower bound (mean - {gate_mod.Z_ONE_SIDED_95} standard errors) above 0",
           "tasks": dict(sorted(rows.items())),
           "budget": {"tuning_trials": int(sum(x["trials"] for x in rows.values())),
                      "env_steps": int(sum(x["robot_transitions"] for x in rows.values())),
                      "wall_s": float(sum(x["wall_s"] for x in rows.values()))}}
    atomic_write_json(path, doc)
    return doc
