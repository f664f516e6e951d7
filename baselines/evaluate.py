"""Reproduce Section 4 of Fan et al. 2022 (and score any policy on any scenario) in one command.

    python -m baselines.evaluate --scenario paper --out results/paper

runs the paper's simulation (20 s, 4 robots, Section 4 gains and disturbances, 1 kHz control,
no torque limits: the paper has none and its transients reach about 1e4 N m) once per observer
(FFTESO, FTESO, LESO) and writes to ``--out``:

* ``metrics.json``: the schema is in :func:`baselines.metrics.episode_metrics`, one tree per
  policy, e.g. ``metrics["fftESO"]["estimation"]["v_tilde"]["0-5"]["IAE"]`` (robot 1, Tables 2-5)
  and ``metrics["fftESO"]["formation"]["robot_1"]["final_e_p"]``; ``metrics["run"]`` records
  the settings, ``metrics["paper"]`` the paper's Tables 2-5, ``metrics["checks"]`` the
  observer ranking. With ``--seeds K > 1`` each policy's tree holds means over seeds, plus
  ``"ci95"`` (the same tree of 95 % Student-t half-widths) and ``"per_seed"``.
* ``tables.md``: Tables 2-5 with this run's numbers beside the paper's, and the formation results.
* figures (PNG): ``trajectories.png`` (path, trajectories, formation snapshots at 5 s and 15 s;
  the paper's Fig. 5a), ``formation_errors.png`` (||e_i^p|| and |phi' - v_s|; Fig. 5b, 6),
  ``estimates_velocity.png`` and ``estimates_disturbance.png`` (robot 1's estimates vs the truth,
  all observers), ``estimation_errors.png`` (the errors over [0, 5] s, the paper's Fig. 4),
  ``states.png`` (heading, v, omega; Fig. 6) and ``torques.png`` (Fig. 7).

Other uses: ``--policy pkg.module:factory`` scores any policy with the ``act(observations,
infos)`` interface (``factory(env) -> policy``) with the same code; ``--scenario`` and
``--env-kwargs`` select any scenario of the env; ``--sweep-control-dt 0.001,0.002,...`` measures
the coarsest stable control period per observer (writes ``dt_sweep.json`` and ``dt_sweep.md``).
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import sys
import time

import numpy as np

from .controller import PaperController, auto_gains, make_gains
from .metrics import INDICES, episode_metrics, rollout, summarize_trees
from .observers import OBSERVERS, canonical_observer

__all__ = ["PAPER_TABLES", "main", "run_policy", "run_evaluation", "write_tables", "make_figures", "dt_sweep"]

#: The paper's Tables 2-5 (robot 1): {signal: {observer: (IAE, ISE, ITAE, ITSE)}}, unscaled
#: (Table 3 prints IAE x 1e-2, ISE x 1e-3, ITSE x 1e-3).
PAPER_TABLES = {
    "v_tilde": {"lESO": (0.939, 0.824, 1.915, 0.349), "ftESO": (0.759, 0.648, 1.156, 0.254),
                "fftESO": (0.244, 0.063, 0.596, 0.020)},
    "omega_tilde": {"lESO": (7.971e-2, 5.613e-3, 0.180, 2.210e-3), "ftESO": (6.292e-2, 4.322e-3, 0.106, 1.523e-3),
                    "fftESO": (2.312e-2, 0.553e-3, 0.058, 0.168e-3)},
    "sigma_v_tilde": {"lESO": (6.807, 52.38, 9.494, 22.49), "ftESO": (6.993, 61.49, 6.899, 25.369),
                      "fftESO": (2.255, 4.882, 5.824, 1.893)},
    "sigma_omega_tilde": {"lESO": (2.439, 5.363, 5.376, 1.917), "ftESO": (1.979, 4.366, 3.461, 1.394),
                          "fftESO": (1.398, 2.044, 3.183, 0.592)},
}
TABLE_INFO = {  # signal: (table number, title, symbol, display scale per index)
    "v_tilde": (2, "estimated linear velocity", "v~_1 = v^_1 - v_1", (1, 1, 1, 1)),
    "omega_tilde": (3, "estimated angular velocity", "omega~_1 = omega^_1 - omega_1", (1e-2, 1e-3, 1, 1e-3)),
    "sigma_v_tilde": (4, "estimated signal sigma_1^v", "sigma~_1^v", (1, 1, 1, 1)),
    "sigma_omega_tilde": (5, "estimated signal sigma_1^omega", "sigma~_1^omega", (1, 1, 1, 1)),
}
OBSERVER_LABEL = {"lESO": "LESO [29]", "ftESO": "FTESO [26]", "fftESO": "FFTESO (proposed)"}
#: tolerance of "FFTESO no worse than FTESO" on the velocity-estimate IAE over [0, 5] s
RANKING_TOLERANCE = 0.10


# ------------------------------------------------------------------ running
def _physics_dt(control_dt: float, requested: float | None) -> float:
    if requested is not None:
        return requested
    n = max(1, int(np.ceil(control_dt / 1e-3 - 1e-9)))
    return control_dt / n


def env_kwargs_for(scenario="paper", control_dt=1e-3, physics_dt=None, horizon=20.0, tau_max=None,
                   extra=None) -> dict:
    """Keyword arguments of ``fftenv.parallel_env`` for one evaluation run. ``tau_max``:
    ``None`` (unsaturated, the paper), ``"env"`` (the env's default limits) or a pair."""
    kw = dict(scenario=scenario, control_dt=control_dt, physics_dt=_physics_dt(control_dt, physics_dt),
              max_cycles=max(1, int(round(horizon / control_dt))))
    if tau_max != "env":
        kw["tau_max"] = tau_max
    kw.update(extra or {})
    return kw


def run_policy(env_kwargs: dict, make_policy, seed=0, progress=None) -> dict:
    """One episode: build the env, ``make_policy(env)``, roll out; returns the trajectory of
    :func:`baselines.metrics.rollout` plus ``"config"``."""
    import fftenv

    env = fftenv.parallel_env(**env_kwargs)
    policy = make_policy(env)
    traj = rollout(env, policy, seed=seed, progress=progress)
    traj["config"] = env.config
    env.close()
    return traj


def _load_factory(spec: str):
    mod, _, attr = spec.partition(":")
    if not attr:
        raise SystemExit(f"--policy must be 'package.module:factory', got {spec!r}")
    return getattr(importlib.import_module(mod), attr)


def run_evaluation(policies: dict, env_kwargs: dict, seeds=(0,), windows=((0.0, 5.0), (0.0, 20.0)),
                   after=5.0, settle_tol=0.05, progress=True) -> tuple[dict, dict]:
    """Run every ``{name: make_policy(env)}`` on every seed; returns ``(metrics, trajectories)``
    with ``metrics[name]`` as described in the module docstring and ``trajectories[name]`` the
    list of per-seed trajectories."""
    seeds = list(seeds)
    n_steps = env_kwargs["max_cycles"] * len(seeds) * len(policies)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=n_steps, unit="step", desc="evaluate", mininterval=0.5, file=sys.stderr)
    metrics, trajs = {}, {}
    for name, make_policy in policies.items():
        per_seed, trajs[name] = [], []
        for seed in seeds:
            if bar is not None:
                bar.set_description(f"{name} seed {seed}")
            traj = run_policy(env_kwargs, make_policy, seed=seed, progress=bar)
            trajs[name].append(traj)
            per_seed.append(episode_metrics(traj, windows=windows, after=after, settle_tol=settle_tol))
        if len(per_seed) == 1:
            metrics[name] = per_seed[0]
        else:
            mean, ci = summarize_trees(per_seed)
            metrics[name] = {**mean, "ci95": ci, "per_seed": per_seed}
    if bar is not None:
        bar.close()
    return metrics, trajs


