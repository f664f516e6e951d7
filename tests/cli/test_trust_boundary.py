"""The trust boundary and the output folder under attack (default suite).

A model folder received from someone else must load without running code from it; result parts
must run nothing and be checked against their key first; nothing may be written outside
``--out`` (planted symlinks, manifest paths); every result file is written atomically; stale parts
are not reused; bad hyper-parameters and call-order mistakes of the CLIs are one named line.
Payloads here are pickles whose loading creates a marker file: a test asserts the marker is absent
on the safe path and present on the trusted one (so each test can fail).
"""

from __future__ import annotations

import io
import json
import os
import pickle
import shutil
import zipfile

import numpy as np
import pytest

import fftenv

pytest.importorskip("stable_baselines3")

import torch  # noqa: E402

from baselines import cli, safeio  # noqa: E402
from baselines.eval import evaluate, metrics, tune  # noqa: E402
from baselines.rl import callbacks, run_folder, safe_load, train, trainer  # noqa: E402
from baselines.rl.features import FeatureBuilder  # noqa: E402
from baselines.rl.policies import SB3Policy  # noqa: E402
from baselines.studies import compare, seeds, sweep  # noqa: E402
from fftenv_helpers import TINY_TRAIN as TINY, TINY_TRAIN_ARGS as TINY_ARGS, Payload as _Payload, poison_zip as _poison_zip  # noqa: E402

pytestmark = [pytest.mark.train, pytest.mark.robustness]

PRETRAINED = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "baselines", "pretrained")


def _err_line(capsys):
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if ln.strip()]
    assert len(err) == 1, err
    return err[0]


def _actions(policy, seed=0):
    """Actions for random raw observations of three formations (the same draws for every policy)."""
    D = FeatureBuilder(policy.config, 1, policy.features_kind).D
    obs = np.random.default_rng(seed).normal(size=(3, policy.N, D)).astype(np.float32)
    return policy.act_batch(obs)


# ------------------------------------------------------------------ models: no code from data
def test_a_poisoned_model_folder_loads_without_running_its_pickles(run, tmp_path):
    clean = SB3Policy(run)
    marker = tmp_path / "ran"
    with open(os.path.join(run, "vecnormalize.pkl"), "wb") as fh:
        pickle.dump(_Payload(marker), fh)
    _poison_zip(os.path.join(run, "model.zip"), marker)
    safe = SB3Policy(run)  # the default path: policy.pth as tensors, vecnormalize.json as numbers
    assert not marker.exists()
    np.testing.assert_array_equal(_actions(safe), _actions(clean))
    with pytest.raises(Exception):  # noqa: B017 - whatever SB3 makes of the payload's return value
        SB3Policy(run, trusted=True)
    assert marker.exists()  # the trusted path does unpickle: the folder had to be trusted


@pytest.mark.parametrize("name", ["ppo_shared_s0", "ppo_residual_s0"])
def test_shipped_models_act_the_same_through_the_safe_and_the_pickle_path(name):
    d = os.path.join(PRETRAINED, name)
    assert os.path.getsize(os.path.join(d, "vecnormalize.json")) < 16_000
    safe, trusted = SB3Policy(d), SB3Policy(d, trusted=True)
    assert isinstance(safe.model, torch.nn.Module)  # the policy alone, no SB3 algorithm object
    np.testing.assert_array_equal(_actions(safe, 1), _actions(trusted, 1))


def test_pickled_objects_inside_policy_pth_are_refused_by_weights_only(run, tmp_path):
    marker = tmp_path / "ran"
    path = os.path.join(run, "model.zip")
    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    buf = io.BytesIO()
    torch.save({"w": _Payload(marker)}, buf)
    members["policy.pth"] = buf.getvalue()
    with zipfile.ZipFile(path, "w") as zf:
        for n, b in members.items():
            zf.writestr(n, b)
    with pytest.raises(ValueError, match=r"model .*model\.zip cannot be loaded"):
        SB3Policy(run)
    assert not marker.exists()


