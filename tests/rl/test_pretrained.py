"""The shipped models (baselines/pretrained/) load and score as recorded in scores.json.

The recorded scores come from the training machine. Another CPU gives other last bits (torch's
float32 matrix products, NumPy's SIMD functions), so the tolerance is derived here: the episode is
run three times, with every observation the policy sees as given and nudged by one float32 ulp
either way, and the recorded score must lie within ``ULP_FACTOR`` times that divergence
(``fftenv_helpers.ulp_tolerances``).
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from fftenv_helpers import assert_close_within, ulp_tolerances

pytest.importorskip("stable_baselines3")  # the train extra (make test installs it)

from baselines.eval.metrics import evaluate_policy  # noqa: E402
from baselines.rl.policies import SB3Policy  # noqa: E402

PRETRAINED = os.path.join(os.path.dirname(__file__), os.pardir, os.pardir, "baselines", "pretrained")
#: the per-task entries' models, one folder per task: TRACK/TASK/ppo_LEARNER_sSEED
PER_TASK = ("track_a", "track_b")
with open(os.path.join(PRETRAINED, "scores.json"), encoding="utf-8") as fh:
    SCORES = json.load(fh)
KEYS = ("final_formation_error", "formation_iae", "path_speed_error", "return_per_agent")


class _Nudged:
    """The policy, fed observations moved by one float32 ulp towards ``direction * inf``."""

    def __init__(self, policy, direction):
        self.policy, self.direction = policy, direction

    def reset(self, seed=None):
        self.policy.reset(seed=seed)

    def act(self, observations, infos=None):
        if self.direction:
            to = np.float32(np.copysign(np.inf, self.direction))
            observations = {a: np.nextafter(np.asarray(o, np.float32), to) for a, o in observations.items()}
        return self.policy.act(observations, infos)


def test_every_shipped_model_has_a_recorded_score():
    # the SB3 models; the exported BenchMARL/RLlib policies (policy.json) are re-scored by the leaderboard's --verify
    # (track_a/TASK/*, track_b/TASK/*: the per-task entries' models, re-scored by the leaderboard,
    # test_per_task_models_are_entries)
    folders = sorted(d for d in os.listdir(PRETRAINED) if os.path.isdir(os.path.join(PRETRAINED, d))
                     and d not in PER_TASK and not os.path.exists(os.path.join(PRETRAINED, d, "policy.json")))
    assert folders and folders == sorted(SCORES["models"])
    for d in folders:  # what the safe load path reads (the weights-only models ship no pickle)
        for f in ("model.zip", "vecnormalize.json", "config.json"):
            assert os.path.getsize(os.path.join(PRETRAINED, d, f)) > 0, (d, f)


@pytest.mark.parametrize("track", PER_TASK)
def test_per_task_models_are_entries(track):
    """Every per-task model ships what the safe load reads and is a run of a submission (which the
    leaderboard's --verify re-scores)."""
    import json

    root = os.path.join(PRETRAINED, track)
    models = sorted(os.path.join("baselines", "pretrained", track, t, m) for t in os.listdir(root)
                    for m in os.listdir(os.path.join(root, t)))
    subs = os.path.join(os.path.dirname(PRETRAINED), "..", "submissions")
    specs = set()
    for e in os.listdir(subs):
        with open(os.path.join(subs, e, "meta.json")) as f:
            specs |= {r["policy"]["spec"] for r in json.load(f)["runs"].values()}
    assert models and set(models) <= specs, sorted(set(models) - specs)
    for m in models:
        for f in ("model.zip", "vecnormalize.json", "config.json", "warm_start.json"):
            assert os.path.getsize(os.path.join(os.path.dirname(PRETRAINED), "..", m, f)) > 0, (m, f)


@pytest.mark.parametrize("name", sorted(SCORES["models"]))
def test_shipped_model_scores_as_recorded(name):
    rec = SCORES["models"][name]["first_episode"]
    env_kwargs = dict(SCORES["evaluation"]["env_kwargs"])
    run_dir = os.path.join(PRETRAINED, name)

    def run(direction):
        res = evaluate_policy(env_kwargs, lambda env: _Nudged(SB3Policy(run_dir, env=env), direction),
                              seeds=[rec["seed"]])
        return {k: res["per_seed"][0][k] for k in KEYS}

    ref, tol = ulp_tolerances(run)
    assert ref["final_formation_error"] < 0.5  # the formation holds (the baseline: 0.105 m)
    assert_close_within(ref, {k: rec[k] for k in KEYS}, tol)


def test_a_reused_policy_starts_each_episode_afresh():
    """Two ``record_episode`` runs in a row with one policy (no ``reset`` in between) are the same
    episode: the policy sees the env's time go back and drops the last one's features."""
    import fftenv

    env = fftenv.parallel_env(scenario="paper", max_cycles=100)
    policy = SB3Policy(os.path.join(PRETRAINED, "ppo_shared_s2"), env=env)
    first = fftenv.record_episode(env, policy, seed=0)
    second = fftenv.record_episode(env, policy, seed=0)
    assert len(first["t"]) == len(second["t"]) == 101
    assert np.array_equal(first["state"], second["state"])
