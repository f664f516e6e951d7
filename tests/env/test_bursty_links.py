"""Bursty links (``comm.gilbert_elliott``): the two-state channel's long-run statistics against
the Markov chain's theory, reproducibility, validation and the API checkers."""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

with warnings.catch_warnings():  # pettingzoo.test imports a deprecated classic env at import time
    warnings.simplefilter("ignore")
    from pettingzoo.test import parallel_api_test

import fftenv
from fftenv.config import make_config
from fftenv.graph import make_graph
from fftenv.gym_env import PathFormationGymEnv
from fftenv.imperfections import CommModel, GilbertElliott
from fftenv.observations import neighbour_table
from fftenv.sensing import Links
from fftenv.simulator import FormationSim
from fftenv_helpers import FAST, strict_warnings

GE = {"p_gb": 0.05, "p_bg": 0.2, "loss_good": 0.05, "loss_bad": 0.8}
BURSTY = dict(FAST, max_cycles=12, comm={"delay": [[0, 0, 0, 0], [5, 0, 0, 0], [0, 7, 0, 0], [0, 0, 10, 0]],
                                         "gilbert_elliott": GE})


def _losses(spec, B=200, T=2000, seed=0):
    """``(chains, T)`` loss indicators of every used slot of a 4-robot chain's links."""
    graph = make_graph("chain", 4)
    comm = CommModel.from_spec(spec, 4, graph)
    slots, mask = neighbour_table(graph.adjacency, 1)
    links, rng = Links(comm, graph, slots, mask, B), np.random.default_rng(seed)
    links.reset(np.zeros((B, 4, 3)), np.arange(B), full=True, rng=rng)
    lost = np.empty((T, B) + slots.shape, dtype=bool)
    for k in range(T):
        links.deliver(np.zeros((B, 4, 3)), np.zeros(B), rng)
        lost[k] = ~links.delivered
    return lost[:, :, mask > 0].reshape(T, -1).T


def test_stationary_loss_rate_matches_the_chain():
    ge = GilbertElliott.from_spec(GE)
    lost = _losses({"gilbert_elliott": GE})
    M, T = lost.shape
    pb, lam, dl = ge.stationary_bad, 1.0 - ge.p_gb - ge.p_bg, ge.loss_bad - ge.loss_good
    ell = ge.loss_rate
    assert ell == pytest.approx(0.8 * 0.05 + 0.2 * 0.8)
    # the chains start stationary; per chain, Var(mean) = [l (1 - l) + 2 dl^2 pb (1 - pb) lam / (1 - lam)] / T
    # (the losses' lag-k covariance is dl^2 pb (1 - pb) lam^k), over M independent chains
    sd = np.sqrt((ell * (1 - ell) + 2 * dl ** 2 * pb * (1 - pb) * lam / (1 - lam)) / (T * M))
    assert abs(lost.mean() - ell) < 5 * sd


def test_mean_burst_length_is_one_over_p_bg_on_gilberts_channel():
    spec = {"p_gb": 0.05, "p_bg": 0.25}  # loss_good = 0, loss_bad = 1: a lost run is a bad sojourn
    lost = _losses({"gilbert_elliott": spec}, B=100, T=3000)
    runs = []
    for row in lost.astype(np.int8):
        d = np.diff(np.concatenate(([0], row, [0])))
        start, end = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
        keep = (start > 0) & (end < row.size)  # runs cut by the window's ends are not whole sojourns
        runs.append(end[keep] - start[keep])
    runs = np.concatenate(runs)
    p = spec["p_bg"]
    sd = np.sqrt((1 - p) / p ** 2 / runs.size)  # geometric sojourns: Var = (1 - p) / p^2
    assert runs.size > 5000
    assert abs(runs.mean() - 1 / p) < 5 * sd
    assert lost.mean() == pytest.approx(0.05 / 0.3, abs=0.01)


def test_bursty_episodes_are_reproducible_bit_for_bit():
    def roll(seed):
        sim = FormationSim(make_config("paper", **{k: v for k, v in BURSTY.items() if k != "max_cycles"}), 8)
        sim.reset(np.random.default_rng(seed))
        out = []
        for _ in range(40):
            sim.step(np.full((8, 4, 2), 0.3))
            out.append(np.concatenate([sim.observe().ravel(), sim.links()["delivered"].ravel()]))
        return np.array(out)

    a, b = roll(5), roll(5)
    np.testing.assert_array_equal(a, b)
    assert not np.array_equal(a, roll(6))


def test_the_link_delays_apply_with_bursts():
    cfg = make_config("paper", **{k: v for k, v in BURSTY.items() if k != "max_cycles"})
    sim = FormationSim(cfg, 1)
    sim.reset(np.random.default_rng(0))
    np.testing.assert_array_equal(sim.links()["delay"][:, 0], [0, 5, 7, 10])


@pytest.mark.parametrize("spec, match", [
    ({"p_gb": 0.1}, r"comm.gilbert_elliott.p_bg is required"),
    ({"p_gb": 0.0, "p_bg": 0.2}, r"comm.gilbert_elliott.p_gb must be a transition probability in \(0, 1\]"),
    ({"p_gb": 0.1, "p_bg": 1.5}, r"comm.gilbert_elliott.p_bg must be a transition probability"),
    ({"p_gb": 0.1, "p_bg": 0.2, "loss_good": 1.0}, r"comm.gilbert_elliott.loss_good must be a probability in \[0, 1\)"),
    ({"p_gb": 0.1, "p_bg": 0.2, "loss_bad": -0.1}, r"comm.gilbert_elliott.loss_bad must be a probability"),
    ({"p_gb": 0.1, "p_bg": 0.2, "loss_good": 0.5, "loss_bad": 0.4}, r"loss_bad >= loss_good"),
    ({"p_gb": 0.1, "p_bg": 0.2, "burst": 3}, r"comm.gilbert_elliott: unknown key"),
])
def test_bad_channel_parameters_name_the_parameter_and_rule(spec, match):
    with pytest.raises(ValueError, match=match):
        make_config("paper", comm={"gilbert_elliott": spec})


def test_dropout_and_bursts_exclude_each_other_and_the_spec_round_trips():
    with pytest.raises(ValueError, match="dropout and gilbert_elliott exclude each other"):
        make_config("paper", comm={"dropout": 0.1, "gilbert_elliott": GE})
    cfg = make_config("paper", comm={"gilbert_elliott": GE})
    assert make_config(cfg.to_kwargs()).comm.gilbert_elliott == cfg.comm.gilbert_elliott


def test_parallel_api_test_with_bursty_links():
    with strict_warnings():
        parallel_api_test(fftenv.parallel_env(**BURSTY), num_cycles=15)


def test_gymnasium_check_env_with_bursty_links():
    with strict_warnings():
        check_env(PathFormationGymEnv(**BURSTY), skip_render_check=True)
