"""The baseline holds by default, handles saturation and noise, and can be tuned.

* ``gains="auto"`` is exactly ``"paper"`` for the paper's reproduction (1 ms, no torque limits);
  under torque limits it adds the command saturation (B20) and the anchored q channel (B21);
  under pose noise it picks ``"noisy"`` or ``"tuned_noisy_20ms"`` (B22, B23);
* the default baseline holds the formation on the paper's task with the env's default torque
  limits at every control_dt in {1, 2, 5, 10, 20} ms (full episodes at 10 and 20 ms, 5 s at the
  finer periods; the full 20 s at every period is the slow test);
* the command saturation is a no-op below its limits;
* the noise option reduces the formation error under ``paper_noisy`` by far;
* ``baselines.eval.tune`` runs 2 trials end to end; the shipped ``"tuned_20ms"`` and
  ``"tuned_noisy_20ms"`` sets are valid and match their studies.
"""

from __future__ import annotations

import json
import os
from dataclasses import fields

import numpy as np
import pytest

import fftenv
from baselines.control.controller import GAIN_SETS, BaselineGains, PaperController, auto_gains, make_gains
from baselines.control.differentiator import TDParams
from baselines.control.laws import ControlGains, limit_speed
from baselines.control.observers import ObserverGains
from baselines.eval import tune
from baselines.eval.metrics import rollout
from fftenv.config import make_config

CONFIGS = os.path.join(os.path.dirname(__file__), "..", "..", "baselines", "configs")


def _final_errors(env_kwargs, gains="auto", seed=0, **ctrl_kw):
    env = fftenv.parallel_env(**env_kwargs)
    tr = rollout(env, PaperController("fftESO", gains=gains, env=env, **ctrl_kw), seed=seed)
    return tr, np.linalg.norm(tr["e_p"], axis=-1)


