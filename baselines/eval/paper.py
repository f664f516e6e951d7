"""The paper's Section 4 as one more caller of the shared evaluator: the runs of each observer
(:func:`run_evaluation`, through :func:`baselines.eval.metrics.evaluate_policy`), the paper's
Tables 2-5 (:data:`PAPER_TABLES`), the observer ranking (:func:`ranking_checks`), ``tables.md``
(:func:`write_tables`) and the ``metrics.json`` document (:func:`metrics_document`).

Each policy's tree is :func:`baselines.eval.metrics.episode_metrics` of its episode; with several
seeds, the means over seeds plus ``"ci95"`` (the same tree of 95 % Student-t half-widths) and
``"per_seed"``.
"""

from __future__ import annotations

import sys

import numpy as np

import fftenv
from fftenv.limits import cycles_for

from baselines.cli import ClockAfterFirstUpdate, ResultParts, atomic_write_bytes
from baselines.control.observers import OBSERVERS
from baselines.eval import metrics  # called as metrics.<name>: a patched evaluator is seen
from baselines.eval.metrics import INDICES, episode_metrics, summarize_trees
from baselines.safeio import content_key

__all__ = ["PAPER_TABLES", "TABLE_INFO", "OBSERVER_LABEL", "RANKING_TOLERANCE", "env_kwargs_for", "windows_for",
           "run_evaluation", "ranking_checks", "write_tables", "metrics_document", "jsonable", "fmt"]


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
              max_cycles=cycles_for(horizon, control_dt, "--horizon"))
    if tau_max != "env":
        kw["tau_max"] = tau_max
    kw.update(extra or {})
    return kw


def evaluate_episodes(env_kwargs: dict, make_policy, seeds=(0,), progress=None) -> list[dict]:
    """The shared evaluator's episodes of ``make_policy(env)`` on ``seeds``: the trajectories of
    :func:`baselines.eval.metrics.rollout`, each with the env's ``"config"`` (the figures draw its path).
    ``progress``: a bar counting env steps, or None."""
    envs = []

    def make_env():
        envs.append(fftenv.parallel_env(**env_kwargs))
        return envs[-1]

    try:
        res = metrics.evaluate_policy(make_env, make_policy, seeds=seeds, progress=progress, return_trajectories=True)
    finally:
        for env in envs:
            env.close()
    return [{**tr, "config": envs[0].config} for tr in res["trajectories"]]


def run_evaluation(policies: dict, env_kwargs: dict, seeds=(0,), windows=((0.0, 5.0), (0.0, 20.0)),
                   after=5.0, settle_tol=0.05, progress=True, parts: ResultParts | None = None,
                   part_key=None, keep_trajectories: bool = True) -> tuple[dict, dict]:
    """Run every ``{name: make_policy(env)}`` on every seed; returns ``(results, trajectories)``
    with ``results[name]`` as described in the module docstring and ``trajectories[name]`` the
    list of per-seed trajectories. With ``parts``, each finished policy is stored at once and
    one stored under the same settings (``part_key`` plus the arguments) is not run again."""
    seeds = list(seeds)
    n_steps = env_kwargs["max_cycles"] * len(seeds) * len(policies)
    bar = ClockAfterFirstUpdate(total=n_steps, unit="step", desc="evaluate") if progress else None
    out, trajs = {}, {}
    for name, make_policy in policies.items():
        key = {"policy": name, "extra": part_key, "env_kwargs": env_kwargs, "seeds": seeds,
               "windows": [list(w) for w in windows], "after": after, "settle_tol": settle_tol,
               "trajectories": keep_trajectories, "content": content_key(env_kwargs)}
        done = parts.get(f"evaluate_{name}", key) if parts is not None else None
        if done is not None:
            out[name], trajs[name] = done
            note = f"[evaluate] {name}: reused the finished part in {parts.dir}"
            if bar is not None:
                bar.update(env_kwargs["max_cycles"] * len(seeds))
                bar.write(note)
            else:
                print(note, file=sys.stderr, flush=True)
            continue
        if bar is not None:
            bar.set_description(name)
        trajs[name] = evaluate_episodes(env_kwargs, make_policy, seeds, progress=bar)
        per_seed = [episode_metrics(tr, windows=windows, after=after, settle_tol=settle_tol) for tr in trajs[name]]
        if len(per_seed) == 1:
            out[name] = per_seed[0]
        else:
            mean, ci = summarize_trees(per_seed)
            out[name] = {**mean, "ci95": ci, "per_seed": per_seed}
        if not keep_trajectories:  # only the first seed's config is needed afterwards
            trajs[name] = [{"config": trajs[name][0]["config"]}]
        if parts is not None:
            parts.put(f"evaluate_{name}", key, (out[name], trajs[name]))
    if bar is not None:
        bar.close()
    return out, trajs


