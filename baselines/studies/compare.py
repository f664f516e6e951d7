"""Score the paper's controller (each observer) and trained RL models on the same seeds.

Usage::

    python -m baselines.compare --scenario paper --models runs/ppo runs/sac --episodes 10 --out results/compare
    python -m baselines.compare --models runs/ppo --settings rl_rate,mismatch_rl_rate --episodes 5 --out results/c

Every ``--models`` entry is a training output folder of :mod:`baselines.rl.train`. Every policy is
scored by the shared evaluator :func:`baselines.eval.metrics.evaluate_policy` on the parallel env,
with the same seeds (paired): seed k gives every policy the same start poses, disturbances and
sensor noise. Settings (``--settings``, comma-separated; default all six):

================== ==============================================================================
setting            env
================== ==============================================================================
``rl_rate``        ``control_dt = 0.02`` s with torque limits ``(200, 100)`` N m: the RL rate.
                   Baseline gains ``"auto"`` = ``"tuned_20ms"`` (docs/paper-notes.md B23).
``paper_1khz``     ``control_dt = physics_dt = 1e-3`` s, no torque limits (the paper's Section 4).
                   Baseline gains ``"auto"`` = ``"paper"``. RL models act every 20 ms (their training rate),
                   holding the action, scaled by their training torque limits.
``plant_*``        the same two rates with a plant the policies were not designed/trained for:
                   masses x1.3 to 1.6 and inertias x0.6 to 0.8 per robot (the controller keeps
                   the nominal Table 1 model), the paper's disturbances x1.5.
``mismatch_*``     the ``plant_*`` settings plus Gaussian sensor noise on the measured pose
                   (0.01 m, 0.005 rad; the env's ``sensing``), which enters every observation
                   derived from it (formation error, relative positions). Baseline ``"auto"`` =
                   ``"noisy"`` (B22).
================== ==============================================================================

All settings add the evaluation start-pose noise ``--init-noise`` (default 0.2 m, 0.05 rad) so
seeds differ; ``--init-noise 0 0`` gives the paper's exact start (every seed alike).

Writes ``OUT/comparison.json`` (per setting and policy: per-seed scores and mean with 95 % CI of
episodic return, formation IAE, final formation error, path-speed error, control effort, failure
rate; paired differences against the FFTESO baseline), ``OUT/comparison.md`` (tables),
``OUT/learning_curves.png`` (each model's ``evaluations.csv`` against the baseline) and
``OUT/episode_<setting>.png`` (one seed, every policy side by side).

``--out`` is checked for writing and every ``--models`` folder is loaded and checked against
every setting's env (team size, neighbour slots, observation mode, rate) before anything runs.
Each finished (setting, policy) is kept in ``OUT/parts/`` at once: a crash loses only the one
in progress, and a rerun with the same arguments skips the finished ones (``--fresh``: recompute).
"""

from __future__ import annotations

import csv
import json
import math
import os
import sys
import time

import numpy as np

import fftenv
from fftenv.limits import cycles_for
from fftenv.rendering import PATH_STYLE, new_figure, paper_rc, running_max
from fftenv.validation import check_pair, check_positive

from baselines.cli import (STEPS_PER_S, ResultParts, add_trust_pickle, atomic_write_bytes, check_writable_dir,
                           duration_text, make_parser, parse_list, parts_kept, read_json, run_main)
from baselines.control.controller import PaperController
from baselines.control.observers import canonical_observer
from baselines.eval import metrics  # called as metrics.<name>: a patched evaluator is seen
from baselines.eval.styles import observer_style
from baselines.rl.policies import SB3Policy, check_model_fits, read_run_config
from baselines.safeio import content_key, save_figure

__all__ = ["SETTINGS", "setting_env_kwargs", "compare", "main", "METRICS"]

#: the scores compared (keys of :func:`baselines.eval.metrics.episode_summary`) and their labels
METRICS = {
    "return_per_agent": "return / robot",
    "formation_iae": "formation IAE [m s]",
    "final_formation_error": "final formation error [m]",
    "path_speed_error": "path-speed error [1/s]",
    "control_effort": "control effort [s]",
    "failure": "failure rate",
}

