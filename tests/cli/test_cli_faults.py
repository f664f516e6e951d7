"""Faults in the default suite: no result lost, every CLI error one named line.

One tiny PPO run (module fixture, ~2 s) is copied into each test that needs a run folder. The CLIs
run as functions (``main(argv)``) with their output captured; a subprocess is used only where the
exit status and the exact stderr of a real process matter. The fault tier (kill -9, concurrent
processes) is tests/cli/test_fault_tier.py (``make test-faults``).
"""

from __future__ import annotations

import hashlib
import json
import os
import subprocess
import sys

import pytest

import fftenv

pytest.importorskip("stable_baselines3")

from baselines import cli  # noqa: E402
from baselines.eval import evaluate, metrics, tune  # noqa: E402
from baselines.rl import callbacks, policies, train, train_rllib  # noqa: E402
from baselines.studies import compare, sweep  # noqa: E402
from baselines.cli import RunLock, RunLockedError  # noqa: E402
from baselines.rl.policies import SB3Policy  # noqa: E402
from fftenv_helpers import TINY_TRAIN as TINY, TINY_TRAIN_ARGS as TINY_ARGS  # noqa: E402

pytestmark = [pytest.mark.train, pytest.mark.robustness]

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
#: a path no one can create a folder under (even root): its parent is a regular file
def _blocked(tmp_path):
    f = tmp_path / "a_file"
    f.write_text("x")
    return str(f / "out")


def _digest(folder):
    out = {}
    for root, _, files in os.walk(folder):
        for f in files:
            if f == ".lock":
                continue
            p = os.path.join(root, f)
            with open(p, "rb") as fh:
                out[os.path.relpath(p, folder)] = hashlib.sha256(fh.read()).hexdigest()
    return out


def _err_line(capsys):
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1, err  # one line, no traceback
    return err[0]


def _interrupt_line(capsys):
    """The one line of a Ctrl-C (the one-time numba compilation notices aside)."""
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if not ln.startswith("fftenv: compiling")]
    assert len(err) == 1, err
    return err[0]


# ------------------------------------------------------------------ 1. one run per folder, lock
def test_second_train_refuses_the_folder_resume_continues_overwrite_replaces(run, capsys):
    before = _digest(run)
    assert train.main(["--out", run, "--timesteps", "256"] + TINY_ARGS) == 2
    line = _err_line(capsys)
    assert "already holds a run" in line and run in line and "--resume" in line and "--overwrite" in line
    assert _digest(run) == before  # nothing replaced, nothing mixed
    with pytest.raises(train.RunFolderError):
        train.train(out=run, timesteps=256, overrides=TINY, progress=False, verbose=0)
    assert train.main(["--out", run, "--resume", "--overwrite"]) == 2
    assert "exclude each other" in _err_line(capsys)
    # --overwrite: a fresh run (its curve starts again at 0, the old checkpoints are gone)
    old_ck = set(os.listdir(os.path.join(run, "checkpoints")))
    assert train.main(["--out", run, "--timesteps", "128", "--overwrite"] + TINY_ARGS) == 0
    out = capsys.readouterr().out
    assert "--overwrite: removed" in out
    assert json.load(open(os.path.join(run, "checkpoints", "latest.json")))["timesteps"] == 128
    assert not (old_ck - {"latest.json"}) & set(os.listdir(os.path.join(run, "checkpoints"))) - {
        "model_128_steps.zip", "vecnormalize_128_steps.pkl", "vecnormalize_128_steps.json"}


