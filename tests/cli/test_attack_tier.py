"""The attack tier (opt-in with the fault tier: ``make test-faults``; also ``-m slow``).

Real processes against the trust boundary and the output folder: poisoned model folders through
``compare``, ``sweep`` and ``seeds``; a planted pickle among ``evaluate``'s parts; a symlinked
lock; a checkpoint manifest pointing out of the run; a symlinked ``OUT/parts``; a FIFO, a
``/dev/zero`` link and a YAML alias bomb as scenarios (the bomb under a 2 GB address-space limit);
a step of 1e9 substeps; SB3 settings it would reject with an assertion. Each must end at once
with exit status 2 and one named line (or succeed without running the payload), and leave
everything outside ``--out`` as it was.
"""

from __future__ import annotations

import os
import pickle
import resource
import shutil
import subprocess
import sys

import pytest

pytest.importorskip("stable_baselines3")

from baselines.rl import train  # noqa: E402
from fftenv_helpers import TINY_TRAIN as TINY, Payload as _Payload, poison_zip  # noqa: E402

pytestmark = [pytest.mark.slow, pytest.mark.faults, pytest.mark.train]

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ENV = {**os.environ, "PYTHONPATH": ROOT + os.pathsep + os.environ.get("PYTHONPATH", "")}
BOMB = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
    f"{c}: &{c} [" + ", ".join([f"*{p}"] * 9) + "]\n" for p, c in zip("abcdefgh", "bcdefghi"))


def _poisoned(tiny_run, tmp_path, marker):
    import base64
    import json
    import zipfile

    d = str(tmp_path / "received")
    shutil.copytree(tiny_run, d)
    with open(os.path.join(d, "vecnormalize.pkl"), "wb") as fh:
        pickle.dump(_Payload(marker), fh)
    poison_zip(os.path.join(d, "model.zip"), marker)
    return d


def _run(*args, timeout=300, **kw):
    return subprocess.run([sys.executable, "-m", *args], env=ENV, capture_output=True, text=True, timeout=timeout,
                          **kw)


def _one_line(p, tool, named):
    lines = [ln for ln in p.stderr.splitlines() if ln.strip() and not ln.startswith("fftenv: compiling")]
    assert p.returncode == 2, p.stderr[-2000:]
    assert len(lines) == 1 and lines[0].startswith(f"python -m baselines.{tool}: error: ") and named in lines[0], lines


@pytest.mark.parametrize("tool", ["compare", "sweep", "seeds"])
def test_received_model_folders_run_no_code_unless_trusted(tiny_run, tmp_path, tool):
    marker = tmp_path / "ran"
    d = _poisoned(tiny_run, tmp_path, marker)
    out = str(tmp_path / "out")
    args = {"compare": ["baselines.compare", "--models", d, "--settings", "rl_rate", "--episodes", "1",
                        "--horizon", "0.1", "--no-plots", "--no-progress", "--observers", "fftESO"],
            "sweep": ["baselines.sweep", "--models", d, "--axes", "dropout", "--levels", "0", "--seeds", "1",
                      "--horizon", "0.1", "--no-plot"],
            "seeds": ["baselines.seeds", "--runs", d, "--episodes", "1", "--baseline-gains", ""]}[tool]
    p = _run(*args, "--out", out)
    assert p.returncode == 0, p.stderr[-2000:]
    assert not marker.exists()
    p = _run(*args, "--out", str(tmp_path / "out2"), "--trust-pickle")
    assert marker.exists()  # the flag unpickles: the payload ran (the folder had to be trusted)


def test_a_planted_pickle_among_evaluate_parts_is_never_loaded(tmp_path):
    out, marker = tmp_path / "e", tmp_path / "ran"
    (out / "parts").mkdir(parents=True)
    for name in ("evaluate_fftESO.npz", "evaluate_fftESO.pkl"):
        with open(out / "parts" / name, "wb") as fh:
            pickle.dump(_Payload(marker), fh)
    p = _run("baselines.evaluate", "--gains", "rl", "--horizon", "0.1", "--no-figures", "--no-progress",
             "--observers", "fftESO", "--out", str(out))
    assert p.returncode == 0, p.stderr[-2000:]
    assert not marker.exists() and (out / "metrics.json").exists()