@pytest.mark.parametrize("edit, match", [
    (lambda d: d["obs_rms"].update(var=[float("nan")] * len(d["obs_rms"]["var"])), r"obs_rms\.var must be finite"),
    (lambda d: d["obs_rms"].update(mean=[0.0]), r"shape \(1,\) does not fit observations"),
    (lambda d: d.pop("obs_rms"), r"are corrupt \(KeyError"),
    (lambda d: d.update(clip_obs=-1.0), r"clip_obs must be finite and >= 0"),
])
def test_bad_statistics_are_named(run, edit, match):
    p = os.path.join(run, "vecnormalize.json")
    d = json.load(open(p))
    edit(d)
    json.dump(d, open(p, "w"))
    with pytest.raises(ValueError, match=match):
        SB3Policy(run)


def test_a_run_without_json_statistics_says_how_to_load_it(run):
    os.remove(os.path.join(run, "vecnormalize.json"))
    with pytest.raises(FileNotFoundError, match=r"vecnormalize\.json.*trusted=True / --trust-pickle"):
        SB3Policy(run)
    SB3Policy(run, trusted=True)
    safe_load.write_safe_stats(run)
    SB3Policy(run)


@pytest.mark.parametrize("field, value, match", [("mode", "bogus", r"mode must be one of \['shared', 'central'\]"),
                                                 ("algo", "a2c", r"algo must be one of")])
def test_a_run_config_with_an_unknown_mode_or_algo_is_refused(run, field, value, match):
    p = os.path.join(run, "config.json")
    meta = json.load(open(p))
    meta[field] = value
    json.dump(meta, open(p, "w"))
    with pytest.raises(ValueError, match=match):
        SB3Policy(run)


def test_compare_loads_a_poisoned_folder_safely_and_the_clis_document_the_trust_flag(run, tmp_path):
    marker = tmp_path / "ran"
    with open(os.path.join(run, "vecnormalize.pkl"), "wb") as fh:
        pickle.dump(_Payload(marker), fh)
    _poison_zip(os.path.join(run, "model.zip"), marker)
    for mod in (compare, sweep, seeds):
        assert "--trust-pickle" in mod.build_parser().format_help()
    meta = json.load(open(os.path.join(run, "config.json")))
    cfg = fftenv.make_config(meta["scenario"], **meta["env_kwargs"])
    compare._load_models([run], {"x": cfg}, plot=False)
    sweep.model_factory(run)(fftenv.parallel_env(**meta["env_kwargs"]))
    assert not marker.exists()
    with pytest.raises(Exception):  # noqa: B017 - the flag does load the pickles
        compare._load_models([run], {"x": cfg}, plot=False, trusted=True)
    assert marker.exists()


# ------------------------------------------------------------------ result parts
def test_result_parts_never_unpickle_and_check_the_key_first(tmp_path, monkeypatch):
    parts = cli.ResultParts(str(tmp_path))
    marker = tmp_path / "ran"
    with open(parts._path("a"), "wb") as fh:  # a planted pickle under a part's name
        pickle.dump(_Payload(marker), fh)
    assert parts.get("a", {"k": 1}) is None and not marker.exists()
    parts.put("a", {"k": 1}, {"x": np.arange(3)})
    decoded = []
    monkeypatch.setattr(safeio, "_decode", lambda *a: decoded.append(a))
    assert parts.get("a", {"k": 2}) is None and not decoded  # another key: nothing decoded


def test_result_parts_round_trip_trajectories_exactly(tmp_path):
    cfg = fftenv.make_config("paper", control_dt=0.05, physics_dt=0.01)
    value = ({"final": np.float64(0.25), "per_seed": [1, 2.5, float("nan"), None, True],
              "formation": {"robot_1": {"iae": np.float32(3.0)}}, "ci95": (0.1, float("inf"))},
             [{"t": np.linspace(0, 1, 5), "state": np.ones((5, 4, 5)), "config": cfg, 3: "int key"}])
    parts = cli.ResultParts(str(tmp_path))
    parts.put("p", {"k": 1}, value)
    back = parts.get("p", {"k": 1})
    assert isinstance(back, tuple) and type(back[0]["final"]) is np.float64 and back[0]["ci95"] == (0.1, float("inf"))
    assert np.isnan(back[0]["per_seed"][2]) and back[0]["per_seed"][3:] == [None, True]
    np.testing.assert_array_equal(back[1][0]["state"], value[1][0]["state"])
    assert back[1][0]["config"].to_kwargs() == cfg.to_kwargs() and back[1][0][3] == "int key"
    with pytest.raises(TypeError, match="cannot store a object"):
        parts.put("q", {"k": 1}, object())


