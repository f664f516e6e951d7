"""Reproduce Section 4 of Fan et al. 2022 (and score any policy on any scenario) in one command.

    python -m baselines.evaluate --scenario paper --out results/paper

runs the paper's simulation (20 s, 4 robots, Section 4 gains and disturbances, 1 kHz control,
no torque limits: the paper has none and its transients reach about 1e4 N m) once per observer
(FFTESO, FTESO, LESO) and writes to ``--out``:

* ``metrics.json``: the schema is in :func:`baselines.eval.metrics.episode_metrics`, one tree per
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

``--out`` is checked for writing before anything runs. Each finished policy (and each sweep
run) is kept in ``OUT/parts/`` at once, so a crash loses only the policy in progress and a rerun
with the same settings skips what is done (``--fresh`` recomputes everything). The parts hold the
trajectories for the figures (~13 MB per policy for the paper's 20 s at 1 kHz), so they are
removed once ``metrics.json`` and the figures are written.
"""

from __future__ import annotations

import os
import sys
import time

import numpy as np

import fftenv
from fftenv.limits import cycles_for
from fftenv.rendering import PATH_STYLE, display_name, new_figure, observer_style, paper_rc, robot_plot, robot_style

from baselines.cli import (ResultParts, atomic_write_bytes, atomic_write_json, check_writable_dir, duration_text, json_arg,
                           load_factory, make_parser, run_cli)
from baselines.control.controller import PaperController, auto_gains, make_gains
from baselines.eval.metrics import INDICES, episode_metrics, rollout, summarize_trees
from baselines.control.observers import OBSERVERS, canonical_observer
from baselines.safeio import content_key, save_figure

__all__ = ["PAPER_TABLES", "ClockAfterFirstUpdate", "main", "run_policy", "run_evaluation", "write_tables", "make_figures", "plot_trajectories", "trajectory_legend", "dt_sweep"]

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
class ClockAfterFirstUpdate:
    """A tqdm bar (on stderr) that appears at its first ``update``, so its rate and ETA start
    after the first steps: those carry the one-time numba compilation (tens of seconds for 100
    steps), after which tqdm's ETA read hours. :func:`fftenv.numerics.compile_notice` prints a
    notice during that compilation instead."""

    def __init__(self, **kw):
        self.kw = {"mininterval": 0.5, "file": sys.stderr, **kw}
        self.bar = None

    def set_description(self, desc):
        self.kw["desc"] = desc
        if self.bar is not None:
            self.bar.set_description(desc)

    def update(self, n=1):
        if self.bar is None:
            from tqdm.auto import tqdm

            self.bar = tqdm(initial=n, **self.kw)  # tqdm's rate counts from `initial`
        else:
            self.bar.update(n)

    def close(self):
        if self.bar is not None:
            self.bar.close()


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


def run_policy(env_kwargs: dict, make_policy, seed=0, progress=None) -> dict:
    """One episode: build the env, ``make_policy(env)``, roll out; returns the trajectory of
    :func:`baselines.eval.metrics.rollout` plus ``"config"``."""

    env = fftenv.parallel_env(**env_kwargs)
    policy = make_policy(env)
    traj = rollout(env, policy, seed=seed, progress=progress)
    traj["config"] = env.config
    env.close()
    return traj


#: env steps per second of the 1 kHz reproduction on the shared 2-core machine (README: 3 x 20 000
#: steps in 30-50 s): the rate behind the expected duration printed at the start
STEPS_PER_S = 1500.0


def _load_factory(spec: str):
    return load_factory(spec, "--policy")