def _windows(horizon: float):
    ws = [(0.0, 5.0)]  # clipped to the horizon when it is shorter
    if horizon > 5.0 + 1e-9:
        ws.append((0.0, float(horizon)))
    return tuple(ws)


def ranking_checks(metrics: dict, window="0-5", tol=RANKING_TOLERANCE) -> dict:
    """The observers' ranking on robot 1's estimation IAE over ``window``: for each signal,
    the IAE per observer, the order, and whether FFTESO and FTESO are below LESO and FFTESO
    within ``tol`` (relative) of FTESO or better."""
    out = {}
    have = [o for o in OBSERVERS if o in metrics and metrics[o].get("estimation")]
    if not have:
        return out
    for sig in PAPER_TABLES:
        iae = {o: metrics[o]["estimation"][sig][window]["IAE"] for o in have}
        entry = {"window": window, "IAE": iae, "order": sorted(iae, key=lambda o: iae[o]),
                 "paper_order": sorted(PAPER_TABLES[sig], key=lambda o: PAPER_TABLES[sig][o][0])}
        if all(o in iae for o in OBSERVERS):
            entry["fft_and_ft_below_l"] = bool(iae["fftESO"] < iae["lESO"] and iae["ftESO"] < iae["lESO"])
            entry["fft_within_tol_of_ft"] = bool(iae["fftESO"] <= (1.0 + tol) * iae["ftESO"])
            entry["tolerance"] = tol
        out[sig] = entry
    return out


