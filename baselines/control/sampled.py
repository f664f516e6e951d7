"""The sampled-data closed loop with no Python in it: :class:`~baselines.control.controller.PaperController`
driving a :class:`~fftenv.simulator.FormationSim` for many control steps in one compiled call.

:func:`run_sampled` does what ``for _ in range(n): sim.step(ctrl.act_batch(sim.observe()))`` does, with
the same numbers: each control step composes the env's outputs pass (:func:`fftenv.outputs.outputs`,
the observation), the controller's step (:func:`baselines.control.step.controller_step`), the env's
integrator (:func:`fftenv.kernels.control_step`) and its checks (:func:`fftenv.termination.step_checks`).
A step that the compiled loop does not model goes through the Python path: one that terminates a
formation (the simulator records it), or an action outside ``[-1, 1]`` (the simulator clips and counts
it). Supported: ideal sensing and links, no actuator model, the controller's ideal mailbox without the
anchored q channel (B21); otherwise the Python loop runs.
"""

from __future__ import annotations

import sys

import numpy as np

from fftenv.kernels import control_step
from fftenv.numerics import jit
from fftenv.outputs import outputs
from fftenv.numerics import compile_notice
from fftenv.termination import record, step_checks

from baselines.control.controller import Mailbox
from baselines.control.step import controller_step

__all__ = ["run_sampled", "compiled_loop_supported"]

_DONE, _EVENT, _OUT_OF_RANGE = 0, 1, 2


@jit
def _loop(n, dt, obs, fresh, ctl, out_c, sim_c, chk, cons, buf, state):
    """Up to ``n`` control steps; returns ``(steps done, why it stopped)``. ``state``: the loop's
    copy of the simulator's state (``s, lead, tau, steps, t, p_r, T, term``) and the controller's
    (``z, tz1, tz2, thp``), moved on in place; ``buf`` the next step's arrays. On ``_EVENT`` the last
    step's new states are in ``buf`` (not yet kept: the simulator decides); on ``_OUT_OF_RANGE`` the
    controller has stepped and its actions are in ``ctl``'s ``act``, the simulator has not."""
    s, lead, tau, steps, t, p_r, T, term, z, zp, tz1, tz2, thp = state
    s2, lead2, tau2, p_r2, T2, flags, om, u, e, terms, no_fresh = buf
    cc, crob, slots, mask, wts, dummy, zn, tdn, stn, rec, inj, act = ctl
    coeffs, consts, carried, limited, scale = sim_c
    ph_t = carried[3]
    p_dc, ps_c, vmax, arena2, bound = chk
    B, N = s.shape[0], s.shape[1]
    for k in range(n):
        if k > 0:  # the observation of the current state (the first one comes from the caller)
            for b in range(B):
                om[b] = lead[b, 1]
            outputs((s, s, p_r, T, om, tau, term), out_c, cons, (e, obs, terms))
        controller_step(cc, crob, obs, z, tz1, tz2, thp, fresh if k == 0 else no_fresh, slots, mask, wts, dummy,
                     dummy, zn, tdn, stn, rec, inj, act)
        zp[...] = z
        z[...] = zn
        tz1[...] = tdn[0]
        tz2[...] = tdn[1]
        thp[...] = stn
        inside = True
        for b in range(B):  # FormationSim.scale_action: within [-1, 1] the clipping leaves the action as it is
            for i in range(N):
                for j in range(2):
                    a = act[b, i, j]
                    if limited:
                        inside = inside and abs(a) <= 1.0
                        u[b, i, j] = a * scale[j]
                    else:
                        u[b, i, j] = a
        if not inside:
            return k, _OUT_OF_RANGE
        control_step((s, lead, t, u), coeffs, consts, carried, (s2, lead2, tau2))
        for b in range(B):
            steps[b] += 1
            t[b] = dt * steps[b]
            ph_t[b] = t[b]
        if step_checks(s2, lead2, p_dc, ps_c, vmax, arena2, bound, p_r2, T2, flags):
            return k + 1, _EVENT
        s[...] = s2
        lead[...] = lead2
        tau[...] = tau2
        p_r[...] = p_r2
        T[...] = T2
    return n, _DONE


