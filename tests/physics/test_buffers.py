"""The recycled step arrays (fftenv.buffers): an array is handed out again only when nothing else refers to it."""

import numpy as np

from fftenv.buffers import Recycler
from fftenv.config import make_config
from fftenv.simulator import FormationSim


def test_an_unheld_array_is_reused():
    rec = Recycler()
    a = rec.empty("x", (4, 3))
    a_id = id(a)
    del a
    b = rec.empty("x", (4, 3))
    assert id(b) == a_id


def test_a_held_array_or_view_is_not_reused():
    rec = Recycler(depth=2)
    a = rec.empty("x", (4, 3))
    v = a.reshape(-1)  # a view holds its base
    del a
    b = rec.empty("x", (4, 3))
    assert not np.shares_memory(b, v)
    mv = memoryview(b)
    c = rec.empty("x", (4, 3))
    assert not np.shares_memory(c, v) and not np.shares_memory(c, np.asarray(mv))


def test_a_copy_keeps_no_arrays():
    import copy
    import pickle

    rec = Recycler()
    rec.empty("x", (1000,))
    for c in (copy.deepcopy(rec), pickle.loads(pickle.dumps(rec))):
        assert c._rings == {} and c.depth == rec.depth and c.enabled == rec.enabled


def test_shape_dtype_and_depth():
    rec = Recycler(depth=1)
    a = rec.empty("x", (4,), np.float32)
    assert a.dtype == np.float32 and a.shape == (4,)
    assert not np.shares_memory(rec.empty("x", (5,), np.float32), a)  # another shape: another ring
    kept = [rec.empty("y", (2,)) for _ in range(3)]  # all held: three distinct arrays, one kept
    assert len({id(k) for k in kept}) == 3
    del kept
    assert rec.empty("y", (2,)).shape == (2,)


def test_simulator_never_changes_arrays_it_handed_out(monkeypatch):
    """Every array a step handed out keeps its values while it is referenced, over steps that recycle
    the others; and recycling changes no number (same seed, same trajectory without recycling)."""
    cfg = make_config(scenario="paper")
    monkeypatch.setattr(FormationSim, "RECYCLE_FROM", 1)
    sim = FormationSim(cfg, batch_size=8)
    assert sim._buf.enabled
    sim.reset(np.random.default_rng(0))
    rng = np.random.default_rng(1)
    acts = [rng.uniform(-1, 1, (8, cfg.n_robots, 2)) for _ in range(6)]
    kept = []
    for k, a in enumerate(acts):
        res = sim.step(a)
        if k % 2 == 0:
            kept.append((sim.s, res, [x.copy() for x in (sim.s, *res)]))
        del res
    for s, res, copies in kept:
        for x, c in zip((s, *res), copies):
            np.testing.assert_array_equal(x, c)
    monkeypatch.setattr(FormationSim, "RECYCLE_FROM", 10 ** 9)
    ref = FormationSim(cfg, batch_size=8)
    assert not ref._buf.enabled
    ref.reset(np.random.default_rng(0))
    for a in acts:
        ref.step(a)
    np.testing.assert_array_equal(ref.s, sim.s)