# ------------------------------------------------------------------ tables
def _fmt(x, scale=1.0):
    if x is None:
        return "-"
    v = x / scale
    return f"{v:.3g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"


def write_tables(metrics: dict, path: str, run: dict) -> str:
    """Write ``tables.md`` (Tables 2-5 beside the paper's, formation results) and return its text."""
    names = [n for n in metrics if isinstance(metrics[n], dict) and "formation" in metrics[n]]
    obs_names = [o for o in ("lESO", "ftESO", "fftESO") if o in names and metrics[o].get("estimation")]
    L = ["# Reproduction of Fan et al. 2022, Section 4", "",
         f"Generated by `python -m baselines.evaluate` ({run['command']}). Scenario `{run['scenario']}`, "
         f"gains `{run['gains']['name']}`, control_dt = {run['control_dt']:g} s, physics_dt = {run['physics_dt']:g} s, "
         f"horizon {run['horizon']:g} s, torque limits: {run['tau_max'] if run['tau_max'] is not None else 'none (as in the paper)'}, "
         f"seeds {run['seeds']}.", "",
         "Robot 1's estimation errors (estimate minus truth). `paper`: the paper's table; `[0, 5] s` and "
         "`[0, T] s`: this run, integrals over that window with the time weight measured from 0. "
         "The [0, 5] s window is the one that matches the paper's magnitudes (docs/paper-notes.md, B12).", ""]
    if len(run["seeds"]) > 1:
        L += [f"Values are means over {len(run['seeds'])} seeds (95 % CI half-widths in metrics.json).", ""]
    for sig, (num, title, sym, scale) in TABLE_INFO.items():
        if not obs_names:
            break
        hdr = [f"{ix}" + (f" (x{s:g})" if s != 1 else "") for ix, s in zip(INDICES, scale)]
        L += [f"## Table {num}: comparison of performance indices of the {title} ({sym})", "",
              "| Observer | Source | " + " | ".join(hdr) + " |", "|---|---|" + "---|" * 4]
        for o in obs_names:
            L.append(f"| {OBSERVER_LABEL[o]} | paper | " +
                     " | ".join(_fmt(v, s) for v, s in zip(PAPER_TABLES[sig][o], scale)) + " |")
            for wkey, wres in metrics[o]["estimation"][sig].items():
                t0, t1 = wres.get("t0") or 0.0, wres.get("t1")
                lab = f"this run [{t0:g}, {t1:g}] s" if t1 is not None else f"this run {wkey}"
                L.append(f"| | {lab} | " + " | ".join(_fmt(wres[ix], s) for ix, s in zip(INDICES, scale)) + " |")
        L.append("")
    checks = run.get("checks") or {}
    if checks:
        L += ["## Observer ranking (IAE over [0, 5] s, robot 1)", "",
              "| Signal | this run (best first) | paper (best first) | FFTESO, FTESO < LESO | FFTESO <= (1 + tol) FTESO |",
              "|---|---|---|---|---|"]
        for sig, c in checks.items():
            fmt = lambda order, vals=None: " < ".join(o for o in order)  # noqa: E731
            L.append(f"| {sig} | {fmt(c['order'])} | {fmt(c['paper_order'])} | {c.get('fft_and_ft_below_l', '-')} | "
                     f"{c.get('fft_within_tol_of_ft', '-')} (tol {c.get('tolerance', RANKING_TOLERANCE):g}) |")
        L += ["", "The velocity-estimate ranking (v~, omega~) is the one a faithful implementation reproduces; "
              "for the disturbance estimates the FFTESO's g2 = g3 gives the LESO's quasi-steady lag "
              "(docs/paper-notes.md, B13).", ""]
    L += ["## Formation (all robots)", "",
          f"||e_i^p|| (22) at the end and its maximum over t >= {run['after']:g} s; settling time: the first t after "
          f"which ||e_i^p|| <= {run['settle_tol']:g} m for good; peak torques over the whole run.", "",
          "| Policy | Robot | final ‖e^p‖ [m] | max ‖e^p‖ after [m] | final slot err [m] | settling [s] | "
          "effort ∫‖τ‖² [N²m²s] | peak τ_v [N m] | peak τ_ω [N m] |", "|---|---|---|---|---|---|---|---|---|"]
    for n in names:
        for r, f in metrics[n]["formation"].items():
            L.append(f"| {n} | {r} | {_fmt(f['final_e_p'])} | {_fmt(f['max_e_p_after'])} | {_fmt(f['final_slot_error'])} | "
                     f"{_fmt(f['settling_time'])} | {_fmt(f['effort'])} | {_fmt(f['peak_tau_v'])} | {_fmt(f['peak_tau_omega'])} |")
    L += ["", "| Policy | final abs(phi' - v_s) | max after | max over run | phi(T) | failed |", "|---|---|---|---|---|---|"]
    for n in names:
        ld, ep = metrics[n]["leader"], metrics[n]["episode"]
        L.append(f"| {n} | {_fmt(ld['final_path_speed_error'])} | {_fmt(ld['max_path_speed_error_after'])} | "
                 f"{_fmt(ld['max_path_speed_error'])} | {_fmt(ld['final_phi'])} | {ep['failed']} |")
    text = "\n".join(L) + "\n"
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return text


