"""Formation offsets p_id and the distributed formation error (22)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fftenv.formation import FORMATION_NAMES, PAPER_SQUARE, formation_error, formation_offsets, slot_error
from fftenv.graph import GRAPH_NAMES, make_graph


def literal_22(p, p_d, p_r, A, a0):
    """(22) as printed: e_i = sum_j a_ij (p_i - p_j - p_ijd) + a_i0 (p_i - p_r - p_id), p_ijd = p_id - p_jd."""
    B, N = p.shape[:2]
    e = np.zeros((B, N, 2))
    for b in range(B):
        for i in range(N):
            for j in range(N):
                e[b, i] += A[i, j] * (p[b, i] - p[b, j] - (p_d[i] - p_d[j]))
            e[b, i] += a0[i] * (p[b, i] - p_r[b] - p_d[i])
    return e


@pytest.mark.parametrize("graph", GRAPH_NAMES)
@pytest.mark.parametrize("n", [1, 3, 6])
def test_22_equals_the_sum_form(graph, n, rng):
    g = make_graph(graph, n, rng=rng)
    p = rng.normal(size=(3, n, 2)) * 5
    p_d = formation_offsets("grid", n)
    p_r = rng.normal(size=(3, 2))
    np.testing.assert_allclose(formation_error(p, p_d, p_r, g.H, g.pinning),
                               literal_22(p, p_d, p_r, g.adjacency, g.pinning), rtol=1e-12, atol=1e-12)


@given(st.integers(1, 8), st.integers(0, 2**31 - 1))
def test_22_sum_form_weighted_graphs(n, seed):
    rng = np.random.default_rng(seed)
    A = rng.uniform(0, 2, (n, n)) * (rng.uniform(size=(n, n)) < 0.5)
    np.fill_diagonal(A, 0)
    a0 = np.ones(n) * rng.uniform(0.5, 2.0)  # everyone pinned: Assumption 1 holds
    p, p_d, p_r = rng.normal(size=(2, n, 2)), rng.normal(size=(n, 2)), rng.normal(size=(2, 2))
    H = np.diag(A.sum(1)) - A + np.diag(a0)
    np.testing.assert_allclose(formation_error(p, p_d, p_r, H, a0), literal_22(p, p_d, p_r, A, a0), atol=1e-10)


@pytest.mark.parametrize("graph", GRAPH_NAMES)
def test_error_vanishes_exactly_in_formation(graph, rng):
    n = 5
    g = make_graph(graph, n, rng=rng)
    p_d = formation_offsets("wedge", n)
    p_r = rng.normal(size=(2, 2))
    p = p_r[:, None, :] + p_d  # every robot in its slot
    np.testing.assert_allclose(formation_error(p, p_d, p_r, g.H, g.pinning), 0.0, atol=1e-12)
    np.testing.assert_allclose(slot_error(p, p_d, p_r), 0.0, atol=1e-12)
    # a rigid shift of the whole team is seen only by the robots that hear the leader
    e = formation_error(p + [1.0, -2.0], p_d, p_r, g.H, g.pinning)
    np.testing.assert_allclose(e[:, 0], [[1.0, -2.0]] * 2)
    np.testing.assert_allclose(e[:, 1:], 0.0, atol=1e-12)


def test_paper_square_and_shapes():
    np.testing.assert_array_equal(formation_offsets("square", 4), [[0, 0], [-3, 0], [0, -3], [-3, -3]])
    np.testing.assert_array_equal(PAPER_SQUARE, formation_offsets("square", 4))
    np.testing.assert_allclose(formation_offsets("square", 4, spacing=1.5), PAPER_SQUARE / 2)
    assert formation_offsets("square", 5).tolist() == formation_offsets("grid", 5).tolist()
    np.testing.assert_array_equal(formation_offsets("line", 3), [[0, 0], [-3, 0], [-6, 0]])
    circ = formation_offsets("circle", 6, spacing=2.0)
    np.testing.assert_allclose(np.linalg.norm(circ - [-2.0, 0.0], axis=1), 2.0)
    np.testing.assert_array_equal(formation_offsets("circle", 1), [[0, 0]])


@pytest.mark.parametrize("name", FORMATION_NAMES)
@pytest.mark.parametrize("n", [1, 2, 4, 7, 32])
def test_named_shapes(name, n):
    off = formation_offsets(name, n)
    assert off.shape == (n, 2) and np.all(np.isfinite(off))
    np.testing.assert_array_equal(off[0], [0.0, 0.0])  # robot 1 sits at the leader's point
    if n > 1:  # no two robots share a slot
        d = np.linalg.norm(off[:, None] - off[None], axis=-1) + np.eye(n)
        assert d.min() > 0.1


def test_custom_offsets_are_copied():
    arr = np.array([[0.0, 0.0], [1.0, 2.0]])
    off = formation_offsets(arr, 2)
    arr[1] = 9.0
    np.testing.assert_array_equal(off[1], [1.0, 2.0])


@pytest.mark.parametrize("spec, n, match", [
    ("hexagon", 3, "formation: unknown shape 'hexagon'"),
    (np.zeros((3, 2)), 4, r"formation: offsets must have shape \(4, 2\)"),
    (np.zeros((4, 3)), 4, r"formation: offsets must have shape \(4, 2\)"),
    ([[0, 0], [np.nan, 1]], 2, "formation: offsets must be finite"),
    ([[0, 0], [np.inf, 1]], 2, "formation: offsets must be finite"),
])
def test_bad_formations(spec, n, match):
    with pytest.raises(ValueError, match=match):
        formation_offsets(spec, n)


@pytest.mark.parametrize("spacing", [0.0, -1.0, np.nan, np.inf])
def test_bad_spacing(spacing):
    with pytest.raises(ValueError, match="formation: spacing must be > 0"):
        formation_offsets("grid", 3, spacing=spacing)