def run_evaluation(policies: dict, env_kwargs: dict, seeds=(0,), windows=((0.0, 5.0), (0.0, 20.0)),
                   after=5.0, settle_tol=0.05, progress=True, parts: ResultParts | None = None,
                   part_key=None, keep_trajectories: bool = True) -> tuple[dict, dict]:
    """Run every ``{name: make_policy(env)}`` on every seed; returns ``(metrics, trajectories)``
    with ``metrics[name]`` as described in the module docstring and ``trajectories[name]`` the
    list of per-seed trajectories. With ``parts``, each finished policy is stored at once and
    one stored under the same settings (``part_key`` plus the arguments) is not run again."""
    seeds = list(seeds)
    n_steps = env_kwargs["max_cycles"] * len(seeds) * len(policies)
    bar = ClockAfterFirstUpdate(total=n_steps, unit="step", desc="evaluate") if progress else None
    metrics, trajs = {}, {}
    for name, make_policy in policies.items():
        key = {"policy": name, "extra": part_key, "env_kwargs": env_kwargs, "seeds": seeds,
               "windows": [list(w) for w in windows], "after": after, "settle_tol": settle_tol,
               "trajectories": keep_trajectories, "content": content_key(env_kwargs)}
        done = parts.get(f"evaluate_{name}", key) if parts is not None else None
        if done is not None:
            metrics[name], trajs[name] = done
            note = f"[evaluate] {name}: reused the finished part in {parts.dir}"
            if bar is not None:
                bar.update(env_kwargs["max_cycles"] * len(seeds))
                bar.write(note, file=sys.stderr)
            else:
                print(note, file=sys.stderr, flush=True)
            continue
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
        if not keep_trajectories:  # only the first seed's config is needed afterwards
            trajs[name] = [{"config": trajs[name][0]["config"]}]
        if parts is not None:
            parts.put(f"evaluate_{name}", key, (metrics[name], trajs[name]))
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
    atomic_write_bytes(path, text.encode())
    return text


# ------------------------------------------------------------------ figures
FIG_WIDTH = 7.16  # inches: a two-column journal figure


def _zoom_inset(ax, zoom, place, curves, width=(0.3, 0.97)):
    """A zoomed inset of ``ax`` on the x window ``zoom`` where the curves overlap, put in the
    empty band (above or below the curves) over the x window ``place``; the main y range grows
    when the band is too thin. ``curves``: (x, y, style) triples drawn again in the inset."""
    def band(x0, x1):
        ys = [y[(x >= x0) & (x <= x1)] for x, y, _ in curves]
        ys = np.concatenate([y[np.isfinite(y)] for y in ys if y.size])
        return float(ys.min()), float(ys.max())

    Y0, Y1 = ax.get_ylim()
    lo, hi = band(*place)
    above, below = (Y1 - hi) / (Y1 - Y0), (lo - Y0) / (Y1 - Y0)
    need = 0.5
    if max(above, below) < need:  # make room on the emptier side
        if above >= below:
            Y1 = hi + (need * (hi - Y0)) / (1 - need)
        else:
            Y0 = lo - (need * (Y1 - lo)) / (1 - need)
        ax.set_ylim(Y0, Y1)
        above, below = (Y1 - hi) / (Y1 - Y0), (lo - Y0) / (Y1 - Y0)
    lab = 0.1  # room for the inset's tick labels (below it), clear of the curves or the axis' labels
    h = min(0.42, max(above, below) - 0.04 - lab)
    y_ax = 1 - h - 0.03 if above >= below else lab
    axins = ax.inset_axes((width[0], y_ax, width[1] - width[0], h))
    for x, y, st in curves:
        axins.plot(x, y, **{k: v for k, v in st.items() if k != "label"})
    zlo, zhi = band(*zoom)
    pad = 0.08 * (zhi - zlo) + 1e-12
    axins.set_xlim(*zoom)
    axins.set_ylim(zlo - pad, zhi + pad)
    axins.tick_params(labelsize=6.5)
    axins.grid(alpha=0.3, lw=0.4)
    ax.indicate_inset_zoom(axins, edgecolor="0.35", lw=0.6)
    return axins


def _snapshot_order(n):
    return [0, 1, 3, 2, 0] if n == 4 else list(range(n)) + [0]


