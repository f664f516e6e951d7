"""The fault tier (opt-in: ``make test-faults`` = ``pytest -m faults``; also ``-m slow``).

Real processes under real faults: ``kill -9`` of training at random points and resume, two
trainings started together on one folder, unwritable and read-only ``--out`` for every CLI,
corrupt side files of a run, concurrent evaluations into one ``--out``. Every test checks that no
finished result is lost (the counts are in tests/README.md).

Read-only folders: the tests run as root, for whom ``chmod`` does not block writes; the read-only
case uses ``chattr +i`` (immutable; skipped where the file system refuses it), the unwritable
cases a path under a regular file and a path in ``/proc``.
"""

from __future__ import annotations

import glob
import hashlib
import json
import os
import shutil
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from baselines.rl import train  # noqa: E402
from baselines.studies import compare  # noqa: E402
from baselines.rl.policies import SB3Policy  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.faults, pytest.mark.train]

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ENV = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
TINY = ["env_kwargs.control_dt=0.02", "env_kwargs.physics_dt=0.01", "env_kwargs.max_cycles=20",
        "algo_kwargs.n_steps=16", "algo_kwargs.batch_size=64", "algo_kwargs.n_epochs=1",
        "algo_kwargs.policy_kwargs.net_arch=[8]"]
SETS = [a for kv in TINY for a in ("--set", kv)]


def _train_cmd(out, *extra):
    return [sys.executable, "-m", "baselines.train", "--out", out, "--n-formations", "2", "--eval-freq", "512",
            "--eval-episodes", "1", "--checkpoint-freq", "256", "--no-progress", *SETS, *extra]


def _digest(folder):
    out = {}
    for root, _, files in os.walk(folder):
        for f in files:
            if f != ".lock":
                with open(os.path.join(root, f), "rb") as fh:
                    out[os.path.relpath(os.path.join(root, f), folder)] = hashlib.sha256(fh.read()).hexdigest()
    return out


def _wait_for(pred, timeout=120.0):
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        if pred():
            return True
        time.sleep(0.05)
    return False


def _latest(out):
    try:
        with open(os.path.join(out, "checkpoints", "latest.json")) as fh:
            return json.load(fh)
    except (OSError, ValueError):
        return None