def compiled_loop_supported(sim, ctrl) -> bool:
    """Whether :func:`run_sampled` runs ``sim`` and ``ctrl`` in the compiled loop (else: the Python one)."""
    cfg = sim.cfg
    return (cfg.sensing is None and cfg.comm is None and cfg.actuation is None and cfg.action_mode == "torque"
            and cfg.obstacles is None and cfg.contact is None and not cfg.obs_messages
            and type(ctrl.mailbox) is Mailbox and not ctrl.gains.q_anchor)


def run_sampled(sim, ctrl, n_steps: int) -> None:
    """``n_steps`` control steps of ``ctrl`` (a :class:`PaperController`) on ``sim`` (a
    :class:`FormationSim`): ``sim.step(ctrl.act_batch(sim.observe()))`` each, in one compiled call
    where :func:`compiled_loop_supported` (the same numbers either way)."""
    n_steps = int(n_steps)
    if n_steps <= 0:
        return
    if not compiled_loop_supported(sim, ctrl):
        obs = sim.observe()
        for _ in range(n_steps):
            obs = sim.step(ctrl.act_batch(obs)).obs  # the step record's observation: one outputs pass a step
        return
    compile_notice("the sampled-data loop", "10-40", sys.modules[__name__])
    done = 0
    while done < n_steps:
        obs = sim.observe()
        args = ctrl.step_inputs(obs)
        (cc, crob, obs, z, tz1, tz2, thp, fresh, slots, mask, wts, _, _, zn, tdn, stn, rec, inj, act) = args
        z, tz1, tz2, thp = (np.array(a, dtype=float) for a in (z, tz1, tz2, thp))
        dummy = np.zeros((1, 1, 1))
        p_r, T = (np.array(a) for a in sim._path_state())
        B, N = sim.B, sim.N
        state = (sim.s.copy(), sim.lead.copy(), sim.tau.copy(), sim.steps.copy(), sim.t.copy(), p_r, T,
                 sim.terminated.copy(), z, np.empty_like(z), tz1, tz2, thp)
        buf = (np.empty((B, N, 5)), np.empty((B, 2)), np.empty((B, N, 2)), np.empty((B, 2)), np.empty((B, 2)),
               np.empty(B, dtype=np.int8), np.empty(B), np.empty((B, N, 2)), np.empty((B, N, 2)),
               np.empty((B, N, 6)), np.zeros(B, dtype=np.uint8))
        lim = sim.tau_max is not None
        sim_c = (*sim.integrator_inputs(), lim, np.asarray(sim.tau_max if lim else (1.0, 1.0), dtype=float))
        out_c, cons = sim.outputs_inputs()
        ctl = (cc, crob, slots, mask, wts, dummy, zn, tdn, stn, rec, inj, act)
        obs = np.array(obs, dtype=float)
        k, why = _loop(n_steps - done, float(sim.cfg.control_dt), obs, fresh, ctl, out_c, sim_c, sim.checks_inputs(),
                       cons, buf, state)
        s, lead, tau, steps, t, p_r, T = state[:7]
        if k > 0 or why == _OUT_OF_RANGE:  # the controller's last step: the state it keeps
            ctrl.step_commit(state[9].copy(), None, None, None, state[8].copy(), np.stack((tz1, tz2)), thp.copy(),
                             rec, inj)
        sim.s, sim.lead, sim.tau, sim.steps, sim.t = s.copy(), lead.copy(), tau.copy(), steps.copy(), t.copy()
        sim._pcache = (sim.lead[:, 0].copy(), p_r.copy(), T.copy())
        done += k
        if why == _EVENT:  # the simulator keeps (or rolls back) the new states and records the events
            s2, lead2, tau2, p_r2, T2, flags = buf[:6]
            events = sim._keep(s2.copy(), lead2.copy(), tau2.copy(), 1, flags.copy(), p_r2.copy(), T2.copy())
            if events:
                record(sim.terminated, sim.reason, sim.code, events)
        elif why == _OUT_OF_RANGE:  # the simulator clips and counts the actions
            sim.step(act.copy())
            done += 1
