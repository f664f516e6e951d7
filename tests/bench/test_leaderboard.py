"""The leaderboard: the shipped submissions validate, every score is recomputed, a sample re-scores."""

import json
import os
import shutil

import numpy as np
import pytest

from baselines.bench import cli, leaderboard as lb
from baselines.bench.results import load_submission
from baselines.bench.scoring import load_references, references_hash
from baselines.bench.tasks import task_ids

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
SUBS = os.path.join(ROOT, "submissions")


@pytest.fixture(scope="module")
def board():
    return lb.build(SUBS, load_references())


def test_every_submission_validates_and_covers_the_frozen_tasks(board):
    assert {"zero", "random", "controller-auto", "controller-rl", "controller-paper", "classical-reference",
            "ppo-shared", "ppo-residual", "ppo-shared-2slot", "ppo-residual-2slot"} <= set(board["entries"])
    assert set(board["tasks"]) == set(task_ids())  # every shipped task has frozen references


def test_references_score_zero_and_one(board):
    for t in task_ids("A"):  # controller-auto is Track A's reference (Track B's are its add-ons)
        assert board["entries"]["controller-auto"]["tasks"][t]["score"]["value"] == pytest.approx(1.0, abs=1e-12)
        assert board["entries"]["zero"]["tasks"][t]["score"]["value"] == pytest.approx(0.0, abs=1e-12)
    a = board["entries"]["controller-auto"]["tracks"]["A"]
    assert a["iqm"]["value"] == pytest.approx(1.0) and a["optimality_gap"]["value"] == pytest.approx(0.0, abs=1e-12)
    for t in task_ids("B"):  # each Track-B task's reference: the controller with its add-on
        assert board["entries"]["classical-reference"]["tasks"][t]["score"]["value"] == pytest.approx(1.0, abs=1e-12)
        assert board["entries"]["zero"]["tasks"][t]["score"]["value"] == pytest.approx(0.0, abs=1e-12)
    assert board["entries"]["classical-reference"]["tracks"]["B"]["iqm"]["value"] == pytest.approx(1.0)


def test_models_trained_with_two_slots_cover_track_a(board):
    for name in ("ppo-shared-2slot", "ppo-residual-2slot"):
        e = board["entries"][name]
        # trained without object slots, they cannot see the corridor's obstacles: not scored there
        assert set(e["tasks"]) == set(task_ids()) - {"obstacle-corridor-v1"} and e["tracks"]["A"]["n_runs"] == 3


def test_a_missing_task_leaves_the_track_aggregate_empty(board, tmp_path):
    # the shipped one-slot models cannot act on switching-graph-v1: no Track-A mean for them
    e = board["entries"]["ppo-shared"]
    if "switching-graph-v1" not in e["tasks"]:
        assert e["tracks"]["A"] is None
    sub = tmp_path / "subs"
    shutil.copytree(os.path.join(SUBS, "controller-rl"), sub / "controller-rl")
    res = json.loads((sub / "controller-rl" / "results.json").read_text())
    del res["fftenv"]["nominal-v1"]
    (sub / "controller-rl" / "results.json").write_text(json.dumps(res))
    meta = json.loads((sub / "controller-rl" / "meta.json").read_text())
    meta["references_sha256"] = references_hash(load_references(), res["fftenv"])  # as scored without that task
    (sub / "controller-rl" / "meta.json").write_text(json.dumps(meta))
    b = lb.build(str(sub), load_references())
    assert b["entries"]["controller-rl"]["tracks"]["A"] is None
    assert "nominal-v1" not in b["entries"]["controller-rl"]["tasks"]


def test_a_tampered_score_is_refused(tmp_path):
    sub = tmp_path / "subs"
    shutil.copytree(os.path.join(SUBS, "controller-rl"), sub / "controller-rl")
    p = sub / "controller-rl" / "results.json"
    res = json.loads(p.read_text())
    res["fftenv"]["nominal-v1"]["controller-rl"]["seed_0"]["absolute_metrics"]["score"][0] += 0.1
    p.write_text(json.dumps(res))
    with pytest.raises(ValueError, match="scores are recomputed"):
        lb.build(str(sub), load_references())


def test_other_references_are_refused(tmp_path):
    sub = tmp_path / "subs"
    shutil.copytree(os.path.join(SUBS, "zero"), sub / "zero")
    p = sub / "zero" / "meta.json"
    meta = json.loads(p.read_text())
    meta["references_sha256"] = "0" * 64
    p.write_text(json.dumps(meta))
    with pytest.raises(ValueError, match="scored against suite"):
        lb.build(str(sub), load_references())