def test_a_symlinked_lock_does_not_empty_its_target(tmp_path):
    victim, out = tmp_path / "victim", tmp_path / "out"
    victim.write_text("precious\n")
    out.mkdir()
    os.symlink(victim, out / ".lock")
    p = _run("baselines.train", "--out", str(out), "--timesteps", "64", "--no-progress",
             *[a for kv in TINY for a in ("--set", kv)])
    _one_line(p, "train", "is a symlink; refusing to follow it")
    assert victim.read_text() == "precious\n"


@pytest.mark.parametrize("bad", ["../../outside.pkl", "ABSOLUTE"])
def test_a_manifest_path_out_of_the_run_is_neither_loaded_nor_copied(tiny_run, tmp_path, bad):
    import json

    run = str(tmp_path / "run")
    shutil.copytree(tiny_run, run)
    outside = tmp_path / "outside.pkl"
    marker = tmp_path / "ran"
    with open(outside, "wb") as fh:
        pickle.dump(_Payload(marker), fh)
    ck = os.path.join(run, "checkpoints", "latest.json")
    latest = json.load(open(ck))
    latest["vecnormalize"] = str(outside) if bad == "ABSOLUTE" else bad
    latest.pop("vecnormalize_json", None)
    json.dump(latest, open(ck, "w"))
    p = _run("baselines.train", "--out", run, "--resume", "--no-progress")
    _one_line(p, "train", "checkpoint manifest")
    assert not marker.exists() and not any("outside" in f for f in os.listdir(run))


def test_a_symlinked_parts_folder_keeps_sweep_inside_out(tmp_path):
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    os.symlink(elsewhere, out / "parts")
    p = _run("baselines.sweep", "--out", str(out), "--axes", "dropout", "--levels", "0", "--seeds", "1",
             "--horizon", "0.1", "--no-plot")
    _one_line(p, "sweep", "parts/ is a symlink")
    assert os.listdir(elsewhere) == []


def _limit_memory():
    resource.setrlimit(resource.RLIMIT_AS, (2 << 30, 2 << 30))


@pytest.mark.parametrize("kind", ["fifo", "dev_zero", "bomb"])
def test_scenario_files_that_would_hang_or_exhaust_memory_end_at_once(tmp_path, kind):
    f = tmp_path / "x.yaml"
    if kind == "fifo":
        os.mkfifo(f)
    elif kind == "dev_zero":
        os.symlink("/dev/zero", f)
    else:
        f.write_text(BOMB)
    p = _run("baselines.evaluate", "--scenario", str(f), "--no-figures", "--no-progress", "--out",
             str(tmp_path / "o"), timeout=120, preexec_fn=_limit_memory)
    named = {"fifo": "is a FIFO", "dev_zero": "is a device", "bomb": "aliases expand"}[kind]
    _one_line(p, "evaluate", named)


@pytest.mark.parametrize("args, named", [
    (["baselines.evaluate", "--control-dt", "1.0", "--physics-dt", "1e-9", "--no-figures"], "substeps"),
    (["baselines.evaluate", "--horizon", "1e306", "--no-figures"], "--horizon=1e+306"),
    (["baselines.tune", "--reference", "bogus", "--trials", "1"], "--reference: unknown gain set 'bogus'"),
])
def test_runs_that_would_never_end_or_fail_late_are_refused_at_once(tmp_path, args, named):
    p = _run(*args, "--out", str(tmp_path / "o"), timeout=120)
    _one_line(p, args[0].split(".")[1], named)


@pytest.mark.parametrize("kv, named", [("algo_kwargs.batch_size=1", "algo_kwargs.batch_size"),
                                       ("algo_kwargs.n_steps=0", "algo_kwargs.n_steps"),
                                       ("algo_kwargs.learning_rate=abc", "algo_kwargs.learning_rate")])
def test_settings_sb3_would_assert_on_are_one_line_without_traceback(tmp_path, kv, named):
    p = _run("baselines.train", "--out", str(tmp_path / "o"), "--timesteps", "64", "--no-progress", "--set", kv)
    _one_line(p, "train", named)
    assert "Traceback" not in p.stderr and "AssertionError" not in p.stderr
