"""Across training seeds: is a training recipe's result a property of the recipe or of one seed?

    python -m baselines.seeds --runs runs/ppo_s0 runs/ppo_s1 runs/ppo_s2 --episodes 10 --out results/seeds

For every run folder (one training seed of one config): its learning curve (``evaluations.json``,
the shared evaluator during training) and its final model scored by the shared evaluator on
``--episodes`` paired episodes (randomized starts, and random disturbance draws with
``--random-disturbance``), against the baseline (each ``--baseline-gains`` set) on the same episodes. Across the training seeds:
mean and 95 % confidence interval (Student t, over seeds: each seed's mean over episodes is one
sample), median, interquartile mean with a bootstrap 95 % interval (rliable's IQM, computed
with scipy), and the seeds whose final formation error is more than twice the median.

Writes ``seeds.json``, ``seeds.md`` and ``learning_curves.png`` (one line per seed, the
curriculum's stage ends dotted) into ``--out``.
"""

from __future__ import annotations

import os

import numpy as np

from fftenv.rendering import new_figure, paper_rc
from fftenv.validation import check_positive

from baselines.cli import (CLIError, add_trust_pickle, atomic_write_bytes, atomic_write_json, check_writable_dir,
                           command_line, duration_text, make_parser, parse_list, read_json, run_cli)
from baselines.control.controller import PaperController, policy_name
from baselines.eval.metrics import evaluate_policy, mean_ci
from baselines.eval.styles import display_name
from baselines.rl.policies import SB3Policy
from baselines.studies.compare import SETTINGS, setting_env_kwargs
from baselines.safeio import save_figure

__all__ = ["summarize_runs", "across_seeds", "main"]

#: the metrics compared across seeds (lower is better for all but the return)
METRICS = ("final_formation_error", "formation_iae", "path_speed_error", "return_per_agent", "failure")


def iqm(values) -> dict:
    """Interquartile mean of ``values`` (rliable's IQM: the 25 %-trimmed mean) and its bootstrap
    95 % percentile interval over the runs (``scipy.stats.bootstrap``; with one task, rliable's
    stratified bootstrap is this one). ``{"iqm", "lo", "hi"}``, the interval ``None`` below 4 values.
    rliable itself is not used: its 1.2.0 pins arch < 8, which fails to import with pandas 3."""
    from scipy.stats import bootstrap, trim_mean

    v = np.asarray([x for x in values if x is not None and np.isfinite(x)], float)
    if v.size == 0:
        return {"iqm": None, "lo": None, "hi": None}
    out = {"iqm": float(trim_mean(v, 0.25)), "lo": None, "hi": None}
    if v.size >= 4 and np.ptp(v) > 0:
        ci = bootstrap((v,), lambda x, axis: trim_mean(x, 0.25, axis=axis), confidence_level=0.95,
                       n_resamples=5000, method="percentile", random_state=np.random.default_rng(0)).confidence_interval
        out["lo"], out["hi"] = float(ci.low), float(ci.high)
    return out


def across_seeds(per_seed: dict) -> dict:
    """``{metric: {"mean", "ci95", "median", "iqm", ..., "outliers"}}`` over training seeds from
    ``per_seed = {run: {metric: value}}``; ``outliers``: runs whose final formation error is more
    than twice the median (only for that metric)."""
    out = {}
    for m in METRICS:
        vals = {r: s[m] for r, s in per_seed.items() if s.get(m) is not None}
        v = np.asarray(list(vals.values()), float)
        row = {**mean_ci(v), "median": float(np.median(v)) if v.size else None,
               "min": float(v.min()) if v.size else None, "max": float(v.max()) if v.size else None, **iqm(v)}
        if m == "final_formation_error" and v.size:
            row["outliers"] = sorted(r for r, x in vals.items() if x > 2.0 * row["median"])
        out[m] = row
    return out


def _stage_ends(config: dict) -> list:
    return [int(st["until"]) for st in config.get("curriculum") or [] if int(st["until"]) < int(config["timesteps"])]