def plot_trajectories(ax, tr, snapshots=(5.0, 15.0)):
    """Path, trajectories, start poses and formation snapshots of one run on ``ax`` (Fig. 5a)."""
    cfg, t, s = tr["config"], tr["t"], tr["state"]
    n = s.shape[1]
    for i in range(n):
        st = robot_style(i)
        robot_plot(ax, s[:, i, 0], s[:, i, 1], i, n_markers=6, n_robots=n, zorder=3)
        ax.plot(s[0, i, 0], s[0, i, 1], "*", color=st["color"], mec="k", mew=0.5, ms=10, zorder=8)
    phis = np.linspace(min(0.0, tr["phi"][0]), max(tr["phi"][-1], 1e-3), 600)
    pr = cfg.path.point(phis)
    centre = pr.mean(0)
    for ts in snapshots:
        if t[-1] >= ts:
            k = int(np.argmin(np.abs(t - ts)))
            order = _snapshot_order(n)
            ax.plot(s[k, order, 0], s[k, order, 1], "-", color="0.35", lw=0.7, zorder=7)
            for i in range(n):
                st = robot_style(i)
                ax.plot(s[k, i, 0], s[k, i, 1], st["marker"], color=st["color"], mec="k", mew=0.6, ms=6.5, zorder=9)
            lead = cfg.path.point(tr["phi"][k])
            ax.plot(*lead, "o", color="k", mfc="none", ms=4.5, mew=0.9, zorder=9)
            c = s[k, :, :2].mean(0)
            off = (c - centre) / (np.linalg.norm(c - centre) + 1e-9) * 4.5  # outwards, off the curves
            u = off[0] / np.linalg.norm(off)
            ha = "left" if u > 0.4 else "right" if u < -0.4 else "center"  # the text grows away from the curves
            ax.annotate(f"$t$ = {ts:g} s", c, xytext=c + off, ha=ha, va="center", fontsize=7.5,
                        arrowprops=dict(arrowstyle="-", color="0.4", lw=0.5, shrinkB=4), zorder=11)
            ax.update_datalim([c + 1.4 * off])  # keep the label inside the axes
    ax.plot(pr[:, 0], pr[:, 1], **PATH_STYLE)
    ax.autoscale_view()
    ax.set_aspect("equal", adjustable="box")  # "box": the panels share their axes
    ax.set_xlabel("$x$ [m]")
    ax.set_ylabel("$y$ [m]")


def trajectory_legend(n):
    """Legend handles of :func:`plot_trajectories` for ``n`` robots."""
    from matplotlib.lines import Line2D

    h = [Line2D([], [], color=robot_style(i)["color"], marker=robot_style(i)["marker"], mfc="white", ms=4.5,
                label=robot_style(i)["label"]) for i in range(min(n, 8))]
    h += [Line2D([], [], **{k: v for k, v in PATH_STYLE.items() if k != "zorder"}),
          Line2D([], [], color="0.3", marker="*", ls="none", ms=8, label="start"),
          Line2D([], [], color="0.35", lw=0.7, marker="s", mec="k", mfc="0.7", ms=5, label="formation at $t$ = 5, 15 s"),
          Line2D([], [], color="k", marker="o", mfc="none", ls="none", ms=4.5, label=r"leader $p_r(\varphi(t))$")]
    return h


def make_figures(trajs: dict, out: str) -> list[str]:
    """The paper's figures from the first seed of each policy; returns the written paths.
    Robots keep one colour and marker (:func:`fftenv.rendering.robot_style`), observers one
    colour and dash pattern (:func:`fftenv.rendering.observer_style`) through every figure."""
    import matplotlib

    first = {n: tr[0] for n, tr in trajs.items()}
    names = list(first)
    written = []

    def save(fig, fname, rect=None):
        p = os.path.join(out, fname)
        fig.tight_layout(rect=rect)
        save_figure(fig, p, dpi=150)
        written.append(p)

    with matplotlib.rc_context(paper_rc()):
        _figures(first, names, save)
    return written


def _figures(first, names, save):
    n_r = first[names[0]]["state"].shape[1]
    _trajectories_figure(first, names, save, n_r)
    _formation_errors_figure(first, names, save, n_r)
    est_names = [n for n in names if first[n]["estimates"]]
    if est_names:
        specs = _estimates_figures(first, est_names, save)
        _estimation_errors_figure(first, est_names, save, specs)
    # states (Fig. 6) and torques (Fig. 7) of the first policy
    _states_figure(first[names[0]], names[0], save, n_r)
    _torques_figure(first[names[0]], names[0], save, n_r)


