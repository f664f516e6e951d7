"""The leaderboard: every submission's scores recomputed from its raw J with the frozen references.

``build(submissions_dir)`` reads ``submissions/<entry>/{meta.json, results.json}`` (schema-checked
JSON, nothing executes), recomputes each episode's score from J, and aggregates over runs
(:mod:`baselines.bench.stats`): per task the mean over runs with a stratified-bootstrap 95 %
interval, per track the IQM, mean, median and optimality gap with intervals, the probability of
improvement over the reference entry and the paired per-episode win rate against it. A track's
aggregate is left empty for an entry that misses any of its tasks: never a partial mean.
"""

from __future__ import annotations

import os

import numpy as np

from fftenv.rendering import new_figure

from baselines.bench import stats
from baselines.bench.results import ENV_NAME, load_submission
from baselines.bench.scoring import episode_scores, references_hash
from baselines.bench.tasks import TRACKS, list_tasks
from baselines.safeio import save_figure

__all__ = ["REFERENCE_ENTRIES", "REFERENCE_ENTRY", "build", "to_markdown", "plot"]

#: per track, the entry whose runs are the score-1 reference (its J1 is the frozen one): the tuned
#: controller on Track A, each task's controller with its classical add-on on Track B
REFERENCE_ENTRIES = {"A": "controller-auto", "B": "classical-reference"}
REFERENCE_ENTRY = REFERENCE_ENTRIES["A"]
_ATOL_SCORE = 1e-9  # a stored score is the same formula on the same floats: only rounding may differ


def _entry_scores(meta, results, refs, tasks, where):
    """``{task: {"runs": {run: mean score}, "episodes": {run: [scores]}, "J": {run: [J]}}}``."""
    out = {}
    for tid, entries in results[ENV_NAME].items():
        if tid not in tasks:
            raise ValueError(f"{where}: unknown task {tid!r}")
        if tid not in refs["tasks"]:
            raise ValueError(f"{where}: task {tid!r} has no frozen reference in this suite")
        r = refs["tasks"][tid]
        (_, runs), = entries.items()
        row = {"runs": {}, "episodes": {}, "J": {}}
        for run, data in runs.items():
            am = data["absolute_metrics"]
            if len(am["J"]) != len(tasks[tid].seeds("test")):
                raise ValueError(f"{where} [{tid}][{run}]: {len(am['J'])} episodes, the task has "
                                 f"{len(tasks[tid].seeds('test'))} test seeds")
            s = episode_scores(am["J"], r["J0"], r["J1"])
            if np.max(np.abs(s - np.asarray(am["score"], float))) > _ATOL_SCORE:
                raise ValueError(f"{where} [{tid}][{run}]: stored scores differ from ln(J0/J)/ln(J0/J1) with the frozen "
                                 "references (scores are recomputed, never taken from a submission)")
            row["runs"][run] = float(np.mean(s))
            row["episodes"][run] = s.tolist()
            row["J"][run] = list(am["J"])
        out[tid] = row
    return out


def _ci(mat, fn):
    lo, hi = stats.stratified_bootstrap_ci(mat, fn)
    return {"value": fn(mat), "lo": lo, "hi": hi}


#: the policy kinds of a learned entry (baselines.bench.policies.describe_spec)
LEARNED_KINDS = ("sb3", "benchmarl", "rllib")
#: when a learned entry beats its task's reference: over runs, IQM above 1 and a probability of
#: improvement above 0.75 (rliable's P(X > Y) against the reference's one run)
BEATS = {"iqm": 1.0, "p_improvement": 0.75}


