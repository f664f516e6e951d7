"""``python -m baselines.bench``: the benchmark's tasks, runner, references and leaderboard.

    python -m baselines.bench list                                   # the frozen tasks
    python -m baselines.bench run --policy controller:auto --tasks A --entry controller-auto --out submissions/controller-auto
    python -m baselines.bench run --policy baselines/pretrained/ppo_shared_s0 --policy baselines/pretrained/ppo_shared_s1 \\
        --tasks A --entry ppo-shared --description "PPO, one shared policy" --out submissions/ppo-shared
    python -m baselines.bench run --policy mypkg.agents:factory --tasks nominal-v1 --entry mine --out /tmp/mine
    python -m baselines.bench leaderboard                            # docs/leaderboard.{md,json}, docs/img/leaderboard_*.png
    python -m baselines.bench references --out FILE                  # measure J0/J1 (a new suite only)
    python -m baselines.bench train --task torque-starved-v1 --init baselines/pretrained/ppo_shared_2slot_s0 \
        --timesteps 500000 --seed 0 --out runs/starved_s0              # SB3 on a task's training settings
    python -m baselines.bench gate --policy baselines/pretrained/ppo_residual_j_2slot_s0 --tasks A  # a residual's gate

``run`` scores each ``--policy`` (one run each: a training seed) on the 100 test episodes of every
task, batched (``baselines.bench.runner``), and writes ``OUT/results.json`` (per-episode numbers,
marl-eval's layout) and ``OUT/meta.json`` (suite, references' hash, commit, budget, information).
Policy specs: ``zero``, ``random[:SEED]``, ``controller:GAINS[:OBSERVER]``, ``sb3:DIR`` or a training
folder, ``pkg.module:factory`` (``factory(config, batch_size)`` -> an object with ``act_batch``).
A training folder loads through stable-baselines3: only score folders you trust (docs/benchmark.md).

``leaderboard`` validates every ``submissions/<entry>/``, recomputes each score from the raw J,
aggregates over runs (IQM, mean, median, optimality gap with stratified-bootstrap CIs, probability
of improvement, performance profile) and, with ``--verify``, re-scores the entries that this
repository can rebuild (the controller, zero, random, the shipped models) and marks them verified.
Rules and the metric: docs/benchmark.md.

``train`` runs :func:`baselines.rl.train.train` on a task's training env (``env_kwargs("train")``:
the evaluation env plus the task's training-only overrides), records the task in ``config.json``,
and with ``--init DIR`` starts from a training folder's weights and observation statistics (a warm
start, whose budget the entry adds to its own); ``--mix TASKS`` trains those tasks' formations beside
in every rollout (``baselines.rl.vec_env.MixtureVecEnv``; the multi-task protocol).

``gate`` chooses a residual's share of its correction on each task from the task's training seeds
(``baselines.bench.gate``) and writes ``DIR/gate.json``; ``--policy sb3:DIR+gate`` then acts with it.
"""

from __future__ import annotations

import json
import os
import sys
import time

import numpy as np

from baselines.cli import CLIError, atomic_write_bytes, check_writable_dir, json_arg, make_parser, parse_list, run_cli
from baselines.bench import leaderboard as lb
from baselines.bench.entries import (default_budget, default_information, run_name, search_budget, training_curve,
                                     with_search)
from baselines.bench.policies import GATE_SUFFIX, ModelDoesNotFit, describe_spec
from baselines.bench.results import (META_FILE, PROTOCOLS, RESULTS_FILE, add_run, git_commit, hardware,
                                     load_submission, make_meta, validate_results, write_json)
from baselines.bench.runner import run_task
from baselines.bench.scoring import (REFERENCES_PATH, SUITE_VERSION, episode_scores, geometric_mean,
                                     load_references, references_hash, score_slope)
from baselines.bench.tasks import TRACKS, list_tasks, load_task, task_ids

__all__ = ["main", "build_parser", "resolve_tasks", "run_entry", "measure_references", "verify_entry"]

REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
#: re-scoring tolerance on a task's geometric-mean J. float64 policies (the controller): the
#: batched and sequential runs of one machine agree to 1e-14; across CPUs libm and SIMD
#: reductions differ by ulps per step, which the contracting closed loop keeps at that order, so
#: 1e-6 leaves eight decades of margin. Torch policies: a float32 action differs by an ulp
#: (6e-8 relative) between CPUs, and the loop carries it at about the same order; 1e-3 is a wide margin.
VERIFY_RTOL = {"float64": 1e-6, "torch": 1e-3}