def windows_for(horizon: float) -> tuple:
    """The integration windows of Tables 2-5: [0, 5] s (the paper's magnitudes) and the whole run."""
    ws = [(0.0, 5.0)]  # clipped to the horizon when it is shorter
    if horizon > 5.0 + 1e-9:
        ws.append((0.0, float(horizon)))
    return tuple(ws)


def ranking_checks(results: dict, window="0-5", tol=RANKING_TOLERANCE) -> dict:
    """The observers' ranking on robot 1's estimation IAE over ``window``: for each signal,
    the IAE per observer, the order, and whether FFTESO and FTESO are below LESO and FFTESO
    within ``tol`` (relative) of FTESO or better."""
    out = {}
    have = [o for o in OBSERVERS if o in results and results[o].get("estimation")]
    if not have:
        return out
    for sig in PAPER_TABLES:
        iae = {o: results[o]["estimation"][sig][window]["IAE"] for o in have}
        entry = {"window": window, "IAE": iae, "order": sorted(iae, key=lambda o: iae[o]),
                 "paper_order": sorted(PAPER_TABLES[sig], key=lambda o: PAPER_TABLES[sig][o][0])}
        if all(o in iae for o in OBSERVERS):
            entry["fft_and_ft_below_l"] = bool(iae["fftESO"] < iae["lESO"] and iae["ftESO"] < iae["lESO"])
            entry["fft_within_tol_of_ft"] = bool(iae["fftESO"] <= (1.0 + tol) * iae["ftESO"])
            entry["tolerance"] = tol
        out[sig] = entry
    return out


# ------------------------------------------------------------------ tables
def fmt(x, scale=1.0) -> str:
    """A table cell: 3 significant digits, ``-`` for None."""
    if x is None:
        return "-"
    v = x / scale
    return f"{v:.3g}" if abs(v) >= 1e-3 or v == 0 else f"{v:.2e}"


