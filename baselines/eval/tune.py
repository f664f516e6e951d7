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

Batches (``--batch T``, default :data:`BATCH`). Optuna's ask/tell: the study asks T trials at once,
and the T trials x S training seeds run as the T S formations of ONE
:class:`fftenv.simulator.FormationSim` under one :class:`~baselines.control.controller.PaperController`
with per-formation gains (formation ``t S + j``: trial t on seed j); each trial is then told its
objective, an invalid set as pruned (it never runs) and a set whose controller turns non-finite as
failed. The held-out scores run the same way (each set x each held-out seed, one simulation).
Formation k starts as ``parallel_env(...).reset(seed)`` of its seed, and observations pass through
the env's float32 observation dtype, so each episode and its scores equal the sequential
evaluator's (:func:`~baselines.eval.metrics.evaluate_policy`, ``--batch 0``) to rounding (1e-12),
on an env without per-step randomness (the study's default env: random start poses and disturbance
draws are per seed). With sensor noise or packet losses the batch shares one per-step noise stream
(as :mod:`baselines.bench.runner` does), so its episodes are other draws of the same distribution.
The TPE sampler sees every result between batches but none within one (its constant liar, on by
default, keeps a batch's trials apart), so a batched study's sequence of trials, and with it its best set,
differs from a sequential study's at the same sampler seed. On the ``tuned_20ms`` setting
(``--seeds 0-4 --heldout-seeds 100-129``, 20 s episodes, 128 trials, back to back on 2 shared
cores) the batched study took 33 s against the sequential one's 870 s (26x; 19x in CPU time), and
its best objective was -5.10 and -5.07 at sampler seeds 0 and 1 against the sequential -4.92 and
-4.54: 0.2-0.5 lost to the coarser feedback at equal trials; the time buys trials (908 batched
trials: -4.01 in 289 s; the shipped sequential 908-trial study: -3.88 in 1819 s).
docs/benchmark.md ("Tuning") has the figures and commands.

Writes ``OUT/study.json`` (budget: trials, simulated seconds, wall time; the best gains; the
held-out table; every trial), ``OUT/study.md`` and ``OUT/gains.json`` (the best set,
``make_gains``'s flat form).
"""

from __future__ import annotations

import json
import os
import time

import numpy as np
from gymnasium.utils import seeding

import fftenv
from fftenv.infos import termination_reason
from fftenv.limits import cycles_for
from fftenv.messages import LinkMailbox
from fftenv.simulator import FormationSim
from baselines.control.controller import GAIN_SETS, BaselineGains, PaperController, auto_gains
from baselines.control.differentiator import TDParams
from baselines.control.laws import ControlGains
from baselines.cli import (CLIError, atomic_write_bytes, atomic_write_json, check_writable_dir, command_line, duration_text,
                           json_arg, make_parser, parse_list, run_cli)
from baselines.eval.metrics import episode_summary, evaluate_policy, mean_ci, paired_difference, random_sources
from baselines.control.observers import ObserverGains, canonical_observer

__all__ = ["FAIL_PENALTY", "SCORES", "BATCH", "env_kwargs", "suggest_gains", "flat_gains", "score", "score_batch",
           "heldout_table", "run_study", "main"]

#: subtracted from the objective per failed episode (on top of the env's own failure term)
FAIL_PENALTY = 1000.0
#: the held-out scores reported (keys of evaluate_policy's summary)
SCORES = ("final_formation_error", "formation_iae", "path_speed_error", "return_per_agent", "failure")
#: trials per ask/tell batch (``--batch``): 16 trials x 5 seeds = 80 formations of one simulation (32 was
#: faster still but its TPE found worse sets at 128 and 908 trials; docs/benchmark.md, "Tuning")
BATCH = 16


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


def _result(per_seed: list, summary: dict) -> dict:
    objective = summary["return_per_agent"]["mean"] - FAIL_PENALTY * summary["failure"]["mean"]
    sim_s = float(sum(r["t_end"] for r in per_seed))
    return {"objective": float(objective), "summary": summary, "per_seed": per_seed, "simulated_s": sim_s}


def score(env_fn, gains, observer: str, seeds) -> dict:
    """``evaluate_policy`` of the baseline with ``gains`` on ``seeds``: its summary and the objective."""
    res = evaluate_policy(env_fn, lambda env: PaperController(observer, gains=gains, env=env), seeds=seeds)
    return _result(res["per_seed"], res["summary"])


def _summary(per_seed: list, cfg) -> dict:
    """``evaluate_policy``'s summary of per-seed rows (no spread where a deterministic scenario has none)."""
    keys = [k for k in per_seed[0] if k not in ("seed", "termination_reason")]
    summary = {k: mean_ci([r[k] for r in per_seed]) for k in keys}
    if random_sources(cfg) == [] and len(per_seed) > 1:
        for k in keys:
            if len({repr(r[k]) for r in per_seed}) == 1:  # n copies of one episode
                summary[k]["ci95"] = summary[k]["std"] = None
    return summary


def score_batch(cfg, gain_sets, observer: str, seeds) -> list:
    """:func:`score` of each of ``gain_sets`` on ``seeds``, all in ONE batched simulation.

    Formation ``k S + j`` (S seeds) runs set k from ``reset(seed_j)`` under a
    :class:`PaperController` with per-formation gains. Returns one :func:`score`-like dict per set;
    a set whose controller returned a non-finite action gets ``{"error": message}`` instead (its
    formations stop there, the others run on). Sets that differ in ``q_anchor`` (which rewrites the
    controller's inputs for all its formations) run as one simulation per value."""
    groups = {}
    for k, g in enumerate(gain_sets):
        groups.setdefault(g.q_anchor, []).append(k)
    if len(groups) > 1:
        out = [None] * len(gain_sets)
        for ks in groups.values():
            for k, r in zip(ks, score_batch(cfg, [gain_sets[k] for k in ks], observer, seeds)):
                out[k] = r
        return out
    seeds = [int(s) for s in seeds]
    S, K = len(seeds), len(gain_sets)
    B, N, dt = K * S, cfg.n_robots, float(cfg.control_dt)
    sim = FormationSim(cfg, B)
    sim.reset(seeding.np_random(seeds[0])[0])  # the per-step noise stream (sensing, packet losses)
    for b in range(B):  # each formation's start as parallel_env(...).reset(seed) draws it
        sim.reset(seeding.np_random(seeds[b % S])[0], index=[b])
    mailbox = (lambda adjacency: LinkMailbox(sim)) if cfg.comm is not None else None  # noqa: E731
    ctrl = PaperController(observer, gains=[g for g in gain_sets for _ in seeds], config=cfg, mailbox=mailbox)
    e_p, obs, _ = sim.outputs(obs_dtype=np.float32)  # the parallel env's observation dtype
    # the series episode_summary reads, one row per step: t, omega_s, e_p, tau, reward
    hist = {"t": [sim.t.copy()], "omega_s": [sim.lead[:, 1].copy()], "e_p": [e_p], "tau": [sim.tau.copy()],
            "reward": [np.zeros((B, N))]}
    alive = np.ones(B, dtype=bool)
    length = np.ones(B, dtype=np.int64)  # rows of each formation's episode
    error = {}
    for _ in range(int(cfg.max_cycles)):
        with np.errstate(invalid="ignore", over="ignore"):  # a diverging set's NaNs are caught below
            a = ctrl.act_batch(obs)
        bad = alive & ~np.isfinite(a).all(axis=(1, 2))
        if bad.any():  # the set leaves the theorems' region numerically: that trial failed
            for b in np.flatnonzero(bad):
                error.setdefault(int(b) // S, f"non-finite action on seed {seeds[b % S]} at t = {sim.t[b]:g} s")
            a = np.where(bad[:, None, None], 0.0, a)
            alive &= ~bad
        sim.step(a)
        e_p, obs, terms = sim.outputs(obs_dtype=np.float32)
        for k, v in (("t", sim.t.copy()), ("omega_s", sim.lead[:, 1].copy()), ("e_p", e_p), ("tau", sim.tau.copy()),
                     ("reward", sim.rewards(terms))):
            hist[k].append(v)
        length += alive
        alive &= ~sim.terminated
        if not alive.any():
            break
    h = {k: np.stack(v, axis=1) for k, v in hist.items()}  # (B, steps + 1, ...)
    tau_ref = np.asarray(cfg.tau_ref, dtype=float)
    out = []
    for k in range(K):
        if k in error:
            out.append({"error": error[k]})
            continue
        rows = []
        for j, seed in enumerate(seeds):
            b, n = k * S + j, length[k * S + j]
            reason = termination_reason(int(sim.code[b])) if sim.terminated[b] else None
            traj = {key: v[b, :n] for key, v in h.items()}
            traj.update(control_dt=dt, tau_ref=tau_ref, termination_reason=reason)
            rows.append({"seed": seed, **episode_summary(traj), "termination_reason": reason})
        out.append(_result(rows, _summary(rows, cfg)))
    return out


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
              references=("rl", "auto"), sampler_seed=0, timeout=None, q_anchor=True, start="rl", progress=True,
              batch=BATCH) -> dict:
    """Run the Optuna study and score the best set against ``references`` on the held-out seeds.

    ``batch``: trials per ask/tell batch, each batch one simulation (:func:`score_batch`); 0: one
    trial after the other through the env (``study.optimize`` and :func:`score`)."""
    import optuna

    if isinstance(batch, bool) or not isinstance(batch, (int, np.integer)) or batch < 0:
        raise ValueError(f"tune: batch must be an integer >= 0 (0: sequential), got {batch!r}")
    observer = canonical_observer(observer)
    seeds, heldout_seeds = [int(s) for s in seeds], [int(s) for s in heldout_seeds]
    if set(seeds) & set(heldout_seeds):
        raise ValueError(f"tune: held-out seeds must differ from the training seeds (both have "
                         f"{sorted(set(seeds) & set(heldout_seeds))})")
    kw = env_kwargs(scenario, control_dt, horizon, init_pose_noise, disturbance, extra)
    env = fftenv.parallel_env(**kw)  # one env for every trial (reset per seed)
    limited = env.config.tau_max is not None
    search = _Search(env, control_dt, limited, observer, q_anchor, seeds, progress)
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = optuna.create_study(direction="maximize", sampler=optuna.samplers.TPESampler(seed=sampler_seed))
    # the set the search starts from (its parameters enqueued as trial 0, where the space has them)
    study.enqueue_trial(_start_params(GAIN_SETS[start], control_dt, limited))
    search.run(study, int(trials), int(batch), timeout)
    budget = search.budget
    best_name = f"tuned_{'' if scenario == 'paper' else str(scenario) + '_'}{control_dt * 1e3:g}ms"
    best = _best_gains(study, best_name, control_dt, limited, observer, q_anchor,
                       f"Optuna ({budget['trials']} trials) on {scenario!r} at control_dt = {control_dt:g} s")
    sets = {best_name: best, **{ref: auto_gains(env.config, observer) if ref == "auto" else GAIN_SETS[ref]
                                for ref in references}}
    held = _heldout(env, sets, observer, heldout_seeds, int(batch))
    budget["simulated_s"] += sum(h["simulated_s"] for h in held.values())
    budget["wall_s"] = time.perf_counter() - search.t0
    budget["batch"] = int(batch)
    paired = {ref: {k: paired_difference(held[best_name]["per_seed"], held[ref]["per_seed"], k) for k in SCORES}
              for ref in references}
    return {
        "scenario": scenario, "control_dt": control_dt, "observer": observer, "env_kwargs": kw,
        "training_seeds": seeds, "heldout_seeds": heldout_seeds, "objective": "mean return_per_agent - "
        f"{FAIL_PENALTY:g} * failure rate (training seeds)", "budget": budget,
        "best_trial": study.best_trial.number, "best_value": study.best_value, "best_params": study.best_params,
        "best_gains": best.to_dict(), "best_gains_flat": flat_gains(best),
        "heldout": {name: h["summary"] for name, h in held.items()},
        "heldout_per_seed": {name: h["per_seed"] for name, h in held.items()},
        "paired_best_minus_reference": paired, "trials": search.log,
    }


class _Search:
    """The trials of one study on the training seeds: sampled sets outside the theorems' premises are
    pruned unrun, each scored one is logged and counted in :attr:`budget`."""

    def __init__(self, env, control_dt, limited, observer, q_anchor, seeds, progress):
        self.env, self.control_dt, self.limited, self.observer = env, control_dt, limited, observer
        self.q_anchor, self.seeds, self.progress = q_anchor, seeds, progress
        self.budget = {"trials": 0, "pruned": 0, "simulated_s": 0.0, "wall_s": 0.0}
        self.log = []
        self.t0 = time.perf_counter()

    def suggest(self, trial):
        try:
            return suggest_gains(trial, self.control_dt, self.limited, self.observer, self.q_anchor)
        except ValueError as err:  # outside the theorems' premises: never run
            trial.set_user_attr("invalid", str(err))
            return None

    def record(self, trial, r):
        self.budget["simulated_s"] += r["simulated_s"]
        s = r["summary"]
        self.log.append({"number": trial.number, "objective": r["objective"], "params": dict(trial.params),
                         **{k: s[k]["mean"] for k in SCORES}})
        if self.progress:
            print(f"[tune] trial {trial.number}: objective {r['objective']:.4g}, final e "
                  f"{s['final_formation_error']['mean']:.3g} m, IAE {s['formation_iae']['mean']:.3g}, failures "
                  f"{s['failure']['mean']:.2f} ({time.perf_counter() - self.t0:.0f} s)", flush=True)

    def objective(self, trial):
        import optuna

        g = self.suggest(trial)
        if g is None:
            raise optuna.TrialPruned(trial.user_attrs["invalid"])
        r = score(lambda: self.env, g, self.observer, self.seeds)
        self.record(trial, r)
        return r["objective"]

    def run(self, study, trials: int, batch: int, timeout) -> None:
        """``trials`` trials: one after the other (``batch`` 0) or ask/tell batches of ``batch``, each
        batch the formations of one simulation; then the budget's counts."""
        import optuna

        State = optuna.trial.TrialState
        if batch == 0:
            study.optimize(self.objective, n_trials=trials, timeout=timeout)
        asked = 0
        while batch and asked < trials and (timeout is None or time.perf_counter() - self.t0 < timeout):
            ask = [study.ask() for _ in range(min(batch, trials - asked))]
            asked += len(ask)
            sets = [(trial, self.suggest(trial)) for trial in ask]
            for trial, g in sets:
                if g is None:
                    study.tell(trial, state=State.PRUNED)
            run = [(trial, g) for trial, g in sets if g is not None]
            results = score_batch(self.env.config, [g for _, g in run], self.observer, self.seeds) if run else []
            for (trial, _), r in zip(run, results):
                if "error" in r:  # told as failed: TPE treats it like a pruned trial, not as a value
                    trial.set_user_attr("error", r["error"])
                    study.tell(trial, state=State.FAIL)
                else:
                    self.record(trial, r)
                    study.tell(trial, r["objective"])
        b = self.budget
        b["trials"] = len(study.trials)
        b["failed"] = sum(t.state == State.FAIL for t in study.trials)
        b["pruned"] = sum(t.state == State.PRUNED for t in study.trials)
        b["train_wall_s"] = time.perf_counter() - self.t0
        if not any(t.state == State.COMPLETE for t in study.trials):
            raise RuntimeError("tune: no trial completed")


def _best_gains(study, name, control_dt, limited, observer, q_anchor, note) -> BaselineGains:
    """The study's best set as a named :class:`BaselineGains`."""
    import optuna

    best = suggest_gains(optuna.trial.FixedTrial(study.best_params, number=study.best_trial.number), control_dt,
                         limited, observer, q_anchor)
    fields = ("observer", "control", "td", "v_eps", "v_max", "omega_max", "q_anchor")
    return BaselineGains(**{f: getattr(best, f) for f in fields}, name=name, note=note)


def _heldout(env, sets: dict, observer, heldout_seeds, batch: int) -> dict:
    """Each named set's scores on the held-out seeds (one simulation for all with ``batch``)."""
    if batch == 0:
        return {name: score(lambda: env, g, observer, heldout_seeds) for name, g in sets.items()}
    held = dict(zip(sets, score_batch(env.config, list(sets.values()), observer, heldout_seeds)))
    bad = {name: h["error"] for name, h in held.items() if "error" in h}
    if bad:
        raise RuntimeError(f"tune: held-out scoring failed: {bad}")
    return held


def write_study(res: dict, out: str) -> str:
    """``study.json``, ``study.md``, ``gains.json`` in ``out`` (each atomically: a failed rerun
    keeps the previous study); returns the markdown."""
    os.makedirs(out, exist_ok=True)
    atomic_write_json(os.path.join(out, "study.json"), res, indent=1, default=float)
    atomic_write_json(os.path.join(out, "gains.json"), res["best_gains_flat"], indent=1)
    b = res["budget"]
    best = res["best_gains"]["name"]
    L = [f"# Gain tuning: {res['scenario']!r} at control_dt = {res['control_dt']:g} s ({res['observer']})", "",
         f"Budget: {b['trials']} trials ({b['pruned']} pruned"
         + (f", {b['failed']} failed" if b.get("failed") else "") + "), "
         f"{b['simulated_s']:.0f} simulated seconds, "
         f"{b['wall_s']:.0f} s wall time ({b['train_wall_s']:.0f} s of it in the search"
         + (f"; {b['batch']} trials per batched simulation" if b.get("batch") else "") + ").", "",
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
        for part in parse_list(s, arg):
            lo, dash, hi = part.partition("-")
            out += list(range(int(lo), int(hi) + 1)) if dash else [int(part)]
    except ValueError:
        raise CLIError(f"{arg} must be integers or ranges like 0,1,2 or 100-119, got {s!r}") from None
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
    p.add_argument("--batch", type=int, default=BATCH,
                   help="trials per ask/tell batch, run as the formations of one simulation (0: one trial at a time)")
    p.add_argument("--sampler-seed", type=int, default=0, help="seed of Optuna's TPE sampler")
    p.add_argument("--no-q-anchor", action="store_true", help="search with the paper's global q frame (B21 off)")
    p.add_argument("--start", default="rl", help="gain set enqueued as the first trial")
    p.add_argument("--out", required=True, help="output folder (study.json, study.md, gains.json)")
    return p


def main(argv=None) -> int:
    return run_cli(build_parser, _main, argv, kept=lambda a: (
        "nothing was kept (the study lives in memory); rerun, shorter with --trials or --timeout: "
        f"{command_line('python -m baselines.tune', argv)}"))


def _main(a) -> int:
    out = check_writable_dir(a.out, "--out")
    if a.trials < 1:
        raise CLIError(f"--trials must be >= 1, got {a.trials}")
    if a.batch < 0:
        raise CLIError(f"--batch must be >= 0 (0: one trial at a time), got {a.batch}")
    noise = None if a.init_pose_noise.lower() == "none" else parse_list(a.init_pose_noise, "--init-pose-noise", float)
    seeds, heldout = _seeds(a.seeds, "--seeds"), _seeds(a.heldout_seeds, "--heldout-seeds")
    extra = json_arg(a.env_kwargs, "--env-kwargs")
    references = parse_list(a.reference, "--reference", allow_empty=True)
    for arg, names in (("--reference", [r for r in references if r != "auto"]), ("--start", [a.start])):
        bad = [r for r in names if r not in GAIN_SETS]
        if bad:  # checked now, not after the search
            raise CLIError(f"{arg}: unknown gain set {bad[0]!r}; known: {sorted(GAIN_SETS)}" +
                           (" or 'auto'" if arg == "--reference" else ""))
    canonical_observer(a.observer)
    print(f"[tune] {a.trials} trials x {len(seeds)} seeds on {a.scenario} at control_dt {a.control_dt} s, "
          + (f"{a.batch} trials per simulation" if a.batch else "one trial at a time")
          + (f", at most {duration_text(a.timeout)}" if a.timeout else "") + f" -> {os.path.abspath(out)}", flush=True)
    res = run_study(a.scenario, a.control_dt, a.trials, seeds, heldout, a.observer, a.horizon,
                    noise, None if a.disturbance == "scenario" else a.disturbance, extra or None,
                    references, a.sampler_seed, a.timeout, not a.no_q_anchor, a.start, batch=a.batch)
    print(write_study(res, out))
    print(f"[tune] wrote {os.path.join(out, 'study.json')}, study.md, gains.json")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
