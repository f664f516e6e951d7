"""Disturbance families: the paper's d_i(t), seeded random draws, statistics and validation."""

from __future__ import annotations

import numpy as np
import pytest

from fftenv.disturbances import (
    ConstantDisturbance,
    Disturbance,
    NoDisturbance,
    PaperDisturbance,
    RandomDisturbance,
    SinusoidDisturbance,
    evaluate,
    make_disturbance,
)


def batch(c):
    """Add a batch axis of one to sampled coefficients."""
    return type(c)(c.c[None], c.A[None], c.w[None], c.phi[None])


def series(dist, n, t, seed=0):
    c = batch(dist.sample(np.random.default_rng(seed), n))
    return np.stack([evaluate(c, np.array([tk]))[0] for tk in t])  # (T, N, 2)


def test_paper_disturbances_are_section_4():
    t = np.linspace(0, 10, 101)
    d = series(PaperDisturbance(), 6, t)
    expect = [
        (4 * np.cos(t), 2 * np.sin(t)),
        (2 + 4 * np.sin(2 * t), 2 * np.cos(2 * t)),
        (-2 + 3 * np.sin(t), -1 + 2 * np.cos(3 * t)),
        (2 + 3 * np.sin(4 * t), 1 + 2 * np.cos(4 * t)),
    ]
    for i in range(6):  # robots 5, 6 reuse d_1, d_2
        np.testing.assert_allclose(d[:, i, 0], expect[i % 4][0], atol=1e-12)
        np.testing.assert_allclose(d[:, i, 1], expect[i % 4][1], atol=1e-12)
    np.testing.assert_allclose(series(PaperDisturbance(scale=0.5), 4, t), 0.5 * d[:, :4], atol=1e-12)


def test_none_and_constant():
    t = np.linspace(0, 3, 7)
    np.testing.assert_array_equal(series(NoDisturbance(), 3, t), 0.0)
    np.testing.assert_array_equal(series(ConstantDisturbance([1.0, -2.0]), 3, t), np.broadcast_to([1.0, -2.0], (7, 3, 2)))
    per_robot = np.array([[1.0, 2.0], [3.0, 4.0]])
    np.testing.assert_array_equal(series(ConstantDisturbance(per_robot), 2, t)[3], per_robot)
    drawn = series(ConstantDisturbance(high=(2.0, 1.0)), 50, t)
    assert np.all(drawn == drawn[0])  # constant in time
    assert np.all(np.abs(drawn[0]) <= [2.0, 1.0]) and np.std(drawn[0, :, 0]) > 0.3


def test_sinusoid_formula():
    dist = SinusoidDisturbance(amplitudes=[[2.0, 1.0], [0.5, 0.25]], freqs=[[1.0, 2.0], [3.0, 5.0]],
                               phases=[[0.1, 0.2], [0.3, 0.4]], offset=(1.0, -1.0))
    t = np.linspace(0, 5, 11)
    d = series(dist, 3, t)
    np.testing.assert_allclose(d[:, 1, 0], 1 + 2 * np.sin(t + 0.1) + 0.5 * np.sin(3 * t + 0.3), atol=1e-12)
    np.testing.assert_allclose(d[:, 2, 1], -1 + np.sin(2 * t + 0.2) + 0.25 * np.sin(5 * t + 0.4), atol=1e-12)


def test_random_disturbance_is_seeded():
    dist = RandomDisturbance()
    t = np.linspace(0, 20, 400)
    a, b, c = series(dist, 4, t, seed=1), series(dist, 4, t, seed=1), series(dist, 4, t, seed=2)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)
    assert not np.allclose(a[:, 0], a[:, 1])  # robots get independent draws
    assert dist.random and not PaperDisturbance.random and not ConstantDisturbance([1, 1]).random
    assert ConstantDisturbance().random


def test_random_disturbance_statistics():
    """RMS per channel is ``std`` (over many robots and a long window), frequencies in (0, f_max]."""
    dist = RandomDisturbance(std=(2.0, 0.5), f_max=3.0, n_components=8, bias_std=(0.0, 0.0))
    c = dist.sample(np.random.default_rng(0), 200)
    assert np.all((c.w > 0) & (c.w <= 3.0))
    np.testing.assert_allclose(np.sqrt(np.sum(c.A ** 2, axis=-1) / 2), [[2.0, 0.5]] * 200)
    d = series(dist, 200, np.linspace(0, 200, 2001))
    rms = np.sqrt(np.mean(d ** 2, axis=(0, 1)))
    np.testing.assert_allclose(rms, [2.0, 0.5], rtol=0.1)
    biased = RandomDisturbance(std=(0.0, 0.0), bias_std=(1.0, 3.0)).sample(np.random.default_rng(0), 2000)
    np.testing.assert_allclose(np.std(biased.c, axis=0), [1.0, 3.0], rtol=0.1)


