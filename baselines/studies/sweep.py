"""Robustness sweep: the formation error of the baseline (and of trained policies) against
sensor noise level, communication delay and packet-dropout probability.

    python -m baselines.sweep --out results/sweep                 # baseline, 3 axes, 3 seeds
    python -m baselines.sweep --out results/sweep --models runs/ppo_shared --seeds 5
    python -m baselines.sweep --axes dropout --levels 0,0.2,0.4 --horizon 5 --out /tmp/s

Each axis varies one imperfection of the base scenario (``--scenario``, default ``paper`` with
start-pose noise 0.2 m, 0.05 rad so seeds differ) and keeps the others ideal:

* ``noise``: ``sensing.noise = (level, level / 2)`` [m, rad] (Gaussian pose noise);
* ``delay``: ``comm.delay = level`` control steps (neighbour data and messages);
* ``dropout``: ``comm.dropout = level`` (per edge and step).

The baseline is the paper's controller with its default ``gains="auto"`` (named ``baseline_<observer>``),
which under pose noise picks a low-bandwidth set with the anchored q channel (docs/paper-notes.md
B21-B23). ``--gains NAME`` scores another set instead (named ``controller_<observer>_<NAME>``); the
noise axis then runs the baseline beside it, the before/after curve of the noise option.

Every policy is scored by :func:`baselines.eval.metrics.evaluate_policy` on the same seeds (the
common evaluator). Writes ``sweep.json`` (per axis, level and policy: the summary of the
evaluator) and ``sweep.png`` (time-averaged formation error ``formation_iae / T`` with 95 %
intervals, one panel per axis).

``--out`` is checked for writing, and every env of the sweep is built once, before the first run.
Each finished (axis, level, policy) is kept in ``OUT/parts/`` at once: a crash loses only the one
in progress, and a rerun with the same arguments skips the finished ones (``--fresh``: recompute).
"""

from __future__ import annotations

import os
import sys

import numpy as np

import fftenv
from fftenv.limits import cycles_for
from fftenv.rendering import ROBOT_MARKERS, new_figure, paper_rc
from fftenv.validation import check_positive

from baselines.cli import (STEPS_PER_S, CLIError, ResultParts, add_trust_pickle, atomic_write_json,
                           check_writable_dir, duration_text, make_parser, parse_list, parts_kept, run_cli)
from baselines.control.controller import PaperController, policy_name
from baselines.eval import metrics  # called as metrics.<name>: a patched evaluator is seen
from baselines.eval.styles import observer_style
from baselines.rl.policies import SB3Policy, check_model_fits, read_run_config
from baselines.safeio import content_key, save_figure

DEFAULT_LEVELS = {
    "noise": (0.0, 0.005, 0.01, 0.02, 0.05),
    "delay": (0, 1, 2, 4, 8),
    "dropout": (0.0, 0.1, 0.2, 0.4, 0.6),
}
AXIS_LABEL = {"noise": "pose noise std [m] (heading: half, in rad)", "delay": "communication delay [control steps]",
              "dropout": "packet dropout probability"}


def axis_kwargs(axis: str, level) -> dict:
    """The env keyword arguments that set one level of one axis."""
    if axis == "noise":
        return {"sensing": {"noise": [float(level), float(level) / 2.0]}}
    if axis == "delay":
        return {"comm": {"delay": int(level)}}
    if axis == "dropout":
        return {"comm": {"dropout": float(level)}}
    raise ValueError(f"axis must be one of {sorted(DEFAULT_LEVELS)}, got {axis!r}")


def baseline_factory(observer="fftESO", gains="auto"):
    return lambda env: PaperController(observer, gains=gains, env=env)


def noise_filter_policies(policies: dict, observer: str = "fftESO") -> dict:
    """``policies`` plus the baseline (``gains="auto"``, whose noise option is the B21 anchored q
    channel and the B22/B23 low-bandwidth sets) if it is not among them, for the noise axis."""
    name = policy_name(observer, "auto")
    return dict(policies) if name in policies else {**policies, name: baseline_factory(observer, "auto")}


def model_factory(run_dir, trusted: bool = False):
    return lambda env: SB3Policy(run_dir, env=env, trusted=trusted)


