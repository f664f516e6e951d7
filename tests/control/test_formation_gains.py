"""Per-formation gains of the batched controller: formation b of a batch runs gain set b, as a single
run of set b does (to 1e-12), and the sets that cannot share one batch are refused."""

from __future__ import annotations

import numpy as np
import pytest
from gymnasium.utils import seeding

import fftenv
from baselines.control.controller import GAIN_SETS, PaperController, make_gains
from fftenv.simulator import FormationSim

KW = dict(scenario="paper", control_dt=0.02, init_pose_noise=[0.3, 0.1], disturbance="random", max_cycles=60)
SEEDS = (0, 1, 2)
#: three sets each, different in every part (observers, laws, differentiator, saturation), one q_anchor per list
SETS = {
    "anchored": ["tuned_20ms", "noisy", {"base": "tuned_20ms", "b1": 20.0, "k_p": 1.0, "td_R": 10.0, "v_max": 3.0}],
    "global q frame": ["rl", {"base": "rl", "gamma1": 25.0, "k_omega": 12.0, "beta_v": 0.8}, "rl"],
}


def _run(cfg, gains, seeds, steps):
    """States and actions of ``len(seeds)`` formations (formation k from ``reset(seeds[k])``)."""
    sim = FormationSim(cfg, len(seeds))
    sim.reset(seeding.np_random(seeds[0])[0])
    for k, s in enumerate(seeds):
        sim.reset(seeding.np_random(s)[0], index=[k])
    ctrl = PaperController("fftESO", gains=gains, config=cfg)
    states, actions = [], []
    for _ in range(steps):
        a = ctrl.act_batch(sim.observe())
        sim.step(a)
        states.append(sim.s.copy())
        actions.append(a)
    return np.stack(states, 1), np.stack(actions, 1)  # (B, steps, N, ...)


@pytest.mark.parametrize("which", sorted(SETS))
def test_formation_b_of_a_batch_equals_a_single_run_with_gain_set_b(which):
    cfg = fftenv.parallel_env(**KW).config
    sets = SETS[which]
    s_batch, a_batch = _run(cfg, sets, SEEDS, 60)
    for b, (g, seed) in enumerate(zip(sets, SEEDS)):
        s_one, a_one = _run(cfg, g, (seed,), 60)
        np.testing.assert_allclose(a_batch[b], a_one[0], rtol=0, atol=1e-12)
        np.testing.assert_allclose(s_batch[b], s_one[0], rtol=0, atol=1e-12)
    # and the sets do act differently (a step reading one set for all formations would fail above)
    s_same, _ = _run(cfg, sets[0], SEEDS, 60)
    assert np.abs(s_same[1] - s_batch[1]).max() > 1e-6


def test_one_set_in_a_list_equals_the_set_itself():
    cfg = fftenv.parallel_env(**KW).config
    s_list, a_list = _run(cfg, ["tuned_20ms"], (4,), 30)
    s_one, a_one = _run(cfg, "tuned_20ms", (4,), 30)
    assert np.array_equal(s_list, s_one) and np.array_equal(a_list, a_one)


def test_per_formation_sets_are_checked():
    cfg = fftenv.parallel_env(**KW).config
    with pytest.raises(ValueError, match="q_anchor"):
        PaperController(gains=["tuned_20ms", "rl"], config=cfg)
    with pytest.raises(ValueError, match="at least one"):
        PaperController(gains=[], config=cfg)
    with pytest.raises(ValueError, match="FTESO"):  # each set is checked against the observer
        PaperController("ftESO", gains=["rl", make_gains({"base": "rl", "alpha": 0.6})], config=cfg)
    ctrl = PaperController(gains=["tuned_20ms", GAIN_SETS["noisy"]], config=cfg)
    assert ctrl.gains is GAIN_SETS["tuned_20ms"] and len(ctrl.formation_gains) == 2
    sim = FormationSim(cfg, 3)
    sim.reset(seeding.np_random(0)[0])
    with pytest.raises(ValueError, match="B = 2 formations, got B = 3"):
        ctrl.act_batch(sim.observe())