# ---------------------------------------------------------------- gains="auto"
def test_auto_is_exactly_the_paper_set_for_the_reproduction():
    cfg = make_config(scenario="paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None)
    assert auto_gains(cfg) is GAIN_SETS["paper"]
    env = fftenv.parallel_env(scenario="paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None)
    assert PaperController(env=env).gains is GAIN_SETS["paper"]  # "auto" is the default


def test_auto_adds_saturation_handling_under_limits_and_the_noise_set_under_noise():
    g = auto_gains(make_config(scenario="paper", control_dt=1e-3))  # default limits (200, 100) N m
    assert (g.observer, g.control, g.td) == (GAIN_SETS["paper"].observer, GAIN_SETS["paper"].control,
                                             GAIN_SETS["paper"].td)
    assert g.v_max == pytest.approx(4.0) and g.omega_max == 6.0 and g.q_anchor  # 1.6 x the leader's 2.5 m/s
    assert auto_gains(make_config(scenario="paper", control_dt=1e-3), "lESO").name == "auto:paper"
    assert auto_gains(make_config(scenario="paper", control_dt=5e-3), "lESO").name != "auto:paper"  # LESO: 3 ms
    coarse = auto_gains(make_config(scenario="paper", control_dt=0.02))
    assert coarse.observer != GAIN_SETS["paper"].observer and coarse.q_anchor
    assert auto_gains(make_config(scenario="paper_noisy")).name == "auto:tuned_noisy_20ms"
    assert auto_gains(make_config(scenario="paper_noisy", control_dt=5e-3)).name == "auto:noisy"
    assert auto_gains(make_config(scenario="paper", control_dt=0.02)).name == "auto:tuned_20ms"


# ---------------------------------------------------------------- holding the formation
@pytest.mark.parametrize("control_dt,horizon", [(0.02, 20.0), (0.01, 20.0), (0.005, 5.0), (0.002, 5.0), (0.001, 5.0)])
def test_default_baseline_holds_the_formation_with_default_torque_limits(control_dt, horizon):
    kw = dict(scenario="paper", control_dt=control_dt, max_cycles=int(round(horizon / control_dt)))
    tr, e = _final_errors(kw)
    assert tr["termination_reason"] is None and tr["t"][-1] == pytest.approx(horizon)
    assert e[-1].max() < 0.05, e[-1]  # 0.028 m at 10-20 ms (20 s); 0.002-0.005 m at 1-5 ms (5 s)


@pytest.mark.slow
@pytest.mark.parametrize("control_dt", [0.001, 0.002, 0.005, 0.01, 0.02])
def test_default_baseline_full_episode_at_every_control_dt(control_dt):
    tr, e = _final_errors(dict(scenario="paper", control_dt=control_dt))
    assert tr["termination_reason"] is None
    assert e[-1].max() < (0.005 if control_dt <= 0.005 else 0.035), e[-1]  # table B20
    assert e[tr["t"] >= 5.0].max() < 0.05


def test_the_paper_set_alone_leaves_the_arena_under_default_limits():
    """What B20 fixes: without the command saturation, the paper's gains wind up and diverge."""
    tr, _ = _final_errors(dict(scenario="paper", control_dt=0.02, max_cycles=400), gains="paper")
    assert tr["termination_reason"] is not None


# ---------------------------------------------------------------- B20 and B21
def test_limit_speed_keeps_slow_commands_and_caps_fast_ones():
    assert limit_speed(0.3, -0.4, 4.0) == (0.3, -0.4, 0.5)
    assert limit_speed(0.0, 0.0, 4.0) == (0.0, 0.0, 0.0)
    vx, vy, v_id = limit_speed(30.0, 40.0, 4.0)  # |(30, 40)| = 50 -> (2.4, 3.2), v_id exactly v_max
    assert (vx, vy) == pytest.approx((2.4, 3.2), rel=1e-15) and v_id == 4.0


def test_command_saturation_is_a_no_op_below_its_limits():
    """The paper's 1 ms unlimited loop with v_max, omega_max far above anything it commands
    gives the same torques, to the last bit, as without them."""
    kw = dict(scenario="paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None, max_cycles=300)
    a, _ = _final_errors(kw, gains="paper")
    b, _ = _final_errors(kw, gains={"base": "paper", "v_max": 1e9, "omega_max": 1e9})
    np.testing.assert_array_equal(a["tau"], b["tau"])


def test_command_saturation_bounds_the_commands():
    env = fftenv.parallel_env(scenario="paper", control_dt=0.02, max_cycles=100)
    ctrl = PaperController("fftESO", gains="auto", env=env)
    obs, infos = env.reset(seed=0)
    for _ in range(100):
        obs, *_ , infos = env.step(ctrl.act(obs, infos))
        c = ctrl.commands()
        assert np.all(c["v_id"] <= ctrl.gains.v_max + 1e-12)
        assert np.all(np.abs(c["omega_id"]) <= ctrl.gains.omega_max)


def test_gain_validation_names_the_new_conditions():
    with pytest.raises(ValueError, match="v_max > v_eps"):
        BaselineGains(v_max=0.0)
    with pytest.raises(ValueError, match="omega_max > 0"):
        make_gains({"base": "rl", "omega_max": -1.0})


# ---------------------------------------------------------------- noise (B22)
def test_noise_option_reduces_the_error_under_paper_noisy():
    kw = dict(scenario="paper_noisy")  # 20 ms, default limits, 1 cm / 0.005 rad pose noise
    _, e_rl = _final_errors(kw, gains="rl")
    _, e_auto = _final_errors(kw, gains="auto")
    assert e_rl[-1].max() > 1.0  # 21 m: the RL-rate set in the global q frame amplifies the noise
    assert e_auto[-1].max() < 0.15, e_auto[-1]  # 0.047 m ("noisy": 0.11 m; noise-free "rl": 0.19 m)


# ---------------------------------------------------------------- tuning
def test_tune_runs_two_trials_end_to_end(tmp_path):
    pytest.importorskip("optuna")
    res = tune.run_study(trials=2, seeds=[0], heldout_seeds=[100, 101], horizon=0.4, references=("rl",),
                         progress=False)
    assert res["budget"]["trials"] == 2 and res["budget"]["simulated_s"] == pytest.approx(0.4 * (2 + 2 * 2))
    text = tune.write_study(res, str(tmp_path))
    assert "Held-out seeds" in text and "rl" in res["heldout"]
    best = make_gains({"base": "paper", **json.loads((tmp_path / "gains.json").read_text())})
    assert best.observer.b1 * best.observer.b2 > best.observer.b3
    with pytest.raises(ValueError, match="held-out seeds"):
        tune.run_study(trials=1, seeds=[0], heldout_seeds=[0])


def test_suggested_gains_always_satisfy_the_theorems_premises():
    optuna = pytest.importorskip("optuna")
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=1))
    for _ in range(200):
        g = tune.suggest_gains(study.ask(), 0.02, True)
        o = g.observer
        assert o.b1 * o.b2 > o.b3 and o.gamma1 * o.gamma2 > o.gamma3 and 0.5 < o.alpha < 1
        assert g.td.R * 0.02 <= 0.8 + 1e-12


@pytest.mark.parametrize("name", ["tuned_20ms", "tuned_noisy_20ms"])
def test_shipped_tuned_set_passes_gain_validation_and_matches_its_study(name):
    g = GAIN_SETS[name]
    # re-validate every part through the constructors (Theorems 1-2, the laws' and the differentiator's conditions)
    for part, cls in (("observer", ObserverGains), ("control", ControlGains), ("td", TDParams)):
        obj = getattr(g, part)
        cls(**{f.name: getattr(obj, f.name) for f in fields(cls)})
    g.observer.check("fftESO")
    with open(os.path.join(CONFIGS, f"{name}.json"), encoding="utf-8") as fh:
        study = json.load(fh)
    assert study["budget"]["trials"] >= 100 and name in study["heldout"]
    # the held-out score beats every reference it was compared with
    ref = [k for k in study["heldout"] if k != name]
    assert all(study["heldout"][name]["formation_iae"]["mean"] < study["heldout"][k]["formation_iae"]["mean"] for k in ref)
    assert make_gains({"base": "paper", **study["best_gains_flat"]}).to_dict() == {**g.to_dict(), "name": "paper+custom"}