def resolve_tasks(text: str) -> list[str]:
    """``all``, a track (``A``/``B``) or comma-separated task ids."""
    if text == "all":
        return task_ids()
    if text in TRACKS:
        ids = task_ids(text)
        if not ids:
            raise CLIError(f"--tasks {text}: track {text} has no tasks yet")
        return ids
    ids = parse_list(text, "--tasks")
    for t in ids:
        load_task(t)
    return ids


def run_entry(specs, tasks, entry, protocol, out, description="", budget=None, information=None, progress=True,
              refs=None, split="test") -> dict:
    """Score every spec (one run each) on every task; write ``OUT/results.json`` and ``OUT/meta.json``.
    ``split="validation"``: the tasks' validation seeds, for selection (the meta says so; the
    leaderboard refuses it)."""
    refs = refs or load_references()
    missing = [t for t in tasks if t not in refs["tasks"]]
    if missing:
        raise CLIError(f"--tasks: {missing} have no frozen references in suite {refs['suite']}")
    hw = hardware()
    names = [run_name(s, k) for k, s in enumerate(specs)]
    if len(set(names)) != len(names):
        raise CLIError(f"--policy: two policies give the same run name ({names}); one run per training seed")
    results, runs_meta, wall = {}, {}, {}
    budget = dict(budget or {})
    search = budget.pop("search", None)
    for spec, run in zip(specs, names):
        b = {**default_budget(spec, hw), **budget}
        if search is not None:
            b = with_search(b, search)
        info = {**default_information(spec), **(information or {})}
        runs_meta[run] = {"policy": describe_spec(spec), "budget": b, "information": info}
        for tid in tasks:
            task = load_task(tid)
            try:
                res = run_task(task, spec, split=split)
            except ModelDoesNotFit as exc:  # recorded, so the track's aggregate stays empty for this entry
                runs_meta[run].setdefault("not_scored", {})[tid] = str(exc)
                if progress:
                    print(f"[bench] {entry} {run} {tid}: not scored ({exc})", flush=True)
                continue
            r = refs["tasks"][tid]
            s = episode_scores(res["episodes"]["J"], r["J0"], r["J1"])
            add_run(results, tid, entry, run, res["episodes"], s)
            if tid == "nominal-v1":  # the training run's learning curve: the nominal task is its training env
                results["fftenv"][tid][entry][run].update(training_curve(spec, task.metric["failure_cap"]))
            wall[f"{run}/{tid}"] = res["wall_s"]
            if progress:
                print(f"[bench] {entry} {run} {tid}: score {np.mean(s):.3f} (GM J {geometric_mean(res['episodes']['J']):.4g}, "
                      f"{int(np.sum(res['episodes']['failure']))} failed, {res['wall_s']:.1f} s)", flush=True)
    validate_results(results, RESULTS_FILE)
    scored = sorted(results.get("fftenv", {}))
    if not scored:
        raise CLIError(f"--policy: no policy could be scored on any of {tasks}")
    meta = make_meta(entry, protocol, runs_meta, references_hash(refs, scored), refs["suite"], description, split)
    for run in runs_meta:
        runs_meta[run]["budget"]["eval_wall_s"] = float(sum(v for k, v in wall.items() if k.startswith(run + "/")))
    os.makedirs(out, exist_ok=True)
    write_json(os.path.join(out, RESULTS_FILE), results)
    write_json(os.path.join(out, META_FILE), meta)
    return {"results": results, "meta": meta, "wall_s": wall}


def measure_references(tasks, out, refs=None) -> dict:
    """J0 (zero torque) and J1 (each task's reference policy) on the test episodes, with provenance;
    added to ``refs`` (a task already there is never measured again)."""
    prov = {"command": "python -m baselines.bench references --tasks " + ",".join(tasks) + " --out "
            + os.path.relpath(out, REPO), "commit": git_commit(), "date": time.strftime("%Y-%m-%d"), "hardware": hardware()}
    refs = refs or {"suite": SUITE_VERSION, "definition": "geometric mean of J over the task's 100 test episodes",
                    "provenance": prov, "tasks": {}}
    for tid in tasks:
        if tid in refs["tasks"]:
            raise CLIError(f"--tasks: {tid} already has frozen references in {out}; a new reference is a new task "
                           "version or a new suite version")
        task = load_task(tid)
        z, c = run_task(task, "zero"), run_task(task, task.reference["policy"])
        refs["tasks"][tid] = {"J0": geometric_mean(z["episodes"]["J"]), "J1": geometric_mean(c["episodes"]["J"]),
                              "J0_policy": "zero", "J1_policy": task.reference["policy"],
                              "J0_failures": int(sum(z["episodes"]["failure"])), "J1_failures": int(sum(c["episodes"]["failure"])),
                              "J1_tuning_budget": task.reference.get("tuning_budget"), "provenance": prov}
        print(f"[bench] {tid}: J0 {refs['tasks'][tid]['J0']:.4g}, J1 {refs['tasks'][tid]['J1']:.4g}", flush=True)
    return refs


