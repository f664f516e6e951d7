"""PaperController's two backends: the compiled step (``backend="numba"``,
baselines/_numba_controller.py) gives the numbers of the NumPy reference (``backend="numpy"``).

* the paper's closed loop (2 s of the 20 s run, 1 kHz, no torque limits) for every observer:
  actions at every step, final states, commands, estimates and injections agree to 1e-12
  (observed: equal to the last bit, over the full 20 s as well; benchmarks/README.md);
* torque limits (the RL-rate set at 20 ms), batches with partial resets and a changing batch
  size, a complete graph (NumPy's pairwise neighbour sums), zero-initialised observers, NaN;
* messages: the env's LinkMailbox (delays, dropouts) and a user Mailbox subclass;
* the state is shared: the backends can take over from each other mid-run, and estimates
  assigned from outside (the residual policies do) are honoured by both;
* selection: ``"auto"`` takes numba when importable, ``FFTENV_DISABLE_NUMBA=1`` or a missing
  numba gives NumPy, and ``"numba"`` then fails clearly.

No timing assertions (benchmarks/ measures speed). The numba cases are skipped without numba.
"""

from __future__ import annotations

import numpy as np
import pytest

import fftenv
from baselines import controller as controller_mod
from baselines.controller import Mailbox, PaperController, numba_available
from fftenv.numerics import compiled_loader
from fftenv.simulator import FormationSim

needs_numba = pytest.mark.skipif(not numba_available(), reason="numba not installed (extra 'fast')")

PAPER_KW = dict(scenario="paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None)
TOL = dict(rtol=1e-12, atol=1e-12)


def _close(a, b, what=""):
    np.testing.assert_allclose(np.asarray(b), np.asarray(a), err_msg=what, equal_nan=True, **TOL)


def _same_records(c_np, c_nb):
    """commands(), both estimates() and the observer's injections of two controllers agree."""
    for get in (lambda c: c.commands(), lambda c: c.estimates(), lambda c: c.estimates("current"),
                lambda c: c.eso.inj):
        a, b = get(c_np), get(c_nb)
        assert set(a) == set(b)
        for k in a:
            _close(a[k], b[k], k)


def _closed_loop(cfg, observer, backend, steps, B=1, gains="paper", **kw):
    sim = FormationSim(cfg, B)
    sim.reset(np.random.default_rng(0))
    ctrl = PaperController(observer, gains=gains, config=cfg, backend=backend, **kw)
    acts = []
    for _ in range(steps):
        a = ctrl.act_batch(sim.observe())
        acts.append(a.copy())
        sim.step(a)
    return np.asarray(acts), sim, ctrl


def _env_loop(env_kwargs, backend, steps, seed=0, mailbox=None, gains="rl"):
    env = fftenv.parallel_env(**env_kwargs)
    ctrl = PaperController("fftESO", gains=gains, env=env, backend=backend, mailbox=mailbox)
    obs, infos = env.reset(seed=seed)
    acts = []
    for _ in range(steps):
        a = ctrl.act(obs, infos)
        acts.append(np.stack([a[k] for k in env.possible_agents]))
        obs, _, _, _, infos = env.step(a)
    return np.asarray(acts), env, ctrl


# ---------------------------------------------------------------- the paper's closed loop


@needs_numba
@pytest.mark.parametrize("observer", ["fftESO", "ftESO", "lESO"])
def test_backends_agree_over_the_paper_closed_loop(observer):
    from fftenv.config import make_config

    cfg = make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None, max_cycles=3000)
    a_np, sim_np, c_np = _closed_loop(cfg, observer, "numpy", 2000)
    a_nb, sim_nb, c_nb = _closed_loop(cfg, observer, "numba", 2000)
    assert (c_np.backend, c_nb.backend) == ("numpy", "numba")
    assert np.abs(a_np).max() > 1e3  # the unsaturated transient of the paper (torques ~1e4 N m)
    _close(a_np, a_nb, "actions")
    _close(sim_np.s, sim_nb.s, "final states")
    _same_records(c_np, c_nb)


# ---------------------------------------------------------------- other configurations


@needs_numba
def test_backends_agree_with_torque_limits_at_the_rl_rate():
    a_np, env_np, c_np = _env_loop(dict(scenario="paper"), "numpy", 150)  # 20 ms, tau_max = (200, 100)
    a_nb, env_nb, c_nb = _env_loop(dict(scenario="paper"), "numba", 150)
    assert np.any(np.abs(a_np) == 1.0)  # the clip is exercised
    _close(a_np, a_nb, "actions")
    _same_records(c_np, c_nb)


