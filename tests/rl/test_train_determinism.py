"""The same seed gives the same training run: two short PPO runs (parameter-shared, curriculum on)
end with bit-identical network weights and learning curves. This is what lets docs/rl.md's
measured run be repeated exactly with ``make train-ppo``."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

pytest.importorskip("stable_baselines3")

from test_train import _train  # noqa: E402

pytestmark = pytest.mark.train


def _weights(out):
    from stable_baselines3 import PPO

    model = PPO.load(os.path.join(out, "model.zip"), device="cpu")
    return {k: v.detach().numpy().copy() for k, v in model.policy.state_dict().items()}


def test_same_seed_same_run(tmp_path):
    curriculum = ['curriculum=[{"until": 600, "env_kwargs": {"leader": "fixed"}}]']
    a, _ = _train(tmp_path, "ppo", name="a", timesteps=1200, seed=3, extra=curriculum)
    b, _ = _train(tmp_path, "ppo", name="b", timesteps=1200, seed=3, extra=curriculum)
    c, _ = _train(tmp_path, "ppo", name="c", timesteps=1200, seed=4, extra=curriculum)
    wa, wb, wc = _weights(a), _weights(b), _weights(c)
    assert wa.keys() == wb.keys()
    for k in wa:
        np.testing.assert_array_equal(wa[k], wb[k], err_msg=k)
    assert any(not np.array_equal(wa[k], wc[k]) for k in wa), "a different seed should train differently"
    ea, eb = (json.load(open(os.path.join(d, "evaluations.json"))) for d in (a, b))
    strip = lambda rows: [{k: v for k, v in r.items() if "time" not in k and "wall" not in k} for r in rows]  # noqa: E731
    assert strip(ea) == strip(eb)


def test_same_seed_same_mixture_run(tmp_path):
    """A mixture's parts are seeded from the run's seed at construction as SB3's reseed of a new
    model sets them (part k from its first slot), so two runs agree bit for bit."""
    part = {"scenario": "figure_eight", "env_kwargs": {"n_robots": 3}, "n_formations": 2, "reward_scale": 2.0}
    extra = ["algo_kwargs.n_steps=64", "algo_kwargs.batch_size=64", "mixture=" + json.dumps([part])]
    a, _ = _train(tmp_path, "ppo", name="a", timesteps=800, seed=5, extra=extra)
    b, _ = _train(tmp_path, "ppo", name="b", timesteps=800, seed=5, extra=extra)
    wa, wb = _weights(a), _weights(b)
    for k in wa:
        np.testing.assert_array_equal(wa[k], wb[k], err_msg=k)


def test_a_mixtures_parts_start_where_its_reseed_puts_them():
    from baselines.rl.vec_env import MixtureVecEnv, SharedFormationVecEnv

    fast = dict(control_dt=0.05, physics_dt=0.01, max_cycles=6)
    built = [SharedFormationVecEnv(n_formations=2, env_kwargs=fast, seed=7, desync=False),
             SharedFormationVecEnv(n_formations=1, env_kwargs=fast, seed=7 + 8, desync=False)]
    reseeded = MixtureVecEnv([SharedFormationVecEnv(n_formations=2, env_kwargs=fast, desync=False),
                              SharedFormationVecEnv(n_formations=1, env_kwargs=fast, desync=False)])
    assert reseeded.seed(7) == list(range(7, 7 + 12))
    np.testing.assert_array_equal(reseeded.reset(), MixtureVecEnv(built).reset())
