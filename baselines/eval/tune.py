"""Tune the baseline's gains with Optuna on the evaluator and reward the RL agents are scored with.

    python -m baselines.tune --scenario paper --control-dt 0.02 --trials 300 --out results/tune_20ms
    python -m baselines.tune --trials 2 --seeds 0 --heldout-seeds 100 --horizon 1 --out /tmp/t  # smoke test

Search space (every sampled set satisfies the theorems' premises by construction, and
:class:`~baselines.control.controller.BaselineGains` validates it again; an invalid set is pruned):

* observers (7), (15): ``b1, b2`` and ``gamma1, gamma2`` log-uniform, ``b3 = r_b b1 b2`` and
  ``gamma3 = r_g gamma1 gamma2`` with ``r in [0.05, 0.95]`` (so ``b1 b2 > b3``,
  ``gamma1 gamma2 > gamma3``, Theorems 1-2); ``alpha in [0.55, 0.99]`` (``1/2 < alpha < 1``;
  ``> 2/3`` for the FTESO);
* laws (24), (30), (33), (35): ``k_p, k_v, k_theta, k_omega > 0`` log-uniform, one ``beta`` for
  all four in ``[0.6, 0.99]`` (``0 < beta < 1``);
* the tracking differentiator's ``R`` (Remark 2) with ``R control_dt <= 0.8``;
* the command saturation of B20 (``v_max``, ``omega_max``) when the env has torque limits;
  ``q_anchor`` (B21) is on (``--no-q-anchor``: the paper's global q frame).

Objective (maximised): the mean over the training seeds of the env's reward per robot
(``return_per_agent`` of :func:`baselines.eval.metrics.evaluate_policy`, the number the RL agents
maximise), minus :data:`FAIL_PENALTY` per failed episode (a fault ends the episode early, and a
short episode must not score better than a complete one). Episodes use randomized start poses
(``--init-pose-noise``) and random disturbance draws (``--disturbance random``, one draw per
seed). The best set and the reference sets (``--reference``) are then scored on the held-out
seeds: mean and 95 % CI of the final formation error, formation IAE, path-speed error and return.

Writes ``OUT/study.json`` (budget: trials, simulated seconds, wall time; the best gains; the
held-out table; every trial), ``OUT/study.md`` and ``OUT/gains.json`` (the best set,
``make_gains``'s flat form).
"""

from __future__ import annotations

import json
import os
import time


import fftenv
from fftenv.limits import cycles_for
from baselines.control.controller import GAIN_SETS, BaselineGains, PaperController, auto_gains
from baselines.control.differentiator import TDParams
from baselines.control.laws import ControlGains
from baselines.cli import (CLIError, atomic_write_bytes, atomic_write_json, check_writable_dir, duration_text, json_arg,
                           make_parser, run_cli)
from baselines.eval.metrics import evaluate_policy, mean_ci
from baselines.control.observers import ObserverGains, canonical_observer

__all__ = ["FAIL_PENALTY", "SCORES", "env_kwargs", "suggest_gains", "flat_gains", "score", "heldout_table",
           "run_study", "main"]

#: subtracted from the objective per failed episode (on top of the env's own failure term)
FAIL_PENALTY = 1000.0
#: the held-out scores reported (keys of evaluate_policy's summary)
SCORES = ("final_formation_error", "formation_iae", "path_speed_error", "return_per_agent", "failure")


def env_kwargs(scenario="paper", control_dt=0.02, horizon=None, init_pose_noise=(0.3, 0.1), disturbance="random",
               extra=None) -> dict:
    """The env of the study: the scenario at ``control_dt`` with randomized starts and disturbances."""
    kw = {"scenario": scenario, "control_dt": float(control_dt), **(extra or {})}
    if init_pose_noise is not None:
        kw["init_pose_noise"] = list(init_pose_noise)
    if disturbance is not None:
        kw["disturbance"] = disturbance
    if horizon is not None:
        kw["max_cycles"] = cycles_for(horizon, control_dt, "--horizon")
    return kw