def test_validation_results_are_for_selection_not_the_leaderboard(tmp_path):
    """``run --split validation`` scores the validation seeds and says so; the leaderboard refuses it."""
    from baselines.bench.tasks import load_task

    out = tmp_path / "subs" / "zero-val"
    cli.main(["run", "--policy", "zero", "--tasks", "nominal-v1", "--entry", "zero-val", "--split", "validation",
              "--out", str(out)])
    meta, results = load_submission(str(out))
    assert meta["split"] == "validation"
    assert len(results["fftenv"]["nominal-v1"]["zero-val"]["seed_0"]["absolute_metrics"]["J"]) == \
        len(load_task("nominal-v1").seeds("validation"))
    with pytest.raises(ValueError, match="validation seeds"):
        lb.build(str(tmp_path / "subs"), load_references())


def test_the_published_leaderboard_is_the_submissions(board):
    with open(os.path.join(ROOT, "docs", "leaderboard.json")) as f:
        pub = json.load(f)
    assert pub["references_sha256"] == board["references_sha256"]
    assert set(pub["entries"]) == set(board["entries"])
    for name, e in board["entries"].items():
        for t, c in e["tasks"].items():
            assert pub["entries"][name]["tasks"][t]["score"]["value"] == pytest.approx(c["score"]["value"], rel=1e-12)


@pytest.mark.parametrize("entry, run", [("controller-auto", "seed_0"), ("ppo-shared", "seed_2"), ("benchmarl-mappo", "seed_1"),
                                        ("rllib-ppo", "seed_0")])
def test_shipped_entries_rescore(entry, run):
    res = cli.verify_entry(os.path.join(SUBS, entry), tasks=["nominal-v1"], runs=[run])
    assert res, f"{entry} {run} should be reproducible here"
    for key, (old, new, ok) in res.items():
        assert ok, f"{entry} {key}: submitted GM J {old}, re-scored {new}"


def test_marl_eval_layout():
    _, res = load_submission(os.path.join(SUBS, "ppo-shared"))
    runs = res["fftenv"]["nominal-v1"]["ppo-shared"]
    assert set(runs) >= {"seed_0", "seed_1", "seed_2", "seed_3", "seed_4"}
    am = runs["seed_0"]["absolute_metrics"]
    assert len(am["J"]) == 100 and np.isfinite(am["score"]).all()
    steps = [k for k in runs["seed_0"] if k.startswith("step_")]
    assert steps and all("step_count" in runs["seed_0"][k] for k in steps)


def test_the_claim_per_task_names_the_best_learned_entry_and_its_verdict():
    """IQM > 1 and P(impr.) > 0.75 over runs: "yes"; a classical entry or one with fewer than 3 runs is not a candidate."""
    def cell(runs, p):
        v = np.array(runs)[:, None]
        return {"iqm": lb._ci(v, lb.stats.aggregate_iqm), "runs": {f"seed_{k}": x for k, x in enumerate(runs)},
                "probability_of_improvement_vs_reference": p}

    board = {"reference_entries": {"B": "classical-reference"}, "entries": {
        "good": {"learned": True, "tasks": {"t1": cell([1.05, 1.1, 1.02, 1.2], 1.0), "t2": cell([0.9, 1.3, 1.01], 0.67)}},
        "two-runs": {"learned": True, "tasks": {"t2": cell([2.0, 2.0], 1.0)}},
        "classical": {"learned": False, "tasks": {"t3": cell([1.5, 1.5, 1.5], 1.0)}}}}
    rows = {ln.split(" | ")[0][2:]: ln for ln in lb._claims(board, "B", ["t1", "t2", "t3"]) if ln.startswith("| t")}
    assert "| good |" in rows["t1"] and rows["t1"].endswith("**yes** |")
    assert "| good |" in rows["t2"] and rows["t2"].endswith("| no |")  # IQM above 1, P(impr.) 0.67
    assert "no learned entry" in rows["t3"]


def test_a_submissions_protocol_is_one_of_three():
    import copy

    from baselines.bench.results import load_submission, validate_meta

    meta, _ = load_submission("submissions/ppo-residual-j-mix")
    assert meta["protocol"] == "multi-task"
    bad = copy.deepcopy(meta)
    bad["protocol"] = "mixed"
    with pytest.raises(ValueError, match=r"protocol must be one of \('robustness', 'per-task', 'multi-task'\)"):
        validate_meta(bad, "meta")