def summarize_runs(runs, episodes: int = 10, seed0: int = 20_000, random_disturbance: bool = False,
                   baseline_gains=("auto", "rl"), init_noise=(0.2, 0.05), progress: bool = True,
                   scenario: str | None = None, setting: str | None = None, trusted: bool = False) -> dict:
    """Score each run's final model and the baseline on the same ``episodes`` seeds (from
    ``seed0``), and aggregate across runs (see the module docstring). ``scenario``: the env's
    scenario (default: the runs' training scenario); ``setting``: one of
    :data:`baselines.compare.SETTINGS` on top of it (rate, plant mismatch, pose noise)."""
    runs = list(runs)
    if not runs:
        raise CLIError("--runs: give at least one training run folder")
    configs = {r: read_json(os.path.join(r, "config.json"), "run config") for r in runs}
    curves = {r: read_json(os.path.join(r, "evaluations.json"), "learning curve") for r in runs}
    scen = {c["scenario"] for c in configs.values()}
    if len(scen) != 1:
        raise CLIError(f"--runs: the runs were trained on different scenarios {sorted(scen)}")
    scenario = scenario or scen.pop()
    if setting is not None:
        if setting not in SETTINGS:
            raise CLIError(f"--setting: unknown setting {setting!r}; choose from {sorted(SETTINGS)}")
        env_kwargs = setting_env_kwargs(setting, scenario=scenario, init_noise=init_noise)
    else:
        env_kwargs = {"scenario": scenario, "init_pose_noise": tuple(init_noise)}
    if random_disturbance:
        env_kwargs["disturbance"] = "random"
    seeds = list(range(seed0, seed0 + int(episodes)))
    per_seed, episodes_out = {}, {}
    for k, r in enumerate(runs):
        if progress:
            print(f"[seeds] {k + 1}/{len(runs)} {r}: {len(seeds)} episodes", flush=True)
        res = evaluate_policy(env_kwargs, lambda env, r=r: SB3Policy(r, env=env, trusted=trusted), seeds=seeds)
        per_seed[r] = {m: res["summary"][m]["mean"] for m in METRICS}
        episodes_out[r] = res["per_seed"]
    out = {"runs": runs, "env_kwargs": env_kwargs, "seeds": seeds,
           "train_seeds": {r: configs[r]["seed"] for r in runs}, "per_run": per_seed,
           "across_seeds": across_seeds(per_seed), "curves": curves,
           "stage_ends": _stage_ends(configs[runs[0]]), "episodes": episodes_out}
    out["baselines"] = {}
    for g in baseline_gains or ():
        res = evaluate_policy(env_kwargs, lambda env, g=g: PaperController("fftESO", gains=g, env=env), seeds=seeds)
        out["baselines"][g] = {m: res["summary"][m] for m in METRICS}
    return out


def _fmt(x, digits=3):
    if x is None:
        return "-"
    return f"{x:.{digits}g}"


def write_markdown(res: dict) -> str:
    lines = [f"# Across training seeds ({len(res['runs'])} runs, {len(res['seeds'])} episodes each)", "",
             f"Evaluation env: `{res['env_kwargs']}`, episode seeds {res['seeds'][0]}-{res['seeds'][-1]}.", "",
             "| run | train seed | " + " | ".join(METRICS) + " |", "|---|---|" + "---|" * len(METRICS)]
    for r in res["runs"]:
        row = res["per_run"][r]
        lines.append(f"| {r} | {res['train_seeds'][r]} | " + " | ".join(_fmt(row[m]) for m in METRICS) + " |")
    lines += ["", "| across seeds | " + " | ".join(METRICS) + " |", "|---|" + "---|" * len(METRICS)]
    agg = res["across_seeds"]
    lines.append("| mean ± 95 % CI | " + " | ".join(f"{_fmt(agg[m]['mean'])} ± {_fmt(agg[m]['ci95'], 2)}"
                                                    for m in METRICS) + " |")
    lines.append("| median | " + " | ".join(_fmt(agg[m]["median"]) for m in METRICS) + " |")
    lines.append("| IQM [95 % bootstrap] | " + " | ".join(
        f"{_fmt(agg[m]['iqm'])} [{_fmt(agg[m]['lo'], 2)}, {_fmt(agg[m]['hi'], 2)}]" for m in METRICS) + " |")
    for g, b in res["baselines"].items():
        lines.append(f"| {display_name(policy_name('fftESO', g))}, mean ± 95 % CI over episodes | " + " | ".join(
            f"{_fmt(b[m]['mean'])} ± {_fmt(b[m]['ci95'], 2)}" for m in METRICS) + " |")
    out = agg["final_formation_error"].get("outliers") or []
    lines += ["", f"Runs whose final formation error is more than twice the median: {out or 'none'}."]
    return "\n".join(lines) + "\n"


