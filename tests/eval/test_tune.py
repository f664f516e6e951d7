"""``baselines.tune``'s ask/tell batches: a batch of trials is one simulation whose per-trial scores equal
the sequential evaluator's, the study writes its files, and an invalid sampled set is pruned."""

from __future__ import annotations

import json

import pytest

import fftenv
from baselines.control.controller import GAIN_SETS, make_gains
from baselines.eval import tune

optuna = pytest.importorskip("optuna")


def test_a_batch_scores_each_set_as_the_sequential_evaluator_does():
    kw = tune.env_kwargs(horizon=1.0)
    env = fftenv.parallel_env(**kw)
    sets = [GAIN_SETS["tuned_20ms"], GAIN_SETS["noisy"], make_gains({"base": "tuned_20ms", "k_p": 0.5, "b1": 8.0})]
    seeds = [0, 3]
    batch = tune.score_batch(env.config, sets, "fftESO", seeds)
    assert len(batch) == len(sets)
    for g, got in zip(sets, batch):
        ref = tune.score(lambda: env, g, "fftESO", seeds)
        assert got["objective"] == pytest.approx(ref["objective"], rel=1e-12, abs=1e-12)
        assert got["simulated_s"] == pytest.approx(ref["simulated_s"], rel=1e-12)
        for row, ref_row in zip(got["per_seed"], ref["per_seed"]):
            assert row.keys() == ref_row.keys() and row["seed"] == ref_row["seed"]
            for k, v in ref_row.items():
                if isinstance(v, float):
                    assert row[k] == pytest.approx(v, rel=1e-12, abs=1e-12), k
                else:
                    assert row[k] == v, k
    assert len({round(r["objective"], 6) for r in batch}) == 3  # three different sets, three scores


def test_the_batched_study_runs_and_writes_its_files(tmp_path):
    out = tmp_path / "study"
    assert tune.main(["--trials", "4", "--batch", "2", "--seeds", "0", "--heldout-seeds", "100,101",
                      "--horizon", "1", "--reference", "rl", "--out", str(out)]) == 0
    for name in ("study.json", "study.md", "gains.json"):
        assert (out / name).is_file()
    res = json.loads((out / "study.json").read_text())
    b = res["budget"]
    assert b["trials"] == 4 and b["batch"] == 2 and b["pruned"] == b["failed"] == 0
    assert b["simulated_s"] == pytest.approx(1.0 * (4 + 2 * 2))  # 4 trials x 1 seed, then 2 sets x 2 held-out seeds
    assert [t["number"] for t in res["trials"]] == [0, 1, 2, 3]
    assert res["trials"][0]["params"]["k_p"] == GAIN_SETS["rl"].control.k_p  # the enqueued start set
    assert set(res["heldout"]) == {res["best_gains"]["name"], "rl"}
    assert res["best_value"] == max(t["objective"] for t in res["trials"])
    best = make_gains({"base": "paper", **json.loads((out / "gains.json").read_text())})
    assert best.observer.b1 * best.observer.b2 > best.observer.b3
    assert "2 trials per batched simulation" in (out / "study.md").read_text()


def test_an_invalid_sampled_set_is_pruned_and_never_run(monkeypatch):
    real = tune.suggest_gains

    def suggest(trial, *args, **kwargs):
        g = real(trial, *args, **kwargs)
        if trial.number == 2:
            make_gains({"base": "rl", "b3": 1e9})  # outside Theorem 1: raises ValueError
        return g

    monkeypatch.setattr(tune, "suggest_gains", suggest)
    res = tune.run_study(trials=4, batch=2, seeds=[0], heldout_seeds=[100], horizon=0.4, references=("rl",),
                         progress=False)
    assert res["budget"]["trials"] == 4 and res["budget"]["pruned"] == 1 and res["budget"]["failed"] == 0
    assert [t["number"] for t in res["trials"]] == [0, 1, 3]
    assert res["budget"]["simulated_s"] == pytest.approx(0.4 * (3 + 2))


#: far outside what forward Euler holds at 20 ms: the observer diverges and the actions turn NaN within 2 s
DIVERGENT = {"base": "tuned_20ms", "b1": 1e6, "b2": 9e11, "b3": 5e11}


def test_a_diverging_set_fails_alone():
    env = fftenv.parallel_env(**tune.env_kwargs(horizon=2.0))
    good = GAIN_SETS["tuned_20ms"]
    bad, ok = tune.score_batch(env.config, [make_gains(DIVERGENT), good], "fftESO", [0, 1])
    assert bad["error"].startswith("non-finite action on seed 0")
    assert ok["objective"] == pytest.approx(tune.score(lambda: env, good, "fftESO", [0, 1])["objective"], rel=1e-12)


def test_a_set_with_non_finite_actions_is_told_as_failed(monkeypatch):
    real = tune.suggest_gains
    monkeypatch.setattr(tune, "suggest_gains", lambda trial, *a, **k: make_gains(DIVERGENT) if trial.number == 1
                        else real(trial, *a, **k))
    res = tune.run_study(trials=3, batch=3, seeds=[0], heldout_seeds=[100], horizon=2.0, references=(),
                         progress=False)
    assert res["budget"]["failed"] == 1 and res["budget"]["pruned"] == 0
    assert [t["number"] for t in res["trials"]] == [0, 2]


def test_batch_must_be_a_count():
    with pytest.raises(ValueError, match="batch must be an integer >= 0"):
        tune.run_study(trials=1, seeds=[0], heldout_seeds=[100], batch=-1)
    assert tune.main(["--out", "/tmp/unused", "--batch", "-1"]) == 2