def test_a_symlinked_parts_folder_is_refused(tmp_path, capsys):
    out, elsewhere = tmp_path / "out", tmp_path / "elsewhere"
    out.mkdir()
    elsewhere.mkdir()
    os.symlink(elsewhere, out / "parts")
    with pytest.raises(cli.CLIError, match=r"parts/ is a symlink"):
        cli.ResultParts(str(out))
    assert sweep.main(["--out", str(out), "--axes", "dropout", "--levels", "0", "--seeds", "1", "--horizon",
                       "0.1", "--no-plot"]) == 2
    assert "parts/ is a symlink" in _err_line(capsys)
    assert os.listdir(elsewhere) == []


def test_content_key_changes_with_the_scenario_bytes_and_the_model_files(run, tmp_path):
    f = tmp_path / "s.yaml"
    f.write_text("base: paper\narena_radius: 30.0\n")
    k1 = safeio.content_key({"scenario": str(f)}, [run])
    assert safeio.content_key({"scenario": str(f)}, [run]) == k1
    f.write_text("base: paper\narena_radius: 31.0\n")
    k2 = safeio.content_key({"scenario": str(f)}, [run])
    assert k2["scenario_sha256"] != k1["scenario_sha256"] and k2["config"] != k1["config"]
    with open(os.path.join(run, "model.zip"), "ab") as fh:
        fh.write(b"\0")
    assert safeio.content_key({"scenario": str(f)}, [run])["models"] != k2["models"]


def test_an_edited_scenario_file_is_not_served_from_a_stale_part(tmp_path, monkeypatch, capsys):
    f = tmp_path / "s.yaml"
    f.write_text("base: paper\ncontrol_dt: 0.05\nphysics_dt: 0.01\n")
    argv = ["--out", str(tmp_path / "o"), "--scenario", str(f), "--axes", "dropout", "--levels", "0", "--seeds",
            "1", "--horizon", "0.1", "--no-plot", "--observer", "fftESO"]
    assert sweep.main(argv) == 0
    assert sweep.main(argv) == 0
    assert "reused the finished part" in capsys.readouterr().out
    f.write_text("base: paper\ncontrol_dt: 0.05\nphysics_dt: 0.01\narena_radius: 7.0\n")
    assert sweep.main(argv) == 0
    assert "reused the finished part" not in capsys.readouterr().out


# ------------------------------------------------------------------ nothing outside the folder
def test_a_symlinked_lock_is_refused_and_its_target_kept(run, tmp_path, capsys):
    victim = tmp_path / "victim.txt"
    victim.write_text("precious\n")
    os.remove(os.path.join(run, ".lock")) if os.path.lexists(os.path.join(run, ".lock")) else None
    os.symlink(victim, os.path.join(run, ".lock"))
    with pytest.raises(OSError, match="is a symlink; refusing to follow it"):
        cli.RunLock(run).acquire()
    assert train.main(["--out", run, "--resume", "--no-progress"]) == 2
    assert "symlink" in _err_line(capsys)
    assert victim.read_text() == "precious\n"


@pytest.mark.parametrize("bad", ["../../v.pkl", "/etc/passwd", "link/model.zip"])
def test_checkpoint_manifest_paths_stay_inside_the_run(run, tmp_path, bad, capsys):
    ck = os.path.join(run, "checkpoints")
    os.symlink(str(tmp_path), os.path.join(ck, "link"))
    latest = json.load(open(os.path.join(ck, "latest.json")))
    latest["vecnormalize"] = bad
    json.dump(latest, open(os.path.join(ck, "latest.json"), "w"))
    with pytest.raises(train.CheckpointError, match=r"(not inside|resolves outside)"):
        train.read_latest_checkpoint(run)
    assert train.main(["--out", run, "--resume", "--timesteps", "512", "--no-progress"]) == 2
    assert "checkpoint manifest" in _err_line(capsys)


