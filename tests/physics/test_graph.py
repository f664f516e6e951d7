"""The communication graph: Assumption 1 validation, L, B, H, s_i and the named topologies."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fftenv.graph import GRAPH_NAMES, Graph, make_graph


def reachable(A, pin):
    """Brute force: robots reachable from the leader by powers of the (leader-augmented) adjacency."""
    n = len(pin)
    reach = pin > 0
    for _ in range(n):
        reach = reach | ((A > 0) @ reach > 0)
    return reach


@pytest.mark.parametrize("name", GRAPH_NAMES)
@pytest.mark.parametrize("n", [1, 2, 5, 16])
def test_named_topologies_satisfy_assumption_1(name, n):
    g = make_graph(name, n, rng=np.random.default_rng(n))
    assert g.n == n and g.name == name
    assert np.all(reachable(g.adjacency, g.pinning))
    assert np.all(np.diag(g.adjacency) == 0)
    np.testing.assert_array_equal(g.pinning, np.eye(n)[0])  # only robot 1 hears the leader
    # H = L + B is nonsingular under Assumption 1 (Lemma in Section 2.1), with eigenvalues in the right half plane
    assert np.all(np.linalg.eigvals(g.H).real > 0)


def test_chain_and_tree_edges():
    A = make_graph("chain", 4).adjacency
    np.testing.assert_array_equal(np.argwhere(A), [[1, 0], [2, 1], [3, 2]])  # 1->2->3->4
    T = make_graph("tree", 7).adjacency
    for i in range(1, 7):  # robot i+1 receives from robot floor((i+1)/2)
        assert np.flatnonzero(T[i]).tolist() == [(i + 1) // 2 - 1]
    C = make_graph("complete", 4)
    assert C.max_in_degree == 3 and C.n_edges == 12 + 1


def test_random_tree_is_seeded_and_a_tree():
    a = make_graph("random_tree", 10, rng=np.random.default_rng(5))
    b = make_graph("random_tree", 10, rng=np.random.default_rng(5))
    assert a == b and hash(a) == hash(b)
    assert np.all(a.adjacency.sum(axis=1)[1:] == 1)  # every robot but 1 has exactly one parent
    assert all(np.flatnonzero(a.adjacency[i])[0] < i for i in range(1, 10))  # parents come earlier
    seen = {make_graph("random_tree", 10, rng=np.random.default_rng(s)) for s in range(20)}
    assert len(seen) > 1


def test_laplacian_H_and_s(rng):
    A = np.array([[0, 0, 0], [2.0, 0, 0], [1.0, 0.5, 0]])
    g = Graph(A, [1.0, 0.0, 0.0])
    L = np.array([[0, 0, 0], [-2.0, 2.0, 0], [-1.0, -0.5, 1.5]])
    np.testing.assert_array_equal(g.laplacian, L)
    np.testing.assert_array_equal(g.laplacian.sum(axis=1), 0.0)
    np.testing.assert_array_equal(g.H, L + np.diag([1.0, 0, 0]))
    np.testing.assert_array_equal(g.s, [1.0, 2.0, 1.5])  # s_i = sum_j a_ij + a_i0
    assert [nb.tolist() for nb in g.in_neighbours] == [[], [0], [0, 1]]
    assert g.max_in_degree == 2 and g.n_edges == 4


def test_graph_arrays_are_read_only():
    g = make_graph("chain", 3)
    for arr in (g.adjacency, g.pinning, g.laplacian, g.H):
        with pytest.raises(ValueError, match="read-only"):
            arr[(0,) * arr.ndim] = 5.0
    # the caller's arrays are copied, not frozen
    A = np.zeros((2, 2))
    A[1, 0] = 1
    Graph(A, np.array([1.0, 0.0]))
    A[0, 1] = 1.0


def test_round_trip_through_dict():
    g = make_graph("tree", 6)
    h = make_graph(g.to_dict(), 6)
    assert g == h and h.name == "tree"
    assert "0->1" in repr(g) and "1->2" in repr(g)


@pytest.mark.parametrize("adjacency, pinning, match", [
    ([[0, 0], [0, 0]], [1, 0], r"robot_2 is not reachable from the leader \(Assumption 1"),
    ([[0, 1], [1, 0]], [0, 0], r"robot_1, robot_2 are not reachable"),
    ([[0, 0, 0], [0, 0, 1], [0, 1, 0]], [1, 0, 0], r"robot_2, robot_3 are not reachable"),
    # edges point the wrong way: robot 1 receives from robot 2, and robot 2 hears nobody
    ([[0, 1], [0, 0]], [1, 0], r"robot_2 is not reachable"),
    ([[1, 0], [1, 0]], [1, 0], "zero diagonal"),
    ([[0, -1], [1, 0]], [1, 0], ">= 0"),
    ([[0, 0], [1, 0]], [-1, 0], ">= 0"),
    ([[0, np.nan], [1, 0]], [1, 0], "finite"),
    ([[0, 0], [1, 0]], [1, np.inf], "finite"),
    ([[0, 0, 0], [1, 0, 0]], [1, 0], "square"),
    ([[0, 0], [1, 0]], [1, 0, 0], r"pinning must have shape \(2,\)"),
    ([[0, 0], [1, 0]], 1.0, "pinning must have shape"),
    (np.zeros((0, 0)), [], "N >= 1"),
])
def test_invalid_graphs_raise(adjacency, pinning, match):
    with pytest.raises(ValueError, match=match):
        Graph(np.asarray(adjacency, dtype=float), np.asarray(pinning, dtype=float))
    with pytest.raises(ValueError, match="graph: "):
        make_graph({"adjacency": adjacency, "pinning": pinning}, np.shape(adjacency)[0] or 1)


def test_make_graph_rejects_bad_specs():
    with pytest.raises(ValueError, match="graph: unknown topology 'ring'"):
        make_graph("ring", 3)
    with pytest.raises(ValueError, match="graph: a mapping needs exactly"):
        make_graph({"adjacency": [[0]]}, 1)
    with pytest.raises(ValueError, match="graph: a mapping needs exactly"):
        make_graph({"adjacency": [[0]], "pinning": [1], "weights": 1}, 1)
    with pytest.raises(ValueError, match="graph: adjacency is 2x2 but n_robots=3"):
        make_graph({"adjacency": [[0, 0], [1, 0]], "pinning": [1, 0]}, 3)
    with pytest.raises(ValueError, match="graph: has 3 robots but n_robots=4"):
        make_graph(make_graph("chain", 3), 4)
    with pytest.raises(TypeError, match="graph: expected a name"):
        make_graph(42, 3)


@given(st.integers(1, 12), st.data())
def test_random_adjacency_validation_agrees_with_brute_force(n, data):
    """Graph() accepts exactly the graphs in which every robot is reachable from the leader."""
    A = np.array(data.draw(st.lists(st.lists(st.sampled_from([0.0, 0.0, 1.0, 0.5]), min_size=n, max_size=n),
                                    min_size=n, max_size=n)))
    np.fill_diagonal(A, 0.0)
    pin = np.array(data.draw(st.lists(st.sampled_from([0.0, 0.0, 1.0]), min_size=n, max_size=n)))
    ok = bool(np.all(reachable(A, pin)))
    if ok:
        g = Graph(A, pin)
        assert np.all(np.linalg.eigvals(g.H).real > 0)
    else:
        with pytest.raises(ValueError, match="not reachable from the leader"):
            Graph(A, pin)
