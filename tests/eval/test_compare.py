"""baselines.studies.compare: paired seeds, the settings, the sensor-noise wrapper, the reports."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

import fftenv  # noqa: E402
from baselines.studies.compare import METRICS, SETTINGS, compare, main, setting_env_kwargs  # noqa: E402

pytestmark = pytest.mark.train


@pytest.fixture(scope="module")
def tiny_model(tmp_path_factory):
    from baselines.rl.train import train

    out = str(tmp_path_factory.mktemp("runs") / "ppo_tiny")
    train(algo="ppo", timesteps=512, out=out, n_formations=1, eval_freq=0, eval_episodes=1, progress=False, verbose=0,
          overrides=["algo_kwargs.n_steps=128", "algo_kwargs.batch_size=128", "algo_kwargs.n_epochs=1",
                     "algo_kwargs.policy_kwargs.net_arch=[16]", "env_kwargs.max_cycles=20"])
    return out


def test_sensor_noise_settings_use_the_envs_sensor_model():
    """The mismatch settings' pose noise is the env's own ``sensing`` (so ``gains="auto"`` sees it):
    paired seeds see the same noise, it enters the derived fields, infos keep the truth."""
    kw = setting_env_kwargs("mismatch_rl_rate", horizon=0.2)
    assert kw["sensing"] == {"noise": [0.01, 0.005]}
    a, b = fftenv.parallel_env(**kw), fftenv.parallel_env(**kw)
    clean = fftenv.parallel_env(**{k: v for k, v in kw.items() if k != "sensing"})
    oa, ia = a.reset(seed=1)
    ob, _ = b.reset(seed=1)
    oc, _ = clean.reset(seed=1)
    L = clean.obs_layout
    for ag in a.possible_agents:
        np.testing.assert_array_equal(oa[ag], ob[ag])  # same seed, same noise
        d = oa[ag] - oc[ag]
        assert 0 < np.abs(d[L["x"]]).max() < 0.1 and np.abs(d[L["e_p"]]).max() > 0
    np.testing.assert_array_equal(ia["robot_1"]["state"], clean.sim.s[0, 0])  # infos keep the truth
    oa2, _ = a.reset(seed=2)
    assert not np.array_equal(oa2["robot_1"], oa["robot_1"])


def test_settings():
    assert set(SETTINGS) == {"rl_rate", "paper_1khz", "plant_rl_rate", "plant_1khz", "mismatch_rl_rate",
                             "mismatch_1khz"}
    assert "sensing" not in SETTINGS["plant_rl_rate"]["env"]
    assert all(spec["gains"] == "auto" for spec in SETTINGS.values())
    kw = setting_env_kwargs("paper_1khz", horizon=0.5)
    assert kw["control_dt"] == 1e-3 and kw["tau_max"] is None and kw["max_cycles"] == 500
    mm = setting_env_kwargs("mismatch_rl_rate")
    env = fftenv.parallel_env(**mm)
    assert env.config.robot.m != fftenv.make_config("paper").robot.m
    assert SETTINGS["mismatch_rl_rate"]["env"]["sensing"]["noise"] == [0.01, 0.005]
    with pytest.raises(ValueError):
        setting_env_kwargs("nope")


def test_compare_writes_reports(tmp_path, tiny_model):
    out = str(tmp_path / "cmp")
    res = compare(models=[tiny_model], episodes=2, out=out, settings=["rl_rate", "mismatch_1khz"],
                  observers=("fftESO", "lESO"), horizon=0.3, progress=False, verbose=False)
    for f in ("comparison.json", "comparison.md", "learning_curves.png", "episode_rl_rate.png",
              "episode_mismatch_1khz.png"):
        assert os.path.exists(os.path.join(out, f)), f
        if f.endswith(".png"):
            assert os.path.getsize(os.path.join(out, f)) < 300_000
    data = json.load(open(os.path.join(out, "comparison.json")))
    assert data["seeds"] == [0, 1]
    for s in ("rl_rate", "mismatch_1khz"):
        pols = data["settings"][s]["policies"]
        assert set(pols) == {"baseline_fftESO", "baseline_lESO", "ppo_tiny"}
        for p in pols.values():
            assert [r["seed"] for r in p["per_seed"]] == [0, 1]
            for k in METRICS:
                assert set(p["summary"][k]) >= {"mean", "ci95"}
        assert set(data["settings"][s]["paired_vs_reference"]) == {"baseline_lESO", "ppo_tiny"}
    # 1 kHz: 300 steps; the model acts every 20 of them
    assert pols["ppo_tiny"]["per_seed"][0]["t_end"] == pytest.approx(0.3)
    md = open(os.path.join(out, "comparison.md")).read()
    assert "## rl_rate" in md and "## mismatch_1khz" in md and "ppo_tiny" in md and "±" in md
    assert res["settings"]["rl_rate"]["baseline_gains"] == "auto"


def test_cli_rejects_bad_input(tmp_path, capsys):
    assert main(["--out", str(tmp_path), "--settings", "bogus"]) == 2
    assert "--settings: unknown 'bogus'; choose from" in capsys.readouterr().err  # one line naming the argument
    assert main(["--out", str(tmp_path), "--models", str(tmp_path / "missing"), "--episodes", "1"]) == 2