def suggest_gains(trial, control_dt: float, limited: bool, observer: str = "fftESO", q_anchor: bool = True) -> BaselineGains:
    """One gain set from an Optuna trial, valid by construction (module docstring)."""
    f = trial.suggest_float
    b1, b2 = f("b1", 5.0, 150.0, log=True), f("b2", 20.0, 4000.0, log=True)
    g1, g2 = f("gamma1", 5.0, 150.0, log=True), f("gamma2", 20.0, 4000.0, log=True)
    lo_alpha = 0.7 if canonical_observer(observer) == "ftESO" else 0.55
    obs = ObserverGains(b1=b1, b2=b2, b3=f("r_b", 0.05, 0.95) * b1 * b2,  # Theorem 1: b1 b2 > b3
                        gamma1=g1, gamma2=g2, gamma3=f("r_g", 0.05, 0.95) * g1 * g2,  # Theorem 2
                        alpha=f("alpha", lo_alpha, 0.99))
    beta = f("beta", 0.6, 0.99)
    ctl = ControlGains(k_p=f("k_p", 0.3, 20.0, log=True), beta_p=beta, k_v=f("k_v", 1.0, 40.0, log=True), beta_v=beta,
                       k_theta=f("k_theta", 0.5, 20.0, log=True), beta_theta=beta,
                       k_omega=f("k_omega", 1.0, 40.0, log=True), beta_omega=beta)
    td = TDParams(R=f("td_R", 3.0, min(150.0, 0.8 / control_dt), log=True))
    sat = {"v_max": f("v_max", 2.6, 8.0), "omega_max": f("omega_max", 1.0, 15.0)} if limited else {}
    return BaselineGains(name=f"trial_{trial.number}", observer=obs, control=ctl, td=td, q_anchor=q_anchor, **sat)


def flat_gains(g: BaselineGains) -> dict:
    """``make_gains``'s flat dict form of a set (differentiator fields with the ``td_`` prefix)."""
    d = g.to_dict()
    out = {**d["observer"], **d["control"], **{f"td_{k}": v for k, v in d["td"].items()}, "v_eps": d["v_eps"]}
    for k in ("v_max", "omega_max"):
        if d[k] is not None:
            out[k] = d[k]
    out["q_anchor"] = d["q_anchor"]
    return out


def score(env_fn, gains, observer: str, seeds) -> dict:
    """``evaluate_policy`` of the baseline with ``gains`` on ``seeds``: its summary and the objective."""
    res = evaluate_policy(env_fn, lambda env: PaperController(observer, gains=gains, env=env), seeds=seeds)
    s = res["summary"]
    objective = s["return_per_agent"]["mean"] - FAIL_PENALTY * s["failure"]["mean"]
    sim_s = float(sum(r["t_end"] for r in res["per_seed"]))
    return {"objective": float(objective), "summary": s, "per_seed": res["per_seed"], "simulated_s": sim_s}


def heldout_table(rows: dict) -> str:
    """Markdown: mean ± 95 % CI of :data:`SCORES` per gain set."""
    head = "| gains | " + " | ".join(SCORES) + " |"
    lines = [head, "|" + "---|" * (len(SCORES) + 1)]
    for name, s in rows.items():
        cells = []
        for k in SCORES:
            m, ci = s[k]["mean"], s[k]["ci95"]
            cells.append(f"{m:.4g}" + ("" if ci is None else f" ± {ci:.2g}"))
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _paired(a_rows, b_rows, key) -> dict:
    """Paired difference ``a - b`` of one per-seed score (same seeds): mean and 95 % CI."""
    return mean_ci([x[key] - y[key] for x, y in zip(a_rows, b_rows)])


def _start_params(rl: BaselineGains, control_dt: float, limited: bool) -> dict:
    """The search-space parameters of the gain set ``rl`` (trial 0 of the study)."""
    first = {"b1": rl.observer.b1, "b2": rl.observer.b2, "r_b": rl.observer.b3 / (rl.observer.b1 * rl.observer.b2),
             "gamma1": rl.observer.gamma1, "gamma2": rl.observer.gamma2,
             "r_g": rl.observer.gamma3 / (rl.observer.gamma1 * rl.observer.gamma2), "alpha": rl.observer.alpha,
             "beta": rl.control.beta_p, "k_p": rl.control.k_p, "k_v": rl.control.k_v, "k_theta": rl.control.k_theta,
             "k_omega": rl.control.k_omega, "td_R": min(rl.td.R, 0.8 / control_dt)}
    if limited:
        first.update(v_max=rl.v_max or 4.0, omega_max=rl.omega_max or 6.0)
    return first


