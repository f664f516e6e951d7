"""PaperController's two backends: the compiled step (``backend="numba"``,
baselines/_numba_controller.py) and the NumPy reference (``backend="numpy"``) agree.

Agreement is judged by the numerics, not by bits: each test runs the NumPy reference three
times, once as given and twice with every observation it is fed nudged by one ulp (either way),
and the compiled run must stay within ``ULP_FACTOR`` times that self-divergence
(``fftenv_helpers.ulp_tolerances``). A nudge at every step is the mechanism by which two
implementations drift apart: a few ulps of difference in each step's arithmetic. On AVX-512 NumPy's own SIMD ``exp``/``power``/``sin`` differ
from libm's in the last bits and the closed loop amplifies that (to ~1e-9 in the actions of the
paper's transient, whose torques reach 1e4 N m); the 1-ulp divergence is of the same size.

* the paper's closed loop (2 s of the 20 s run, 1 kHz, no torque limits) for every observer:
  actions at every step, final states, commands, estimates and injections;
* torque limits (the RL-rate set at 20 ms), batches with partial resets and a changing batch
  size, a complete graph, zero-initialised observers, NaN;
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
from fftenv_helpers import assert_close_within, nudge, ulp_tolerances

import fftenv
from baselines.control import controller as controller_mod
from baselines.control.controller import Mailbox, PaperController, numba_available
from fftenv.config import make_config
from fftenv.numerics import compiled_loader
from fftenv.simulator import FormationSim

needs_numba = pytest.mark.skipif(not numba_available(), reason="numba not importable or FFTENV_DISABLE_NUMBA=1")

PAPER_KW = dict(scenario="paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None)


def _records(ctrl, acts=None, state=None):
    """Everything a run leaves to compare: actions, final plant state, commands(), both
    estimates() and the observer's injections, as one flat dict of arrays."""
    out = {}
    if acts is not None:  # a change of batch size mid-stream gives ragged actions: flattened then
        same = len({np.shape(a) for a in acts}) == 1
        out["actions"] = np.asarray(acts, float) if same else np.concatenate([np.ravel(a) for a in acts])
    if state is not None:
        out["state"] = np.array(state, float)
    for tag, rec in (("cmd", ctrl.commands()), ("est", ctrl.estimates()),
                     ("est_current", ctrl.estimates("current")), ("inj", ctrl.eso.inj)):
        for k, v in rec.items():
            out[f"{tag}.{k}"] = np.array(v, float)
    return out


def _agree(run):
    """``run(backend, direction)`` -> records; the compiled run is within the NumPy reference's
    1-ulp sensitivity. Returns the reference records."""
    ref, tol = ulp_tolerances(lambda d: run("numpy", d))
    assert_close_within(ref, run("numba", 0), tol)
    return ref


def _closed_loop(cfg, observer, backend, steps, direction=0, B=1, gains="paper", **kw):
    sim = FormationSim(cfg, B)
    sim.reset(np.random.default_rng(0))
    ctrl = PaperController(observer, gains=gains, config=cfg, backend=backend, **kw)
    assert ctrl.backend == backend
    acts = []
    for _ in range(steps):
        a = ctrl.act_batch(nudge(sim.observe(), direction))
        acts.append(a.copy())
        sim.step(a)
    return _records(ctrl, acts, sim.s)


def _env_loop(env_kwargs, backend, steps, direction=0, seed=0, mailbox=None, gains="rl", check=None):
    env = fftenv.parallel_env(**env_kwargs)
    ctrl = PaperController("fftESO", gains=gains, env=env, backend=backend, mailbox=mailbox)
    if check is not None:
        check(ctrl)
    obs, infos = env.reset(seed=seed)
    acts = []
    for _ in range(steps):
        # float64 observations, nudged in the controller's precision (float32's ulp would be a
        # perturbation 1e9 times larger than the differences looked for)
        a = ctrl.act({k: nudge(v, direction) for k, v in obs.items()}, infos)
        acts.append(np.stack([a[k] for k in env.possible_agents]))
        obs, _, _, _, infos = env.step(a)
    return _records(ctrl, acts, env.sim.s)


def _on_stream(stream, make, direction=0, between=None):
    """Feed a recorded observation stream (each observation nudged) to ``make()``'s controller;
    ``between(k, ctrl, o)`` may act on it before step k and returns the observation. Records."""
    ctrl = make()
    acts = []
    for k, o in enumerate(stream):
        if between is not None:
            o = between(k, ctrl, o)
        acts.append(ctrl.act_batch(nudge(o, direction)).copy())
    return _records(ctrl, acts)


# ---------------------------------------------------------------- the paper's closed loop


@needs_numba
@pytest.mark.parametrize("observer", ["fftESO", "ftESO", "lESO"])
def test_backends_agree_over_the_paper_closed_loop(observer):
    cfg = make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None, max_cycles=3000)
    ref = _agree(lambda backend, d: _closed_loop(cfg, observer, backend, 2000, d))
    assert np.abs(ref["actions"]).max() > 1e3  # the unsaturated transient of the paper (torques ~1e4 N m)


# ---------------------------------------------------------------- other configurations


@needs_numba
def test_backends_agree_with_torque_limits_at_the_rl_rate():
    ref = _agree(lambda backend, d: _env_loop(dict(scenario="paper"), backend, 150, d))  # 20 ms, (200, 100) N m
    assert np.any(np.abs(ref["actions"]) == 1.0)  # the clip is exercised


