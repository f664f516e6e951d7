"""Robustness sweep: formation error of the baseline (and of trained policies) against sensor
noise level, communication delay and packet-dropout probability.

    python -m baselines.sweep --out results/sweep                 # baseline, 3 axes, 3 seeds
    python -m baselines.sweep --out results/sweep --models runs/ppo_shared --seeds 5
    python -m baselines.sweep --axes dropout --levels 0,0.2,0.4 --horizon 5 --out /tmp/s

Each axis varies one imperfection of the base scenario (``--scenario``, default ``paper`` with
start-pose noise 0.2 m, 0.05 rad so seeds differ) and keeps the others ideal:

* ``noise``: ``sensing.noise = (level, level / 2)`` [m, rad] (Gaussian pose noise);
* ``delay``: ``comm.delay = level`` control steps (neighbour data and messages);
* ``dropout``: ``comm.dropout = level`` (per edge and step).

On the noise axis the baseline also runs with ``gains="auto"`` (:data:`NOISE_FILTER_POLICY`),
which under pose noise picks the low-bandwidth ``"noisy"`` set with the anchored q channel
(docs/paper-notes.md B21, B22): the before/after curve of the noise option.

Every policy is scored by :func:`baselines.metrics.evaluate_policy` on the same seeds (the
common evaluator). Writes ``sweep.json`` (per axis, level and policy: the summary of the
evaluator) and ``sweep.png`` (time-averaged formation error ``formation_iae / T`` with 95 %
intervals, one panel per axis).
"""

from __future__ import annotations

import argparse
import json
import os

import numpy as np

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


def baseline_factory(observer="fftESO", gains="rl"):
    from baselines.controller import PaperController

    return lambda env: PaperController(observer, gains=gains, env=env)


#: the noise axis's "after" curve: the baseline with gains="auto" (B21 anchored q channel, B22 "noisy" set)
NOISE_FILTER_POLICY = "baseline_fftESO_auto (noise option)"


def noise_filter_policies(policies: dict, observer: str = "fftESO") -> dict:
    """``policies`` plus the noise option's baseline (:data:`NOISE_FILTER_POLICY`), for the noise axis."""
    return {**policies, NOISE_FILTER_POLICY: baseline_factory(observer, "auto")} if NOISE_FILTER_POLICY not in policies \
        else dict(policies)


def model_factory(run_dir):
    from baselines.policies import SB3Policy

    return lambda env: SB3Policy(run_dir, env=env)


def run_sweep(axes=("noise", "delay", "dropout"), levels=None, policies=None, scenario="paper", seeds=(0, 1, 2),
              horizon=None, init_noise=(0.2, 0.05), env_kwargs=None, progress=True, noise_filter=True) -> dict:
    from baselines.metrics import evaluate_policy

    policies = policies or {"baseline_fftESO": baseline_factory()}
    out = {"scenario": scenario, "seeds": list(seeds), "axes": {}}
    for axis in axes:
        lv = list(levels if levels is not None else DEFAULT_LEVELS[axis])
        pols = noise_filter_policies(policies) if noise_filter and axis == "noise" else policies
        rows = {name: [] for name in pols}
        for level in lv:
            kw = {"scenario": scenario, **(env_kwargs or {}), **axis_kwargs(axis, level)}
            if init_noise is not None:
                kw["init_pose_noise"] = list(init_noise)
            if horizon is not None:
                import fftenv

                dt = fftenv.make_config(**{k: v for k, v in kw.items()}).control_dt
                kw["max_cycles"] = int(round(horizon / dt))
            for name, factory in pols.items():
                res = evaluate_policy(kw, factory, seeds=seeds)
                s = res["summary"]
                T = np.mean([r["t_end"] for r in res["per_seed"]])
                rows[name].append({"level": level, "t_end": float(T),
                                   "mean_formation_error": s["formation_iae"]["mean"] / max(T, 1e-12),
                                   "mean_formation_error_ci95": (s["formation_iae"]["ci95"] or 0.0) / max(T, 1e-12),
                                   "final_formation_error": s["final_formation_error"]["mean"],
                                   "failure_rate": s["failure"]["mean"], "summary": s})
                if progress:
                    print(f"[sweep] {axis}={level}: {name} mean ||e_p|| {rows[name][-1]['mean_formation_error']:.3g} m, "
                          f"final {rows[name][-1]['final_formation_error']:.3g} m, failures {rows[name][-1]['failure_rate']:.2f}",
                          flush=True)
        out["axes"][axis] = {"levels": lv, "label": AXIS_LABEL[axis], "policies": rows}
    return out


def plot_sweep(result: dict, path: str) -> str:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = list(result["axes"])
    fig, axs = plt.subplots(1, len(axes), figsize=(4.5 * len(axes), 3.6), squeeze=False)
    for ax, axis in zip(axs[0], axes):
        a = result["axes"][axis]
        for name, rows in a["policies"].items():
            x = [r["level"] for r in rows]
            y = [r["mean_formation_error"] for r in rows]
            e = [r["mean_formation_error_ci95"] if np.isfinite(r["mean_formation_error_ci95"]) else 0.0 for r in rows]
            ax.errorbar(x, y, yerr=e, marker="o", capsize=3, label=name)
        ax.set_xlabel(a["label"])
        ax.set_ylabel("time-averaged mean ||e_i^p|| [m]")
        ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axs[0][0].legend(fontsize=8)
    fig.suptitle(f"robustness on scenario {result['scenario']!r} ({len(result['seeds'])} seeds)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--out", required=True)
    p.add_argument("--scenario", default="paper")
    p.add_argument("--axes", default="noise,delay,dropout")
    p.add_argument("--levels", default=None, help="comma-separated levels (with a single axis)")
    p.add_argument("--seeds", type=int, default=3)
    p.add_argument("--horizon", type=float, default=None, help="simulated seconds (default: the env's)")
    p.add_argument("--observer", default="fftESO")
    p.add_argument("--gains", default="rl")
    p.add_argument("--models", nargs="*", default=[], help="training output folders (baselines.train --out)")
    p.add_argument("--no-plot", action="store_true")
    a = p.parse_args(argv)
    axes = [x for x in a.axes.split(",") if x]
    levels = None
    if a.levels is not None:
        if len(axes) != 1:
            raise SystemExit("--levels needs exactly one --axes")
        levels = [float(x) for x in a.levels.split(",")]
    policies = {f"baseline_{a.observer}": baseline_factory(a.observer, a.gains)}
    for m in a.models:
        policies[os.path.basename(os.path.normpath(m))] = model_factory(m)
    res = run_sweep(axes, levels, policies, a.scenario, seeds=range(a.seeds), horizon=a.horizon)
    os.makedirs(a.out, exist_ok=True)
    with open(os.path.join(a.out, "sweep.json"), "w", encoding="utf-8") as fh:
        json.dump(res, fh, indent=1, default=float)
    print(f"[sweep] wrote {os.path.join(a.out, 'sweep.json')}")
    if not a.no_plot:
        print(f"[sweep] wrote {plot_sweep(res, os.path.join(a.out, 'sweep.png'))}")
    return res


if __name__ == "__main__":
    main()
