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