def _trajectories_figure(first, names, save, n_r):
    """Trajectories with the path and formation snapshots (paper Fig. 5a)."""
    ncol = len(names)
    fig = new_figure((FIG_WIDTH, 3.1 if ncol > 1 else 4.0))
    axes = np.atleast_1d(fig.subplots(1, ncol, sharex=True, sharey=True))
    for ax, n in zip(axes, names):
        plot_trajectories(ax, first[n])
        ax.set_title(display_name(n))
    for ax in axes[1:]:
        ax.set_ylabel("")
    fig.legend(handles=trajectory_legend(n_r), loc="lower center", ncol=4, frameon=False,
               handlelength=2.2, columnspacing=1.2)
    save(fig, "trajectories.png", rect=(0, 0.13, 1, 1))


def _formation_errors_figure(first, names, save, n_r):
    """Formation errors and path speed (Fig. 5b, 6)."""
    ncol = len(names)
    fig = new_figure((FIG_WIDTH, 4.0))
    axes = np.atleast_2d(fig.subplots(2, ncol, sharex=True, sharey="row", squeeze=False))
    for j, n in enumerate(names):
        tr = first[n]
        t, e = tr["t"], np.linalg.norm(tr["e_p"], axis=-1)
        for i in range(e.shape[1]):
            robot_plot(axes[0][j], t, np.maximum(e[:, i], 1e-6), i, n_robots=n_r)
        axes[0][j].set_yscale("log")
        axes[0][j].set_title(display_name(n))
        st = observer_style(n, j)
        axes[1][j].semilogy(t, np.maximum(np.abs(tr["omega_s"]), 1e-9), color=st["color"], ls=st["ls"], lw=1.0)
        axes[1][j].set_xlabel("$t$ [s]")
        axes[0][j].grid(alpha=0.3, which="major")
        axes[1][j].grid(alpha=0.3, which="major")
    axes[0][0].set_ylabel(r"$\|e_i^p\|$ [m]")
    axes[1][0].set_ylabel(r"$|\dot\varphi - v_s|$ [1/s]")
    h, lab = axes[0][0].get_legend_handles_labels()
    fig.legend(h[:8], lab[:8], loc="upper center", ncol=min(8, n_r), frameon=False)
    save(fig, "formation_errors.png", rect=(0, 0, 1, 0.94))


def _estimates_figures(first, est_names, save) -> dict:
    """The velocity and disturbance estimates against the truth; returns the curves' specs."""
    t0 = first[est_names[0]]
    # zoom windows: the velocity estimates lie on the truth after the transient, the
    # disturbance estimates differ most in the transient
    zooms = {"estimates_velocity.png": lambda T: (2.0, T), "estimates_disturbance.png": lambda T: (0.0, 1.0)}
    specs = {"estimates_velocity.png": (("v_hat", "state", 3, "v_1", "m/s"), ("omega_hat", "state", 4, "\\omega_1", "rad/s")),
             "estimates_disturbance.png": (("sigma_v_hat", "sigma", 0, "\\sigma_1^v", "m/s$^2$"),
                                           ("sigma_omega_hat", "sigma", 1, "\\sigma_1^\\omega", "rad/s$^2$"))}
    truth_style = {"color": "k", "lw": 1.6, "label": "true value"}
    for fname, rows in specs.items():
        fig = new_figure((FIG_WIDTH, 4.4))
        axes = fig.subplots(len(rows), 1, sharex=True)
        for ax, (ek, src, col, sym, unit) in zip(axes, rows):
            truth = t0[src][:, 0, col]
            curves = [(t0["t"], truth, truth_style)]
            curves += [(first[n]["t"], first[n]["estimates"][ek][:, 0], {**observer_style(n, k), "lw": 1.0})
                       for k, n in enumerate(est_names)]
            for x, y, st in curves:
                ax.plot(x, y, **st)
            pad = 0.5 * (np.nanmax(truth) - np.nanmin(truth)) + 1e-3
            ax.set_ylim(np.nanmin(truth) - pad, np.nanmax(truth) + pad)
            ax.set_ylabel(f"${sym}$, $\\hat{{{sym}}}$ [{unit}]")
            T = float(t0["t"][-1])
            if T > 3.0:
                _zoom_inset(ax, zooms[fname](T), (0.3 * T, T), curves)
        axes[0].legend(ncol=len(est_names) + 1, loc="lower left", bbox_to_anchor=(0.0, 1.0), frameon=False)
        axes[-1].set_xlabel("$t$ [s]")
        save(fig, fname)
    return specs