@needs_numba
def test_backends_agree_on_batches_partial_resets_and_a_new_batch_size():
    from fftenv.config import make_config

    cfg = make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None, init_pose_noise=(0.2, 0.1))
    sim = FormationSim(cfg, 3)
    sim.reset(np.random.default_rng(4))
    stream = []
    ref = PaperController("fftESO", config=cfg, backend="numpy")
    for _ in range(60):
        o = sim.observe()
        stream.append(o)
        sim.step(ref.act_batch(o))
    c_np, c_nb = (PaperController("fftESO", config=cfg, backend=b) for b in ("numpy", "numba"))
    for k, o in enumerate(stream):
        if k == 20:
            for c in (c_np, c_nb):
                c.reset(index=[1])
        if k == 30:
            for c in (c_np, c_nb):
                c.reset(index=np.array([True, False, True]))
        if 40 <= k < 50:
            o = o[:2]  # a new batch size: everything re-initialised
        _close(c_np.act_batch(o), c_nb.act_batch(o), f"step {k}")
        _same_records(c_np, c_nb)


@needs_numba
@pytest.mark.parametrize("kw", [dict(n_robots=10, graph="complete", formation="circle", init_pose=None),
                                dict(graph="tree")], ids=["complete10", "tree"])
def test_backends_agree_on_other_graphs(kw):
    """A complete graph of 10 has 9 message slots: NumPy sums them pairwise, as the kernel does."""
    from fftenv.config import make_config

    cfg = make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None, max_cycles=1000, **kw)
    a_np, sim_np, c_np = _closed_loop(cfg, "fftESO", "numpy", 300)
    a_nb, sim_nb, c_nb = _closed_loop(cfg, "fftESO", "numba", 300)
    _close(a_np, a_nb, "actions")
    _same_records(c_np, c_nb)


@needs_numba
def test_backends_agree_with_zero_initialised_observers_and_gain_overrides():
    from fftenv.config import make_config

    cfg = make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None, max_cycles=1000,
                      arena_radius=1e5, max_speed=1e7)
    gains = {"base": "paper", "alpha": 0.75, "beta_v": 0.5, "td_R": 80}  # exponents 0.5: sqrt in NumPy
    a_np, _, c_np = _closed_loop(cfg, "ftESO", "numpy", 200, gains=gains, observer_init="zero")
    a_nb, _, c_nb = _closed_loop(cfg, "ftESO", "numba", 200, gains=gains, observer_init="zero")
    _close(a_np, a_nb, "actions")
    _same_records(c_np, c_nb)


@needs_numba
def test_backends_agree_on_the_heading_guard_and_unwrapping():
    """Guidance vectors around v_eps (theta_id held below it) and headings crossing +-pi."""
    env = fftenv.parallel_env(**PAPER_KW)
    L = env.obs_layout
    obs, _ = env.reset(seed=0)
    o = np.stack([obs[a] for a in env.possible_agents]).astype(float)[None]
    o[..., L["leader_ff"]] = 0.0
    c_np, c_nb = (PaperController(env=env, backend=b) for b in ("numpy", "numba"))
    held = moved = 0
    for k, mag in enumerate(np.geomspace(1e-7, 1e-1, 40)):
        ok = o.copy()
        ang = 2.5 * k
        ok[..., L["e_p"]] = mag * np.array([np.cos(ang), np.sin(ang)])
        ok[..., L["theta"]] = (3.0 + 0.2 * k + np.pi) % (2 * np.pi) - np.pi  # wraps every few steps
        _close(c_np.act_batch(ok), c_nb.act_batch(ok), f"step {k}")
        _same_records(c_np, c_nb)
        cmd = c_nb.commands()
        if k:
            same = cmd["theta_id"][0] == prev
            held += int(same.sum())
            moved += int((~same).sum())
        prev = cmd["theta_id"][0].copy()
    assert held > 0 and moved > 0  # both branches of the guard ran


@needs_numba
def test_backends_agree_on_non_finite_observations():
    env = fftenv.parallel_env(**PAPER_KW)
    obs, _ = env.reset(seed=0)
    o = np.stack([obs[a] for a in env.possible_agents]).astype(float)[None]
    c_np, c_nb = (PaperController(env=env, backend=b) for b in ("numpy", "numba"))
    for k in range(4):
        ok = o.copy()
        if k == 2:
            ok[0, 1, env.obs_layout["x"]] = np.nan
            ok[0, 2, env.obs_layout["e_p"]] = np.inf
        with np.errstate(all="ignore"):
            _close(c_np.act_batch(ok), c_nb.act_batch(ok), f"step {k}")


