"""``python -m baselines.bench``: list, run into a folder, one-line errors, frozen references."""

import json
import math
import subprocess
import sys

import pytest

from baselines.bench import cli


def test_list_prints_every_task(capsys):
    assert cli.main(["list"]) == 0
    out = capsys.readouterr().out
    assert "nominal-v1" in out and "team16-v1" in out and out.count("track A") == 9


def test_run_writes_results_and_meta(tmp_path, capsys):
    out = tmp_path / "sub"
    assert cli.main(["run", "--policy", "controller:rl", "--tasks", "nominal-v1", "--entry", "x", "--out", str(out)]) == 0
    meta = json.loads((out / "meta.json").read_text())
    res = json.loads((out / "results.json").read_text())
    assert meta["entry"] == "x" and meta["suite"] == "fftenv-bench-1" and len(meta["references_sha256"]) == 64
    run = meta["runs"]["seed_0"]
    assert run["budget"]["tuning_trials"] == 0 and run["information"]["messages"].startswith("in-neighbours")
    assert len(res["fftenv"]["nominal-v1"]["x"]["seed_0"]["absolute_metrics"]["J"]) == 100


def test_references_are_frozen(tmp_path, capsys):
    p = tmp_path / "refs.json"
    p.write_text(open(cli.REFERENCES_PATH).read())
    assert cli.main(["references", "--out", str(p)]) == 2
    assert "frozen" in capsys.readouterr().err
    assert cli.main(["references", "--tasks", "nominal-v1", "--out", str(p)]) == 2  # never re-measured
    assert "already has frozen references" in capsys.readouterr().err
    assert p.read_text() == open(cli.REFERENCES_PATH).read()


@pytest.mark.parametrize("args, msg", [
    (["run", "--policy", "zero", "--tasks", "nominal-v7", "--entry", "x", "--out", "OUT"], "unknown task 'nominal-v7'"),
    (["run", "--policy", "bogus", "--tasks", "A", "--entry", "x", "--out", "OUT"], "not a known spec"),
    (["run", "--policy", "zero", "--tasks", "A", "--entry", "../x", "--out", "OUT"], "--entry must be"),
])
def test_errors_are_one_line(tmp_path, args, msg):
    args = [str(tmp_path / "o") if a == "OUT" else a for a in args]
    p = subprocess.run([sys.executable, "-m", "baselines.bench", *args], capture_output=True, text=True, timeout=120)
    assert p.returncode == 2
    assert msg in p.stderr and len(p.stderr.strip().splitlines()) == 1


@pytest.mark.train
def test_train_runs_on_the_tasks_training_env_and_its_entry_counts_the_warm_start(tmp_path):
    """``train --task`` trains on ``env_kwargs("train")``, records the task; a warm-started run's entry
    budget adds the folder's and names the task."""
    pytest.importorskip("stable_baselines3")
    from baselines.bench.entries import default_budget
    from baselines.bench.scoring import load_references
    from baselines.bench.tasks import load_task

    small = ["--set", "n_formations=2", "--set", "algo_kwargs.n_steps=64", "--set", "algo_kwargs.batch_size=128",
             "--set", "algo_kwargs.n_epochs=1", "--set", "algo_kwargs.policy_kwargs.net_arch=[16, 16]",
             "--set", "curriculum=[]", "--set", "eval.freq=0", "--set", "eval.episodes=0", "--set", "checkpoint.freq=0"]
    src, dst = tmp_path / "src", tmp_path / "dst"
    assert cli.main(["train", "--task", "link-delay-v1", "--timesteps", "512", *small, "--out", str(src)]) == 0
    cfg = json.loads((src / "config.json").read_text())
    want = load_task("link-delay-v1").env_kwargs("train")
    assert cfg["task"] == "link-delay-v1" and cfg["scenario"] == want.pop("scenario")
    assert cfg["env_kwargs"] == want  # the task's env and its training-only overrides, nothing else
    assert cli.main(["train", "--task", "link-delay-v1", "--init", str(src), "--timesteps", "512", "--seed", "1", *small,
                     "--out", str(dst)]) == 0
    b = default_budget(str(dst), "test machine")
    assert b["env_steps"] == 512 + 512 and "link-delay-v1's training settings" in b["how"] and str(src) in b["how"]
    mix = tmp_path / "mix"  # --mix: the other task's training env beside, its formations from --mix-robots
    assert cli.main(["train", "--task", "nominal-v1", "--mix", "team16-v1", "--mix-robots", "40", "--mix-scale", "score",
                     "--timesteps", "512", *small, "--out", str(mix)]) == 0
    part = load_task("team16-v1").env_kwargs("train")
    (got,) = json.loads((mix / "config.json").read_text())["mixture"]
    r = load_references()["tasks"]
    slope = {t: r[t]["J1"] * math.log(r[t]["J0"] / r[t]["J1"]) for t in ("nominal-v1", "team16-v1")}
    assert got == {"scenario": part.pop("scenario"), "env_kwargs": part, "n_formations": 2, "task": "team16-v1",
                   "reward_scale": pytest.approx(slope["nominal-v1"] / slope["team16-v1"], rel=1e-12)}
    assert 3 < got["reward_scale"] < 5  # team16's J is about a fifth of nominal's: its score moves faster per metre
    assert "beside team16-v1's (a mixture, 2 tasks in every rollout)" in default_budget(str(mix), "here")["how"]


def test_run_adds_a_searchs_budget(tmp_path):
    """``run --search search.json``: the search's trials, transitions and wall time join each run's budget."""
    search = {"task": "nominal-v1", "space": [["algo_kwargs.learning_rate", "log", 3e-5, 1e-3]],
              "selection": "mean score on the 32 validation seeds", "best_sets": ["algo_kwargs.learning_rate=0.0003"],
              "budget": {"tuning_trials": 6, "env_steps": 600000, "wall_s": 120.0}}
    (tmp_path / "search.json").write_text(json.dumps(search))
    out = tmp_path / "sub"
    assert cli.main(["run", "--policy", "zero", "--tasks", "nominal-v1", "--entry", "z", "--search",
                     str(tmp_path / "search.json"), "--out", str(out)]) == 0
    b = json.loads((out / "meta.json").read_text())["runs"]["seed_0"]["budget"]
    assert b["tuning_trials"] == 6 and b["env_steps"] == 600000 and b["wall_s"] == 120.0
    assert "algo_kwargs.learning_rate=0.0003" in b["how"] and "6 Optuna trials" in b["how"]
