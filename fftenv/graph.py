"""Directed communication graph with a virtual leader (node 0), Section 2.1.

``adjacency[i, j] = a_ij > 0`` means robot i+1 receives from robot j+1 (j+1 is an
in-neighbour of i+1); ``pinning[i] = a_i0 > 0`` means robot i+1 hears the leader.
``L`` is the Laplacian of the follower subgraph, ``B = diag(pinning)``, ``H = L + B``.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Graph", "make_graph", "GRAPH_NAMES"]

GRAPH_NAMES = ("chain", "tree", "complete", "random_tree")


@dataclass(frozen=True, eq=False)
class Graph:
    """A validated communication graph. Raises ``ValueError`` unless Assumption 1 holds."""

    adjacency: np.ndarray  # (N, N), a_ij
    pinning: np.ndarray  # (N,), a_i0
    name: str = "custom"
    _cache: dict = field(default_factory=dict, init=False, repr=False)

    def __post_init__(self):
        A = np.array(self.adjacency, dtype=float)
        b = np.array(self.pinning, dtype=float).reshape(-1) if np.ndim(self.pinning) else None
        if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] < 1:
            raise ValueError(f"graph: adjacency must be a square (N, N) array with N >= 1, got shape {A.shape}")
        n = A.shape[0]
        if b is None or b.shape != (n,):
            raise ValueError(f"graph: pinning must have shape ({n},) to match adjacency, got {np.shape(self.pinning)}")
        if not (np.all(np.isfinite(A)) and np.all(np.isfinite(b))):
            raise ValueError("graph: adjacency and pinning must be finite")
        if np.any(A < 0) or np.any(b < 0):
            raise ValueError("graph: weights a_ij and a_i0 must be >= 0")
        if np.any(np.diag(A) != 0):
            raise ValueError("graph: adjacency must have a zero diagonal (no self-loops)")
        A.setflags(write=False)
        b.setflags(write=False)
        object.__setattr__(self, "adjacency", A)
        object.__setattr__(self, "pinning", b)
        unreached = self._unreachable()
        if unreached:
            names = ", ".join(f"robot_{i + 1}" for i in unreached)
            raise ValueError(
                f"graph: {names} {'is' if len(unreached) == 1 else 'are'} not reachable from the leader "
                "(Assumption 1: a directed spanning tree rooted at the virtual leader)")

    def _unreachable(self) -> list[int]:
        n = self.n
        reached = self.pinning > 0
        frontier = list(np.flatnonzero(reached))
        while frontier:
            j = frontier.pop()
            for i in np.flatnonzero(self.adjacency[:, j] > 0):  # i receives from j
                if not reached[i]:
                    reached[i] = True
                    frontier.append(i)
        return [int(i) for i in np.flatnonzero(~reached)][:n]

    @property
    def n(self) -> int:
        return self.adjacency.shape[0]

    @property
    def laplacian(self) -> np.ndarray:
        """``L``: ``l_ii = sum_j a_ij``, ``l_ij = -a_ij``."""
        if "L" not in self._cache:
            L = -self.adjacency.copy()
            L[np.diag_indices(self.n)] = self.adjacency.sum(axis=1)
            L.setflags(write=False)
            self._cache["L"] = L
        return self._cache["L"]

    @property
    def H(self) -> np.ndarray:
        """``H = L + B``."""
        if "H" not in self._cache:
            H = self.laplacian + np.diag(self.pinning)
            H.setflags(write=False)
            self._cache["H"] = H
        return self._cache["H"]

    @property
    def s(self) -> np.ndarray:
        """``s_i = sum_j a_ij + a_i0`` of (23)."""
        return self.adjacency.sum(axis=1) + self.pinning

    @property
    def in_neighbours(self) -> list[np.ndarray]:
        """For each robot, the indices j of the robots it receives from."""
        return [np.flatnonzero(row > 0) for row in self.adjacency]

    @property
    def max_in_degree(self) -> int:
        return int((self.adjacency > 0).sum(axis=1).max(initial=0))

    @property
    def n_edges(self) -> int:
        return int((self.adjacency > 0).sum() + (self.pinning > 0).sum())

    def to_dict(self) -> dict:
        return {"adjacency": self.adjacency.tolist(), "pinning": self.pinning.tolist(), "name": self.name}

    def __eq__(self, other):
        return (isinstance(other, Graph) and np.array_equal(self.adjacency, other.adjacency)
                and np.array_equal(self.pinning, other.pinning))

    def __hash__(self):
        return hash((self.adjacency.tobytes(), self.pinning.tobytes()))

    def __repr__(self):
        edges = [f"{j + 1}->{i + 1}" for i, j in zip(*np.nonzero(self.adjacency))]
        pins = [f"0->{i + 1}" for i in np.flatnonzero(self.pinning)]
        return f"Graph({self.name!r}, N={self.n}, edges=[{', '.join(pins + edges)}])"


def make_graph(spec, n_robots: int, rng: np.random.Generator | None = None) -> Graph:
    """Build a graph from a name or a ``{"adjacency": ..., "pinning": ...}`` mapping.

    Named topologies (the leader is heard by robot 1 only):
    ``chain``: 0 -> 1 -> 2 -> ... -> N (the paper's default, see docs/paper-notes.md);
    ``tree``: binary tree, robot i (i >= 2) receives from robot floor(i / 2);
    ``complete``: every robot receives from every other robot;
    ``random_tree``: robot i (i >= 2) receives from one robot drawn uniformly from 1..i-1
    (needs ``rng``; drawn once, when the env is built).
    """
    if isinstance(spec, Graph):
        if spec.n != n_robots:
            raise ValueError(f"graph: has {spec.n} robots but n_robots={n_robots}")
        return spec
    n = int(n_robots)
    pin = np.zeros(n)
    pin[0] = 1.0
    A = np.zeros((n, n))
    if isinstance(spec, str):
        if spec == "chain":
            A[np.arange(1, n), np.arange(n - 1)] = 1.0
        elif spec == "tree":
            for i in range(1, n):
                A[i, (i + 1) // 2 - 1] = 1.0
        elif spec == "complete":
            A[:] = 1.0
            np.fill_diagonal(A, 0.0)
        elif spec == "random_tree":
            rng = rng if rng is not None else np.random.default_rng(0)
            for i in range(1, n):
                A[i, rng.integers(0, i)] = 1.0
        else:
            raise ValueError(f"graph: unknown topology {spec!r}; choose one of {GRAPH_NAMES} or pass "
                             "{'adjacency': (N, N), 'pinning': (N,)}")
        return Graph(A, pin, name=spec)
    if isinstance(spec, dict):
        unknown = set(spec) - {"adjacency", "pinning", "name"}
        if unknown or "adjacency" not in spec or "pinning" not in spec:
            raise ValueError(f"graph: a mapping needs exactly the keys 'adjacency' and 'pinning' (and optional 'name'), got {sorted(spec)}")
        arrays = {}
        for key in ("adjacency", "pinning"):
            try:
                arrays[key] = np.asarray(spec[key], dtype=float)
            except (TypeError, ValueError):
                raise TypeError(f"graph: {key} must be a regular numeric array, got {spec[key]!r}") from None
        g = Graph(arrays["adjacency"], arrays["pinning"], name=spec.get("name", "custom"))
        if g.n != n:
            raise ValueError(f"graph: adjacency is {g.n}x{g.n} but n_robots={n}")
        return g
    raise TypeError(f"graph: expected a name, a mapping or a Graph, got {type(spec).__name__}")