def sweep_env_kwargs(axis, level, scenario="paper", horizon=None, init_noise=(0.2, 0.05), env_kwargs=None) -> dict:
    """The ``fftenv.parallel_env`` arguments of one level of one axis."""
    kw = {"scenario": scenario, **(env_kwargs or {}), **axis_kwargs(axis, level)}
    if init_noise is not None:
        kw["init_pose_noise"] = list(init_noise)
    if horizon is not None:
        dt = fftenv.make_config(**kw).control_dt
        kw["max_cycles"] = cycles_for(horizon, dt, "--horizon")
    return kw


def run_sweep(axes=("noise", "delay", "dropout"), levels=None, policies=None, scenario="paper", seeds=(0, 1, 2),
              horizon=None, init_noise=(0.2, 0.05), env_kwargs=None, progress=True, noise_filter=True,
              parts: ResultParts | None = None, part_key=None) -> dict:
    """Score every policy at every level of every axis (the noise axis also the noise option's
    baseline, with ``noise_filter``); with ``parts``, each finished (axis, level, policy) is stored
    at once and reused by a rerun with the same settings."""

    policies = policies or {policy_name("fftESO", "auto"): baseline_factory()}
    out = {"scenario": scenario, "seeds": list(seeds), "axes": {}}
    for axis in axes:
        lv = list(levels if levels is not None else DEFAULT_LEVELS[axis])
        pols = noise_filter_policies(policies) if noise_filter and axis == "noise" else policies
        rows = {name: [] for name in pols}
        for level in lv:
            kw = sweep_env_kwargs(axis, level, scenario, horizon, init_noise, env_kwargs)
            for name, factory in pols.items():
                key = {"env_kwargs": kw, "seeds": list(seeds), "policy": name, "extra": part_key,
                       "content": content_key(kw)}
                pname = f"sweep_{axis}={level}__{name}"
                stored = parts.get(pname, key) if parts is not None else None
                if stored is not None:
                    rows[name].append(stored)
                    if progress:
                        print(f"[sweep] {axis}={level}: {name} reused the finished part in {parts.dir}", flush=True)
                    continue
                res = metrics.evaluate_policy(kw, factory, seeds=seeds)
                s = res["summary"]
                T = np.mean([r["t_end"] for r in res["per_seed"]])
                rows[name].append({"level": level, "t_end": float(T),
                                   "mean_formation_error": s["formation_iae"]["mean"] / max(T, 1e-12),
                                   "mean_formation_error_ci95": (s["formation_iae"]["ci95"] or 0.0) / max(T, 1e-12),
                                   "final_formation_error": s["final_formation_error"]["mean"],
                                   "failure_rate": s["failure"]["mean"], "summary": s})
                if parts is not None:
                    parts.put(pname, key, rows[name][-1])
                if progress:
                    print(f"[sweep] {axis}={level}: {name} mean ||e_p|| {rows[name][-1]['mean_formation_error']:.3g} m, "
                          f"final {rows[name][-1]['final_formation_error']:.3g} m, failures {rows[name][-1]['failure_rate']:.2f}",
                          flush=True)
        out["axes"][axis] = {"levels": lv, "label": AXIS_LABEL[axis], "policies": rows}
    return out