def _estimation_errors_figure(first, est_names, save, specs):
    """Estimation errors over [0, 5] s (the paper's Fig. 4)."""
    fig = new_figure((FIG_WIDTH, 4.6))
    axes = fig.subplots(2, 2, sharex=True)
    for ax, (ek, src, col, sym, unit) in zip(axes.ravel(), specs["estimates_velocity.png"] + specs["estimates_disturbance.png"]):
        curves = []
        for k, n in enumerate(est_names):
            tr = first[n]
            m = tr["t"] <= 5.0
            curves.append((tr["t"][m], tr["estimates"][ek][m, 0] - tr[src][m, 0, col], {**observer_style(n, k), "lw": 1.0}))
        for x, y, st in curves:
            ax.plot(x, y, **st)
        ax.set_ylabel(f"$\\tilde{{{sym}}} = \\hat{{{sym}}} - {sym}$ [{unit}]")
        t_end = min(5.0, float(curves[0][0][-1]))
        if t_end > 1.5:
            _zoom_inset(ax, (1.0, t_end), (1.0, t_end), curves)
    for ax in axes[-1]:
        ax.set_xlabel("$t$ [s]")
    h, lab = axes[0][0].get_legend_handles_labels()
    fig.legend(h, lab, loc="upper center", ncol=len(est_names), frameon=False)
    save(fig, "estimation_errors.png", rect=(0, 0, 1, 0.95))


def _states_figure(tr, n0, save, n_r):
    fig = new_figure((FIG_WIDTH, 5.2))
    axes = fig.subplots(3, 1, sharex=True)
    for ax, col, lab in zip(axes, (2, 3, 4), ("$\\theta_i$ [rad]", "$v_i$ [m/s]", "$\\omega_i$ [rad/s]")):
        for i in range(n_r):
            robot_plot(ax, tr["t"], tr["state"][:, i, col], i, n_robots=n_r)
        ax.set_ylabel(lab)
        T = float(tr["t"][-1])
        if col != 2 and T > 3.0:  # the speeds overlap at the scale of the transient: zoom in after it
            curves = [(tr["t"], tr["state"][:, i, col], {"color": robot_style(i)["color"], "lw": 0.9})
                      for i in range(n_r)]
            _zoom_inset(ax, (2.0, T), (0.3 * T, T), curves)
    axes[0].set_title(f"{display_name(n0)}: states")
    axes[-1].set_xlabel("$t$ [s]")
    h, lab = axes[0].get_legend_handles_labels()
    fig.legend(h[:8], lab[:8], loc="upper center", ncol=min(8, n_r), frameon=False)
    save(fig, "states.png", rect=(0, 0, 1, 0.95))


def _torques_figure(tr, n0, save, n_r):
    fig = new_figure((FIG_WIDTH, 4.4))
    axes = fig.subplots(2, 2, sharex="col")
    t1 = tr["t"][1:]
    m = t1 >= 1.0
    for r, lab in enumerate(("$\\tau_i^v$ [N m]", "$\\tau_i^\\omega$ [N m]")):
        for i in range(n_r):
            robot_plot(axes[r][0], t1, tr["tau"][1:, i, r], i, n_robots=n_r)
            robot_plot(axes[r][1], t1[m], tr["tau"][1:, i, r][m], i, n_robots=n_r)
        axes[r][0].set_ylabel(lab)
    axes[0][0].set_title(f"{display_name(n0)}: torques, whole run")
    axes[0][1].set_title("$t \\geq 1$ s")
    for ax in axes[1]:
        ax.set_xlabel("$t$ [s]")
    h, lab = axes[0][0].get_legend_handles_labels()
    fig.legend(h[:8], lab[:8], loc="upper center", ncol=min(8, n_r), frameon=False)
    save(fig, "torques.png", rect=(0, 0, 1, 0.94))