# ------------------------------------------------------------------ kill -9 and resume
def test_kill_9_at_random_points_then_resume(tmp_path):
    out = str(tmp_path / "run")
    rng = np.random.default_rng(15)
    total, kills, saved, after_kill, held = 16384, 0, [], [], []  # long enough that kills land mid-run
    cmd = _train_cmd(out, "--timesteps", str(total))
    for k in range(4):
        before = _latest(out)
        p = subprocess.Popen(cmd + (["--resume"] if k else []), env=ENV, stdout=subprocess.PIPE,
                             stderr=subprocess.PIPE, text=True)
        # a random point after the run has saved something new (or still starting up, for k = 0)
        done0 = before["timesteps"] if before else -1
        _wait_for(lambda: (_latest(out) or {"timesteps": -1})["timesteps"] > done0 or p.poll() is not None)
        time.sleep(float(rng.uniform(0.0, 1.5)))
        if p.poll() is not None:
            after_kill.append(p.communicate()[0]) if k else None
            break
        os.kill(p.pid, signal.SIGKILL)
        stdout = p.communicate()[0]
        if k:
            after_kill.append(stdout)
        kills += 1
        held.append(bool(open(os.path.join(out, ".lock")).read().strip()))  # killed while holding the lock
        latest = _latest(out)
        assert latest is not None, "the manifest of a checkpoint was lost"
        saved.append(latest)
        # what the manifest points to is whole: it loads
        SB3Policy(out, model_path=os.path.join(out, "checkpoints", latest["model"]),
                  vecnormalize_path=os.path.join(out, "checkpoints", latest["vecnormalize_json"]))
    assert kills >= 1
    print(f"[fault tier] {kills} kill -9 at steps {[s['timesteps'] for s in saved]}")
    p = subprocess.run(cmd + ["--resume"], env=ENV, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    if kills == len(after_kill) + 1:  # the last kill's successor is this process
        after_kill.append(p.stdout)
    # every process started after a kill -9 that left its lock took it over and said so
    assert len(after_kill) == kills and any(held)
    assert all(("took over the lock left by process" in o) == h for o, h in zip(after_kill, held)), after_kill
    timing = json.load(open(os.path.join(out, "timing.json")))
    assert timing["timesteps"] >= total
    # wall time: at least what the checkpoints had recorded before the last kill
    assert timing["wall_total_s"] >= max(s["wall_s"] for s in saved)
    rows = json.load(open(os.path.join(out, "evaluations.json")))
    steps = [r["timesteps"] for r in rows]
    assert steps == sorted(set(steps)) and steps[0] == 0 and steps[-1] >= total
    # nothing left half-written, every checkpoint of the manifest history is monotone
    assert not glob.glob(os.path.join(out, "**", "*.tmp*"), recursive=True)
    assert [s["timesteps"] for s in saved] == sorted(s["timesteps"] for s in saved)
    SB3Policy(out)  # the final model loads


# ------------------------------------------------------------------ Ctrl-C
def _sigint_after(cmd, ready, timeout=120.0):
    """Start ``cmd``, send SIGINT once ``ready()``; returns (returncode, stdout, stderr lines
    without the one-time compilation notices)."""
    p = subprocess.Popen(cmd, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert _wait_for(lambda: ready() or p.poll() is not None, timeout)
    assert p.poll() is None, p.communicate()
    p.send_signal(signal.SIGINT)
    out, err = p.communicate(timeout=120)
    return p.returncode, out, [ln for ln in err.strip().splitlines() if not ln.startswith("fftenv: compiling")]


def test_sigint_of_train_saves_a_checkpoint_and_resume_continues_from_it(tmp_path):
    out = str(tmp_path / "run")
    rc, _, err = _sigint_after(_train_cmd(out, "--timesteps", "1000000"),
                               lambda: (_latest(out) or {"timesteps": 0})["timesteps"] >= 512)
    latest = _latest(out)
    assert rc == 130 and len(err) == 1, err
    assert err[0] == (f"python -m baselines.train: interrupted: checkpoint at {latest['timesteps']} timesteps saved in "
                      f"{os.path.join(out, 'checkpoints')}; continue: python -m baselines.train --resume --out {out}")
    p = subprocess.run(_train_cmd(out, "--resume", "--timesteps", str(latest["timesteps"] + 1)), env=ENV,
                       capture_output=True, text=True, timeout=600)
    assert p.returncode == 0 and f"timesteps from {latest['timesteps']} ->" in p.stdout, p.stdout + p.stderr


def test_sigint_of_evaluate_keeps_the_finished_parts_and_names_the_command(tmp_path):
    out = str(tmp_path / "e")
    args = ["--horizon", "20", "--no-figures", "--no-progress", "--out", out]
    rc, _, err = _sigint_after([sys.executable, "-m", "baselines.evaluate", *args],
                               lambda: os.path.exists(os.path.join(out, "parts", "evaluate_fftESO.npz")))
    assert rc == 130 and len(err) == 1, err
    assert err[0] == (f"python -m baselines.evaluate: interrupted: the finished parts are kept in "
                      f"{os.path.join(out, 'parts')}; continue (they are skipped): python -m baselines.evaluate "
                      + " ".join(args))


# ------------------------------------------------------------------ two trainings on one folder
def test_two_trainings_started_together_on_one_folder(tmp_path):
    out = str(tmp_path / "run")
    ps = [subprocess.Popen(_train_cmd(out, "--timesteps", "512", "--seed", str(s)), env=ENV, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True) for s in (1, 2)]
    res = [p.communicate(timeout=600) + (p.returncode,) for p in ps]
    codes = sorted(r[2] for r in res)
    assert codes == [0, 2], res
    winner = next(s for s, r in zip((1, 2), res) if r[2] == 0)
    loser_err = next(r[1] for r in res if r[2] == 2).strip().splitlines()
    assert len(loser_err) == 1 and ("in progress" in loser_err[0] or "already holds a run" in loser_err[0])
    assert json.load(open(os.path.join(out, "config.json")))["seed"] == winner
    assert len(os.listdir(os.path.join(out, "tb"))) == 1  # no mixed TensorBoard runs
    SB3Policy(out)
    # a second training after the first finished is refused, and the run is unchanged
    before = _digest(out)
    p = subprocess.run(_train_cmd(out, "--timesteps", "512"), env=ENV, capture_output=True, text=True, timeout=300)
    assert p.returncode == 2 and "already holds a run" in p.stderr and _digest(out) == before


# ------------------------------------------------------------------ unwritable and read-only --out
@pytest.fixture
def read_only_dir(tmp_path):
    d = tmp_path / "immutable"
    d.mkdir()
    if shutil.which("chattr") is None or subprocess.run(["chattr", "+i", str(d)], capture_output=True).returncode:
        pytest.skip("chattr +i not available here (as root, chmod does not make a folder read-only)")
    yield str(d)
    subprocess.run(["chattr", "-i", str(d)], check=True)


CLIS = {
    "evaluate": ["--gains", "rl", "--horizon", "0.1"],
    "compare": ["--settings", "rl_rate", "--episodes", "1", "--horizon", "0.1"],
    "sweep": ["--axes", "dropout", "--levels", "0", "--seeds", "1", "--horizon", "0.1"],
    "train": ["--timesteps", "128", *SETS],
    "train_rllib": ["--iterations", "1"],
}


@pytest.mark.parametrize("tool", sorted(CLIS))
def test_unwritable_and_read_only_out_fail_at_once_for_every_cli(tool, tmp_path, read_only_dir):
    f = tmp_path / "file"
    f.write_text("x")
    for bad in (str(f / "out"), "/proc/fftenv_out", read_only_dir, os.path.join(read_only_dir, "sub")):
        t0 = time.monotonic()
        p = subprocess.run([sys.executable, "-m", f"baselines.{tool}", "--out", bad, *CLIS[tool]], env=ENV,
                           capture_output=True, text=True, timeout=300)
        lines = p.stderr.strip().splitlines()
        assert p.returncode == 2 and len(lines) == 1, p.stderr
        assert "--out" in lines[0] and bad in lines[0] and "Traceback" not in p.stderr
        assert time.monotonic() - t0 < 60  # before any work (the work would be minutes at full size)
    assert os.listdir(read_only_dir) == []


# ------------------------------------------------------------------ corrupt side files
@pytest.fixture(scope="module")
def finished_run(tmp_path_factory):
    out = str(tmp_path_factory.mktemp("runs") / "ppo")
    train.train(algo="ppo", timesteps=256, out=out, n_formations=2, eval_freq=128, eval_episodes=1,
                checkpoint_freq=128, progress=False, verbose=0, overrides=TINY)
    return out


def _spoil(path, how):
    data = open(path, "rb").read()
    with open(path, "wb") as fh:
        fh.write({"truncate": data[: len(data) // 2], "garbage": b"\x00garbage\xff" * 8, "empty": b""}[how])


SIDE = ["config.json", "evaluations.json", "timing.json", "checkpoints/latest.json", "model", "vecnormalize"]


@pytest.mark.parametrize("how", ["truncate", "garbage", "empty"])
@pytest.mark.parametrize("target", SIDE)
def test_corrupt_side_files_are_named_and_change_nothing(finished_run, tmp_path, target, how, capsys):
    run = str(tmp_path / "ppo")
    shutil.copytree(finished_run, run)
    latest = json.load(open(os.path.join(run, "checkpoints", "latest.json")))
    rel = {"model": os.path.join("checkpoints", latest["model"]),
           "vecnormalize": os.path.join("checkpoints", latest["vecnormalize_json"])}.get(target, target)
    path = os.path.join(run, rel)
    _spoil(path, how)
    before = _digest(run)
    # timing.json is read when nothing is left to do (the checkpoints carry the wall time)
    argv = ["--out", run, "--resume"] + ([] if target == "timing.json" else ["--timesteps", "512", "--no-progress"])
    assert train.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and path in err[0] and ("corrupt" in err[0] or "not a zip" in err[0].lower()), err
    assert _digest(run) == before
    if target in ("config.json", "evaluations.json"):  # compare reads these of every --models folder
        assert compare.main(["--models", run, "--out", str(tmp_path / "c"), "--settings", "rl_rate",
                             "--episodes", "1", "--horizon", "0.1", "--no-plots", "--no-progress"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and path in err[0]


# ------------------------------------------------------------------ concurrent evaluations
def test_concurrent_evaluations_into_one_out(tmp_path):
    out = str(tmp_path / "e")
    cmds = [[sys.executable, "-m", "baselines.evaluate", "--gains", "rl", "--horizon", "0.4", "--no-figures",
             "--no-progress", "--out", out]] * 3
    cmds.append([sys.executable, "-m", "baselines.sweep", "--out", out, "--axes", "dropout", "--levels", "0,0.3",
                 "--seeds", "1", "--horizon", "0.2", "--no-plot"])
    ps = [subprocess.Popen(c, env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for c in cmds]
    res = [p.communicate(timeout=600) + (p.returncode,) for p in ps]
    assert all(r[2] == 0 for r in res), [r[1][-500:] for r in res]
    m = json.load(open(os.path.join(out, "metrics.json")))
    assert {"fftESO", "ftESO", "lESO"} <= set(m)
    s = json.load(open(os.path.join(out, "sweep.json")))
    assert [r["level"] for r in s["axes"]["dropout"]["policies"]["baseline_fftESO"]] == [0.0, 0.3]
    assert not glob.glob(os.path.join(out, "**", "*.tmp*"), recursive=True)
    # every sweep part is whole and reusable: a rerun computes nothing (evaluate removes its own
    # parts once metrics.json is written)
    p = subprocess.run(cmds[3], env=ENV, capture_output=True, text=True, timeout=300)
    assert p.returncode == 0 and p.stdout.count("reused the finished part") == 2
    assert not glob.glob(os.path.join(out, "parts", "evaluate_*"))