def plot_sweep(result: dict, path: str) -> str:
    import matplotlib

    axes = list(result["axes"])
    n_pol = len({name for a in result["axes"].values() for name in a["policies"]})
    legend_rows = -(-n_pol // 2)
    with matplotlib.rc_context(paper_rc()):
        fig = new_figure((max(3.5, min(7.16, 2.6 * len(axes))), 2.7 + 0.2 * legend_rows))
        axs = np.atleast_1d(fig.subplots(1, len(axes), squeeze=False)[0])
        for ax, axis in zip(axs, axes):
            a = result["axes"][axis]
            for k, (name, rows) in enumerate(a["policies"].items()):
                x = [r["level"] for r in rows]
                y = [r["mean_formation_error"] for r in rows]
                e = [r["mean_formation_error_ci95"] if np.isfinite(r["mean_formation_error_ci95"]) else 0.0 for r in rows]
                st = observer_style(name, k)
                ax.errorbar(x, y, yerr=e, marker=ROBOT_MARKERS[k % len(ROBOT_MARKERS)], ms=4, capsize=3,
                            color=st["color"], ls=st["ls"], label=st["label"])
            ax.set_xlabel(a["label"])
            ax.set_yscale("log")
        axs[0].set_ylabel(r"time-averaged mean $\|e_i^p\|$ [m]")
        handles, labels = {}, []
        for ax in axs:  # one legend below the panels: inside one it would hide points
            for h, lab in zip(*ax.get_legend_handles_labels()):
                handles.setdefault(lab, h)
        fig.legend(list(handles.values()), list(handles), loc="lower center", ncol=2, fontsize=7, frameon=False)
        fig.suptitle(f"robustness on the {result['scenario']} scenario ({len(result['seeds'])} seeds, "
                     f"mean and 95 % CI)", fontsize=9)
        fig.tight_layout(rect=(0, 0.1 * legend_rows / (1 + 0.1 * legend_rows) + 0.02, 1, 1))
        save_figure(fig, path, dpi=130)
    return path


def build_parser():
    p = make_parser("sweep", __doc__.split("\n\n")[0])
    p.add_argument("--out", required=True, help="output folder")
    p.add_argument("--scenario", default="paper", help="fftenv scenario name or file")
    p.add_argument("--axes", default="noise,delay,dropout", help=f"comma-separated, from {sorted(DEFAULT_LEVELS)}")
    p.add_argument("--levels", default=None, help="comma-separated levels (with a single axis; default: the axis's own)")
    p.add_argument("--seeds", type=int, default=3, help="seeds 0..K-1 per level and policy")
    p.add_argument("--horizon", type=float, default=None, help="simulated seconds (default: the env's)")
    p.add_argument("--observer", default="fftESO", help="the baseline's observer")
    p.add_argument("--gains", default="auto", help="the controller's gain set: auto (the baseline) or a named set, "
                   "e.g. rl (scored beside the baseline on the noise axis)")
    p.add_argument("--models", nargs="*", default=[], help="training output folders (baselines.train --out)")
    p.add_argument("--no-plot", action="store_true", help="no figure")
    p.add_argument("--fresh", action="store_true", help="recompute every part, ignoring OUT/parts/")
    add_trust_pickle(p)
    return p


def main(argv=None) -> int:
    return run_cli(build_parser, _main, argv,
                   kept=lambda a: parts_kept("python -m baselines.sweep", argv, a.out, written=not a.fresh))


def _main(a) -> int:
    out = check_writable_dir(a.out, "--out")
    axes = parse_list(a.axes, "--axes", choices=sorted(DEFAULT_LEVELS))
    check_positive("--seeds", a.seeds, integer=True)
    if a.horizon is not None:
        check_positive("--horizon", a.horizon)
    levels = None
    if a.levels is not None:
        if len(axes) != 1:
            raise CLIError("--levels needs exactly one --axes")
        levels = parse_list(a.levels, "--levels", float)
    PaperController(a.observer, gains=a.gains, config=fftenv.make_config(a.scenario))  # bad observer/gains: now
    # every env of the sweep, and every model against it, before the first run
    kws = [sweep_env_kwargs(x, lv, a.scenario, a.horizon) for x in axes
           for lv in (levels if levels is not None else DEFAULT_LEVELS[x])]
    cfgs = [fftenv.make_config(**kw) for kw in kws]
    policies = {policy_name(a.observer, a.gains): baseline_factory(a.observer, a.gains)}
    if a.models:  # small MLPs: one torch thread is fastest, by far on a shared machine
        import torch

        torch.set_num_threads(1)
    for m in a.models:
        meta = read_run_config(m)
        train_cfg = fftenv.make_config(meta["scenario"], **meta.get("env_kwargs", {}))
        for cfg in cfgs:
            check_model_fits(m, train_cfg, cfg, meta.get("mode", "central"))
        policies[os.path.basename(os.path.normpath(m))] = model_factory(m, a.trust_pickle)
    n = sum(c.max_cycles for c in cfgs) * a.seeds * len(policies)
    print(f"[sweep] {len(cfgs)} levels x {len(policies)} policies x {a.seeds} seeds = {n} env steps: expected about "
          f"{duration_text(n / STEPS_PER_S)} (~{STEPS_PER_S:.0f} steps/s on 2 cores) -> {os.path.abspath(out)}",
          flush=True)
    parts = ResultParts(out, enabled=not a.fresh)
    res = run_sweep(axes, levels, policies, a.scenario, seeds=range(a.seeds), horizon=a.horizon, parts=parts,
                    part_key={"observer": a.observer, "gains": a.gains, "models": [os.path.abspath(m) for m in a.models],
                              "model_files": content_key(models=a.models)})
    atomic_write_json(os.path.join(out, "sweep.json"), res, indent=1, default=float)
    print(f"[sweep] wrote {os.path.join(out, 'sweep.json')}")
    if not a.no_plot:
        print(f"[sweep] wrote {plot_sweep(res, os.path.join(out, 'sweep.png'))}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
