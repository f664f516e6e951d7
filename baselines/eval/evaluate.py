"""Reproduce Section 4 of Fan et al. 2022 (and score any policy on any scenario) in one command.

    python -m baselines.evaluate --scenario paper --out results/paper

runs the paper's simulation (20 s, 4 robots, Section 4 gains and disturbances, 1 kHz control,
no torque limits: the paper has none and its transients reach about 1e4 N m) once per observer
(FFTESO, FTESO, LESO) and writes to ``--out``:

* ``metrics.json`` (:func:`baselines.eval.paper.metrics_document`): one tree per policy as
  :func:`baselines.eval.metrics.episode_metrics` gives it, e.g.
  ``metrics["fftESO"]["estimation"]["v_tilde"]["0-5"]["IAE"]`` (robot 1, Tables 2-5) and
  ``metrics["fftESO"]["formation"]["robot_1"]["final_e_p"]``; ``metrics["run"]`` records the
  settings, ``metrics["paper"]`` the paper's Tables 2-5, ``metrics["checks"]`` the observer
  ranking. With ``--seeds K > 1`` each policy's tree holds means over seeds, plus ``"ci95"`` (the
  same tree of 95 % Student-t half-widths) and ``"per_seed"``.
* ``tables.md`` (:mod:`baselines.eval.paper`): Tables 2-5 with this run's numbers beside the
  paper's, and the formation results.
* figures (PNG, :mod:`baselines.eval.figures`): ``trajectories.png`` (path, trajectories,
  formation snapshots at 5 s and 15 s; the paper's Fig. 5a), ``formation_errors.png``
  (||e_i^p|| and |phi' - v_s|; Fig. 5b, 6), ``estimates_velocity.png`` and
  ``estimates_disturbance.png`` (robot 1's estimates vs the truth, all observers),
  ``estimation_errors.png`` (the errors over [0, 5] s, the paper's Fig. 4), ``states.png``
  (heading, v, omega; Fig. 6) and ``torques.png`` (Fig. 7).

Other uses: ``--policy pkg.module:factory`` scores any policy with the ``act(observations,
infos)`` interface (``factory(env) -> policy``) with the same code; ``--scenario`` and
``--env-kwargs`` select any scenario of the env; ``--sweep-control-dt 0.001,0.002,...`` measures
the coarsest stable control period per observer (writes ``dt_sweep.json`` and ``dt_sweep.md``;
:mod:`baselines.eval.dt_sweep`). Every run goes through the shared evaluator,
:func:`baselines.eval.metrics.evaluate_policy`, as the studies' runs do.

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

import fftenv
from fftenv.limits import cycles_for
from fftenv.validation import check_positive

from baselines.cli import (STEPS_PER_S, ResultParts, atomic_write_json, check_writable_dir, duration_text, json_arg,
                           load_factory, make_parser, parse_list, parts_kept, run_cli)
from baselines.control.controller import PaperController, auto_gains, make_gains
from baselines.control.observers import OBSERVERS, canonical_observer
from baselines.eval.dt_sweep import dt_sweep, write_sweep
from baselines.eval.figures import make_figures
from baselines.eval.paper import (env_kwargs_for, metrics_document, ranking_checks, run_evaluation, windows_for,
                                  write_tables)

__all__ = ["main", "build_parser"]


def _parse_tau_max(s: str | None, gains: str):
    if s is None:
        return None if gains == "paper" else "env"
    if s.lower() == "none":
        return None
    if s.lower() == "env":
        return "env"
    vals = parse_list(s, "--tau-max", float)
    if len(vals) not in (1, 2):
        raise ValueError(f"--tau-max must be none, env, one or two numbers 'tv,tw', got {s!r}")
    return tuple(vals) if len(vals) == 2 else (vals[0], vals[0])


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
    return run_cli(build_parser, lambda args: _main(args, argv), argv,
                   kept=lambda a: parts_kept("python -m baselines.evaluate", argv, a.out, written=not a.fresh))


def _main(args, argv) -> int:
    out = check_writable_dir(args.out, "--out")
    for name in ("horizon", "seeds", "control_dt", "physics_dt", "settle_tol", "converged_tol"):
        if getattr(args, name) is not None:
            check_positive(f"--{name.replace('_', '-')}", getattr(args, name))
    gains_name = args.gains
    gains = "auto" if gains_name == "auto" else make_gains(gains_name)
    control_dt = args.control_dt if args.control_dt is not None else (1e-3 if gains_name == "paper" else 0.02)
    tau_max = _parse_tau_max(args.tau_max, gains_name)
    extra = json_arg(args.env_kwargs, "--env-kwargs")
    observers = [canonical_observer(o) for o in parse_list(args.observers, "--observers")]
    progress = not args.no_progress
    parts = ResultParts(out, enabled=not args.fresh)
    t_start = time.perf_counter()

    if args.sweep_control_dt:
        return _main_dt_sweep(args, out, gains_name, tau_max, extra, observers, progress, parts)

    kw = env_kwargs_for(args.scenario, control_dt, args.physics_dt, args.horizon, tau_max, extra)
    fftenv.make_config(**kw)  # a bad scenario or --env-kwargs fails here, before any run
    if args.policy:
        factory = load_factory(args.policy, "--policy")
        policies = {args.policy.rpartition(":")[2]: factory}
    else:
        policies = {o: (lambda env, o=o: PaperController(o, gains, env=env, observer_init=args.observer_init))
                    for o in observers}
    seeds = list(range(max(1, args.seeds)))
    windows = windows_for(args.horizon)
    n = kw["max_cycles"] * len(seeds) * len(policies)
    print(f"[evaluate] {len(policies)} policies x {len(seeds)} seeds = {n} env steps: expected about "
          f"{duration_text(n / STEPS_PER_S)} (~{STEPS_PER_S:.0f} steps/s on 2 cores; a fresh install adds up to 2 min of "
          f"numba compilation) -> {os.path.abspath(out)}", flush=True)
    # "auto" resolves per env and observer inside the controller: the name is the key
    part_key = {"policy_spec": args.policy, "gains": gains if isinstance(gains, str) else gains.to_dict(),
                "observer_init": args.observer_init}
    results, trajs = run_evaluation(policies, kw, seeds=seeds, windows=windows, settle_tol=args.settle_tol,
                                    progress=progress, parts=parts, part_key=part_key,
                                    keep_trajectories=not args.no_figures)
    cfg = next(iter(trajs.values()))[0]["config"]
    if gains == "auto":  # what "auto" resolved to (for the first observer)
        gains = auto_gains(cfg, observers[0])
    checks = ranking_checks(results)
    run = {
        "command": "python -m baselines.evaluate " + " ".join(argv if argv is not None else sys.argv[1:]),
        "scenario": args.scenario, "policies": list(policies), "gains": gains.to_dict(),
        "observer_init": args.observer_init,
        "control_dt": cfg.control_dt, "physics_dt": cfg.physics_dt, "horizon": args.horizon,
        "tau_max": cfg.tau_max, "seeds": seeds, "windows": [list(w) for w in windows], "after": 5.0,
        "settle_tol": args.settle_tol, "env_kwargs": {k: v for k, v in kw.items()},
        "env_config": cfg.to_dict(), "checks": checks, "wall_time_s": None,
    }
    write_tables(results, os.path.join(out, "tables.md"), run)
    figs = [] if args.no_figures else make_figures(trajs, out)
    run["wall_time_s"] = round(time.perf_counter() - t_start, 2)
    atomic_write_json(os.path.join(out, "metrics.json"), metrics_document(results, run, checks))
    parts.discard(f"evaluate_{name}" for name in policies)  # the complete result is written
    _print_written(out, figs, policies, results)
    return 0


def _main_dt_sweep(args, out, gains_name, tau_max, extra, observers, progress, parts) -> int:
    """``--sweep-control-dt``: the observers at each control period; writes dt_sweep.md/json."""
    dts = parse_list(args.sweep_control_dt, "--sweep-control-dt", float)
    for dt in dts:  # every env of the sweep is validated before the first one runs
        fftenv.make_config(**env_kwargs_for(args.scenario, dt, None, args.horizon, tau_max, extra))
    n = sum(cycles_for(args.horizon, dt, "--horizon") for dt in dts) * len(observers)
    print(f"[evaluate] {n} env steps: expected about {duration_text(n / STEPS_PER_S)} "
          f"(~{STEPS_PER_S:.0f} steps/s on 2 cores) -> {os.path.abspath(out)}", flush=True)
    res = dt_sweep(observers, dts, gains_name, args.scenario, args.horizon, tau_max, extra, progress,
                   args.converged_tol, parts=parts)
    text = write_sweep(res, out, gains_name, args.converged_tol)
    parts.discard(f"dt_sweep_{o}_{dt:g}" for o in observers for dt in dts)
    print(text)
    print(f"control_dt sweep written to {os.path.abspath(out)}/dt_sweep.md and dt_sweep.json")
    return 0


def _print_written(out, figs, policies, results) -> None:
    print(f"\nResults written to {os.path.abspath(out)}:")
    for f in ["metrics.json", "tables.md"] + [os.path.basename(p) for p in figs]:
        print(f"  {os.path.join(out, f)}")
    for n in policies:
        fe = ", ".join(f"{v['final_e_p']:.4f}" for v in results[n]["formation"].values())
        line = f"  {n}: final ||e_p|| = [{fe}] m"
        if results[n].get("estimation"):
            line += f"; robot 1 v~ IAE[0,5] = {results[n]['estimation']['v_tilde']['0-5']['IAE']:.4g}"
        print(line)


if __name__ == "__main__":
    sys.exit(main())
