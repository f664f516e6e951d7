"""Formation offsets ``p_id`` and the distributed formation error ``e_i^p`` of (22)."""

from __future__ import annotations

import numpy as np

from .numerics import jit

__all__ = ["formation_offsets", "formation_error", "formation_error_i", "slot_error", "slot_error_i", "FORMATION_NAMES"]

FORMATION_NAMES = ("square", "grid", "line", "wedge", "circle")
PAPER_SQUARE = np.array([[0.0, 0.0], [-3.0, 0.0], [0.0, -3.0], [-3.0, -3.0]])  # Section 4


def formation_offsets(spec, n_robots: int, spacing: float = 3.0) -> np.ndarray:
    """Offsets ``p_id`` of shape ``(N, 2)`` in the global frame (as in the paper).

    ``square``: the paper's square for N = 4, else the ``grid``; ``grid``: rows of
    ceil(sqrt(N)) robots, robot 1 at the origin, the others behind (-x) and below (-y), like the
    paper's square; ``line``: robots 1..N along -x; ``wedge``: a V behind robot 1;
    ``circle``: a regular polygon of circumradius ``spacing`` (robot 1 at angle 0).
    An ``(N, 2)`` array is taken as given.
    """
    n = int(n_robots)
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"formation: spacing must be > 0, got {spacing!r}")
    if isinstance(spec, str):
        if spec == "square" and n == 4:
            return PAPER_SQUARE * (spacing / 3.0)
        if spec in ("square", "grid"):
            cols = int(np.ceil(np.sqrt(n)))
            i = np.arange(n)
            return -spacing * np.stack((i % cols, i // cols), axis=-1).astype(float)
        if spec == "line":
            return np.stack((-spacing * np.arange(n), np.zeros(n)), axis=-1)
        if spec == "wedge":
            i = np.arange(n)
            rank = (i + 1) // 2
            side = np.where(i % 2 == 1, 1.0, -1.0)
            return np.stack((-spacing * rank, side * spacing * rank * (i > 0)), axis=-1)
        if spec == "circle":
            if n == 1:
                return np.zeros((1, 2))
            a = 2 * np.pi * np.arange(n) / n
            return spacing * np.stack((np.cos(a) - 1.0, np.sin(a)), axis=-1)
        raise ValueError(f"formation: unknown shape {spec!r}; choose one of {FORMATION_NAMES} or pass an (N, 2) array")
    try:
        arr = np.asarray(spec, dtype=float)
    except (TypeError, ValueError):
        raise TypeError(f"formation: expected a shape name or an (N, 2) array of numbers, got {spec!r}") from None
    if arr.shape != (n, 2):
        raise ValueError(f"formation: offsets must have shape ({n}, 2), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError("formation: offsets must be finite")
    return arr.copy()


@jit(inline=True)
def formation_error_i(s_i, qx, qy, ax, ay, a_i0, prx, pry):
    """(22) ``e_i^p = sum_j a_ij (p_i - p_j - p_ijd) + a_i0 (p_i - p_r - p_id)``, ``p_ijd = p_id - p_jd``,
    of one robot. With ``q = p - p_d``: ``e_i^p = s_i q_i - sum_j a_ij q_j - a_i0 p_r``, ``s_i = sum_j a_ij + a_i0``;
    ``(qx, qy) = q_i``, ``(ax, ay) = sum_j a_ij q_j``, ``(prx, pry) = p_r``."""
    return s_i * qx - ax - a_i0 * prx, s_i * qy - ay - a_i0 * pry


@jit
def _errors(q, p_r, A, s, pin, out):
    B, N = q.shape[0], q.shape[1]
    for b in range(B):
        for i in range(N):
            ax, ay = 0.0, 0.0
            for j in range(N):
                if A[i, j] != 0.0:
                    ax += A[i, j] * q[b, j, 0]
                    ay += A[i, j] * q[b, j, 1]
            out[b, i, 0], out[b, i, 1] = formation_error_i(s[i], q[b, i, 0], q[b, i, 1], ax, ay, pin[i],
                                                           p_r[b, 0], p_r[b, 1])


def formation_error(p: np.ndarray, p_d: np.ndarray, p_r: np.ndarray, H: np.ndarray,
                    pinning: np.ndarray) -> np.ndarray:
    """:func:`formation_error_i` of every robot. p: ``(B, N, 2)``, p_d: ``(N, 2)``, p_r: ``(B, 2)``,
    ``H = L + diag(a_i0)``; returns ``(B, N, 2)``."""
    H = np.asarray(H, float)
    pin = np.ascontiguousarray(pinning, dtype=float)
    A = np.ascontiguousarray(np.diag(np.diag(H)) - H)  # a_ij off the diagonal
    s = np.ascontiguousarray(np.diag(H))  # s_i = sum_j a_ij + a_i0
    q = np.ascontiguousarray(np.asarray(p, float) - p_d)
    out = np.empty(q.shape)
    _errors(q, np.ascontiguousarray(p_r, dtype=float), A, s, pin, out)
    return out


@jit(inline=True)
def slot_error_i(px, py, pdx, pdy, prx, pry):
    """``p_i - p_id - p_r``: the robot's offset from its own slot (the reward's slot term, the arena rule)."""
    return (px - pdx) - prx, (py - pdy) - pry


@jit
def _slots(p, p_d, p_r, out):
    for b in range(p.shape[0]):
        for i in range(p.shape[1]):
            out[b, i, 0], out[b, i, 1] = slot_error_i(p[b, i, 0], p[b, i, 1], p_d[i, 0], p_d[i, 1], p_r[b, 0], p_r[b, 1])


def slot_error(p: np.ndarray, p_d: np.ndarray, p_r: np.ndarray) -> np.ndarray:
    """:func:`slot_error_i` of every robot: p ``(B, N, 2)`` (or ``(B, N, 5)`` states), p_d ``(N, 2)``,
    p_r ``(B, 2)``; returns ``(B, N, 2)``."""
    p = np.asarray(p, float)
    out = np.empty(p.shape[:2] + (2,))
    _slots(p, np.ascontiguousarray(p_d, dtype=float), np.ascontiguousarray(p_r, dtype=float), out)
    return out