def write_tables(results: dict, path: str, run: dict) -> str:
    """Write ``tables.md`` (Tables 2-5 beside the paper's, formation results) and return its text."""
    names = [n for n in results if isinstance(results[n], dict) and "formation" in results[n]]
    obs_names = [o for o in ("lESO", "ftESO", "fftESO") if o in names and results[o].get("estimation")]
    L = ["# Reproduction of Fan et al. 2022, Section 4", "",
         f"Generated by `python -m baselines.evaluate` ({run['command']}). Scenario `{run['scenario']}`, "
         f"gains `{run['gains']['name']}`, control_dt = {run['control_dt']:g} s, physics_dt = {run['physics_dt']:g} s, "
         f"horizon {run['horizon']:g} s, torque limits: {run['tau_max'] if run['tau_max'] is not None else 'none (as in the paper)'}, "
         f"seeds {run['seeds']}.", "",
         "Robot 1's estimation errors (estimate minus truth). `paper`: the paper's table; `[0, 5] s` and "
         "`[0, T] s`: this run, integrals over that window with the time weight measured from 0. "
         "The [0, 5] s window is the one that matches the paper's magnitudes (docs/paper-notes.md, B13).", ""]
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
                     " | ".join(fmt(v, s) for v, s in zip(PAPER_TABLES[sig][o], scale)) + " |")
            for wkey, wres in results[o]["estimation"][sig].items():
                t0, t1 = wres.get("t0") or 0.0, wres.get("t1")
                lab = f"this run [{t0:g}, {t1:g}] s" if t1 is not None else f"this run {wkey}"
                L.append(f"| | {lab} | " + " | ".join(fmt(wres[ix], s) for ix, s in zip(INDICES, scale)) + " |")
        L.append("")
    checks = run.get("checks") or {}
    if checks:
        L += ["## Observer ranking (IAE over [0, 5] s, robot 1)", "",
              "| Signal | this run (best first) | paper (best first) | FFTESO, FTESO < LESO | FFTESO <= (1 + tol) FTESO |",
              "|---|---|---|---|---|"]
        for sig, c in checks.items():
            L.append(f"| {sig} | {' < '.join(c['order'])} | {' < '.join(c['paper_order'])} | {c.get('fft_and_ft_below_l', '-')} | "
                     f"{c.get('fft_within_tol_of_ft', '-')} (tol {c.get('tolerance', RANKING_TOLERANCE):g}) |")
        L += ["", "The velocity-estimate ranking (v~, omega~) is the one a faithful implementation reproduces; "
              "for the disturbance estimates the FFTESO's g2 = g3 gives the LESO's quasi-steady lag "
              "(docs/paper-notes.md, B14).", ""]
    L += ["## Formation (all robots)", "",
          f"||e_i^p|| (22) at the end and its maximum over t >= {run['after']:g} s; settling time: the first t after "
          f"which ||e_i^p|| <= {run['settle_tol']:g} m for good; peak torques over the whole run.", "",
          "| Policy | Robot | final ‖e^p‖ [m] | max ‖e^p‖ after [m] | final slot err [m] | settling [s] | "
          "effort ∫‖τ‖² [N²m²s] | peak τ_v [N m] | peak τ_ω [N m] |", "|---|---|---|---|---|---|---|---|---|"]
    for n in names:
        for r, f in results[n]["formation"].items():
            L.append(f"| {n} | {r} | {fmt(f['final_e_p'])} | {fmt(f['max_e_p_after'])} | {fmt(f['final_slot_error'])} | "
                     f"{fmt(f['settling_time'])} | {fmt(f['effort'])} | {fmt(f['peak_tau_v'])} | {fmt(f['peak_tau_omega'])} |")
    L += ["", "| Policy | final abs(phi' - v_s) | max after | max over run | phi(T) | failed |", "|---|---|---|---|---|---|"]
    for n in names:
        ld, ep = results[n]["leader"], results[n]["episode"]
        L.append(f"| {n} | {fmt(ld['final_path_speed_error'])} | {fmt(ld['max_path_speed_error_after'])} | "
                 f"{fmt(ld['max_path_speed_error'])} | {fmt(ld['final_phi'])} | {ep['failed']} |")
    text = "\n".join(L) + "\n"
    atomic_write_bytes(path, text.encode())
    return text


def jsonable(x):
    """``x`` with NumPy scalars and arrays as Python values and non-finite floats as None (JSON null)."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return None if not np.isfinite(x) else float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    if isinstance(x, np.ndarray):
        return jsonable(x.tolist())
    return x


def metrics_document(results: dict, run: dict, checks: dict) -> dict:
    """The ``metrics.json`` tree: ``run`` (the settings), one tree per policy, ``paper`` (Tables 2-5,
    unscaled) and ``checks`` (the observer ranking), JSON-ready."""
    return jsonable({
        "schema": "baselines.evaluate/1",
        "about": ("Per policy: estimation (robot 1, Tables 2-5: IAE/ISE/ITAE/ITSE per window), formation "
                  "(per robot), leader, episode; see baselines.eval.metrics.episode_metrics for every key. "
                  "'paper' holds the paper's Tables 2-5 (unscaled); 'checks' the observer ranking."),
        "run": run, **results,
        "paper": {s: {o: dict(zip(INDICES, v)) for o, v in d.items()} for s, d in PAPER_TABLES.items()},
        "checks": checks,
    })
