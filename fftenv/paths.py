"""Parameterized paths ``p_r(phi)`` with analytic ``dp_r/dphi`` (Assumption 2: both bounded
on the parameter range used).

Every built-in path is written once, in :func:`path_eval`, as a function of ``phi`` and of
``cos, sin`` of the angle ``k phi`` (so an integrator that carries that unit vector needs no
trigonometry); :func:`path_at` evaluates it at ``phi``. A path's :class:`PathSpec` (its
:meth:`Path.spec`) is what compiled code receives; ``Path.point`` and ``Path.tangent`` evaluate the
same function over arrays.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .numerics import jit

__all__ = ["PATH_TYPES", "Path", "PaperPath", "LinePath", "CirclePath", "FigureEightPath", "SinePath",
           "make_path", "PATH_NAMES", "PathSpec", "path_eval", "path_at", "LINE", "PAPER", "CIRCLE",
           "FIGURE_EIGHT", "SINE"]

LINE, PAPER, CIRCLE, FIGURE_EIGHT, SINE = 0, 1, 2, 3, 4  # PathSpec.code


class PathSpec(NamedTuple):
    """A built-in path for compiled code. ``code``: which path; ``k``: the angle ``k phi``;
    ``a``, ``b``: its sizes; ``cx``, ``cy``: its centre or start (per path: see :func:`path_eval`)."""

    code: int
    k: float
    a: float
    b: float
    cx: float
    cy: float


@jit(inline=True)
def path_eval(p, phi, cu, su):
    """``(p_r, dp_r/dphi)`` as ``(px, py, tx, ty)`` of the path ``p`` (a :class:`PathSpec`) at ``phi``,
    with ``cu, su = cos(k phi), sin(k phi)``."""
    if p.code == PAPER:  # Section 4: a [sin, cos](k phi); a k [cos, -sin]
        ak = p.a * p.k
        return p.a * su, p.a * cu, ak * cu, -(ak * su)
    if p.code == CIRCLE:  # c + a [cos, sin](k phi); a k [-sin, cos]
        ak = p.a * p.k
        return p.cx + p.a * cu, p.cy + p.a * su, -(ak * su), ak * cu
    if p.code == FIGURE_EIGHT:  # c + a [sin u, sin u cos u], u = k phi; a k [cos u, cos 2u]
        ak = p.a * p.k
        return p.cx + p.a * su, p.cy + p.a * (su * cu), ak * cu, ak * (cu * cu - su * su)
    if p.code == SINE:  # start + [a phi, b sin(k phi)]; [a, b k cos(k phi)]
        return p.cx + p.a * phi, p.cy + p.b * su, p.a, (p.b * p.k) * cu
    # LINE: start + phi (a, b); (a, b)
    return p.cx + phi * p.a, p.cy + phi * p.b, p.a, p.b


@jit(inline=True)
def path_at(p, phi):
    """:func:`path_eval` at ``phi``."""
    u = p.k * phi
    return path_eval(p, phi, math.cos(u), math.sin(u))


@jit
def _path_rows(p, phi, out):
    for r in range(phi.shape[0]):
        out[r, 0], out[r, 1], out[r, 2], out[r, 3] = path_at(p, phi[r])


class Path:
    """``point(phi)`` and ``tangent(phi)`` take ``phi`` of any shape ``S`` and return ``S + (2,)``.

    A built-in path evaluates :func:`path_eval` with its :meth:`spec`. A subclass may override
    ``point`` and ``tangent`` instead (for plotting and analysis); the simulator runs built-in paths
    only (it needs the compiled :class:`PathSpec`), and says so."""

    name = "base"

    def spec(self) -> PathSpec | None:
        """The path for compiled code, or None (not a built-in path)."""
        return None

    def evaluate(self, phi) -> np.ndarray:
        """``[p_r, dp_r/dphi]`` at ``phi`` (any shape ``S``), shape ``S + (4,)``."""
        spec = self.spec()
        if spec is None:
            raise NotImplementedError(f"path: {type(self).__name__} defines no spec(); override point and tangent")
        phi = np.asarray(phi, dtype=float)
        out = np.empty((phi.size, 4))
        _path_rows(spec, np.ascontiguousarray(phi).reshape(-1), out)
        return out.reshape(phi.shape + (4,))

    def point(self, phi):
        return self.evaluate(phi)[..., :2]

    def tangent(self, phi):
        return self.evaluate(phi)[..., 2:]

    def __repr__(self):
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in vars(self).items())})"

    def __eq__(self, other):
        return type(self) is type(other) and vars(self) == vars(other)

    def __hash__(self):
        return hash((type(self).__name__, tuple(sorted(vars(self).items()))))


def _check(name, **vals):
    for k, v in vals.items():
        if not np.isfinite(v):
            raise ValueError(f"path: {name}.{k} must be finite, got {v!r}")


class PaperPath(Path):
    """Section 4: ``p_r = [a sin(k phi), a cos(k phi)]`` with a = 10, k = 0.5 (a circle of radius
    10 about the origin, travelled clockwise)."""

    name = "paper"

    def __init__(self, radius: float = 10.0, k: float = 0.5):
        _check("paper", radius=radius, k=k)
        if radius <= 0 or k <= 0:
            raise ValueError(f"path: paper radius and k must be > 0, got {radius}, {k}")
        self.radius, self.k = float(radius), float(k)

    def spec(self) -> PathSpec:
        return PathSpec(PAPER, self.k, self.radius, 0.0, 0.0, 0.0)


class LinePath(Path):
    """Straight line ``p_r = start + phi * direction`` (``direction`` need not be unit)."""

    name = "line"

    def __init__(self, start=(0.0, 10.0), direction=(1.0, 0.0)):
        self.start = tuple(float(x) for x in start)
        self.direction = tuple(float(x) for x in direction)
        if len(self.start) != 2 or len(self.direction) != 2 or not np.all(np.isfinite(self.start + self.direction)):
            raise ValueError("path: line start and direction must be two finite numbers each")
        if np.hypot(*self.direction) == 0:
            raise ValueError("path: line direction must be non-zero")

    def spec(self) -> PathSpec:
        return PathSpec(LINE, 0.0, self.direction[0], self.direction[1], self.start[0], self.start[1])


class CirclePath(Path):
    """Counter-clockwise circle ``p_r = center + radius [cos(k phi), sin(k phi)]``."""

    name = "circle"

    def __init__(self, center=(0.0, 0.0), radius: float = 10.0, k: float = 0.5):
        self.center = tuple(float(x) for x in center)
        _check("circle", radius=radius, k=k)
        if radius <= 0 or k <= 0:
            raise ValueError(f"path: circle radius and k must be > 0, got {radius}, {k}")
        self.radius, self.k = float(radius), float(k)

    def spec(self) -> PathSpec:
        return PathSpec(CIRCLE, self.k, self.radius, 0.0, self.center[0], self.center[1])


class FigureEightPath(Path):
    """Lemniscate of Gerono ``p_r = center + [a sin(k phi), a sin(k phi) cos(k phi)]``."""

    name = "figure_eight"

    def __init__(self, center=(0.0, 0.0), a: float = 10.0, k: float = 0.25):
        self.center = tuple(float(x) for x in center)
        _check("figure_eight", a=a, k=k)
        if a <= 0 or k <= 0:
            raise ValueError(f"path: figure_eight a and k must be > 0, got {a}, {k}")
        self.a, self.k = float(a), float(k)

    def spec(self) -> PathSpec:
        return PathSpec(FIGURE_EIGHT, self.k, self.a, 0.0, self.center[0], self.center[1])


class SinePath(Path):
    """Sine wave ``p_r = start + [speed phi, amplitude sin(k phi)]``."""

    name = "sine"

    def __init__(self, start=(0.0, 10.0), speed: float = 1.0, amplitude: float = 3.0, k: float = 0.3):
        self.start = tuple(float(x) for x in start)
        _check("sine", speed=speed, amplitude=amplitude, k=k)
        if speed <= 0 or k <= 0:
            raise ValueError(f"path: sine speed and k must be > 0, got {speed}, {k}")
        self.speed, self.amplitude, self.k = float(speed), float(amplitude), float(k)

    def spec(self) -> PathSpec:
        return PathSpec(SINE, self.k, self.speed, self.amplitude, self.start[0], self.start[1])


PATH_TYPES = {"paper": PaperPath, "line": LinePath, "circle": CirclePath, "figure_eight": FigureEightPath,
          "sine": SinePath}
PATH_NAMES = tuple(PATH_TYPES)


#: sizes, centres and starts of a built-in path (m) and its angular rate ``k`` (rad per unit of
#: ``phi``) are bounded so that the path, its tangent and the observations stay finite
MAX_PATH_SIZE = 1e6
MAX_PATH_RATE = 1e3


def _bounded(path: Path) -> Path:
    spec = path.spec()
    if spec is None:  # a custom path: its own point/tangent
        return path
    for f in ("a", "b", "cx", "cy"):
        v = getattr(spec, f)
        if not (np.isfinite(v) and abs(v) <= MAX_PATH_SIZE):
            raise ValueError(f"path: {type(path).__name__} sizes, centre and start must be finite and within "
                             f"+-{MAX_PATH_SIZE:g} m (fftenv.paths.MAX_PATH_SIZE), got {path!r}")
    if not (np.isfinite(spec.k) and abs(spec.k) <= MAX_PATH_RATE):
        raise ValueError(f"path: k must be finite and at most {MAX_PATH_RATE:g} (fftenv.paths.MAX_PATH_RATE), got {spec.k!r}")
    return path


def make_path(spec) -> Path:
    """A path from a name in :data:`PATH_NAMES`, ``{"type": name, **kwargs}`` or a :class:`Path`.
    A built-in path's sizes, centre, start and rate must be finite and within
    :data:`MAX_PATH_SIZE` / :data:`MAX_PATH_RATE`."""
    if isinstance(spec, Path):
        return _bounded(spec)
    if isinstance(spec, str):
        if spec not in PATH_TYPES:
            raise ValueError(f"path: unknown path {spec!r}; choose one of {PATH_NAMES} or pass a Path")
        return PATH_TYPES[spec]()
    if isinstance(spec, dict):
        spec = dict(spec)
        kind = spec.pop("type", None)
        if kind not in PATH_TYPES:
            raise ValueError(f"path: 'type' must be one of {PATH_NAMES}, got {kind!r}")
        try:
            path = PATH_TYPES[kind](**spec)
        except (TypeError, ValueError) as exc:
            if str(exc).startswith("path:"):
                raise
            # a value numpy or float() cannot read: name the path and the arguments
            raise TypeError(f"path: bad arguments for {kind!r} {spec!r}: {exc}") from None
        return _bounded(path)
    raise TypeError(f"path: expected a name, a dict or a Path, got {type(spec).__name__}")