MISMATCH_ROBOT = {"m": [0.365 * 1.3, 0.365 * 1.6, 0.365 * 1.45, 0.365 * 1.5],
                  "I": [0.3941 * 0.7, 0.3941 * 0.6, 0.3941 * 0.8, 0.3941 * 0.65]}
_PLANT = {"robot": MISMATCH_ROBOT, "disturbance": {"type": "paper", "scale": 1.5}}
_NOISE = {"sensing": {"noise": [0.01, 0.005]}}  # m, rad: the env's own sensor model (fftenv.imperfections)
# Baselines run gains="auto": the controller picks its set from the env it drives (docs/paper-notes.md
# B20-B23: "paper" at 1 kHz without limits, "tuned_20ms" at the RL rate, "noisy" under pose noise).
SETTINGS = {
    "rl_rate": {"env": {"control_dt": 0.02}, "gains": "auto"},
    "paper_1khz": {"env": {"control_dt": 1e-3, "physics_dt": 1e-3, "tau_max": None}, "gains": "auto"},
    "plant_rl_rate": {"env": {"control_dt": 0.02, **_PLANT}, "gains": "auto"},
    "plant_1khz": {"env": {"control_dt": 1e-3, "physics_dt": 1e-3, "tau_max": None, **_PLANT}, "gains": "auto"},
    "mismatch_rl_rate": {"env": {"control_dt": 0.02, **_PLANT, **_NOISE}, "gains": "auto"},
    "mismatch_1khz": {"env": {"control_dt": 1e-3, "physics_dt": 1e-3, "tau_max": None, **_PLANT, **_NOISE},
                      "gains": "auto"},
}


#: the settings' names in figure titles
SETTING_TITLES = {"rl_rate": "the RL rate (20 ms, torque limits)", "paper_1khz": "the paper's 1 kHz loop, no torque limits",
                  "plant_rl_rate": "plant mismatch at the RL rate", "plant_1khz": "plant mismatch at 1 kHz",
                  "mismatch_rl_rate": "plant mismatch and pose noise at the RL rate",
                  "mismatch_1khz": "plant mismatch and pose noise at 1 kHz"}


def setting_env_kwargs(name: str, scenario="paper", init_noise=(0.2, 0.05), n_robots: int | None = None,
                       horizon: float | None = None) -> dict:
    """``fftenv.parallel_env`` keyword arguments of a setting (``horizon`` [s] shortens the
    episodes, default the env's 20 s)."""
    if name not in SETTINGS:
        raise ValueError(f"unknown setting {name!r}; choose from {sorted(SETTINGS)}")
    kw = {"scenario": scenario, **SETTINGS[name]["env"]}
    if horizon is not None:
        kw["max_cycles"] = cycles_for(horizon, kw.get("control_dt", 0.02), "--horizon")
    if n_robots is not None and n_robots != 4 and "robot" in kw:
        r = kw["robot"]
        kw["robot"] = {k: [v[i % len(v)] for i in range(n_robots)] for k, v in r.items()}
    if init_noise is not None and any(x > 0 for x in init_noise):
        kw["init_pose_noise"] = list(init_noise)
    return kw


def _env_factory(kw: dict):
    return lambda: fftenv.parallel_env(**kw)


def _fmt(s: dict, digits=3) -> str:
    m, ci = s.get("mean"), s.get("ci95")
    if m is None:
        return "n/a"

    def f(x):
        if x == 0:
            return "0"
        ax = abs(x)
        if ax >= 1e4 or ax < 1e-3:
            return f"{x:.{digits - 1}e}"
        return f"{x:.{max(0, digits - 1 - int(math.floor(math.log10(ax))))}f}" if ax < 100 else f"{x:.1f}"

    return f(m) if ci is None else f"{f(m)} ± {f(ci)}"