def build(submissions_dir: str, refs: dict) -> dict:
    """The leaderboard tree (written as ``leaderboard.json``)."""
    tasks = {t.id: t for t in list_tasks()}
    entries = {}
    for name in sorted(os.listdir(submissions_dir)):
        folder = os.path.join(submissions_dir, name)
        if not os.path.isdir(folder) or os.path.islink(folder):
            continue
        meta, results = load_submission(folder)
        if meta.get("split", "test") != "test":
            raise ValueError(f"{folder}: scored on the {meta['split']} seeds; the leaderboard takes test-seed results "
                             "only (validation results are for selection)")
        want = references_hash(refs, results[ENV_NAME]) if meta["suite"] == refs["suite"] else None
        if meta["references_sha256"] != want:
            raise ValueError(f"{folder}: scored against suite {meta['suite']!r} / references {meta['references_sha256'][:12]}, "
                             f"not this suite's {refs['suite']!r} / {str(want)[:12]} for its tasks")
        if meta["entry"] != name:
            raise ValueError(f"{folder}: the folder is {name!r}, meta.json's entry {meta['entry']!r}")
        entries[name] = {"meta": meta, "tasks": _entry_scores(meta, results, refs, tasks, folder),
                         "curves": _curves(results)}
    board = {"suite": refs["suite"], "references_sha256": references_hash(refs), "reference_entries": REFERENCE_ENTRIES,
             "tasks": {t: {"track": tasks[t].track, "J0": refs["tasks"][t]["J0"], "J1": refs["tasks"][t]["J1"]}
                       for t in sorted(refs["tasks"])},
             "entries": {}}
    for name, e in entries.items():
        rows = {}
        for tid, row in e["tasks"].items():
            v = np.array(list(row["runs"].values()))[:, None]
            eps = np.concatenate([np.asarray(x) for x in row["episodes"].values()])
            cell = {"score": _ci(v, stats.aggregate_mean), "runs": row["runs"], "tail": stats.tail_mean(eps, 0.5),
                    "failure_rate": float(np.mean(np.asarray(list(row["J"].values())) >= tasks[tid].metric["failure_cap"]))}
            rname = REFERENCE_ENTRIES[tasks[tid].track]
            ref = entries.get(rname)
            cell["iqm"] = _ci(v, stats.aggregate_iqm)
            if ref is not None and tid in ref["tasks"] and name != rname:
                (jref,) = ref["tasks"][tid]["J"].values()
                cell["win_rate_vs_reference"] = float(np.mean([stats.paired_win_rate(j, jref) for j in row["J"].values()]))
                (sref,) = ref["tasks"][tid]["runs"].values()
                cell["probability_of_improvement_vs_reference"] = stats.probability_of_improvement(v, np.array([[sref]]))
            rows[tid] = cell
        tracks = {}
        for tr in TRACKS:
            ids = sorted(t for t in board["tasks"] if board["tasks"][t]["track"] == tr)
            if not ids:
                continue
            if any(t not in e["tasks"] for t in ids):
                tracks[tr] = None  # a missing task: no partial mean
                continue
            runs = sorted(set.intersection(*(set(e["tasks"][t]["runs"]) for t in ids)))
            mat = np.array([[e["tasks"][t]["runs"][r] for t in ids] for r in runs])
            agg = {k: _ci(mat, fn) for k, fn in stats.AGGREGATES.items()}
            agg["n_runs"] = len(runs)
            ref = entries.get(REFERENCE_ENTRIES[tr])
            if ref is not None and name != REFERENCE_ENTRIES[tr] and all(t in ref["tasks"] for t in ids):
                rmat = np.array([[list(ref["tasks"][t]["runs"].values())[0] for t in ids]])
                agg["probability_of_improvement_vs_reference"] = stats.probability_of_improvement(mat, rmat)
            tracks[tr] = agg
        learned = all(r["policy"].get("kind") in LEARNED_KINDS for r in e["meta"]["runs"].values())
        board["entries"][name] = {"description": e["meta"]["description"], "protocol": e["meta"]["protocol"],
                                  "runs": e["meta"]["runs"], "tasks": rows, "tracks": tracks, "curves": e["curves"],
                                  "learned": learned, "verified": None}
    return board


def _curves(results) -> dict:
    """``{task: {run: [(step_count, wall_s, mean J)]}}`` from the ``step_K`` entries."""
    out = {}
    for tid, entries in results[ENV_NAME].items():
        (_, runs), = entries.items()
        for run, data in runs.items():
            pts = sorted((int(v["step_count"]), v.get("wall_s"), float(np.mean(v["J"])))
                         for k, v in data.items() if k.startswith("step_") and "J" in v)
            if pts:
                out.setdefault(tid, {})[run] = pts
    return out


def _fmt(c) -> str:
    if c is None:
        return "—"
    v, lo, hi = c["value"] + 0.0, c.get("lo"), c.get("hi")
    v = 0.0 if abs(v) < 5e-4 else v  # no "-0.000"
    return f"{v:.3f}" if lo is None else f"{v:.3f} [{lo:.2f}, {hi:.2f}]"