@needs_numba
def test_backends_agree_on_batches_partial_resets_and_a_new_batch_size():
    cfg = make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None, init_pose_noise=(0.2, 0.1))
    sim = FormationSim(cfg, 3)
    sim.reset(np.random.default_rng(4))
    stream = []
    ref = PaperController("fftESO", config=cfg, backend="numpy")
    for _ in range(60):
        o = sim.observe()
        stream.append(o)
        sim.step(ref.act_batch(o))

    def between(k, ctrl, o):
        if k == 20:
            ctrl.reset(index=[1])
        if k == 30:
            ctrl.reset(index=np.array([True, False, True]))
        return o[:2] if 40 <= k < 50 else o  # a new batch size: everything re-initialised

    _agree(lambda backend, d: _on_stream(stream, lambda: PaperController("fftESO", config=cfg, backend=backend),
                                         d, between))


@needs_numba
@pytest.mark.parametrize("kw", [dict(n_robots=10, graph="complete", formation="circle", init_pose=None),
                                dict(graph="tree")], ids=["complete10", "tree"])
def test_backends_agree_on_other_graphs(kw):
    """A complete graph of 10 has 9 message slots, summed over neighbours in each backend."""
    cfg = make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None, max_cycles=1000, **kw)
    _agree(lambda backend, d: _closed_loop(cfg, "fftESO", backend, 300, d))


@needs_numba
def test_backends_agree_with_zero_initialised_observers_and_gain_overrides():
    cfg = make_config("paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None, max_cycles=1000,
                      arena_radius=1e5, max_speed=1e7)
    gains = {"base": "paper", "alpha": 0.75, "beta_v": 0.5, "td_R": 80}  # exponents 0.5: sqrt in NumPy
    _agree(lambda backend, d: _closed_loop(cfg, "ftESO", backend, 200, d, gains=gains, observer_init="zero"))


@needs_numba
def test_backends_agree_on_the_heading_guard_and_unwrapping():
    """Guidance vectors around v_eps (theta_id held below it) and headings crossing +-pi."""
    env = fftenv.parallel_env(**PAPER_KW)
    L = env.obs_layout
    obs, _ = env.reset(seed=0)
    o = np.stack([obs[a] for a in env.possible_agents]).astype(float)[None]
    o[..., L["leader_ff"]] = 0.0
    stream = []
    for k, mag in enumerate(np.geomspace(1e-7, 1e-1, 40)):
        ok = o.copy()
        ang = 2.5 * k
        ok[..., L["e_p"]] = mag * np.array([np.cos(ang), np.sin(ang)])
        ok[..., L["theta"]] = (3.0 + 0.2 * k + np.pi) % (2 * np.pi) - np.pi  # wraps every few steps
        stream.append(ok)
    theta_id = []

    def run(backend, d):
        def between(k, ctrl, o):
            if k and backend == "numba" and d == 0:
                theta_id.append(ctrl.commands()["theta_id"][0].copy())
            return o

        return _on_stream(stream, lambda: PaperController(env=env, backend=backend), d, between)

    _agree(run)
    same = [a == b for a, b in zip(theta_id[:-1], theta_id[1:])]
    held, moved = sum(int(x.sum()) for x in same), sum(int((~x).sum()) for x in same)
    assert held > 0 and moved > 0  # both branches of the guard ran


@needs_numba
def test_backends_agree_on_non_finite_observations():
    env = fftenv.parallel_env(**PAPER_KW)
    obs, _ = env.reset(seed=0)
    o = np.stack([obs[a] for a in env.possible_agents]).astype(float)[None]
    stream = [o.copy() for _ in range(4)]
    stream[2][0, 1, env.obs_layout["x"]] = np.nan
    stream[2][0, 2, env.obs_layout["e_p"]] = np.inf
    with np.errstate(all="ignore"):
        ref = _agree(lambda backend, d: _on_stream(stream, lambda: PaperController(env=env, backend=backend), d))
    assert np.isnan(ref["actions"][2:]).any()  # the NaN reaches the actions in both


# ---------------------------------------------------------------- messages


@needs_numba
@pytest.mark.parametrize("scenario", ["comm_delay", "dropout"])
def test_backends_agree_over_the_envs_links(scenario):
    from fftenv.messages import LinkMailbox

    def check(ctrl):
        assert isinstance(ctrl.mailbox, LinkMailbox)

    _agree(lambda backend, d: _env_loop(dict(scenario=scenario), backend, 80, d, check=check))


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
    ref = _agree(lambda backend, d: _env_loop(PAPER_KW, backend, 100, d, mailbox=_NoisyMailbox, gains="paper"))
    plain = _env_loop(PAPER_KW, "numba", 100, gains="paper")
    assert not np.allclose(ref["actions"], plain["actions"])  # the mailbox matters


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

    def run(backend, d):
        def between(k, ctrl, o):
            if backend == "numba" and k in (20, 40):  # the compiled run hands over and takes back
                ctrl.backend = "numpy" if k == 20 else "numba"
            if k in (10, 30, 50):  # as baselines.policies.BatchedResidualController does
                ctrl.eso.v_hat = ctrl.eso.v_hat + 0.05
                ctrl.eso.omega_hat = ctrl.eso.omega_hat - 0.02
            return o

        return _on_stream(stream, lambda: PaperController(env=env, backend=backend), d, between)

    _agree(run)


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
    monkeypatch.setattr(controller_mod, "_load_numba", compiled_loader("baselines.control._numba_controller"))
    assert not numba_available()
    assert PaperController(env=env).backend == "numpy"
    with pytest.raises(ValueError, match="backend='numba' cannot be used.*FFTENV_DISABLE_NUMBA"):
        PaperController(env=env, backend="numba")
    monkeypatch.delenv("FFTENV_DISABLE_NUMBA")