def compare(models=(), scenario="paper", episodes: int = 5, out: str = "results/compare", settings=None,
            observers=("fftESO", "ftESO", "lESO"), seed0: int = 0, init_noise=(0.2, 0.05), progress: bool = True,
            plot: bool = True, verbose: bool = True, horizon: float | None = None, resume: bool = True,
            trusted: bool = False) -> dict:
    """Run the comparison and write the reports; returns the ``comparison.json`` tree.

    Before any episode: ``out`` must be writable, and each model is loaded and must fit every
    setting's env (``ValueError`` naming the folder, the trained and the requested values).
    Each finished (setting, policy) is stored in ``out/parts/``; with ``resume`` a stored one
    with the same arguments is reused instead of run again."""

    check_writable_dir(out, "--out")
    settings = list(settings or SETTINGS)
    for sname in settings:
        if sname not in SETTINGS:
            raise ValueError(f"--settings: unknown setting {sname!r}; choose from {list(SETTINGS)}")
    check_positive("--episodes", episodes, integer=True)
    for ob in observers:
        canonical_observer(ob)
    seeds = [seed0 + k for k in range(int(episodes))]
    kws = {sname: setting_env_kwargs(sname, scenario, init_noise, horizon=horizon) for sname in settings}
    cfgs = {sname: fftenv.make_config(**kw) for sname, kw in kws.items()}  # bad scenario: fails here
    loaded = _load_models(models, cfgs, plot, trusted)
    parts = ResultParts(out, enabled=True)
    names = {}
    for d in models:
        base = os.path.basename(os.path.normpath(d))
        names[d] = base if base not in names.values() else f"{base}_{len(names)}"
    result = {"scenario": scenario, "seeds": seeds, "horizon": horizon, "init_noise": list(init_noise) if init_noise else None,
              "metrics": METRICS, "reference": f"baseline_{observers[0]}" if observers else None,
              "settings": {}, "models": {names[d]: d for d in models}}
    trajectories = {}
    t_all = time.perf_counter()
    if verbose:
        n = sum(kw.get("max_cycles", int(round(20.0 / kw.get("control_dt", 0.02)))) for kw in kws.values())
        n *= len(seeds) * (len(observers) + len(models))
        print(f"[compare] {len(settings)} settings x {len(observers) + len(models)} policies x {len(seeds)} seeds = "
              f"{n} env steps: expected about {duration_text(n / STEPS_PER_S)} (~{STEPS_PER_S:.0f} steps/s on 2 "
              f"cores) -> {os.path.abspath(out)}", flush=True)
    for sname in settings:
        spec = SETTINGS[sname]
        kw = kws[sname]
        make = _env_factory(kw)
        noise = (kw.get("sensing") or {}).get("noise")
        entry = {"env_kwargs": kw, "sensor_noise": noise, "baseline_gains": spec["gains"],
                 "policies": {}}
        policies = [(f"baseline_{ob}", (lambda env, ob=ob: PaperController(ob, gains=spec["gains"], env=env)))
                    for ob in observers]
        policies += [(names[d], (lambda env, d=d: SB3Policy(d, env=env, model=loaded[d][0], vecnorm=loaded[d][1])))
                     for d in models]
        trajectories[sname] = {}
        if plot:  # the episode figure draws the setting's reference path
            probe = make()
            path_cfg = getattr(getattr(probe, "unwrapped", probe), "config", None)
            probe.close()
        for pname, factory in policies:
            model = next((d for d in models if names[d] == pname), None)
            res, traj = _score_part(parts, sname, kw, seeds, pname, factory, make, model, plot, resume, progress,
                                    verbose)
            if plot:
                trajectories[sname][pname] = {**traj, "config": path_cfg}
            entry["policies"][pname] = res
        ref = result["reference"]
        if ref in entry["policies"]:
            ref_rows = entry["policies"][ref]["per_seed"]
            entry["paired_vs_reference"] = {
                p: {k: metrics.paired_difference(r["per_seed"], ref_rows, k) for k in METRICS}
                for p, r in entry["policies"].items() if p != ref}
        result["settings"][sname] = entry
    result["wall_s"] = time.perf_counter() - t_all
    _write_reports(result, out, models, names, trajectories if plot else None)
    return result