# ------------------------------------------------------------------ control_dt sweep
def classify(m: dict, converged_tol=0.1) -> str:
    """``"diverged"`` (the episode terminated on a fault), ``"converged"`` (max ||e_i^p|| over
    t >= 5 s below ``converged_tol`` m for every robot) or ``"oscillating"`` (finite but not converged)."""
    if m["episode"]["failed"]:
        return "diverged"
    mx = max((f["max_e_p_after"] or np.inf) for f in m["formation"].values())
    return "converged" if mx < converged_tol else "oscillating"


def dt_sweep(observers, dts, gains="paper", scenario="paper", horizon=20.0, tau_max=None, extra=None,
             progress=True, converged_tol=0.1, parts: ResultParts | None = None) -> dict:
    """Run each observer at each control period; returns ``{observer: {dt: summary}}`` plus
    ``"coarsest_stable_control_dt"``: the largest dt such that it and every finer dt tried
    converged (:func:`classify` with ``converged_tol``)."""
    out = {}
    total = sum(cycles_for(horizon, dt, "--horizon") for dt in dts) * len(observers)
    bar = ClockAfterFirstUpdate(total=total, unit="step", desc="dt sweep") if progress else None
    for o in observers:
        out[o] = {}
        for dt in dts:
            kw = env_kwargs_for(scenario, dt, None, horizon, tau_max, extra)
            key = {"observer": o, "gains": gains, "env_kwargs": kw, "converged_tol": converged_tol,
                   "content": content_key(kw)}
            stored = parts.get(f"dt_sweep_{o}_{dt:g}", key) if parts is not None else None
            if stored is not None:
                out[o][f"{dt:g}"] = stored
                if bar is not None:
                    bar.update(cycles_for(horizon, dt, "--horizon"))
                continue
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
            if parts is not None:
                parts.put(f"dt_sweep_{o}_{dt:g}", key, out[o][f"{dt:g}"])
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
    atomic_write_json(os.path.join(out, "dt_sweep.json"), res)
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
    atomic_write_bytes(os.path.join(out, "dt_sweep.md"), text.encode())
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
    vals = _floats(s, "--tau-max")
    if len(vals) not in (1, 2):
        raise ValueError(f"--tau-max must be none, env, one or two numbers 'tv,tw', got {s!r}")
    return tuple(vals) if len(vals) == 2 else (vals[0], vals[0])


def _floats(text: str, arg: str) -> list:
    try:
        vals = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise ValueError(f"{arg} must be comma-separated numbers, got {text!r}") from None
    if not vals:
        raise ValueError(f"{arg} must list at least one number, got {text!r}")
    return vals


def build_parser():
    p = make_parser("evaluate", __doc__.split("\n\n")[0])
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
    p.add_argument("--fresh", action="store_true", help="recompute every policy, ignoring the finished parts in OUT/parts/")
    return p


def main(argv=None) -> int:
    return run_cli(build_parser, lambda args: _main(args, argv), argv)


