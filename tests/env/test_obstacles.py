"""Obstacle layouts, the footprint contact test and the nearest-object observation
(fftenv.obstacles), against plain NumPy geometry."""

import numpy as np
import pytest

import fftenv
from fftenv.obstacles import (OBJECT_DIM, ObstacleLayout, contact_flags, nearest_objects, parse_contact,
                              parse_obstacles)

CORRIDOR = {"type": "corridor", "gates": 3, "gap": [4.0, 6.0], "radius": 0.6, "phi": [1.0, 5.0]}
FIELD = {"type": "field", "count": 5, "radius": [0.3, 0.8], "band": 2.0, "phi": [0.5, 4.0]}


def _cfg():
    return fftenv.make_config()


def test_corridor_gates_are_on_the_normal_with_the_drawn_gap():
    cfg = _cfg()
    layout = parse_obstacles(CORRIDOR)
    discs = layout.draw(np.random.default_rng(0), cfg.path, cfg.formation.mean(0))
    assert discs.shape == (6, 3) and layout.n_obstacles == 6
    for left, right in zip(discs[0::2], discs[1::2]):
        gap = np.hypot(*(left[:2] - right[:2])) - left[2] - right[2]
        assert 4.0 <= gap <= 6.0
        mid = (left[:2] + right[:2]) / 2  # on the formation's centre line at some phi in the range
        phis = np.linspace(0.5, 5.5, 20001)
        d = np.hypot(*(np.asarray(cfg.path.point(phis)).reshape(-1, 2) + cfg.formation.mean(0) - mid).T)
        assert d.min() < 1e-3


def test_layouts_follow_the_seed_and_parse_errors_name_the_key():
    cfg = _cfg()
    layout = parse_obstacles(FIELD)
    a = layout.draw(np.random.default_rng(3), cfg.path, cfg.formation.mean(0))
    b = layout.draw(np.random.default_rng(3), cfg.path, cfg.formation.mean(0))
    c = layout.draw(np.random.default_rng(4), cfg.path, cfg.formation.mean(0))
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert np.all((a[:, 2] >= 0.3) & (a[:, 2] <= 0.8))
    fixed = parse_obstacles([[1.0, 2.0, 0.5]])
    assert isinstance(fixed, ObstacleLayout) and fixed.draw(None, cfg.path, None).tolist() == [[1.0, 2.0, 0.5]]
    assert parse_obstacles(fixed.to_spec()) == fixed and parse_obstacles(layout.to_spec()) == layout
    for bad, key in [({"type": "maze"}, "obstacles.type"), ({**CORRIDOR, "gates": 0}, "obstacles.gates"),
                     ({**CORRIDOR, "gap": [5, 4]}, "obstacles.gap"), ({**FIELD, "band": -1}, "obstacles.band"),
                     ({**FIELD, "phi": [2, 2]}, "obstacles.phi"), ([[0, 0, -1]], "obstacles"),
                     ({**FIELD, "speed": 1}, "unknown keys")]:
        with pytest.raises(ValueError, match=key):
            parse_obstacles(bad)
    with pytest.raises(ValueError, match="contact.mode"):
        parse_contact({"mode": "bounce"}, (0.75,), True)
    assert parse_contact(None, (0.75,) * 4, False) is None
    assert parse_contact(None, (0.75,) * 4, True).radius == (0.75,) * 4


def _reference(pos, obst, R, robots):
    """Per robot: all objects' (dx, dy, clearance, radius), sorted by clearance."""
    out = []
    for i in range(len(pos)):
        rows = [(o[0] - pos[i, 0], o[1] - pos[i, 1], np.hypot(*(o[:2] - pos[i])) - o[2] - R[i], o[2]) for o in obst]
        if robots:
            rows += [(pos[j, 0] - pos[i, 0], pos[j, 1] - pos[i, 1], np.hypot(*(pos[j] - pos[i])) - R[j] - R[i], R[j])
                     for j in range(len(pos)) if j != i]
        out.append(sorted(rows, key=lambda r: r[2]))
    return out


@pytest.mark.parametrize("robots", [True, False])
def test_nearest_objects_and_contacts_match_numpy(robots):
    rng = np.random.default_rng(1)
    B, N, M, K = 3, 4, 5, 4
    pos = rng.uniform(-3, 3, (B, N, 2))
    obst = np.concatenate([rng.uniform(-3, 3, (B, M, 2)), rng.uniform(0.2, 1.0, (B, M, 1))], axis=2)
    R = rng.uniform(0.3, 0.8, N)
    out = np.full((B, N, K, OBJECT_DIM), np.nan)
    nearest_objects(pos, obst, R, robots, out)
    flags = np.zeros((B, N), np.int8)
    contact_flags(pos, obst, R, robots, flags)
    for b in range(B):
        ref = _reference(pos[b], obst[b], R, robots)
        for i in range(N):
            want = np.array(ref[i][:K])
            np.testing.assert_allclose(out[b, i, :, 1:], want, rtol=0, atol=1e-12)
            assert np.all(out[b, i, :, 0] == 1.0)
            assert flags[b, i] == int(ref[i][0][2] < 0)


def test_empty_slots_are_zero():
    pos = np.zeros((1, 2, 2)); pos[0, 1] = [5.0, 0.0]
    obst = np.array([[[1.0, 1.0, 0.5]]])
    out = np.full((1, 2, 3, OBJECT_DIM), np.nan)
    nearest_objects(pos, obst, np.array([0.5, 0.5]), False, out)
    assert out[0, :, 0, 0].tolist() == [1.0, 1.0] and np.all(out[0, :, 1:] == 0.0)