# ---------------------------------------------------------------- messages


@needs_numba
@pytest.mark.parametrize("scenario", ["comm_delay", "dropout"])
def test_backends_agree_over_the_envs_links(scenario):
    from fftenv.observations import LinkMailbox

    a_np, _, c_np = _env_loop(dict(scenario=scenario), "numpy", 80)
    a_nb, _, c_nb = _env_loop(dict(scenario=scenario), "numba", 80)
    assert isinstance(c_nb.mailbox, LinkMailbox)
    _close(a_np, a_nb, "actions")
    _same_records(c_np, c_nb)


class _NoisyMailbox(Mailbox):
    """A user mailbox: the receiver gets v-hat with a deterministic offset and a one-step delay."""

    def reset(self):
        self._prev = None

    def deliver(self, messages, t=None):
        out = super().deliver(messages, t)
        prev, self._prev = self._prev, {k: v.copy() for k, v in out.items()}
        out = prev if prev is not None else out
        return {"v_hat": out["v_hat"] + 0.01 * self.mask, "theta_hat": out["theta_hat"]}


@needs_numba
def test_backends_agree_with_a_user_mailbox():
    a_np, _, c_np = _env_loop(PAPER_KW, "numpy", 100, mailbox=_NoisyMailbox, gains="paper")
    a_nb, _, c_nb = _env_loop(PAPER_KW, "numba", 100, mailbox=_NoisyMailbox, gains="paper")
    a_id, _, _ = _env_loop(PAPER_KW, "numba", 100, gains="paper")
    assert not np.allclose(a_nb, a_id)  # the mailbox matters
    _close(a_np, a_nb, "actions")
    _same_records(c_np, c_nb)


# ---------------------------------------------------------------- shared state


@needs_numba
def test_backends_share_the_state_and_honour_estimates_set_from_outside():
    env = fftenv.parallel_env(**PAPER_KW)
    sim = FormationSim(env.config, 1)
    sim.reset(np.random.default_rng(0))
    stream = []
    ref = PaperController(env=env, backend="numpy")
    for _ in range(60):
        stream.append(sim.observe())
        sim.step(ref.act_batch(stream[-1]))
    ref = PaperController(env=env, backend="numpy")
    mixed = PaperController(env=env, backend="numba")
    for k, o in enumerate(stream):
        if k == 20:
            mixed.backend = "numpy"
        if k == 40:
            mixed.backend = "numba"
        if k in (10, 30, 50):  # as baselines.policies.BatchedResidualController does
            for c in (ref, mixed):
                c.eso.v_hat = c.eso.v_hat + 0.05
                c.eso.omega_hat = c.eso.omega_hat - 0.02
        _close(ref.act_batch(o), mixed.act_batch(o), f"step {k}")
    _same_records(ref, mixed)


# ---------------------------------------------------------------- selection


def test_backend_selection(monkeypatch):
    env = fftenv.parallel_env(**PAPER_KW)
    with pytest.raises(ValueError, match="backend must be one of"):
        PaperController(env=env, backend="cuda")
    assert PaperController(env=env, backend="numpy").backend == "numpy"
    assert PaperController(env=env).backend == ("numba" if numba_available() else "numpy")
    assert "backend=" in repr(PaperController(env=env))
    monkeypatch.setenv("FFTENV_DISABLE_NUMBA", "1")
    # a fresh loader re-reads the switch (monkeypatch puts the module's own back afterwards)
    monkeypatch.setattr(controller_mod, "_load_numba", compiled_loader("baselines._numba_controller"))
    assert not numba_available()
    assert PaperController(env=env).backend == "numpy"
    with pytest.raises(ValueError, match="backend='numba' cannot be used.*FFTENV_DISABLE_NUMBA"):
        PaperController(env=env, backend="numba")
    monkeypatch.delenv("FFTENV_DISABLE_NUMBA")


@needs_numba
def test_neighbour_sums_follow_numpys_summation_order():
    from baselines._numba_controller import _np_sum

    rng = np.random.default_rng(0)
    for n in [*range(0, 140), 255, 256, 300, 1000, 4099]:
        a = rng.standard_normal(n) * 10.0 ** rng.uniform(-8, 8, n)
        assert _np_sum(a, n) == a.sum(), n