def _load_models(models, cfgs: dict, plot: bool, trusted: bool = False) -> dict:
    """``{folder: (model, vecnorm)}``: each model folder checked (files, run config, learning
    curve) and fitted against every setting's env before any episode, then loaded once."""
    loaded = {}
    for d in models:
        for f in ("config.json", "model.zip"):
            if not os.path.exists(os.path.join(d, f)):
                raise FileNotFoundError(f"--models {d}: {f} not found (not a baselines.train output folder?)")
        meta = read_run_config(d)
        if os.path.exists(os.path.join(d, "evaluations.json")):
            read_json(os.path.join(d, "evaluations.json"), "learning curve")
        if plot and os.path.exists(os.path.join(d, "evaluations.csv")):  # the learning-curve figure reads it
            read_curve_csv(os.path.join(d, "evaluations.csv"))
        train_cfg = fftenv.make_config(meta["scenario"], **meta.get("env_kwargs", {}))
        for sname, cfg in cfgs.items():
            try:
                check_model_fits(d, train_cfg, cfg, meta.get("mode", "central"))
            except ValueError as exc:
                raise ValueError(f"--models {d}, setting {sname}: {exc}") from None
        # loads model.zip and the statistics once (without unpickling unless trusted)
        first = SB3Policy(d, config=next(iter(cfgs.values())), trusted=trusted)
        loaded[d] = (first.model, first.vecnorm)
    return loaded


def _score_part(parts, sname, kw, seeds, pname, factory, make, model, plot, resume, progress, verbose):
    """``(result, trajectory for the plot)`` of one policy in one setting: the stored part when
    ``resume`` finds one with the same arguments, else the evaluator's run (then stored)."""
    key = {"setting": sname, "env_kwargs": kw, "seeds": seeds,
           "policy": pname, "model": None if model is None else os.path.abspath(model),
           "content": content_key(kw, [model] if model is not None else []), "plot": plot}
    stored = parts.get(f"compare_{sname}__{pname}", key) if resume else None
    if stored is not None:
        res, traj = stored
        if verbose:
            print(f"[compare] {sname:>16s} {pname:>22s}: reused the finished part in {parts.dir}", flush=True)
    else:
        t0 = time.perf_counter()
        res = metrics.evaluate_policy(make, factory, seeds=seeds, progress=progress, return_trajectories=plot)
        traj = _for_plot(res.pop("trajectories")[0]) if plot else None
        res["wall_s"] = time.perf_counter() - t0
        parts.put(f"compare_{sname}__{pname}", key, (res, traj))
    if verbose:
        s = res["summary"]
        print(f"[compare] {sname:>16s} {pname:>22s}: final ||e_p|| {_fmt(s['final_formation_error'])} m, "
              f"IAE {_fmt(s['formation_iae'])}, path-speed {_fmt(s['path_speed_error'])}, "
              f"failure {_fmt(s['failure'])} ({res['wall_s']:.0f} s)", flush=True)
    return res, traj


def _write_reports(result: dict, out: str, models, names: dict, trajectories: dict | None) -> None:
    """``comparison.json``, ``comparison.md`` and (with ``trajectories``) the figures."""
    text = json.dumps(result, indent=2, default=lambda o: o.tolist() if isinstance(o, np.ndarray) else str(o))
    atomic_write_bytes(os.path.join(out, "comparison.json"), text.encode())
    atomic_write_bytes(os.path.join(out, "comparison.md"), render_markdown(result).encode())
    if trajectories is not None:
        plot_learning_curves(models, names, result, os.path.join(out, "learning_curves.png"))
        for sname, trajs in trajectories.items():
            plot_episode(trajs, os.path.join(out, f"episode_{sname}.png"), title=f"{SETTING_TITLES.get(sname, sname)}, seed {result['seeds'][0]}")


def _for_plot(traj: dict) -> dict:
    """What :func:`plot_episode` draws (positions, formation errors, time) in float32: a 1 kHz
    episode's part stays ~1.4 MB instead of ~13 MB for the whole trajectory."""
    return {"t": np.asarray(traj["t"]), "state": np.asarray(traj["state"])[..., :2].astype(np.float32),
            "e_p": np.asarray(traj["e_p"]).astype(np.float32), "phi": np.asarray(traj["phi"])}