def test_atomic_write_keeps_the_old_file_and_never_follows_a_planted_temp_link(tmp_path):
    target, victim = tmp_path / "study.json", tmp_path / "victim"
    target.write_text("old")
    victim.write_text("keep")
    os.symlink(victim, f"{target}.tmp{os.getpid()}")

    def failing(fh):
        fh.write(b"half")
        raise OSError(28, "No space left on device")

    with pytest.raises(OSError, match="No space"):
        safeio.atomic_write(str(target), failing)
    assert target.read_text() == "old" and victim.read_text() == "keep"
    assert sorted(os.listdir(tmp_path)) == ["study.json", "victim"]
    safeio.atomic_write_bytes(str(target), b"new")
    assert target.read_text() == "new" and victim.read_text() == "keep"


def test_one_atomic_write_for_every_result_file():
    assert cli.atomic_write_bytes is safeio.atomic_write_bytes and cli.atomic_write_json is safeio.atomic_write_json
    assert run_folder.atomic_write is safeio.atomic_write and callbacks.atomic_write is safeio.atomic_write
    assert run_folder.atomic_write_json is safeio.atomic_write_json is trainer.atomic_write_json
    # no module of baselines writes a file but through safeio (a temp file, fsync, rename)
    import pathlib
    import re

    root = pathlib.Path(safeio.__file__).parent
    writes = re.compile(r"""open\([^)]*["'](w|wb|a|ab|x)["']|\.savefig\(|np\.save[z]?\(|\.write_text\(|\.write_bytes\(""")
    found = [f"{p.relative_to(root)}:{i}" for p in root.rglob("*.py") if p.name != "safeio.py"
             for i, line in enumerate(p.read_text().splitlines(), 1) if writes.search(line)]
    assert found == [], found


def test_a_failed_tune_rerun_keeps_the_previous_study(tmp_path):
    res = {"budget": {"trials": 1}, "best_gains_flat": {"b1": 1.0}}
    out = str(tmp_path)
    open(os.path.join(out, "study.json"), "w").write('{"previous": true}')
    with pytest.raises((TypeError, ValueError)):
        tune.write_study({**res, "bad": object()}, out)
    assert json.load(open(os.path.join(out, "study.json"))) == {"previous": True}


# ------------------------------------------------------------------ every error named, at once
def _forbid(*_, **__):
    raise AssertionError("the work started before the bad argument was named")


@pytest.mark.parametrize("args, named", [
    (["--set", "algo_kwargs.batch_size=1"], "algo_kwargs.batch_size must be in [2,"),
    (["--set", "algo_kwargs.n_steps=0"], "algo_kwargs.n_steps must be in [1,"),
    (["--set", "algo_kwargs.learning_rate=abc"], "algo_kwargs.learning_rate must be a number, got 'abc'"),
    (["--set", "algo_kwargs.gamma=1.5"], "algo_kwargs.gamma must be in (0.0, 1.0]"),
    (["--set", "algo_kwargs.ent_coef=-1"], "algo_kwargs.ent_coef must be a number >= 0 or 'auto'"),
    (["--algo", "sac", "--set", "algo_kwargs.buffer_size=1000000000000"], "algo_kwargs.buffer_size must be in"),
    (["--n-formations", "1000000000"], "n_formations must be at most 1048576"),
    (["--set", "n_formations=4096", "--set", "algo_kwargs.n_steps=100000"], "transitions per rollout"),
    (["--set", "env_kwargs.control_dt=50"], "max_cycles would be 0"),
])
def test_bad_training_settings_are_one_named_line(args, named, tmp_path, capsys):
    rc = train.main(["--out", str(tmp_path / "o"), "--timesteps", "64", "--no-progress"] + args)
    assert rc == 2
    line = _err_line(capsys)
    assert line.startswith("python -m baselines.train: error: ") and named in line, line
    assert not os.path.exists(tmp_path / "o" / "config.json")