def _reproducible(spec: str) -> str | None:
    """The tolerance class of a spec this repository can rebuild, else None."""
    d = describe_spec(spec)
    if d["kind"] in ("zero", "random", "controller", "reference"):
        return "float64"
    if d["kind"] in ("sb3", "benchmarl", "rllib"):  # a shipped model (float32 weights: the torch tolerance)
        path = os.path.realpath(os.path.join(REPO, d["run_dir"] if d["kind"] == "sb3" else d["folder"]))
        if path.startswith(os.path.join(REPO, "baselines", "pretrained") + os.sep) and os.path.isdir(path):
            return "torch"
    return None


def verify_entry(folder: str, tasks=None, runs=None) -> dict:
    """Re-score a submission's reproducible runs: ``{run/task: (stored GM J, new GM J, ok)}``;
    empty when none can be rebuilt here."""
    meta, results = load_submission(folder)
    out = {}
    for run, r in meta["runs"].items():
        if runs is not None and run not in runs:
            continue
        tol = _reproducible(r["policy"]["spec"])
        if tol is None:
            continue
        for tid, entries in results["fftenv"].items():
            if tasks is not None and tid not in tasks:
                continue
            (runs_data,) = entries.values()
            if run not in runs_data:
                continue
            old = geometric_mean(runs_data[run]["absolute_metrics"]["J"])
            spec = r["policy"]["spec"]
            d = describe_spec(spec)
            if d["kind"] in ("sb3", "benchmarl", "rllib"):
                gate = d.get("gate")
                spec = f"{d['kind']}:" + os.path.join(REPO, d["run_dir"] if d["kind"] == "sb3" else d["folder"]) + \
                    ("" if gate is None else GATE_SUFFIX if gate == "file" else f"{GATE_SUFFIX}={gate!r}")
            new = geometric_mean(run_task(load_task(tid), spec)["episodes"]["J"])
            out[f"{run}/{tid}"] = (old, new, bool(abs(new - old) <= VERIFY_RTOL[tol] * abs(old)))
    return out