def test_lock_keeps_a_second_process_out_and_a_stale_lock_is_taken_over(run, capsys):
    with RunLock(run):  # a run in progress (another open file description: flock conflicts)
        with pytest.raises(RunLockedError, match="in progress"):
            train.train(out=run, resume=True, progress=False, verbose=0)
        assert train.main(["--out", run, "--resume"]) == 2
        line = _err_line(capsys)
        assert "in progress" in line and f"pid={os.getpid()}" in line
    assert open(os.path.join(run, ".lock")).read() == ""  # released: emptied
    # a lock file left by a killed process (its pid written, the flock gone with it)
    with open(os.path.join(run, ".lock"), "w") as fh:
        fh.write("pid=4194303 host=elsewhere\n")
    assert train.main(["--out", run, "--resume", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "took over the lock left by process 4194303" in out


# ------------------------------------------------------------------ 3. resume cases, side files, wall time
def test_resume_of_a_finished_run_or_past_timesteps_says_so_and_exits_0(run, capsys):
    before = _digest(run)
    assert train.main(["--out", run, "--resume"]) == 0
    assert "nothing to do" in capsys.readouterr().out
    assert train.main(["--out", run, "--resume", "--timesteps", "100"]) == 0
    out = capsys.readouterr().out
    assert "nothing to do" in out and "--timesteps 100" in out and "256" in out
    res = train.train(out=run, resume=True, timesteps=128, progress=False, verbose=0)
    assert res["status"] == "nothing to do" and res["timesteps"] == 256
    assert _digest(run) == before


@pytest.mark.parametrize("name, garbage", [("config.json", '{"algo": "ppo", '), ("evaluations.json", "[{]"),
                                           ("timing.json", "\x00\x01"), ("evaluations.json", '{"a": 1}')])
def test_corrupt_side_files_are_named(run, capsys, name, garbage):
    path = os.path.join(run, name)
    with open(path, "w") as fh:
        fh.write(garbage)
    if name == "timing.json":  # read when the checkpoint has no wall time (older runs) or nothing is left to do
        argv = ["--out", run, "--resume"]
    else:
        argv = ["--out", run, "--resume", "--timesteps", "384", "--no-progress"]
    before = _digest(run)
    assert train.main(argv) == 2
    line = _err_line(capsys)
    assert path in line and "corrupt" in line
    assert _digest(run) == before


def test_compare_names_a_corrupt_model_folder_file(run, tmp_path, capsys):
    for name, garbage in (("evaluations.csv", "timesteps,return\n0,x\n"), ("evaluations.json", "{not json"),
                          ("config.json", "[1, 2")):
        with open(os.path.join(run, name), "w") as fh:
            fh.write(garbage)
        rc = compare.main(["--models", run, "--out", str(tmp_path / "c"), "--settings", "rl_rate", "--episodes", "1",
                           "--horizon", "0.1", "--no-progress"] + ([] if name.endswith(".csv") else ["--no-plots"]))
        assert rc == 2
        line = _err_line(capsys)
        assert os.path.join(run, name) in line and "corrupt" in line


def test_wall_time_accumulates_over_resumes_and_kills(run):
    latest_p = os.path.join(run, "checkpoints", "latest.json")
    latest = json.load(open(latest_p))
    assert latest["wall_s"] > 0  # stored with every checkpoint
    # as after a kill -9: timing.json is stale, the checkpoint holds the wall time so far
    latest["wall_s"] = 1000.0
    with open(latest_p, "w") as fh:
        json.dump(latest, fh)
    os.remove(os.path.join(run, "timing.json"))
    res = train.train(out=run, resume=True, timesteps=384, progress=False, verbose=0)
    assert res["timing"]["wall_total_s"] > 1000.0
    assert json.load(open(latest_p))["wall_s"] > 1000.0
    # an older checkpoint without wall time: timing.json's total carries over
    latest = json.load(open(latest_p))
    del latest["wall_s"]
    with open(latest_p, "w") as fh:
        json.dump(latest, fh)
    prev = json.load(open(os.path.join(run, "timing.json")))["wall_total_s"]
    res = train.train(out=run, resume=True, timesteps=512, progress=False, verbose=0)
    assert res["timing"]["wall_total_s"] > prev


def test_train_announces_rounding_duration_and_where_it_wrote(tmp_path, capsys):
    out = str(tmp_path / "r")
    assert train.main(["--out", out, "--timesteps", "100"] + TINY_ARGS) == 0
    text = capsys.readouterr().out
    assert "--timesteps 100 rounds up to 128" in text and "expected duration" in text
    assert f"wrote {os.path.join(out, 'model.zip')}" in text
    # a bad env or hyper-parameter leaves no half-made run behind: the corrected command works
    bad = str(tmp_path / "bad")
    assert train.main(["--out", bad, "--set", "env_kwargs.n_robots=four"] + TINY_ARGS) == 2
    assert "n_robots" in _err_line(capsys)
    assert not os.path.exists(os.path.join(bad, "config.json"))


# ------------------------------------------------------------------ 2. output checked first, parts kept
def _forbid(*_, **__):
    raise AssertionError("work started before --out was checked")


@pytest.mark.parametrize("tool", ["evaluate", "compare", "sweep", "train", "train_rllib"])
def test_unwritable_out_fails_before_any_work(tool, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(metrics, "evaluate_policy", _forbid)
    monkeypatch.setattr(train, "Trainer", _forbid)
    bad = _blocked(tmp_path)
    mains = {"evaluate": evaluate.main, "compare": compare.main, "sweep": sweep.main, "train": train.main,
             "train_rllib": train_rllib.main}
    assert mains[tool](["--out", bad]) == 2
    line = _err_line(capsys)
    assert "--out" in line and bad in line and "cannot write" in line
    a_file = os.path.dirname(bad)  # --out naming a regular file (was a raw FileExistsError)
    assert mains[tool](["--out", a_file]) == 2
    line = _err_line(capsys)
    assert f"--out {a_file}: exists and is not a folder" in line


def _crash_on(n_calls, real):
    calls = {"n": 0}

    def wrapped(*a, **k):
        calls["n"] += 1
        if calls["n"] == n_calls:
            raise KeyboardInterrupt  # a crash / Ctrl-C in the middle of the work
        return real(*a, **k)

    return wrapped, calls


def test_evaluate_keeps_finished_policies_and_a_rerun_skips_them(tmp_path, monkeypatch, capsys):
    out = str(tmp_path / "e")
    argv = ["--gains", "rl", "--horizon", "0.1", "--no-figures", "--no-progress", "--out", out]
    wrapped, calls = _crash_on(2, metrics.evaluate_policy)
    monkeypatch.setattr(metrics, "evaluate_policy", wrapped)
    assert evaluate.main(argv) == 130  # Ctrl-C: one line, what was kept and the command that continues
    line = _interrupt_line(capsys)
    assert line.startswith("python -m baselines.evaluate: interrupted: the finished parts are kept in")
    assert line.endswith("python -m baselines.evaluate " + " ".join(argv))
    assert os.listdir(os.path.join(out, "parts")) == ["evaluate_fftESO.npz"]  # the finished policy survived
    wrapped, calls = _crash_on(0, metrics.evaluate_policy)
    monkeypatch.setattr(metrics, "evaluate_policy", wrapped)
    assert evaluate.main(argv) == 0
    assert calls["n"] == 2  # fftESO reused; ftESO, lESO run
    assert "reused the finished part" in capsys.readouterr().err
    first = json.load(open(os.path.join(out, "metrics.json")))
    assert {"fftESO", "ftESO", "lESO"} <= set(first)
    assert not os.path.exists(os.path.join(out, "parts"))  # the complete result is written: parts removed
    assert evaluate.main(argv + ["--fresh"]) == 0 and calls["n"] == 5
    again = json.load(open(os.path.join(out, "metrics.json")))
    assert again["fftESO"] == first["fftESO"]  # the reused part gave the same result as a fresh run


def test_compare_keeps_finished_parts_and_a_rerun_skips_them(tmp_path, monkeypatch):
    out = str(tmp_path / "c")
    kw = dict(out=out, settings=["rl_rate", "plant_rl_rate"], episodes=1, horizon=0.1, plot=False, progress=False,
              verbose=False)
    wrapped, calls = _crash_on(4, metrics.evaluate_policy)
    monkeypatch.setattr(metrics, "evaluate_policy", wrapped)
    with pytest.raises(KeyboardInterrupt):
        compare.compare(**kw)
    assert len(os.listdir(os.path.join(out, "parts"))) == 3
    wrapped, calls = _crash_on(0, metrics.evaluate_policy)
    monkeypatch.setattr(metrics, "evaluate_policy", wrapped)
    res = compare.compare(**kw)
    assert calls["n"] == 3 and len(res["settings"]["plant_rl_rate"]["policies"]) == 3
    assert json.load(open(os.path.join(out, "comparison.json")))["settings"].keys() == {"rl_rate", "plant_rl_rate"}


def test_sweep_keeps_finished_levels_and_a_rerun_skips_them(tmp_path, monkeypatch, capsys):
    out = str(tmp_path / "s")
    argv = ["--out", out, "--axes", "dropout", "--levels", "0,0.3,0.6", "--seeds", "1", "--horizon", "0.1",
            "--no-plot"]
    wrapped, calls = _crash_on(3, metrics.evaluate_policy)
    monkeypatch.setattr(metrics, "evaluate_policy", wrapped)
    assert sweep.main(argv) == 130
    line = _interrupt_line(capsys)
    assert "interrupted: the finished parts are kept in" in line and line.endswith("baselines.sweep " + " ".join(argv))
    assert len(os.listdir(os.path.join(out, "parts"))) == 2
    wrapped, calls = _crash_on(0, metrics.evaluate_policy)
    monkeypatch.setattr(metrics, "evaluate_policy", wrapped)
    assert sweep.main(argv) == 0 and calls["n"] == 1
    rows = json.load(open(os.path.join(out, "sweep.json")))["axes"]["dropout"]["policies"]["baseline_fftESO"]
    assert [r["level"] for r in rows] == [0.0, 0.3, 0.6]


def _interrupt(*_, **__):
    raise KeyboardInterrupt


@pytest.mark.parametrize("tool", ["compare", "seeds", "tune", "evaluate_fresh"])
def test_ctrl_c_is_one_line_with_what_was_kept_and_the_command(tool, run, tmp_path, monkeypatch, capsys):
    from baselines.studies import seeds

    monkeypatch.setattr(metrics, "evaluate_policy", _interrupt)
    monkeypatch.setattr(seeds, "evaluate_policy", _interrupt)
    monkeypatch.setattr(tune, "run_study", _interrupt)
    out = str(tmp_path / "o")
    argv, main, kept = {
        "compare": (["--settings", "rl_rate", "--episodes", "1", "--no-plots", "--out", out], compare.main,
                    "the finished parts are kept in"),
        "seeds": (["--runs", run, "--episodes", "1", "--out", out], None, "nothing was kept"),
        "tune": (["--trials", "1", "--out", out], tune.main, "nothing was kept"),
        "evaluate_fresh": (["--horizon", "0.1", "--fresh", "--no-progress", "--out", out], evaluate.main,
                           "nothing was kept (--fresh writes no parts)"),
    }[tool]
    main = main or seeds.main
    assert main(argv) == 130
    line = _interrupt_line(capsys)
    name = tool.partition("_")[0]
    assert line.startswith(f"python -m baselines.{name}: interrupted: {kept}")
    assert line.endswith(f"python -m baselines.{name} " + " ".join(argv))


def test_ctrl_c_in_train_checkpoints_where_it_stopped_and_resume_continues(tmp_path, monkeypatch, capsys):
    out = str(tmp_path / "r")
    real = callbacks.Checkpoint._on_step

    def on_step(self):
        if self.num_timesteps >= 192:
            raise KeyboardInterrupt
        return real(self)

    monkeypatch.setattr(callbacks.Checkpoint, "_on_step", on_step)
    assert train.main(["--out", out, "--timesteps", "512"] + TINY_ARGS) == 130
    line = _interrupt_line(capsys)
    latest = json.load(open(os.path.join(out, "checkpoints", "latest.json")))
    assert latest["timesteps"] == 192  # not the periodic checkpoint at 128
    assert line == (f"python -m baselines.train: interrupted: checkpoint at 192 timesteps saved in "
                    f"{os.path.join(out, 'checkpoints')}; continue: python -m baselines.train --resume --out {out}")
    monkeypatch.setattr(callbacks.Checkpoint, "_on_step", real)
    res = train.train(out=out, resume=True, progress=False, verbose=0)
    t = res["timing"]  # from 192 on, in whole rollouts of 128 timesteps
    assert t["timesteps"] == 192 + 3 * 128 and t["timesteps_this_run"] == 3 * 128


def test_result_parts_recompute_a_torn_or_foreign_part(tmp_path):
    parts = cli.ResultParts(str(tmp_path))
    parts.put("a", {"k": 1}, [1, 2])
    assert parts.get("a", {"k": 1}) == [1, 2] and parts.get("a", {"k": 2}) is None
    with open(os.path.join(parts.dir, "a.npz"), "wb") as fh:
        fh.write(b"\x80\x04garbage")
    assert parts.get("a", {"k": 1}) is None


# ------------------------------------------------------------------ 4. one-line errors
BAD_INPUTS = [
    ("evaluate", ["--env-kwargs", "{bad"], "--env-kwargs"),
    ("evaluate", ["--env-kwargs", "[1, 2]"], "--env-kwargs"),
    ("evaluate", ["--env-kwargs", '{"n_robots": "four"}'], "n_robots"),
    ("evaluate", ["--env-kwargs", '{"sensing": {"delay": 1e400}}'], "sensing.delay"),
    ("evaluate", ["--policy", "no_such_module_xyz:make"], "no_such_module_xyz"),
    ("evaluate", ["--policy", "baselines.control.controller"], "--policy"),
    ("evaluate", ["--policy", "baselines.control.controller:nope"], "nope"),
    ("evaluate", ["--seeds", "0"], "--seeds"),
    ("evaluate", ["--horizon", "-1"], "--horizon"),
    ("evaluate", ["--tau-max", "a,b"], "--tau-max"),
    ("evaluate", ["--gains", "fast"], "fast"),
    ("evaluate", ["--observers", "kalman"], "kalman"),
    ("evaluate", ["--scenario", "missing.yaml"], "missing.yaml"),
    ("evaluate", ["--sweep-control-dt", "0.01,x"], "--sweep-control-dt"),
    ("compare", ["--episodes", "0"], "--episodes"),
    ("compare", ["--observers", "kalman"], "kalman"),
    ("compare", ["--models", "/nonexistent/run"], "/nonexistent/run"),
    ("compare", ["--horizon", "0"], "--horizon"),
    ("compare", ["--scenario", "nope"], "nope"),
    ("sweep", ["--axes", "wind"], "wind"),
    ("sweep", ["--axes", "dropout", "--levels", "a"], "--levels"),
    ("sweep", ["--levels", "0.1"], "--levels"),
    ("sweep", ["--seeds", "0"], "--seeds"),
    ("sweep", ["--observer", "kalman"], "kalman"),
    ("sweep", ["--models", "/nonexistent/run"], "/nonexistent/run"),
    ("train", ["--timesteps", "0"], "--timesteps"),
    ("train", ["--config", "/nonexistent/c.yaml"], "/nonexistent/c.yaml"),
    ("train", ["--set", "no_equals"], "--set"),
    ("train", ["--n-formations", "0"], "--n-formations"),
    ("train", ["--resume"], "config.json"),
    ("train_rllib", ["--env-kwargs", "{"], "--env-kwargs"),
    ("train_rllib", ["--iterations", "0"], "--iterations"),
    ("train_rllib", ["--env-kwargs", '{"comm": {"dropout": "x"}}'], "comm.dropout"),
    ("tune", ["--seeds", "a-b"], "--seeds"),
    ("tune", ["--heldout-seeds", ""], "--heldout-seeds"),
    ("tune", ["--trials", "0"], "--trials"),
    ("tune", ["--init-pose-noise", "x"], "--init-pose-noise"),
    ("tune", ["--env-kwargs", "{"], "--env-kwargs"),
]


@pytest.mark.parametrize("tool, args, named", BAD_INPUTS, ids=[f"{t}-{' '.join(a)}" for t, a, _ in BAD_INPUTS])
def test_bad_input_is_one_named_line_with_status_2(tool, args, named, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(metrics, "evaluate_policy", _forbid)
    mod = {"evaluate": evaluate, "compare": compare, "sweep": sweep, "train": train, "train_rllib": train_rllib,
           "tune": tune}[tool]
    rc = mod.main(["--out", str(tmp_path / "o")] + args)
    assert rc == 2
    line = _err_line(capsys)
    assert line.startswith(f"python -m baselines.{tool}: error: ") and named in line


def test_a_model_that_does_not_fit_is_named_before_any_baseline_runs(run, tmp_path, monkeypatch, capsys):
    """A parameter-shared policy acts per robot: a 16-robot team with the same neighbour slots fits
    (the transfer setting); two slots per robot (``switching``) do not, named before any run."""
    monkeypatch.setattr(metrics, "evaluate_policy", _forbid)
    rc = compare.main(["--models", run, "--scenario", "switching", "--settings", "rl_rate", "--out",
                       str(tmp_path / "c"), "--episodes", "1"])
    assert rc == 2
    line = _err_line(capsys)
    assert run in line and "neighbour_slots=1" in line and "neighbour_slots=2" in line
    rc = sweep.main(["--models", run, "--scenario", "switching", "--axes", "noise", "--levels", "0", "--out",
                     str(tmp_path / "s")])
    assert rc == 2 and "neighbour_slots=2" in _err_line(capsys)
    with pytest.raises(ValueError, match=r"trained with neighbour_slots=1.*the env has neighbour_slots=2"):
        SB3Policy(run, env=fftenv.parallel_env(scenario="switching"))
    policy = SB3Policy(run, env=fftenv.parallel_env(scenario="large_team"))  # shared: 16 robots fit
    assert policy.N == 16


def test_a_central_model_must_match_the_team_size(tmp_path):
    from fftenv.config import make_config

    with pytest.raises(ValueError, match=r"model m does not fit the env: trained with n_robots=4.*n_robots=16"):
        policies.check_model_fits("m", make_config("paper"), make_config("large_team"), "central")
    policies.check_model_fits("m", make_config("paper"), make_config("large_team"), "shared")


def test_real_processes_print_one_line_and_debug_shows_the_traceback(tmp_path):
    env = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
    cmd = [sys.executable, "-m", "baselines.evaluate", "--out", str(tmp_path), "--env-kwargs", "{oops"]
    p = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 2 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1].startswith("python -m baselines.evaluate: error: --env-kwargs")
    assert len([ln for ln in p.stderr.splitlines() if ln.strip()]) == 1
    p = subprocess.run(cmd + ["--debug"], capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 2 and "Traceback" in p.stderr
    # argparse's own errors are one line too
    p = subprocess.run([sys.executable, "-m", "baselines.sweep", "--out", str(tmp_path), "--seeds", "x"],
                       capture_output=True, text=True, env=env, timeout=120)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1 and "--seeds" in p.stderr


def test_train_rllib_without_ray_points_to_its_own_venv(tmp_path, monkeypatch, capsys):
    monkeypatch.setitem(sys.modules, "ray", None)  # as in the main venv: ray not installed
    assert train_rllib.main(["--out", str(tmp_path / "r")]) == 2
    line = _err_line(capsys)
    assert "make rllib-deps" in line and ".venv-rllib" in line and "pip install" not in line


# ------------------------------------------------------------------ 9. help text and usage
@pytest.mark.parametrize("mod", [train, evaluate, compare, sweep, train_rllib], ids=lambda m: m.__name__)
def test_every_option_has_help_with_its_default_and_the_usage_is_python_m(mod):
    p = mod.build_parser()
    name = mod.__name__.rpartition(".")[2]
    assert p.prog == f"python -m baselines.{name}"
    assert p.format_usage().startswith(f"usage: python -m baselines.{name}")
    fmt = p._get_formatter()
    for action in p._actions:
        if action.dest == "help":
            continue
        assert action.help, f"{name} {action.option_strings} has no help"
        shown = fmt._get_help_string(action)
        assert action.required or "default" in shown.lower(), f"{name} {action.option_strings}: no default shown"


def test_a_kill_between_the_final_checkpoint_and_the_final_files_loses_nothing(run, capsys):
    """Found by the fault tier: killed after its last checkpoint, before model.zip/timing.json."""
    latest = json.load(open(os.path.join(run, "checkpoints", "latest.json")))
    for f in ("model.zip", "vecnormalize.pkl", "timing.json"):
        os.remove(os.path.join(run, f))
    assert train.main(["--out", run, "--resume"]) == 0
    assert "written from it" in capsys.readouterr().out
    timing = json.load(open(os.path.join(run, "timing.json")))
    assert timing["timesteps"] == latest["timesteps"] and timing["wall_total_s"] == latest["wall_s"]
    SB3Policy(run)  # the final model and statistics are the checkpoint's
    # a kill -9 can leave the temp file of an interrupted atomic write: a resume removes it
    torn = os.path.join(run, "checkpoints", "latest.json.tmp4194303")
    with open(torn, "w") as fh:
        fh.write('{"timesteps": 99')
    assert train.main(["--out", run, "--resume"]) == 0 and not os.path.exists(torn)


def test_a_part_survives_a_concurrent_cleanup(tmp_path, monkeypatch):
    """Another run's discard may remove the empty parts/ folder between put's folder check and its
    temp file: the part is written all the same."""
    from baselines import cli

    parts = cli.ResultParts(str(tmp_path))
    real = cli.atomic_write_bytes
    calls = []

    def racing(path, data):
        calls.append(path)
        if len(calls) == 1:  # the other run's discard wins the race once
            os.rmdir(os.path.dirname(path))
        return real(path, data)

    monkeypatch.setattr(cli, "atomic_write_bytes", racing)
    parts.put("p", {"k": 1}, {"x": 1.0})
    assert len(calls) == 2 and parts.get("p", {"k": 1}) == {"x": 1.0}