def run_study(scenario="paper", control_dt=0.02, trials=50, seeds=(0, 1, 2), heldout_seeds=tuple(range(100, 120)),
              observer="fftESO", horizon=None, init_pose_noise=(0.3, 0.1), disturbance="random", extra=None,
              references=("rl", "auto"), sampler_seed=0, timeout=None, q_anchor=True, start="rl", progress=True) -> dict:
    """Run the Optuna study and score the best set against ``references`` on the held-out seeds."""
    import optuna

    observer = canonical_observer(observer)
    seeds, heldout_seeds = [int(s) for s in seeds], [int(s) for s in heldout_seeds]
    if set(seeds) & set(heldout_seeds):
        raise ValueError(f"tune: held-out seeds must differ from the training seeds (both have "
                         f"{sorted(set(seeds) & set(heldout_seeds))})")
    kw = env_kwargs(scenario, control_dt, horizon, init_pose_noise, disturbance, extra)
    env = fftenv.parallel_env(**kw)  # one env for every trial (reset per seed)
    env_fn = lambda: env  # noqa: E731
    limited = env.config.tau_max is not None
    budget = {"trials": 0, "pruned": 0, "simulated_s": 0.0, "wall_s": 0.0}
    t0 = time.perf_counter()
    log = []

    def objective(trial):
        try:
            g = suggest_gains(trial, control_dt, limited, observer, q_anchor)
        except ValueError as err:  # outside the theorems' premises: never run
            trial.set_user_attr("invalid", str(err))
            raise optuna.TrialPruned(str(err)) from None
        r = score(env_fn, g, observer, seeds)
        budget["simulated_s"] += r["simulated_s"]
        s = r["summary"]
        row = {"number": trial.number, "objective": r["objective"], "params": dict(trial.params),
               **{k: s[k]["mean"] for k in SCORES}}
        log.append(row)
        if progress:
            print(f"[tune] trial {trial.number}: objective {r['objective']:.4g}, final e {s['final_formation_error']['mean']:.3g} m, "
                  f"IAE {s['formation_iae']['mean']:.3g}, failures {s['failure']['mean']:.2f} "
                  f"({time.perf_counter() - t0:.0f} s)", flush=True)
        return r["objective"]

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=sampler_seed))
    # the set the search starts from (its parameters enqueued as trial 0, where the space has them)
    study.enqueue_trial(_start_params(GAIN_SETS[start], control_dt, limited))
    study.optimize(objective, n_trials=int(trials), timeout=timeout)
    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    budget["trials"] = len(study.trials)
    budget["pruned"] = len(study.trials) - len(done)
    budget["train_wall_s"] = time.perf_counter() - t0
    if not done:
        raise RuntimeError("tune: no trial completed")
    best = suggest_gains(optuna.trial.FixedTrial(study.best_params, number=study.best_trial.number), control_dt,
                         limited, observer, q_anchor)
    best_name = f"tuned_{'' if scenario == 'paper' else str(scenario) + '_'}{control_dt * 1e3:g}ms"
    best = BaselineGains(**{**{f: getattr(best, f) for f in ("observer", "control", "td", "v_eps", "v_max", "omega_max",
                                                              "q_anchor")},
                            "name": best_name,
                            "note": f"Optuna ({budget['trials']} trials) on {scenario!r} at control_dt = {control_dt:g} s"})
    # held-out seeds: the best set against the references
    sets = {best_name: best}
    for ref in references:
        sets[ref] = auto_gains(env.config, observer) if ref == "auto" else GAIN_SETS[ref]
    held = {name: score(env_fn, g, observer, heldout_seeds) for name, g in sets.items()}
    budget["simulated_s"] += sum(h["simulated_s"] for h in held.values())
    budget["wall_s"] = time.perf_counter() - t0
    paired = {ref: {k: _paired(held[best_name]["per_seed"], held[ref]["per_seed"], k) for k in SCORES}
              for ref in references}
    return {
        "scenario": scenario, "control_dt": control_dt, "observer": observer, "env_kwargs": kw,
        "training_seeds": seeds, "heldout_seeds": heldout_seeds, "objective": "mean return_per_agent - "
        f"{FAIL_PENALTY:g} * failure rate (training seeds)", "budget": budget,
        "best_trial": study.best_trial.number, "best_value": study.best_value, "best_params": study.best_params,
        "best_gains": best.to_dict(), "best_gains_flat": flat_gains(best),
        "heldout": {name: h["summary"] for name, h in held.items()},
        "heldout_per_seed": {name: h["per_seed"] for name, h in held.items()},
        "paired_best_minus_reference": paired, "trials": log,
    }


def write_study(res: dict, out: str) -> str:
    """``study.json``, ``study.md``, ``gains.json`` in ``out`` (each atomically: a failed rerun
    keeps the previous study); returns the markdown."""
    os.makedirs(out, exist_ok=True)
    atomic_write_json(os.path.join(out, "study.json"), res, indent=1, default=float)
    atomic_write_json(os.path.join(out, "gains.json"), res["best_gains_flat"], indent=1)
    b = res["budget"]
    best = res["best_gains"]["name"]
    L = [f"# Gain tuning: {res['scenario']!r} at control_dt = {res['control_dt']:g} s ({res['observer']})", "",
         f"Budget: {b['trials']} trials ({b['pruned']} pruned), {b['simulated_s']:.0f} simulated seconds, "
         f"{b['wall_s']:.0f} s wall time ({b['train_wall_s']:.0f} s of it in the search).", "",
         f"Env: `{json.dumps(res['env_kwargs'])}`; objective: {res['objective']}; training seeds "
         f"{res['training_seeds']}; held-out seeds {res['heldout_seeds'][0]}..{res['heldout_seeds'][-1]} "
         f"({len(res['heldout_seeds'])}).", "",
         f"Best trial {res['best_trial']} (objective {res['best_value']:.4g}): `{json.dumps(res['best_gains_flat'])}`", "",
         "Held-out seeds, mean ± 95 % CI:", "", heldout_table(res["heldout"]), ""]
    for ref, d in res["paired_best_minus_reference"].items():
        cells = ", ".join(f"{k} {v['mean']:+.4g}" + ("" if v["ci95"] is None else f" ± {v['ci95']:.2g}") for k, v in d.items())
        L.append(f"Paired difference {best} minus {ref} (same seeds): {cells}.")
    text = "\n".join(L) + "\n"
    atomic_write_bytes(os.path.join(out, "study.md"), text.encode())
    return text