def render_markdown(result: dict) -> str:
    lines = ["# Comparison: the paper's controller vs learned policies", "",
             f"Scenario `{result['scenario']}`, {len(result['seeds'])} paired seeds {result['seeds']}"
             + (f", start-pose noise {result['init_noise']} (m, rad)" if result.get("init_noise") else "")
             + ". Mean ± 95 % CI half-width (Student t) over seeds. Return: the env's reward summed over "
               "the episode, per robot (higher is better); formation IAE: "
               "int mean_i ||e_i^p|| dt; final formation error: mean_i ||e_i^p(T)||; path-speed error: "
               "time mean of |phi' - v_s|; effort: int sum_i ||tau_i / tau_ref||^2 dt; failure: share of "
               "episodes ended by a fault.", ""]
    for sname, entry in result["settings"].items():
        lines += [f"## {sname}", "", f"env: `{json.dumps(entry['env_kwargs'])}`"
                  + (f", sensor noise {entry['sensor_noise']} (m, rad)" if entry["sensor_noise"] else "")
                  + f"; baseline gains `{entry['baseline_gains']}`.", ""]
        head = "| policy | " + " | ".join(METRICS.values()) + " |"
        lines += [head, "|" + "---|" * (len(METRICS) + 1)]
        for p, r in entry["policies"].items():
            lines.append(f"| {p} | " + " | ".join(_fmt(r["summary"][k]) for k in METRICS) + " |")
        if entry.get("paired_vs_reference"):
            lines += ["", f"Paired differences against `{result['reference']}` (policy minus reference):", "",
                      head, "|" + "---|" * (len(METRICS) + 1)]
            for p, d in entry["paired_vs_reference"].items():
                lines.append(f"| {p} | " + " | ".join(_fmt(d[k]) for k in METRICS) + " |")
        lines.append("")
    return "\n".join(lines)