def test_evaluate_batches_over_time():
    dist = PaperDisturbance()
    one = dist.sample(np.random.default_rng(0), 4)
    c = type(one)(*(np.stack([getattr(one, k)] * 3) for k in ("c", "A", "w", "phi")))
    t = np.array([0.0, 1.0, 2.5])
    d = evaluate(c, t)
    assert d.shape == (3, 4, 2)
    for b in range(3):
        np.testing.assert_allclose(d[b], evaluate(batch(one), t[b:b + 1])[0])


def test_make_disturbance_specs():
    assert isinstance(make_disturbance("paper"), PaperDisturbance)
    assert isinstance(make_disturbance(None), NoDisturbance)
    inst = RandomDisturbance(std=(1.0, 1.0))
    assert make_disturbance(inst) is inst
    d = make_disturbance({"type": "random", "std": (1.0, 0.5), "f_max": 2.0})
    assert isinstance(d, RandomDisturbance) and d.f_max == 2.0
    assert "RandomDisturbance(" in repr(d)
    spec = {"type": "constant", "value": [1.0, 2.0]}
    make_disturbance(spec)
    assert spec == {"type": "constant", "value": [1.0, 2.0]}  # the caller's dict is not consumed


@pytest.mark.parametrize("spec, exc, match", [
    ("storm", ValueError, "disturbance: unknown family 'storm'"),
    ({"type": "storm"}, ValueError, "disturbance: 'type' must be one of"),
    ({"std": 1.0}, ValueError, "disturbance: 'type' must be one of"),
    ({"type": "random", "sdt": 1.0}, TypeError, "disturbance: bad arguments for 'random'"),
    ({"type": "paper", "scale": -1.0}, ValueError, "disturbance: scale must be finite and >= 0"),
    ({"type": "paper", "scale": np.nan}, ValueError, "disturbance: scale"),
    ({"type": "constant", "value": [1.0, 2.0, 3.0]}, ValueError, "disturbance: constant value"),
    ({"type": "constant", "value": [1.0, np.inf]}, ValueError, "disturbance: constant value"),
    ({"type": "constant", "high": [-1.0, 1.0]}, ValueError, "disturbance: high"),
    ({"type": "sinusoid", "amplitudes": [[1.0, 2.0]], "freqs": [[1.0, 2.0], [3.0, 4.0]]}, ValueError, "disturbance: freqs"),
    ({"type": "sinusoid", "amplitudes": [[1.0, 2.0, 3.0]], "freqs": [[1.0, 2.0, 3.0]]}, ValueError, "disturbance: amplitudes"),
    ({"type": "sinusoid", "amplitudes": [[np.nan, 2.0]], "freqs": [[1.0, 2.0]]}, ValueError, "disturbance: amplitudes must be finite"),
    ({"type": "sinusoid", "offset": [1.0]}, ValueError, "disturbance: offset"),
    ({"type": "random", "std": [-1.0, 1.0]}, ValueError, "disturbance: std"),
    ({"type": "random", "std": [np.nan, 1.0]}, ValueError, "disturbance: std"),
    ({"type": "random", "bias_std": [-1.0, 0.0]}, ValueError, "disturbance: bias_std"),
    ({"type": "random", "bias_std": [np.nan, 0.0]}, ValueError, "disturbance: bias_std"),
    ({"type": "random", "bias_std": [np.inf, 0.0]}, ValueError, "disturbance: bias_std"),
    ({"type": "random", "f_max": 0.0}, ValueError, "disturbance: f_max"),
    ({"type": "random", "n_components": 0}, ValueError, "disturbance: n_components"),
    ({"type": "random", "n_components": 2.5}, ValueError, "disturbance: n_components"),
    (3.0, TypeError, "disturbance: expected a name"),
])
def test_bad_disturbance_specs(spec, exc, match):
    with pytest.raises(exc, match=match):
        make_disturbance(spec)


def test_constant_rows_must_match_n_robots_at_construction():
    """A per-robot constant with the wrong number of rows fails when the env is built, not at reset."""
    import fftenv

    with pytest.raises(ValueError, match="disturbance: constant value has 3 rows, n_robots=4"):
        fftenv.parallel_env(disturbance={"type": "constant", "value": np.ones((3, 2))})


def test_base_class_is_abstract():
    with pytest.raises(NotImplementedError):
        Disturbance().sample(np.random.default_rng(0), 2)