def _seeds(s: str, arg: str) -> list:
    """``"0,1,2"`` or ``"100-119"`` (inclusive range) or a mix; a bad list raises naming ``arg``."""
    out = []
    try:
        for part in s.split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = part.split("-")
                out += list(range(int(lo), int(hi) + 1))
            elif part:
                out.append(int(part))
    except ValueError:
        raise CLIError(f"{arg} must be integers or ranges like 0,1,2 or 100-119, got {s!r}") from None
    if not out:
        raise CLIError(f"{arg} must name at least one seed, got {s!r}")
    return out


def build_parser():
    p = make_parser("tune", __doc__.split("\n")[0])
    p.add_argument("--scenario", default="paper", help="fftenv scenario name or file")
    p.add_argument("--control-dt", type=float, default=0.02, help="control period [s] the gains are tuned for")
    p.add_argument("--trials", type=int, default=100, help="Optuna trials")
    p.add_argument("--seeds", default="0,1,2", help="training seeds, e.g. 0,1,2 or 0-4")
    p.add_argument("--heldout-seeds", default="100-119", help="held-out seeds for the final score")
    p.add_argument("--observer", default="fftESO", help="fftESO, ftESO or lESO")
    p.add_argument("--horizon", type=float, default=None, help="simulated seconds per episode (default: the env's 20 s)")
    p.add_argument("--init-pose-noise", default="0.3,0.1", help="start-pose noise std [m],[rad]; 'none' for none")
    p.add_argument("--disturbance", default="random", help="disturbance family ('scenario': the scenario's own)")
    p.add_argument("--env-kwargs", default=None, help="JSON of further env keyword arguments")
    p.add_argument("--reference", default="rl,auto", help="gain sets scored beside the best one")
    p.add_argument("--timeout", type=float, default=None, help="wall-time limit of the search [s]")
    p.add_argument("--sampler-seed", type=int, default=0, help="seed of Optuna's TPE sampler")
    p.add_argument("--no-q-anchor", action="store_true", help="search with the paper's global q frame (B21 off)")
    p.add_argument("--start", default="rl", help="gain set enqueued as the first trial")
    p.add_argument("--out", required=True, help="output folder (study.json, study.md, gains.json)")
    return p


def main(argv=None) -> int:
    return run_cli(build_parser, _main, argv)


def _main(a) -> int:
    out = check_writable_dir(a.out, "--out")
    if a.trials < 1:
        raise CLIError(f"--trials must be >= 1, got {a.trials}")
    try:
        noise = None if a.init_pose_noise.lower() == "none" else [float(x) for x in a.init_pose_noise.split(",")]
    except ValueError:
        raise CLIError(f"--init-pose-noise must be two numbers like 0.3,0.1 or 'none', got {a.init_pose_noise!r}") from None
    seeds, heldout = _seeds(a.seeds, "--seeds"), _seeds(a.heldout_seeds, "--heldout-seeds")
    extra = json_arg(a.env_kwargs, "--env-kwargs")
    references = [r for r in a.reference.split(",") if r]
    for arg, names in (("--reference", [r for r in references if r != "auto"]), ("--start", [a.start])):
        bad = [r for r in names if r not in GAIN_SETS]
        if bad:  # checked now, not after the search
            raise CLIError(f"{arg}: unknown gain set {bad[0]!r}; known: {sorted(GAIN_SETS)}" +
                           (" or 'auto'" if arg == "--reference" else ""))
    canonical_observer(a.observer)
    print(f"[tune] {a.trials} trials x {len(seeds)} seeds on {a.scenario} at control_dt {a.control_dt} s"
          + (f", at most {duration_text(a.timeout)}" if a.timeout else "") + f" -> {os.path.abspath(out)}", flush=True)
    res = run_study(a.scenario, a.control_dt, a.trials, seeds, heldout, a.observer, a.horizon,
                    noise, None if a.disturbance == "scenario" else a.disturbance, extra or None,
                    references, a.sampler_seed, a.timeout, not a.no_q_anchor, a.start)
    print(write_study(res, out))
    print(f"[tune] wrote {os.path.join(out, 'study.json')}, study.md, gains.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