def read_curve_csv(path, keys=("final_formation_error", "return_per_agent")):
    """``evaluations.csv`` of a run: timesteps and one column per key; a corrupt file is named."""
    try:
        with open(path, encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
        x = np.array([float(r["timesteps"]) for r in rows])
        ys = [np.array([float(r[k]) if r[k] not in ("", "None") else np.nan for r in rows]) for k in keys]
    except (ValueError, KeyError, TypeError, UnicodeDecodeError) as exc:
        raise ValueError(f"learning curve {path} is corrupt ({type(exc).__name__}: {exc})") from exc
    return x, ys


def plot_learning_curves(models, names, result, path, setting="rl_rate"):
    """Each model's ``evaluations.csv`` (final formation error and return per robot vs
    timesteps) with the baselines' values in ``setting`` as horizontal lines, and the first
    model's curriculum stage ends as dotted vertical lines."""
    import matplotlib

    with matplotlib.rc_context(paper_rc()):
        fig = new_figure((7.16, 2.8))
        axes = fig.subplots(1, 2)
        keys = (("final_formation_error", "final formation error [m]"), ("return_per_agent", "return per robot [-]"))
        for k_m, d in enumerate(models):
            p = os.path.join(d, "evaluations.csv")
            if not os.path.exists(p):
                continue
            x, ys = read_curve_csv(p, [k for k, _ in keys])
            st = observer_style(names[d], k_m)
            for ax, y in zip(axes, ys):
                ax.plot(x / 1e6, y, marker="o", ms=3, color=st["color"], label=st["label"])
            if d == models[0]:  # curriculum stage ends of the first model
                try:
                    with open(os.path.join(d, "config.json"), encoding="utf-8") as fh:
                        stages = json.load(fh).get("curriculum") or []
                except (OSError, ValueError):
                    stages = []
                for stg in stages:
                    for ax in axes:
                        ax.axvline(float(stg["until"]) / 1e6, color="0.6", lw=0.8, ls=":")
        entry = result["settings"].get(setting) or next(iter(result["settings"].values()), None)
        if entry:
            for j, (p, r) in enumerate(entry["policies"].items()):
                if p.startswith("baseline_"):
                    st = observer_style(p, j)
                    for ax, (k, _) in zip(axes, keys):
                        m = r["summary"][k]["mean"]
                        if m is not None:
                            ax.axhline(m, lw=1, **st)
        for ax, (k, lab) in zip(axes, keys):
            ax.set_xlabel("robot transitions [millions]")
            ax.set_ylabel(lab)
        axes[0].set_yscale("log")
        axes[1].set_yscale("symlog")
        axes[0].legend(fontsize=7)
        fig.tight_layout()
        save_figure(fig, path, dpi=130)


def plot_episode(trajs: dict, path, title=""):
    """One episode per policy: the robots' paths (left) and mean ||e_i^p|| over time (right)."""
    import matplotlib

    with matplotlib.rc_context(paper_rc()):
        rows = -(-(len(trajs) + 1) // 3)  # the legend's rows (policies and the path, 3 a row)
        fig = new_figure((7.16, 3.0 + 0.22 * rows))
        axes = fig.subplots(1, 2)
        for j, (p, tr) in enumerate(trajs.items()):
            s = tr["state"]
            st = observer_style(p, j)
            for i in range(s.shape[1]):
                axes[0].plot(s[:, i, 0], s[:, i, 1], color=st["color"], ls=st["ls"], lw=0.8,
                             label=st["label"] if i == 0 else None)
            e = running_max(tr["t"], np.linalg.norm(tr["e_p"], axis=-1).mean(axis=1))  # no zero-crossing spikes
            axes[1].semilogy(tr["t"], np.maximum(e, 1e-6), lw=1, **st)
        first = next(iter(trajs.values()))
        if first.get("config") is not None:
            phi = first["phi"]
            lap = first["config"].path.period() or 0.0  # a closed path is drawn whole
            pr = first["config"].path.point(np.linspace(phi[0], max(phi[-1], phi[0] + lap), 400))
            axes[0].plot(pr[:, 0], pr[:, 1], **PATH_STYLE)
        axes[0].set_aspect("equal", adjustable="datalim")
        axes[0].set_xlabel("$x$ [m]")
        axes[0].set_ylabel("$y$ [m]")
        axes[1].set_xlabel("$t$ [s]")
        axes[1].set_ylabel(r"mean over robots of $\|e_i^p\|$, max over 0.5 s [m]")
        # one legend for both panels (the paths' colours are the curves' colours), below them
        fig.legend(*axes[0].get_legend_handles_labels(), loc="lower center", ncol=3, fontsize=7, frameon=False)
        if title:
            fig.suptitle(title, fontsize=9)
        fig.tight_layout(rect=(0, 0.075 * rows, 1, 1))
        save_figure(fig, path, dpi=130)


def build_parser():
    p = make_parser("compare", __doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="paper", help="fftenv scenario name or file")
    p.add_argument("--models", nargs="*", default=[], help="training output folders (baselines.train --out)")
    p.add_argument("--episodes", type=int, default=5, help="paired seeds per policy and setting")
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--settings", default=",".join(SETTINGS), help=f"comma-separated, from {list(SETTINGS)}")
    p.add_argument("--observers", default="fftESO,ftESO,lESO", help="baseline observers (comma-separated)")
    p.add_argument("--seed0", type=int, default=0, help="first seed")
    p.add_argument("--init-noise", type=float, nargs=2, default=(0.2, 0.05), metavar=("POS_M", "HEADING_RAD"),
                   help="start-pose noise std [m, rad]")
    p.add_argument("--horizon", type=float, default=None, help="episode length [s] (default: the env's 20 s)")
    p.add_argument("--no-plots", action="store_true", help="no figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--fresh", action="store_true", help="recompute every part, ignoring OUT/parts/")
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch threads for the models' forward passes (small MLPs: 1 is fastest on a shared machine)")
    add_trust_pickle(p)
    return p


def main(argv=None) -> int:
    p = build_parser()
    a = p.parse_args(argv)

    def body():
        settings = parse_list(a.settings, "--settings", choices=SETTINGS)
        if a.horizon is not None:
            check_positive("--horizon", a.horizon)
        check_pair("--init-noise", a.init_noise, strict=False)
        observers = tuple(parse_list(a.observers, "--observers"))
        if a.models:
            import torch

            torch.set_num_threads(max(1, a.torch_threads))
        res = compare(models=a.models, scenario=a.scenario, episodes=a.episodes, out=a.out, settings=settings,
                      observers=observers, seed0=a.seed0, init_noise=tuple(a.init_noise),
                      progress=not a.no_progress, plot=not a.no_plots, horizon=a.horizon, resume=not a.fresh,
                      trusted=a.trust_pickle)
        print(f"[compare] wrote {os.path.join(a.out, 'comparison.md')} and comparison.json ({res['wall_s']:.0f} s)")
        if not a.no_plots:
            pngs = ["learning_curves.png"] + [f"episode_{s}.png" for s in settings]
            print("[compare] figures: " + ", ".join(os.path.join(a.out, f) for f in pngs))

    return run_main(p.prog, body, argv, kept=lambda: parts_kept(p.prog, argv, a.out))


if __name__ == "__main__":
    sys.exit(main())
