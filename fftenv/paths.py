"""Parameterized paths ``p_r(phi)`` with analytic ``dp_r/dphi`` (Assumption 2: both bounded
on the parameter range used)."""

from __future__ import annotations

import numpy as np

__all__ = ["PATH_TYPES", "Path", "PaperPath", "LinePath", "CirclePath", "FigureEightPath", "SinePath",
           "make_path", "PATH_NAMES"]


class Path:
    """``point(phi)`` and ``tangent(phi)`` take ``phi`` of any shape ``S`` and return ``S + (2,)``."""

    name = "base"

    def point(self, phi):  # pragma: no cover
        raise NotImplementedError

    def tangent(self, phi):  # pragma: no cover
        raise NotImplementedError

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

    def point(self, phi):
        a = self.k * np.asarray(phi, dtype=float)
        return self.radius * np.stack((np.sin(a), np.cos(a)), axis=-1)

    def tangent(self, phi):
        a = self.k * np.asarray(phi, dtype=float)
        return self.radius * self.k * np.stack((np.cos(a), -np.sin(a)), axis=-1)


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

    def point(self, phi):
        phi = np.asarray(phi, dtype=float)[..., None]
        return np.asarray(self.start) + phi * np.asarray(self.direction)

    def tangent(self, phi):
        phi = np.asarray(phi, dtype=float)
        return np.broadcast_to(np.asarray(self.direction), phi.shape + (2,)).copy()


class CirclePath(Path):
    """Counter-clockwise circle ``p_r = center + radius [cos(k phi), sin(k phi)]``."""

    name = "circle"

    def __init__(self, center=(0.0, 0.0), radius: float = 10.0, k: float = 0.5):
        self.center = tuple(float(x) for x in center)
        _check("circle", radius=radius, k=k)
        if radius <= 0 or k <= 0:
            raise ValueError(f"path: circle radius and k must be > 0, got {radius}, {k}")
        self.radius, self.k = float(radius), float(k)

    def point(self, phi):
        a = self.k * np.asarray(phi, dtype=float)
        return np.asarray(self.center) + self.radius * np.stack((np.cos(a), np.sin(a)), axis=-1)

    def tangent(self, phi):
        a = self.k * np.asarray(phi, dtype=float)
        return self.radius * self.k * np.stack((-np.sin(a), np.cos(a)), axis=-1)


class FigureEightPath(Path):
    """Lemniscate of Gerono ``p_r = center + [a sin(k phi), a sin(k phi) cos(k phi)]``."""

    name = "figure_eight"

    def __init__(self, center=(0.0, 0.0), a: float = 10.0, k: float = 0.25):
        self.center = tuple(float(x) for x in center)
        _check("figure_eight", a=a, k=k)
        if a <= 0 or k <= 0:
            raise ValueError(f"path: figure_eight a and k must be > 0, got {a}, {k}")
        self.a, self.k = float(a), float(k)

    def point(self, phi):
        u = self.k * np.asarray(phi, dtype=float)
        s = np.sin(u)
        return np.asarray(self.center) + self.a * np.stack((s, s * np.cos(u)), axis=-1)

    def tangent(self, phi):
        u = self.k * np.asarray(phi, dtype=float)
        return self.a * self.k * np.stack((np.cos(u), np.cos(2 * u)), axis=-1)


class SinePath(Path):
    """Sine wave ``p_r = start + [speed phi, amplitude sin(k phi)]``."""

    name = "sine"

    def __init__(self, start=(0.0, 10.0), speed: float = 1.0, amplitude: float = 3.0, k: float = 0.3):
        self.start = tuple(float(x) for x in start)
        _check("sine", speed=speed, amplitude=amplitude, k=k)
        if speed <= 0 or k <= 0:
            raise ValueError(f"path: sine speed and k must be > 0, got {speed}, {k}")
        self.speed, self.amplitude, self.k = float(speed), float(amplitude), float(k)

    def point(self, phi):
        phi = np.asarray(phi, dtype=float)
        return np.asarray(self.start) + np.stack((self.speed * phi, self.amplitude * np.sin(self.k * phi)), axis=-1)

    def tangent(self, phi):
        phi = np.asarray(phi, dtype=float)
        return np.stack((np.full_like(phi, self.speed), self.amplitude * self.k * np.cos(self.k * phi)), axis=-1)


PATH_TYPES = {"paper": PaperPath, "line": LinePath, "circle": CirclePath, "figure_eight": FigureEightPath,
          "sine": SinePath}
PATH_NAMES = tuple(PATH_TYPES)


def make_path(spec) -> Path:
    """A path from a name in :data:`PATH_NAMES`, ``{"type": name, **kwargs}`` or a :class:`Path`."""
    if isinstance(spec, Path):
        return spec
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
            return PATH_TYPES[kind](**spec)
        except (TypeError, ValueError) as exc:
            if str(exc).startswith("path:"):
                raise
            # a value numpy or float() cannot read: name the path and the arguments
            raise TypeError(f"path: bad arguments for {kind!r} {spec!r}: {exc}") from None
    raise TypeError(f"path: expected a name, a dict or a Path, got {type(spec).__name__}")