def _claims(board: dict, track: str, tids: list) -> list[str]:
    """The claim per task: the learned entry with the highest IQM over runs, and whether it beats
    the reference (:data:`BEATS`: IQM above 1 and probability of improvement above 0.75)."""
    ents = board["entries"]
    lines = [f"Does learning beat `{board['reference_entries'][track]}`, per task? The learned entry with the highest "
             f"IQM over its runs (3 or more); it beats the reference when its IQM > {BEATS['iqm']:g} and its "
             f"probability of improvement > {BEATS['p_improvement']:g}.", "",
             "| task | learned entry | runs | IQM | P(impr.) | beats the reference |", "|---|---|---|---|---|---|"]
    for t in tids:
        cand = [(c["iqm"]["value"], n, c) for n, e in ents.items() if e.get("learned")
                for c in [e["tasks"].get(t)] if c is not None and len(c["runs"]) >= 3]
        if not cand:
            lines.append(f"| {t} | — | — | — | — | no learned entry with 3 runs |")
            continue
        _, n, c = max(cand, key=lambda x: x[0])
        p = c.get("probability_of_improvement_vs_reference")
        yes = c["iqm"]["value"] > BEATS["iqm"] and p is not None and p > BEATS["p_improvement"]
        lines.append(f"| {t} | {n} | {len(c['runs'])} | {_fmt(c['iqm'])} | {'—' if p is None else f'{p:.2f}'} | "
                     f"{'**yes**' if yes else 'no'} |")
    return lines + [""]


def to_markdown(board: dict) -> str:
    """``docs/leaderboard.md``: per-track aggregates and the tasks x entries table."""
    ents = board["entries"]
    order = sorted(ents, key=lambda n: -((ents[n]["tracks"].get("A") or {}).get("iqm", {}).get("value", -1e9)))
    lines = [f"# Leaderboard ({board['suite']})", "",
             "Generated by `python -m baselines.bench leaderboard` from `submissions/`; every score recomputed from the "
             "raw per-episode J with the frozen references (`baselines/bench/references.json`, sha256 "
             f"`{board['references_sha256'][:16]}`). Score s = ln(J0/J) / ln(J0/J1): 0 is zero torque, 1 the tuned "
             "controller. Rules, metric and how to submit: [benchmark.md](benchmark.md).", ""]
    for tr in ("A", "B"):
        tids = [t for t, v in board["tasks"].items() if v["track"] == tr]
        if not tids:
            continue
        lines += [f"## Track {tr}", "", "IQM, mean and optimality gap over runs (stratified bootstrap 95 % CI; "
                  "— where an entry misses a task or has one run); P(impr.): probability of improvement over the "
                  f"reference entry `{board['reference_entries'][tr]}`.", "",
                  "| entry | runs | protocol | verified | IQM | mean | median | optimality gap | P(impr.) |",
                  "|---|---|---|---|---|---|---|---|---|"]
        for n in order:
            e, a = ents[n], ents[n]["tracks"].get(tr)
            v = e["verified"]
            ver = "—" if v is None else (f"yes ({v['matched']}/{v['checked']}, {v['scope']})" if v["matched"] == v["checked"]
                                         else f"**no** ({v['matched']}/{v['checked']})")
            if a is None:
                lines.append(f"| {n} | {len(e['runs'])} | {e['protocol']} | {ver} | — | — | — | — | — |")
                continue
            p = a.get("probability_of_improvement_vs_reference")
            lines.append(f"| {n} | {a['n_runs']} | {e['protocol']} | {ver} | {_fmt(a['iqm'])} | {_fmt(a['mean'])} | "
                         f"{_fmt(a['median'])} | {_fmt(a['optimality_gap'])} | {'—' if p is None else f'{p:.2f}'} |")
        lines += ["", f"Per task: mean score over runs [95 % CI over runs]; win: paired per-episode win rate against "
                  f"`{board['reference_entries'][tr]}`; fail: share of failed episodes.", "",
                  "| task | J0 | J1 | " + " | ".join(order) + " |", "|---|---|---|" + "---|" * len(order)]
        for t in sorted(tids):
            cells = []
            for n in order:
                c = ents[n]["tasks"].get(t)
                if c is None:
                    cells.append("—")
                    continue
                extra = [f"win {c['win_rate_vs_reference']:.2f}"] if "win_rate_vs_reference" in c else []
                if c["failure_rate"] > 0:
                    extra.append(f"fail {c['failure_rate']:.2f}")
                cells.append(_fmt(c["score"]) + (f" ({', '.join(extra)})" if extra else ""))
            v = board["tasks"][t]
            lines.append(f"| {t} | {v['J0']:.4g} | {v['J1']:.4g} | " + " | ".join(cells) + " |")
        lines += [""] + _claims(board, tr, sorted(tids))
    lines += ["## Entries", "", "| entry | description | budget (per run) | information |", "|---|---|---|---|"]
    for n in order:
        e = ents[n]
        r0 = next(iter(e["runs"].values()))
        b, info = r0["budget"], r0["information"]
        steps = "—" if b.get("env_steps") is None else f"{b['env_steps']:,}"
        wall = "—" if b.get("wall_s") is None else f"{b['wall_s']:.0f} s"
        lines.append(f"| {n} | {e['description']} | {steps} transitions, {wall}, {b.get('tuning_trials')} tuning trials, "
                     f"track {b.get('budget_track')} | {info['observation']}; messages: {info['messages'] or 'none'} |")
    return "\n".join(lines) + "\n"