@pytest.mark.parametrize("config_text, named", [("algo: ppo\nalgo: sac\n", "duplicate key 'algo'"),
                                                ("a: &a [1,1,1,1,1,1,1,1,1]\n" + "".join(
                                                    f"{c}: &{c} [" + ",".join([f"*{p}"] * 9) + "]\n"
                                                    for p, c in zip("abcdefgh", "bcdefghi")), "aliases expand")])
def test_a_bad_training_config_file_is_named(tmp_path, config_text, named, capsys):
    f = tmp_path / "c.yaml"
    f.write_text(config_text)
    assert train.main(["--out", str(tmp_path / "o"), "--config", str(f), "--no-progress"]) == 2
    assert named in _err_line(capsys)


def test_a_fifo_training_config_is_refused_at_once(tmp_path, capsys):
    fifo = tmp_path / "c.yaml"
    os.mkfifo(fifo)
    assert train.main(["--out", str(tmp_path / "o"), "--config", str(fifo), "--no-progress"]) == 2
    assert "is a FIFO" in _err_line(capsys)


def test_a_run_that_stopped_before_its_first_checkpoint_names_overwrite(run, capsys):
    shutil.rmtree(os.path.join(run, "checkpoints"))
    for f in ("model.zip", "timing.json"):
        os.remove(os.path.join(run, f))
    assert train.main(["--out", run, "--no-progress"]) == 2
    first = _err_line(capsys)
    assert "--overwrite" in first and "--resume" not in first
    assert train.main(["--out", run, "--resume", "--no-progress"]) == 2
    second = _err_line(capsys)
    assert "--overwrite" in second and "without --resume" not in second


@pytest.mark.parametrize("args, named", [(["--reference", "bogus"], "--reference: unknown gain set 'bogus'"),
                                         (["--start", "nope"], "--start: unknown gain set 'nope'"),
                                         (["--horizon", "1e306"], "--horizon=1e+306 s")])
def test_tune_names_a_bad_reference_before_the_search(args, named, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tune, "run_study", _forbid) if "--horizon" not in args else None
    assert tune.main(["--out", str(tmp_path / "o"), "--trials", "1"] + args) == 2
    assert named in _err_line(capsys)


@pytest.mark.parametrize("args, named", [(["--horizon", "1e306"], "--horizon=1e+306 s"),
                                         (["--control-dt", "1e-300"], "control_dt=1e-300 s is 2e+301 control steps"),
                                         (["--sweep-control-dt", "1e-300", "--horizon", "1"], "--horizon=1")])
def test_evaluate_names_horizons_and_periods_over_the_limits(args, named, tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(metrics, "evaluate_policy", _forbid)
    assert evaluate.main(["--out", str(tmp_path / "o"), "--no-figures", "--no-progress"] + args) == 2
    line = _err_line(capsys)
    assert named in line, line


def test_figures_and_the_write_probe_never_write_through_a_planted_link(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    victim = tmp_path / "victim"
    victim.write_text("keep")
    out = tmp_path / "out"
    out.mkdir()
    os.symlink(victim, out / "comparison.png")
    os.symlink(victim, out / f".write_test.{os.getpid()}")
    cli.check_writable_dir(str(out))
    fig = plt.figure()
    safeio.save_figure(fig, str(out / "comparison.png"))
    plt.close(fig)
    assert victim.read_text() == "keep"
    assert not os.path.islink(out / "comparison.png") and open(out / "comparison.png", "rb").read(4) == b"\x89PNG"


@pytest.mark.parametrize("name", ["config.json", "evaluations.json", "vecnormalize.json", "model.zip"])
def test_a_fifo_in_a_received_model_folder_is_refused_without_blocking(run, name):
    import signal

    os.remove(os.path.join(run, name))
    os.mkfifo(os.path.join(run, name))

    def blocked(*_):
        raise TimeoutError("the read blocked on the FIFO")

    old = signal.signal(signal.SIGALRM, blocked)
    signal.alarm(20)  # a blocking open is interrupted: the test fails instead of hanging
    try:
        with pytest.raises(ValueError, match=rf"{name}: is a FIFO"):
            compare._load_models([run], {"x": fftenv.make_config("paper", control_dt=0.02, physics_dt=0.01)},
                                 plot=False)
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, old)
