"""Paths p_r(phi): analytic tangents against finite differences, shapes, the paper's circle,
and validation of the path specs."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from fftenv.paths import PATH_NAMES, CirclePath, FigureEightPath, LinePath, PaperPath, SinePath, make_path

NON_DEFAULT = [
    PaperPath(radius=3.0, k=1.7),
    LinePath(start=(1.0, -2.0), direction=(0.3, -2.0)),
    CirclePath(center=(4.0, -1.0), radius=2.5, k=1.3),
    FigureEightPath(center=(-1.0, 2.0), a=6.0, k=0.8),
    SinePath(start=(2.0, 1.0), speed=0.7, amplitude=-2.0, k=1.1),
]
ALL_PATHS = [make_path(name) for name in PATH_NAMES] + NON_DEFAULT


def central_difference(path, phi, h=1e-5):
    return (path.point(phi + h) - path.point(phi - h)) / (2 * h)


@pytest.mark.parametrize("path", ALL_PATHS, ids=repr)
def test_tangent_matches_finite_differences(path):
    phi = np.linspace(-20.0, 40.0, 301)
    np.testing.assert_allclose(path.tangent(phi), central_difference(path, phi), rtol=0, atol=1e-7)


@pytest.mark.parametrize("name", PATH_NAMES)
@given(phi=st.floats(-1e3, 1e3, allow_nan=False))
def test_tangent_finite_differences_anywhere(name, phi):
    path = make_path(name)
    scale = max(1.0, float(np.max(np.abs(path.tangent(phi)))))
    np.testing.assert_allclose(path.tangent(phi), central_difference(path, np.float64(phi), h=1e-4),
                               rtol=0, atol=1e-5 * scale)


@pytest.mark.parametrize("path", ALL_PATHS, ids=repr)
@pytest.mark.parametrize("shape", [(), (3,), (2, 5)])
def test_shapes_and_finiteness(path, shape):
    phi = np.random.default_rng(0).uniform(-50, 50, shape)
    for f in (path.point, path.tangent):
        out = f(phi)
        assert out.shape == shape + (2,)
        assert np.all(np.isfinite(out))
    assert path.point(0.5).shape == (2,)  # plain floats work too


def test_paper_path_is_section_4_circle():
    path = make_path("paper")
    phi = np.linspace(0, 40, 50)
    np.testing.assert_allclose(path.point(phi), np.column_stack((10 * np.sin(0.5 * phi), 10 * np.cos(0.5 * phi))))
    np.testing.assert_allclose(np.linalg.norm(path.point(phi), axis=-1), 10.0)
    np.testing.assert_allclose(path.point(0.0), [0.0, 10.0])  # p_r(0), near robot 1 at (-1.3, 10.5)
    np.testing.assert_allclose(np.linalg.norm(path.tangent(phi), axis=-1), 5.0)  # |dp/dphi| = a k
    # clockwise: the cross product of position and tangent is negative
    p, t = path.point(phi), path.tangent(phi)
    assert np.all(p[:, 0] * t[:, 1] - p[:, 1] * t[:, 0] < 0)


def test_geometry_of_the_other_paths():
    phi = np.linspace(-10, 10, 41)
    c = CirclePath(center=(1.0, 2.0), radius=3.0, k=0.5)
    np.testing.assert_allclose(np.linalg.norm(c.point(phi) - [1.0, 2.0], axis=-1), 3.0)
    line = LinePath(start=(0.0, 1.0), direction=(2.0, 0.0))
    np.testing.assert_allclose(line.point(phi)[:, 1], 1.0)
    np.testing.assert_allclose(line.point(phi)[:, 0], 2.0 * phi)
    eight = FigureEightPath(a=4.0, k=0.25)
    np.testing.assert_allclose(eight.point(0.0), [0.0, 0.0])
    np.testing.assert_allclose(eight.point(2 * np.pi / 0.25), [0.0, 0.0], atol=1e-12)  # period 2 pi / k
    sine = SinePath(start=(0.0, 0.0), speed=1.0, amplitude=2.0, k=1.0)
    assert np.max(np.abs(sine.point(phi)[:, 1])) <= 2.0


def test_equality_and_hash():
    assert make_path("circle") == CirclePath()
    assert make_path({"type": "circle", "radius": 2.0}) != CirclePath()
    assert hash(make_path("sine")) == hash(SinePath())
    p = PaperPath()
    assert make_path(p) is p


@pytest.mark.parametrize("spec, exc, match", [
    ("spiral", ValueError, "path: unknown path 'spiral'"),
    ({"type": "spiral"}, ValueError, "path: 'type' must be one of"),
    ({"radius": 2.0}, ValueError, "path: 'type' must be one of"),
    ({"type": "circle", "radious": 2.0}, TypeError, "path: bad arguments for 'circle'"),
    ({"type": "paper", "radius": -1.0}, ValueError, "path: paper radius and k must be > 0"),
    ({"type": "paper", "k": 0.0}, ValueError, "path: paper radius and k must be > 0"),
    ({"type": "circle", "radius": np.nan}, ValueError, "path: circle.radius must be finite"),
    ({"type": "figure_eight", "a": np.inf}, ValueError, "path: figure_eight.a must be finite"),
    ({"type": "sine", "speed": 0.0}, ValueError, "path: sine speed and k must be > 0"),
    ({"type": "sine", "amplitude": np.nan}, ValueError, "path: sine.amplitude must be finite"),
    ({"type": "line", "direction": (0.0, 0.0)}, ValueError, "path: line direction must be non-zero"),
    ({"type": "line", "start": (0.0, 1.0, 2.0)}, ValueError, "path: line start and direction"),
    ({"type": "line", "start": (0.0, np.inf)}, ValueError, "path: line start and direction"),
    (3.5, TypeError, "path: expected a name, a dict or a Path"),
])
def test_bad_path_specs(spec, exc, match):
    with pytest.raises(exc, match=match):
        make_path(spec)