def plot(board: dict, out_dir: str) -> list[str]:
    """Performance profile (Track A) and sample-efficiency curves (nominal task); returns the PNG paths."""
    ents, paths = board["entries"], []
    ids = sorted(t for t, v in board["tasks"].items() if v["track"] == "A")
    taus = np.linspace(-0.25, 1.25, 121)
    fig = new_figure((6.0, 3.8))
    ax = fig.add_subplot()
    for n, e in ents.items():
        if e["tracks"].get("A") is None:
            continue
        mat = np.array([[e["tasks"][t]["runs"][r] for t in ids] for r in sorted(e["tasks"][ids[0]]["runs"])])
        ax.plot(taus, stats.performance_profile(mat, taus), label=n, lw=1.6)
    ax.axvline(1.0, color="0.5", ls=":", lw=1)
    ax.set_xlabel(r"score $\tau$ (0: zero torque, 1: tuned controller)")
    ax.set_ylabel(r"fraction of runs $\times$ tasks with score $> \tau$")
    ax.set_title("Track A performance profile")
    ax.legend(fontsize=8, loc="lower left", framealpha=0.9)
    fig.tight_layout()
    p = os.path.join(out_dir, "leaderboard_profile.png")
    save_figure(fig, p, dpi=110)
    paths.append(p)
    curves = {n: e["curves"].get("nominal-v1") for n, e in ents.items() if e["curves"].get("nominal-v1")}
    if curves:
        J0, J1 = board["tasks"]["nominal-v1"]["J0"], board["tasks"]["nominal-v1"]["J1"]
        fig = new_figure((9.0, 3.6))
        axs = fig.subplots(1, 2)
        for k, (n, runs) in enumerate(sorted(curves.items())):
            for j, (run, pts) in enumerate(sorted(runs.items())):
                a = np.array([(s, np.nan if w is None else w, jm) for s, w, jm in pts], float)
                sc = np.log(J0 / a[:, 2]) / np.log(J0 / J1)
                lab = n if j == 0 else None
                axs[0].plot(a[:, 0] / 1e6, sc, color=f"C{k}", lw=1.2, alpha=0.8, label=lab)
                axs[1].plot(a[:, 1] / 60.0, sc, color=f"C{k}", lw=1.2, alpha=0.8, label=lab)
        for ax, xl in zip(axs, ("robot transitions [millions]", "wall clock [min]")):
            ax.axhline(1.0, color="0.5", ls=":", lw=1)
            ax.set_xlabel(xl)
            ax.set_ylabel("nominal-v1 score (training-time evaluator)")
        axs[0].legend(fontsize=8, loc="lower right")
        fig.suptitle("Sample efficiency: the training run's own evaluations (2 episodes each, not the test seeds)",
                     fontsize=9)
        fig.tight_layout()
        p = os.path.join(out_dir, "leaderboard_curves.png")
        save_figure(fig, p, dpi=110)
        paths.append(p)
    return paths