def build_parser():
    p = make_parser("bench", __doc__)
    sub = p.add_subparsers(dest="command", required=True, metavar="{list,run,leaderboard,references,train,search,gate}")
    ls = sub.add_parser("list", help="print the tasks")
    ls.add_argument("--track", choices=TRACKS, default=None, help="only this track (default: all)")
    r = sub.add_parser("run", help="score policies on tasks")
    r.add_argument("--policy", action="append", required=True, help="a policy spec; repeat for more runs (training seeds)")
    r.add_argument("--tasks", default="A", help="all, a track (A, B) or comma-separated task ids")
    r.add_argument("--entry", required=True, help="the entry's name (lower case, dashes)")
    r.add_argument("--protocol", choices=PROTOCOLS, default="robustness",
                   help="robustness: trained once on nominal-v1's training settings; per-task: on each task's own; multi-task: once on the track's tasks' training settings together")
    r.add_argument("--description", default="", help="one line for the leaderboard")
    r.add_argument("--budget", default=None, help="JSON object overriding the declared budget")
    r.add_argument("--information", default=None, help="JSON object overriding the declared information")
    r.add_argument("--search", default=None, help="the search.json of the runs' hyper-parameter search (python -m "
                   "baselines.bench search): its trials, robot transitions and wall time join each run's budget")
    r.add_argument("--split", choices=("test", "validation"), default="test",
                   help="the seeds: test (a submission) or validation (to select a model or setting on; never submitted)")
    r.add_argument("--out", required=True, help="the submission folder (results.json, meta.json)")
    b = sub.add_parser("leaderboard", help="build docs/leaderboard.{md,json} and figures from submissions/")
    b.add_argument("--submissions", default=os.path.join(REPO, "submissions"), help="the submissions folder")
    b.add_argument("--out", default=os.path.join(REPO, "docs"), help="folder of leaderboard.md/json (figures in OUT/img)")
    b.add_argument("--verify", choices=("none", "sample", "all"), default="all",
                   help="re-score the reproducible entries: all their runs and tasks, or nominal-v1 of one run each")
    t = sub.add_parser("train", help="train an SB3 policy on a task's training settings (python -m baselines.train)")
    t.add_argument("--task", required=True, help="the task id (python -m baselines.bench list)")
    t.add_argument("--init", default=None, help="warm start from this training folder: its policy weights and "
                                                "observation statistics (read as tensors and numbers only)")
    t.add_argument("--algo", default="ppo", help="SB3 algorithm")
    t.add_argument("--residual", action="store_true", help="learn a correction added to the controller's torques")
    t.add_argument("--seed", type=int, default=0, help="seed of the env, the policy and SB3")
    t.add_argument("--timesteps", type=int, default=None, help="robot transitions (default: the config's)")
    t.add_argument("--config", default=None, help="YAML/JSON config (default: baselines/configs/<algo>.yaml)")
    t.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config entry after the task's settings (repeatable)")
    t.add_argument("--mix", default=None, help="comma-separated task ids whose training settings are trained beside "
                                               "--task's in every rollout (the config's mixture)")
    t.add_argument("--mix-robots", type=int, default=32, help="robot slots of each --mix task (its formations: this "
                                                              "over its team size, at least 1)")
    t.add_argument("--mix-scale", choices=("none", "score"), default="none",
                   help="score: each --mix task's rewards times the score's slope there relative to --task's, "
                        "(J1 ln(J0/J1)) of --task over the task's, from the frozen references (docs/benchmark.md)")
    t.add_argument("--out", required=True, help="output folder (one run per folder)")
    se = sub.add_parser("search", help="a learner's hyper-parameter search on a task's validation seeds")
    se.add_argument("--task", required=True, help="the task id")
    se.add_argument("--init", required=True, help="the training folder every trial warm-starts from")
    se.add_argument("--residual", action="store_true", help="a residual learner")
    se.add_argument("--trials", type=int, default=8, help="Optuna trials")
    se.add_argument("--trial-steps", type=int, default=100_000, help="robot transitions per trial")
    se.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="a fixed config entry of every trial (repeatable)")
    se.add_argument("--out", required=True, help="the search folder (search.json, trial_K/)")
    g = sub.add_parser("gate", help="a residual's share of its correction per task, chosen on training seeds")
    g.add_argument("--policy", action="append", required=True, help="a residual's training folder (repeat for seeds); "
                                                                     "writes DIR/gate.json")
    g.add_argument("--tasks", default="A", help="all, a track (A, B) or comma-separated task ids")
    f = sub.add_parser("references", help="measure J0/J1 of new tasks (frozen once written)")
    f.add_argument("--tasks", default="all", help="all, a track or task ids")
    f.add_argument("--out", required=True, help="the references file; an existing one only gains the references of "
                                                "new tasks (the frozen ones are never re-measured)")
    return p


def _cmd_list(args):
    for t in list_tasks(args.track):
        e = t.env
        print(f"{t.id:24s} track {t.track}  N={e['n_robots']:<3d} dt={e['control_dt']} s  T={e['horizon']:g} s  {t.description}")
    return 0


def _cmd_run(args):
    if not all(c.isalnum() or c in "-_." for c in args.entry) or args.entry.startswith("."):
        raise CLIError(f"--entry must be letters, digits, '-', '_' or '.', got {args.entry!r}")
    check_writable_dir(args.out)
    tasks = resolve_tasks(args.tasks)
    budget = json_arg(args.budget, "--budget", default={})
    if args.search:
        budget = {"search": search_budget(args.search), **budget}
    information = json_arg(args.information, "--information", default={})
    for s in args.policy:
        describe_spec(s)
    t0 = time.perf_counter()
    run_entry(args.policy, tasks, args.entry, args.protocol, args.out, args.description, budget, information,
              split=args.split)
    print(f"[bench] wrote {os.path.join(args.out, RESULTS_FILE)} and {META_FILE} ({time.perf_counter() - t0:.1f} s)")
    return 0