def plot_curves(res: dict, path: str) -> None:
    import matplotlib

    with matplotlib.rc_context(paper_rc()):  # the project's figure style
        fig = new_figure((7.0, 3.2), dpi=120)
        ax = fig.add_subplot(1, 1, 1)
        for r in res["runs"]:
            c = res["curves"][r]
            t = np.array([e["timesteps"] for e in c]) / 1e6
            y = np.array([e["final_formation_error"] for e in c])
            ax.plot(t, y, marker="o", ms=3, lw=1.2, label=f"seed {res['train_seeds'][r]}")
        for s in res["stage_ends"]:
            ax.axvline(s / 1e6, color="0.5", ls=":", lw=1)
        for (g, b), ls in zip(res["baselines"].items(), ("--", "-.", ":")):
            ax.axhline(b["final_formation_error"]["mean"], color="k", ls=ls, lw=1,
                       label=display_name(policy_name("fftESO", g)))
        ax.set_yscale("log")
        ax.set_xlabel("robot transitions [millions]")
        ax.set_ylabel(r"final $\|e_i^p\|$, mean over robots [m]")
        ax.legend(fontsize=7, ncol=2)
        fig.tight_layout()
        save_figure(fig, path)


def build_parser():
    p = make_parser("seeds", __doc__.split("\n\n")[0])
    p.add_argument("--runs", nargs="+", required=True, help="training run folders (one per training seed)")
    p.add_argument("--episodes", type=int, default=10, help="evaluation episodes per run (paired across runs)")
    p.add_argument("--seed0", type=int, default=20_000, help="first episode seed (held out from training)")
    p.add_argument("--random-disturbance", action="store_true",
                   help="evaluate with random disturbance draws instead of the scenario's own")
    p.add_argument("--scenario", default=None, help="evaluation scenario (default: the runs' training scenario), "
                   "e.g. large_team (16 robots), comm_delay, dropout")
    p.add_argument("--setting", default=None, help="a baselines.compare setting on top of the scenario, e.g. "
                   "plant_rl_rate (model mismatch) or mismatch_rl_rate (mismatch and pose noise)")
    p.add_argument("--baseline-gains", default="auto,rl", help="comma-separated PaperController gain sets scored "
                   "on the same episodes ('' for none)")
    p.add_argument("--out", default="results/seeds", help="output folder")
    add_trust_pickle(p)
    p.add_argument("--torch-threads", type=int, default=1,
                   help="torch threads for the models' forward passes (small MLPs: 1 is fastest, by far on a shared machine)")
    return p


def main(argv=None) -> int:
    return run_cli(build_parser, _main, argv, kept=lambda a: (
        f"nothing was kept (the runs are scored in one pass, in a few minutes); rerun: "
        f"{command_line('python -m baselines.seeds', argv)}"))


def _main(a) -> int:
    out = check_writable_dir(a.out, "--out")
    check_positive("--episodes", a.episodes, integer=True)
    import torch

    torch.set_num_threads(max(1, a.torch_threads))
    gains = parse_list(a.baseline_gains, "--baseline-gains", allow_empty=True)
    # per 20 s episode on 2 shared cores: 1-5 s (a model or a baseline), ~15 s to load torch and the models
    eta = 15 + 3.0 * a.episodes * (len(a.runs) + len(gains))
    print(f"[seeds] {len(a.runs)} runs x {a.episodes} episodes, plus {len(gains)} baselines: about "
          f"{duration_text(eta)} on 2 cores", flush=True)
    res = summarize_runs(a.runs, episodes=a.episodes, seed0=a.seed0, random_disturbance=a.random_disturbance,
                         baseline_gains=gains, scenario=a.scenario,
                         setting=a.setting, trusted=a.trust_pickle)
    atomic_write_json(os.path.join(out, "seeds.json"), res, indent=1, default=str)
    md = write_markdown(res)
    atomic_write_bytes(os.path.join(out, "seeds.md"), md.encode())
    plot_curves(res, os.path.join(out, "learning_curves.png"))
    print(md)
    print(f"[seeds] wrote {out}/seeds.json, seeds.md, learning_curves.png")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
