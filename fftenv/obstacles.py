"""Static circular obstacles and the robots' footprints: the layouts, the contact test and the
per-robot observation of the nearest objects.

The paper has no obstacles; they are an env option (``obstacles=``, ``contact=``). An obstacle is
a disc ``(x, y, r)``; a robot is a disc of radius ``R_b`` around its position (default Table 1's
``R``, half the axle: the robot's width is ``2R``). The layouts:

* a list ``[[x, y, r], ...]``, the same every episode;
* ``{"type": "corridor", "gates": G, "gap": [lo, hi], "radius": r, "phi": [phi0, phi1]}``: G gates
  at path parameters spread evenly over ``[phi0, phi1]`` (each jittered by a tenth of the spacing).
  A gate is two discs on the path's normal through the formation's centre line
  ``p_r(phi) + mean(p_id)``, their surfaces ``gap`` apart (drawn per gate and episode);
* ``{"type": "field", "count": M, "radius": [lo, hi], "band": d, "phi": [phi0, phi1]}``: M discs at
  path parameters uniform in ``[phi0, phi1]``, offset along the normal uniformly in ``[-d, d]``.

Drawn layouts come from the episode's generator at reset, so the same seed gives the same layout.
The geometry below is compiled over a batch: ``pos (B, N, 2)``, ``obst (B, M, 3)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .numerics import jit

__all__ = ["OBSTACLE_TYPES", "CONTACT_MODES", "ObstacleLayout", "ContactSpec", "parse_obstacles", "parse_contact",
           "OBJECT_FIELDS", "OBJECT_DIM", "nearest_objects", "contact_flags"]

OBSTACLE_TYPES = ("list", "corridor", "field")
CONTACT_MODES = ("fail", "penalty")
#: (name, width, meaning) of each nearest-object slot of the observation
OBJECT_FIELDS = (
    ("mask", 1, "1 if the slot holds an object (an obstacle, or another robot with contact.robots), else 0"),
    ("rel_pos", 2, "the object's centre minus p_i [m]"),
    ("clearance", 1, "the distance between the surfaces, norm(rel_pos) - r_object - R_b,i [m] (< 0: contact)"),
    ("radius", 1, "the object's radius [m]"),
)
OBJECT_DIM = sum(w for _, w, _ in OBJECT_FIELDS)


def _range(name, value, positive=True) -> tuple[float, float]:
    try:
        lo, hi = (float(v) for v in (value if np.ndim(value) else (value, value)))
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number or [lo, hi], got {value!r}") from None
    if not (math.isfinite(lo) and math.isfinite(hi) and lo <= hi and (lo > 0 or not positive)):
        raise ValueError(f"{name}: need finite lo <= hi{' with lo > 0' if positive else ''}, got {value!r}")
    return lo, hi


def _count(name, value) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 1 <= value <= 4096:
        raise ValueError(f"{name}: an integer in [1, 4096], got {value!r}")
    return int(value)


@dataclass(frozen=True)
class ObstacleLayout:
    """One obstacle layout (see the module docstring); :meth:`draw` gives an episode's discs."""

    kind: str
    fixed: tuple = ()            # "list": ((x, y, r), ...)
    count: int = 0               # gates or discs
    radius: tuple = (0.5, 0.5)
    gap: tuple = (0.0, 0.0)      # "corridor"
    band: float = 0.0            # "field"
    phi: tuple = (0.0, 0.0)

    @property
    def n_obstacles(self) -> int:
        return len(self.fixed) if self.kind == "list" else (2 * self.count if self.kind == "corridor" else self.count)

    def to_spec(self) -> dict:
        """The ``obstacles=`` value that rebuilds this layout."""
        if self.kind == "list":
            return {"type": "list", "obstacles": [list(o) for o in self.fixed]}
        out = {"type": self.kind, "radius": list(self.radius), "phi": list(self.phi)}
        if self.kind == "corridor":
            out.update(gates=self.count, gap=list(self.gap))
        else:
            out.update(count=self.count, band=self.band)
        return out

    def draw(self, rng: np.random.Generator, path, centre: np.ndarray) -> np.ndarray:
        """``(M, 3)`` discs ``[x, y, r]``; ``path`` evaluates ``p_r`` and its tangent, ``centre`` is
        ``mean(p_id)``, the formation's centre relative to ``p_r``."""
        if self.kind == "list":
            return np.array(self.fixed, dtype=float).reshape(-1, 3)
        lo, hi = self.phi
        if self.kind == "corridor":
            step = (hi - lo) / self.count
            phis = lo + step * (np.arange(self.count) + 0.5 + rng.uniform(-0.1, 0.1, self.count))
            gaps = rng.uniform(*self.gap, self.count)
            r = rng.uniform(*self.radius, self.count)
            lateral = np.stack([gaps / 2 + r, -(gaps / 2 + r)], axis=1).ravel()
            phis, r = np.repeat(phis, 2), np.repeat(r, 2)
        else:
            phis = rng.uniform(lo, hi, self.count)
            lateral = rng.uniform(-self.band, self.band, self.count)
            r = rng.uniform(*self.radius, self.count)
        p = np.asarray(path.point(phis), dtype=float).reshape(-1, 2) + centre
        t = np.asarray(path.tangent(phis), dtype=float).reshape(-1, 2)
        n = np.stack([-t[:, 1], t[:, 0]], axis=1) / np.maximum(np.linalg.norm(t, axis=1, keepdims=True), 1e-12)
        return np.column_stack([p + lateral[:, None] * n, r])