# ------------------------------------------------------------------ figures
def make_figures(trajs: dict, out: str) -> list[str]:
    """The paper's figures from the first seed of each policy; returns the written paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    first = {n: tr[0] for n, tr in trajs.items()}
    names = list(first)
    written = []

    def save(fig, fname):
        p = os.path.join(out, fname)
        fig.tight_layout()
        fig.savefig(p, dpi=110, bbox_inches="tight")
        plt.close(fig)
        written.append(p)

    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    # trajectories with the path and formation snapshots (paper Fig. 5a)
    fig, axes = plt.subplots(1, len(names), figsize=(5.2 * len(names), 5), squeeze=False)
    for ax, n in zip(axes[0], names):
        tr = first[n]
        cfg = tr["config"]
        t, s = tr["t"], tr["state"]
        phis = np.linspace(0.0, max(tr["phi"][-1], 1e-3), 400)
        pr = cfg.path.point(phis)
        ax.plot(pr[:, 0], pr[:, 1], "k--", lw=1, label="path $p_r(\\varphi)$")
        for i in range(s.shape[1]):
            ax.plot(s[:, i, 0], s[:, i, 1], color=colors[i % len(colors)], lw=1.2, label=f"robot {i + 1}")
            ax.plot(s[0, i, 0], s[0, i, 1], "*", color=colors[i % len(colors)], ms=10)
        for ts in (5.0, 15.0):
            if t[-1] >= ts:
                k = int(np.argmin(np.abs(t - ts)))
                ax.plot(s[k, :, 0], s[k, :, 1], "^", color="k", ms=6)
                order = [0, 1, 3, 2, 0] if s.shape[1] == 4 else list(range(s.shape[1])) + [0]
                ax.plot(s[k, order, 0], s[k, order, 1], "k-", lw=0.6, alpha=0.6)
                lead = cfg.path.point(tr["phi"][k])
                ax.plot(*lead, "ko", ms=4, mfc="none")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{n}: * start, ^ t = 5 s, 15 s")
        ax.set_xlabel("x [m]")
        ax.set_ylabel("y [m]")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=7, loc="best")
    save(fig, "trajectories.png")

    # formation errors and path speed (Fig. 5b, 6)
    fig, axes = plt.subplots(2, len(names), figsize=(5.2 * len(names), 6.5), squeeze=False, sharex=True)
    for j, n in enumerate(names):
        tr = first[n]
        t, e = tr["t"], np.linalg.norm(tr["e_p"], axis=-1)
        for i in range(e.shape[1]):
            axes[0][j].semilogy(t, np.maximum(e[:, i], 1e-6), lw=1, label=f"robot {i + 1}")
        axes[0][j].set_title(f"{n}: $\\|e_i^p\\|$ [m]")
        axes[0][j].grid(alpha=0.3, which="both")
        axes[1][j].semilogy(t, np.maximum(np.abs(tr["omega_s"]), 1e-9), "k", lw=1)
        axes[1][j].set_title("$|\\dot\\varphi - v_s| = |\\omega_s|$")
        axes[1][j].set_xlabel("t [s]")
        axes[1][j].grid(alpha=0.3, which="both")
    axes[0][0].legend(fontsize=7)
    save(fig, "formation_errors.png")

    est_names = [n for n in names if first[n]["estimates"]]
    if est_names:
        t0 = first[est_names[0]]
        specs = {"estimates_velocity.png": (("v_hat", "state", 3, "$v_1$ [m/s]"), ("omega_hat", "state", 4, "$\\omega_1$ [rad/s]")),
                 "estimates_disturbance.png": (("sigma_v_hat", "sigma", 0, "$\\sigma_1^v$ [m/s$^2$]"),
                                               ("sigma_omega_hat", "sigma", 1, "$\\sigma_1^\\omega$ [rad/s$^2$]"))}
        for fname, rows in specs.items():
            fig, axes = plt.subplots(len(rows), 1, figsize=(9, 3.2 * len(rows)), sharex=True)
            for ax, (ek, src, col, lab) in zip(axes, rows):
                ax.plot(t0["t"], t0[src][:, 0, col], "k", lw=1.5, label="truth")
                for n in est_names:
                    ax.plot(first[n]["t"], first[n]["estimates"][ek][:, 0], lw=0.9, label=n)
                truth = t0[src][:, 0, col]
                pad = 0.5 * (np.nanmax(truth) - np.nanmin(truth)) + 1e-3
                ax.set_ylim(np.nanmin(truth) - pad, np.nanmax(truth) + pad)
                ax.set_ylabel(lab)
                ax.grid(alpha=0.3)
            axes[0].legend(fontsize=8, ncol=4)
            axes[-1].set_xlabel("t [s]")
            axes[0].set_title("robot 1: estimates vs truth")
            save(fig, fname)
        # estimation errors over [0, 5] s (the paper's Fig. 4)
        fig, axes = plt.subplots(2, 2, figsize=(11, 6.5))
        for ax, (ek, src, col, lab) in zip(axes.ravel(), specs["estimates_velocity.png"] + specs["estimates_disturbance.png"]):
            for n in est_names:
                tr = first[n]
                m = tr["t"] <= 5.0
                ax.plot(tr["t"][m], tr["estimates"][ek][m, 0] - tr[src][m, 0, col], lw=0.9, label=n)
            ax.set_title("error of " + lab.split(" ")[0])
            ax.grid(alpha=0.3)
            ax.set_xlabel("t [s]")
        axes[0][0].legend(fontsize=8)
        save(fig, "estimation_errors.png")

    # states (Fig. 6) and torques (Fig. 7) of the first policy
    n0 = names[0]
    tr = first[n0]
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    for i in range(tr["state"].shape[1]):
        for ax, col in zip(axes, (2, 3, 4)):
            ax.plot(tr["t"], tr["state"][:, i, col], lw=1, label=f"robot {i + 1}")
    for ax, lab in zip(axes, ("$\\theta_i$ [rad]", "$v_i$ [m/s]", "$\\omega_i$ [rad/s]")):
        ax.set_ylabel(lab)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=4)
    axes[0].set_title(f"{n0}: states")
    axes[-1].set_xlabel("t [s]")
    save(fig, "states.png")
    fig, axes = plt.subplots(2, 2, figsize=(11, 6.5), sharex="col")
    for i in range(tr["tau"].shape[1]):
        for r, col in enumerate((0, 1)):
            axes[r][0].plot(tr["t"][1:], tr["tau"][1:, i, col], lw=0.8, label=f"robot {i + 1}")
            m = tr["t"][1:] >= 1.0
            axes[r][1].plot(tr["t"][1:][m], tr["tau"][1:, i, col][m], lw=0.8)
    for r, lab in enumerate(("$\\tau_i^v$ [N m]", "$\\tau_i^\\omega$ [N m]")):
        axes[r][0].set_ylabel(lab)
        for c in range(2):
            axes[r][c].grid(alpha=0.3)
    axes[0][0].set_title(f"{n0}: torques (whole run)")
    axes[0][1].set_title("t >= 1 s")
    axes[0][0].legend(fontsize=8, ncol=2)
    axes[1][0].set_xlabel("t [s]")
    axes[1][1].set_xlabel("t [s]")
    save(fig, "torques.png")
    return written


# ------------------------------------------------------------------ control_dt sweep
def classify(m: dict, converged_tol=0.1) -> str:
    """``"diverged"`` (the episode terminated on a fault), ``"converged"`` (max ||e_i^p|| over
    t >= 5 s below ``converged_tol`` m for every robot) or ``"oscillating"`` (finite but not converged)."""
    if m["episode"]["failed"]:
        return "diverged"
    mx = max((f["max_e_p_after"] or np.inf) for f in m["formation"].values())
    return "converged" if mx < converged_tol else "oscillating"


def dt_sweep(observers, dts, gains="paper", scenario="paper", horizon=20.0, tau_max=None, extra=None,
             progress=True, converged_tol=0.1) -> dict:
    """Run each observer at each control period; returns ``{observer: {dt: summary}}`` plus
    ``"coarsest_stable_control_dt"``: the largest dt such that it and every finer dt tried
    converged (:func:`classify` with ``converged_tol``)."""
    out = {}
    total = sum(int(round(horizon / dt)) for dt in dts) * len(observers)
    bar = None
    if progress:
        from tqdm.auto import tqdm

        bar = tqdm(total=total, unit="step", desc="dt sweep", mininterval=0.5, file=sys.stderr)
    for o in observers:
        out[o] = {}
        for dt in dts:
            kw = env_kwargs_for(scenario, dt, None, horizon, tau_max, extra)
            if bar is not None:
                bar.set_description(f"{o} dt={dt:g}")
            traj = run_policy(kw, lambda env, o=o: PaperController(o, gains, env=env), progress=bar)
            m = episode_metrics(traj, windows=((0.0, 5.0),))
            f = m["formation"]
            out[o][f"{dt:g}"] = {
                "control_dt": dt, "status": classify(m, converged_tol), "termination_reason": m["episode"]["termination_reason"],
                "t_end": m["episode"]["t_end"],
                "final_e_p": [f[r]["final_e_p"] for r in f], "max_e_p_after_5s": [f[r]["max_e_p_after"] for r in f],
                "max_abs_omega_after_5s": (float(np.max(np.abs(traj["state"][traj["t"] >= 5.0, :, 4])))
                                           if traj["t"][-1] > 5.0 else None),
            }
    if bar is not None:
        bar.close()
    for o in out:
        ok = [v["control_dt"] for v in out[o].values() if v["status"] == "converged"]
        # the coarsest dt such that it and every finer dt tried converged
        coarsest = None
        for dt in sorted(v["control_dt"] for v in out[o].values()):
            if dt in ok:
                coarsest = dt
            else:
                break
        out[o]["coarsest_stable_control_dt"] = coarsest
    return out


def _write_sweep(res: dict, out: str, gains: str, converged_tol: float = 0.1) -> str:
    with open(os.path.join(out, "dt_sweep.json"), "w", encoding="utf-8") as fh:
        json.dump(res, fh, indent=2)
    L = [f"# control_dt stability sweep (gains `{gains}`)", "",
         "Each run: the scenario's 20 s (or --horizon), physics at <= 1 ms, observers and differentiators advanced by "
         "forward Euler at control_dt. final ‖e^p‖: at the end of the run (at the termination for diverged runs). "
         f"converged: max ||e_i^p|| over t >= 5 s < {converged_tol:g} m for every robot; oscillating: finite but not; "
         "diverged: the episode terminated (non-finite state, speed or arena limit).", "",
         "| Observer | control_dt [s] | status | t_end [s] | max ‖e^p‖ after 5 s (robots 1..N) [m] | final ‖e^p‖ [m] | "
         "max abs(ω) after 5 s [rad/s] |",
         "|---|---|---|---|---|---|---|"]
    for o, rows in res.items():
        for k, v in rows.items():
            if k == "coarsest_stable_control_dt":
                continue
            fm = lambda xs: ", ".join(_fmt(x) for x in xs)  # noqa: E731
            L.append(f"| {o} | {v['control_dt']:g} | {v['status']} | {v['t_end']:.3g} | {fm(v['max_e_p_after_5s'])} | "
                     f"{fm(v['final_e_p'])} | "
                     f"{_fmt(v['max_abs_omega_after_5s'])} |")
    L += ["", "| Observer | coarsest stable control_dt [s] |", "|---|---|"]
    L += [f"| {o} | {rows['coarsest_stable_control_dt']} |" for o, rows in res.items()]
    text = "\n".join(L) + "\n"
    with open(os.path.join(out, "dt_sweep.md"), "w", encoding="utf-8") as fh:
        fh.write(text)
    return text


# ------------------------------------------------------------------ CLI
def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    return x


def _parse_tau_max(s: str | None, gains: str):
    if s is None:
        return None if gains == "paper" else "env"
    if s.lower() == "none":
        return None
    if s.lower() == "env":
        return "env"
    vals = [float(v) for v in s.split(",")]
    return tuple(vals) if len(vals) == 2 else (vals[0], vals[0])


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m baselines.evaluate", description=__doc__.split("\n\n")[0],
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--scenario", default="paper", help="env scenario name or YAML/JSON/TOML file (default: paper)")
    p.add_argument("--out", default="results/paper", help="output directory (default: results/paper)")
    p.add_argument("--observers", default=",".join(OBSERVERS),
                   help="comma-separated observers of the PaperController (default: fftESO,ftESO,lESO)")
    p.add_argument("--gains", default="paper", help="gain set of the PaperController: paper | rl | auto | tuned_20ms (default: paper)")
    p.add_argument("--horizon", type=float, default=20.0, help="simulated seconds per run (default: 20)")
    p.add_argument("--control-dt", type=float, default=None,
                   help="control period [s] (default: 1e-3 with --gains paper, else 0.02)")
    p.add_argument("--physics-dt", type=float, default=None, help="RK4 step [s] (default: <= 1e-3, dividing control_dt)")
    p.add_argument("--tau-max", default=None,
                   help="torque limits: none | env | 'tv,tw' (default: none with --gains paper, env otherwise)")
    p.add_argument("--observer-init", default="measurement", choices=("measurement", "zero"),
                   help="initial observer state (default: measurement, see docs/paper-notes.md B12)")
    p.add_argument("--seeds", type=int, default=1, help="number of seeds 0..K-1 (for randomized scenarios; default 1)")
    p.add_argument("--env-kwargs", default=None, help="JSON dict of extra fftenv.parallel_env arguments")
    p.add_argument("--policy", default=None,
                   help="evaluate 'pkg.module:factory' (factory(env) -> policy with reset/act) instead of the observers")
    p.add_argument("--sweep-control-dt", default=None,
                   help="comma-separated control periods: measure the stability of each observer instead")
    p.add_argument("--converged-tol", type=float, default=0.1,
                   help="--sweep-control-dt: max ||e_i^p|| after 5 s [m] below which a run counts as converged (default 0.1)")
    p.add_argument("--settle-tol", type=float, default=0.05, help="settling threshold on ||e_i^p|| [m] (default 0.05)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    out = args.out
    os.makedirs(out, exist_ok=True)
    gains_name = args.gains
    gains = "auto" if gains_name == "auto" else make_gains(gains_name)
    control_dt = args.control_dt if args.control_dt is not None else (1e-3 if gains_name == "paper" else 0.02)
    tau_max = _parse_tau_max(args.tau_max, gains_name)
    extra = json.loads(args.env_kwargs) if args.env_kwargs else {}
    observers = [canonical_observer(o) for o in args.observers.split(",") if o.strip()]
    progress = not args.no_progress
    t_start = time.perf_counter()

    if args.sweep_control_dt:
        dts = [float(v) for v in args.sweep_control_dt.split(",")]
        res = dt_sweep(observers, dts, gains_name, args.scenario, args.horizon, tau_max, extra, progress,
                       args.converged_tol)
        text = _write_sweep(res, out, gains_name, args.converged_tol)
        print(text)
        print(f"control_dt sweep written to {os.path.abspath(out)}/dt_sweep.md and dt_sweep.json")
        return 0

    kw = env_kwargs_for(args.scenario, control_dt, args.physics_dt, args.horizon, tau_max, extra)
    if args.policy:
        factory = _load_factory(args.policy)
        policies = {args.policy.rpartition(":")[2]: factory}
    else:
        policies = {o: (lambda env, o=o: PaperController(o, gains, env=env, observer_init=args.observer_init))
                    for o in observers}
    seeds = list(range(max(1, args.seeds)))
    windows = _windows(args.horizon)
    metrics, trajs = run_evaluation(policies, kw, seeds=seeds, windows=windows, settle_tol=args.settle_tol,
                                    progress=progress)
    cfg = next(iter(trajs.values()))[0]["config"]
    if gains == "auto":  # what "auto" resolved to (for the first observer)
        gains = auto_gains(cfg, observers[0])
    checks = ranking_checks(metrics)
    run = {
        "command": "python -m baselines.evaluate " + " ".join(argv if argv is not None else sys.argv[1:]),
        "scenario": args.scenario, "policies": list(policies), "gains": gains.to_dict(),
        "observer_init": args.observer_init,
        "control_dt": cfg.control_dt, "physics_dt": cfg.physics_dt, "horizon": args.horizon,
        "tau_max": cfg.tau_max, "seeds": seeds, "windows": [list(w) for w in windows], "after": 5.0,
        "settle_tol": args.settle_tol, "env_kwargs": {k: v for k, v in kw.items()},
        "env_config": cfg.to_dict(), "checks": checks, "wall_time_s": None,
    }
    doc = {
        "schema": "baselines.evaluate/1",
        "about": ("Per policy: estimation (robot 1, Tables 2-5: IAE/ISE/ITAE/ITSE per window), formation "
                  "(per robot), leader, episode; see baselines.metrics.episode_metrics for every key. "
                  "'paper' holds the paper's Tables 2-5 (unscaled); 'checks' the observer ranking."),
        "run": run, **metrics,
        "paper": {s: {o: dict(zip(INDICES, v)) for o, v in d.items()} for s, d in PAPER_TABLES.items()},
        "checks": checks,
    }
    write_tables(metrics, os.path.join(out, "tables.md"), run)
    figs = [] if args.no_figures else make_figures(trajs, out)
    run["wall_time_s"] = round(time.perf_counter() - t_start, 2)
    with open(os.path.join(out, "metrics.json"), "w", encoding="utf-8") as fh:
        json.dump(_jsonable(doc), fh, indent=2)
    print(f"\nResults written to {os.path.abspath(out)}:")
    for f in ["metrics.json", "tables.md"] + [os.path.basename(p) for p in figs]:
        print(f"  {os.path.join(out, f)}")
    for n in policies:
        fe = ", ".join(f"{v['final_e_p']:.4f}" for v in metrics[n]["formation"].values())
        line = f"  {n}: final ||e_p|| = [{fe}] m"
        if metrics[n].get("estimation"):
            line += f"; robot 1 v~ IAE[0,5] = {metrics[n]['estimation']['v_tilde']['0-5']['IAE']:.4g}"
        print(line)
    return 0


if __name__ == "__main__":
    sys.exit(main())