def _cmd_leaderboard(args):
    check_writable_dir(args.out)
    os.makedirs(os.path.join(args.out, "img"), exist_ok=True)
    refs = load_references()
    board = lb.build(args.submissions, refs)
    if args.verify != "none":
        for name in board["entries"]:
            folder = os.path.join(args.submissions, name)
            sample = args.verify == "sample"
            meta, _ = load_submission(folder)
            runs = [sorted(meta["runs"])[0]] if sample else None
            res = verify_entry(folder, tasks=["nominal-v1"] if sample else None, runs=runs)
            if res:
                bad = {k: v for k, v in res.items() if not v[2]}
                board["entries"][name]["verified"] = {"scope": args.verify, "checked": len(res),
                                                      "matched": len(res) - len(bad)}
                for k, (old, new, _) in bad.items():
                    print(f"[bench] {name} {k}: re-scored GM J {new:.6g} differs from the submitted {old:.6g}", file=sys.stderr)
                print(f"[bench] {name}: {len(res) - len(bad)}/{len(res)} re-scored runs x tasks match", flush=True)
    write_json(os.path.join(args.out, "leaderboard.json"), board)
    atomic_write_bytes(os.path.join(args.out, "leaderboard.md"), lb.to_markdown(board).encode())
    pngs = lb.plot(board, os.path.join(args.out, "img"))
    print(f"[bench] wrote {os.path.join(args.out, 'leaderboard.md')}, leaderboard.json and {', '.join(pngs)}")
    return 0


def _cmd_references(args):
    tasks = resolve_tasks(args.tasks)
    old = None
    if os.path.lexists(args.out):
        old = load_references(args.out)
        if args.tasks == "all" or not tasks:
            raise CLIError(f"--out {args.out} exists: references are measured once and frozen; name the new tasks "
                           "with --tasks to add theirs (a changed reference is a new suite version)")
    refs = measure_references(tasks, args.out, old)
    write_json(args.out, refs)
    print(f"[bench] wrote {args.out}")
    return 0


def _cmd_train(args):
    from baselines.rl.train import train  # the train extra (SB3, torch): only for this command

    task = load_task(args.task)
    scenario, sets = task.training_overrides(args.init)
    if args.mix:
        if args.mix_robots < 1:
            raise CLIError(f"--mix-robots must be >= 1, got {args.mix_robots}")
        parts, refs = [], load_references()["tasks"]
        slope = lambda tid: score_slope(refs[tid]["J0"], refs[tid]["J1"])  # noqa: E731
        for tid in parse_list(args.mix, "--mix"):
            kw = load_task(tid).env_kwargs("train")
            parts.append({"scenario": kw.pop("scenario"), "env_kwargs": kw, "task": tid,
                          "n_formations": max(1, args.mix_robots // int(kw["n_robots"])),
                          "reward_scale": float(slope(task.id) / slope(tid)) if args.mix_scale == "score" else 1.0})
        sets.append("mixture=" + json.dumps(parts))
    result = train(algo=args.algo, scenario=scenario, timesteps=args.timesteps, seed=args.seed, out=args.out,
                   config=args.config, overrides=sets + list(args.overrides), residual=args.residual)
    mixed = f" beside {args.mix}'s" if args.mix else ""
    print(f"[bench] trained {result['out']} on {task.id}'s training settings{mixed}")
    return 0


def _cmd_search(args):
    from baselines.bench.search import search

    if args.trials < 1 or args.trial_steps < 1:
        raise CLIError(f"--trials and --trial-steps must be >= 1, got {args.trials} and {args.trial_steps}")
    check_writable_dir(args.out)
    doc = search(args.task, args.init, args.out, residual=args.residual, trials=args.trials,
                 trial_steps=args.trial_steps, extra_sets=args.overrides)
    print(f"[bench] best of {len(doc['trials'])} trials: {' '.join('--set ' + s for s in doc['best_sets'])} "
          f"(validation score {doc['best']['validation_score']:.4f}); wrote {os.path.join(args.out, 'search.json')}")
    return 0


def _cmd_gate(args):
    from baselines.bench.search import select_gate

    tasks = resolve_tasks(args.tasks)
    for folder in args.policy:
        if not os.path.isfile(os.path.join(folder, "config.json")):
            raise CLIError(f"--policy {folder!r}: not a training folder (no config.json)")
        check_writable_dir(folder)
        doc = select_gate(folder, tasks)
        print(f"[bench] wrote {os.path.join(folder, 'gate.json')}: "
              + ", ".join(f"{t} {doc['tasks'][t]['alpha']:g}" for t in tasks), flush=True)
    return 0


def _body(args):
    return {"list": _cmd_list, "run": _cmd_run, "leaderboard": _cmd_leaderboard,
            "references": _cmd_references, "train": _cmd_train,
            "search": _cmd_search, "gate": _cmd_gate}[args.command](args)


def main(argv=None) -> int:
    return run_cli(build_parser, _body, argv)