def parse_obstacles(spec) -> ObstacleLayout | None:
    """``obstacles=`` as an :class:`ObstacleLayout` (None: no obstacles); ValueError names the rule."""
    if spec is None:
        return None
    if isinstance(spec, ObstacleLayout):
        return spec
    if not isinstance(spec, dict):
        try:
            arr = np.asarray(spec, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"obstacles: a list of [x, y, r] or a dict with a 'type', got {spec!r}") from None
        spec = {"type": "list", "obstacles": arr.tolist()}
    spec = dict(spec)
    kind = spec.pop("type", None)
    if kind not in OBSTACLE_TYPES:
        raise ValueError(f"obstacles.type: one of {OBSTACLE_TYPES}, got {kind!r}")
    allowed = {"list": {"obstacles"}, "corridor": {"gates", "gap", "radius", "phi"},
               "field": {"count", "radius", "band", "phi"}}[kind]
    extra = set(spec) - allowed
    if extra:
        raise ValueError(f"obstacles: unknown keys {sorted(extra)} for type {kind!r} (allowed: {sorted(allowed)})")
    if kind == "list":
        arr = np.asarray(spec.get("obstacles", []), dtype=float)
        if arr.ndim != 2 or arr.shape[1] != 3 or len(arr) == 0 or not np.all(np.isfinite(arr)) or np.any(arr[:, 2] <= 0):
            raise ValueError(f"obstacles: a non-empty (M, 3) list of finite [x, y, r] with r > 0, got {arr.tolist()!r}")
        return ObstacleLayout("list", fixed=tuple(map(tuple, arr.tolist())))
    for key in allowed:
        if key not in spec:
            raise ValueError(f"obstacles.{key}: required for type {kind!r}")
    phi = _range("obstacles.phi", spec["phi"], positive=False)
    if not phi[1] > phi[0]:
        raise ValueError(f"obstacles.phi: need phi0 < phi1, got {spec['phi']!r}")
    radius = _range("obstacles.radius", spec["radius"])
    if kind == "corridor":
        return ObstacleLayout("corridor", count=_count("obstacles.gates", spec["gates"]), radius=radius,
                              gap=_range("obstacles.gap", spec["gap"]), phi=phi)
    band = float(spec["band"])
    if not (math.isfinite(band) and band >= 0):
        raise ValueError(f"obstacles.band: a finite number >= 0, got {spec['band']!r}")
    return ObstacleLayout("field", count=_count("obstacles.count", spec["count"]), radius=radius, band=band, phi=phi)


@dataclass(frozen=True)
class ContactSpec:
    """``contact=``: the footprint radius per robot, whether robots collide with each other, and
    whether a contact ends the episode (``"fail"``, code ``collision``) or costs ``penalty`` per
    robot and step (``"penalty"``)."""

    radius: tuple            # R_b per robot [m]
    robots: bool = True
    mode: str = "fail"
    penalty: float = 1.0

    def to_spec(self) -> dict:
        """The ``contact=`` value that rebuilds this spec."""
        return {"radius": list(self.radius), "robots": self.robots, "mode": self.mode, "penalty": self.penalty}