def _main(args, argv) -> int:
    out = check_writable_dir(args.out, "--out")
    for name in ("horizon", "seeds", "control_dt", "physics_dt", "settle_tol", "converged_tol"):
        v = getattr(args, name)
        if v is not None and not (np.isfinite(v) and v > 0):
            raise ValueError(f"--{name.replace('_', '-')} must be finite and > 0, got {v}")
    gains_name = args.gains
    gains = "auto" if gains_name == "auto" else make_gains(gains_name)
    control_dt = args.control_dt if args.control_dt is not None else (1e-3 if gains_name == "paper" else 0.02)
    tau_max = _parse_tau_max(args.tau_max, gains_name)
    extra = json_arg(args.env_kwargs, "--env-kwargs")
    observers = [canonical_observer(o) for o in args.observers.split(",") if o.strip()]
    progress = not args.no_progress
    parts = ResultParts(out, enabled=not args.fresh)
    t_start = time.perf_counter()

    if args.sweep_control_dt:
        return _main_dt_sweep(args, out, gains_name, tau_max, extra, observers, progress, parts)

    kw = env_kwargs_for(args.scenario, control_dt, args.physics_dt, args.horizon, tau_max, extra)
    fftenv.make_config(**kw)  # a bad scenario or --env-kwargs fails here, before any run
    if args.policy:
        factory = _load_factory(args.policy)
        policies = {args.policy.rpartition(":")[2]: factory}
    else:
        policies = {o: (lambda env, o=o: PaperController(o, gains, env=env, observer_init=args.observer_init))
                    for o in observers}
    seeds = list(range(max(1, args.seeds)))
    windows = _windows(args.horizon)
    n = kw["max_cycles"] * len(seeds) * len(policies)
    print(f"[evaluate] {len(policies)} policies x {len(seeds)} seeds = {n} env steps: expected about "
          f"{duration_text(n / STEPS_PER_S)} (~{STEPS_PER_S:.0f} steps/s on 2 cores; a fresh install adds ~45 s of "
          f"numba compilation) -> {os.path.abspath(out)}", flush=True)
    part_key = {"policy_spec": args.policy, "gains": gains.to_dict(), "observer_init": args.observer_init}
    metrics, trajs = run_evaluation(policies, kw, seeds=seeds, windows=windows, settle_tol=args.settle_tol,
                                    progress=progress, parts=parts, part_key=part_key,
                                    keep_trajectories=not args.no_figures)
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
    atomic_write_json(os.path.join(out, "metrics.json"), _jsonable(doc))
    parts.discard(f"evaluate_{name}" for name in policies)  # the complete result is written
    _print_written(out, figs, policies, metrics)
    return 0


def _main_dt_sweep(args, out, gains_name, tau_max, extra, observers, progress, parts) -> int:
    """``--sweep-control-dt``: the observers at each control period; writes dt_sweep.md/json."""
    dts = _floats(args.sweep_control_dt, "--sweep-control-dt")
    for dt in dts:  # every env of the sweep is validated before the first one runs
        fftenv.make_config(**env_kwargs_for(args.scenario, dt, None, args.horizon, tau_max, extra))
    n = sum(cycles_for(args.horizon, dt, "--horizon") for dt in dts) * len(observers)
    print(f"[evaluate] {n} env steps: expected about {duration_text(n / STEPS_PER_S)} "
          f"(~{STEPS_PER_S:.0f} steps/s on 2 cores) -> {os.path.abspath(out)}", flush=True)
    res = dt_sweep(observers, dts, gains_name, args.scenario, args.horizon, tau_max, extra, progress,
                   args.converged_tol, parts=parts)
    text = _write_sweep(res, out, gains_name, args.converged_tol)
    parts.discard(f"dt_sweep_{o}_{dt:g}" for o in observers for dt in dts)
    print(text)
    print(f"control_dt sweep written to {os.path.abspath(out)}/dt_sweep.md and dt_sweep.json")
    return 0


def _print_written(out, figs, policies, metrics) -> None:
    print(f"\nResults written to {os.path.abspath(out)}:")
    for f in ["metrics.json", "tables.md"] + [os.path.basename(p) for p in figs]:
        print(f"  {os.path.join(out, f)}")
    for n in policies:
        fe = ", ".join(f"{v['final_e_p']:.4f}" for v in metrics[n]["formation"].values())
        line = f"  {n}: final ||e_p|| = [{fe}] m"
        if metrics[n].get("estimation"):
            line += f"; robot 1 v~ IAE[0,5] = {metrics[n]['estimation']['v_tilde']['0-5']['IAE']:.4g}"
        print(line)


if __name__ == "__main__":
    sys.exit(main())