def parse_contact(spec, axle_R, has_obstacles: bool) -> ContactSpec | None:
    """``contact=`` (None: no contact test unless there are obstacles, then the defaults: Table 1's
    ``R`` as footprint, robots collide, a contact fails the episode)."""
    if spec is None:
        spec = {} if has_obstacles else None
    if spec is None:
        return None
    if not isinstance(spec, dict):
        raise ValueError(f"contact: a dict with radius, robots, mode, penalty, got {spec!r}")
    extra = set(spec) - {"radius", "robots", "mode", "penalty"}
    if extra:
        raise ValueError(f"contact: unknown keys {sorted(extra)} (allowed: mode, penalty, radius, robots)")
    R = np.broadcast_to(np.asarray(spec.get("radius", axle_R), dtype=float), np.shape(axle_R))
    if not np.all(np.isfinite(R)) or np.any(R <= 0):
        raise ValueError(f"contact.radius: finite and > 0 (scalar or per robot), got {spec.get('radius')!r}")
    mode = spec.get("mode", "fail")
    if mode not in CONTACT_MODES:
        raise ValueError(f"contact.mode: one of {CONTACT_MODES}, got {mode!r}")
    penalty = float(spec.get("penalty", 1.0))
    if not (math.isfinite(penalty) and penalty >= 0):
        raise ValueError(f"contact.penalty: a finite number >= 0, got {spec.get('penalty')!r}")
    robots = spec.get("robots", True)
    if not isinstance(robots, (bool, np.bool_)):
        raise ValueError(f"contact.robots: true or false, got {robots!r}")
    return ContactSpec(tuple(float(r) for r in R), bool(robots), mode, penalty)


@jit
def nearest_objects(pos, obst, R_b, robots, out):
    """Each robot's ``K = out.shape[2]`` nearest objects by clearance (:data:`OBJECT_FIELDS`, rows of
    ``out (B, N, K, 5)``): the discs ``obst (B, M, 3)`` and, with ``robots``, the other robots (discs
    of radius ``R_b (N,)``). Empty slots are zero."""
    B, N, K = out.shape[0], out.shape[1], out.shape[2]
    M = obst.shape[1]
    n_obj = M + (N if robots else 0)
    cl = np.empty(n_obj)
    for b in range(B):
        for i in range(N):
            xi, yi = pos[b, i, 0], pos[b, i, 1]
            for m in range(n_obj):
                if m < M:
                    dx, dy, r = obst[b, m, 0] - xi, obst[b, m, 1] - yi, obst[b, m, 2]
                elif m - M == i:
                    cl[m] = np.inf
                    continue
                else:
                    j = m - M
                    dx, dy, r = pos[b, j, 0] - xi, pos[b, j, 1] - yi, R_b[j]
                cl[m] = math.sqrt(dx * dx + dy * dy) - r - R_b[i]
            order = np.argsort(cl, kind="mergesort")  # stable: ties keep the objects' order
            for k in range(K):
                row = out[b, i, k]
                if k >= n_obj or cl[order[k]] == np.inf:
                    row[:] = 0.0
                    continue
                m = order[k]
                if m < M:
                    dx, dy, r = obst[b, m, 0] - xi, obst[b, m, 1] - yi, obst[b, m, 2]
                else:
                    dx, dy, r = pos[b, m - M, 0] - xi, pos[b, m - M, 1] - yi, R_b[m - M]
                row[0], row[1], row[2], row[3], row[4] = 1.0, dx, dy, cl[m], r


@jit
def contact_flags(pos, obst, R_b, robots, out):
    """``out (B, N)``: 1 where robot i's footprint overlaps an obstacle or (with ``robots``)
    another robot's footprint, else 0."""
    B, N, M = pos.shape[0], pos.shape[1], obst.shape[1]
    for b in range(B):
        for i in range(N):
            hit = 0
            xi, yi = pos[b, i, 0], pos[b, i, 1]
            for m in range(M):
                dx, dy = obst[b, m, 0] - xi, obst[b, m, 1] - yi
                rr = obst[b, m, 2] + R_b[i]
                if dx * dx + dy * dy < rr * rr:
                    hit = 1
            if robots:
                for j in range(N):
                    if j != i:
                        dx, dy = pos[b, j, 0] - xi, pos[b, j, 1] - yi
                        rr = R_b[i] + R_b[j]
                        if dx * dx + dy * dy < rr * rr:
                            hit = 1
            out[b, i] = hit
