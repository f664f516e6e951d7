"""The batched simulator: B independent formations integrated in one array program.

No PettingZoo or Gymnasium inside. Arrays carry a leading batch axis:
``s: (B, N, 5)`` robot states ``[x, y, theta, v, omega]``, ``lead: (B, 2)`` leader state
``[phi, omega_s]``, ``t: (B,)``. One control step holds the action (zero-order hold) and
integrates robots and leader together with fixed-step RK4 at ``physics_dt``.
The single env is the batch of one.

The compiled passes it calls compose the equations' one implementation: the integrator
(:mod:`fftenv.kernels`), the termination checks (:func:`fftenv.termination.step_checks`) and the
outputs ((22), observation, reward terms: :mod:`fftenv.outputs`). Without numba they run
interpreted (slow, the same code). ``step`` assigns new arrays to ``s``, ``lead``, ``tau`` and
``t`` (arrays handed out earlier are never changed).
The simulator orchestrates; the models are elsewhere: the actuators, sensor and links in
:mod:`fftenv.sensing` (``Actuator.apply``, ``Sensor.measure``, ``Links.deliver``), the
termination rules in :mod:`fftenv.termination`.
"""

from __future__ import annotations

import contextlib
import functools
import sys
from typing import NamedTuple

import numpy as np

from .buffers import Recycler
from .disturbances import SinusoidCoeffs, evaluate
from .dynamics import lumped_disturbance
from .formation import slot_error
from .kernels import KernelConsts, control_step, control_step_parallel, disturbance_rotation
from .limits import MAX_FORMATIONS, check_count
from .numerics import compile_notice, jit, numba_enabled
from .observations import ObservationBuilder
from .obstacles import OBJECT_DIM, contact_flags, nearest_objects
from .outputs import outputs, outputs_parallel
from .rewards import TERM_NAMES
from .sensing import Actuator, Links, Sensor
from .termination import (NON_FINITE, REASON_NAMES, STATE_BOUND, TERMINATION_REASONS, Termination, flag_events, record,
                          step_checks)

__all__ = ["FormationSim", "StepResult", "TERMINATION_REASONS", "STATE_BOUND"]


class StepResult(NamedTuple):
    """What :meth:`FormationSim.step` (and :meth:`FormationSim.result`) give for B formations: every
    view (parallel, Gymnasium, vector, SB3) only reshapes it. Fresh arrays, not kept by the simulator."""

    obs: np.ndarray  # (B, N, D) observations (layout of fftenv.observations), dtype as asked
    e_p: np.ndarray  # (B, N, 2) formation error (22) of the true state [m]
    terms: np.ndarray  # (B, N, 6) reward cost terms, in fftenv.rewards.TERM_NAMES order
    rewards: np.ndarray  # (B, N) -control_dt * w . terms - w_failure * [fault]
    terminated: np.ndarray  # (B,) bool: the episode ended on a fault (code != 0)
    truncated: np.ndarray  # (B,) bool: not terminated and steps >= limit (max_cycles unless shortened)
    code: np.ndarray  # (B,) int64 fftenv.termination.Termination codes (0: none)


def _threads() -> int:
    """numba's current thread count (``numba.set_num_threads``; 1 without numba)."""
    if not numba_enabled():
        return 1
    import numba

    return numba.get_num_threads()


@jit
def _clip_scale(a, scale, u, clipped):
    """``u = clip(a, -1, 1) * scale`` per channel, ``clipped``: a robot's action had an entry outside [-1, 1]
    (a NaN is not clipped: it stays NaN and the step's checks report it). One pass over ``a (B, N, 2)``."""
    for b in range(a.shape[0]):
        for i in range(a.shape[1]):
            hit = False
            for c in range(2):
                x = a[b, i, c]
                if x > 1.0:
                    x, hit = 1.0, True
                elif x < -1.0:
                    x, hit = -1.0, True
                u[b, i, c] = x * scale[c]
            clipped[b, i] = hit


class FormationSim:
    """B formations of one :class:`~fftenv.config.EnvConfig`.

    Actions are the env's normalized actions ``(B, N, 2)`` in ``[-1, 1]`` (or raw torques in
    N m when ``tau_max is None``); out-of-range values are clipped and counted. The path must
    be a built-in one (a :class:`~fftenv.paths.Path` with a ``spec()``).
    """

    #: formations per call from which the compiled passes run threaded (integrator and
    #: outputs; the same numbers), if numba has more than one thread. Off by default: on an idle
    #: 2-core machine 128 (two chunks of the vectorized kernel) gives 1.6-1.75x per call, but with
    #: one core taken by another process the threaded calls were 3-7x slower (benchmarks/README.md)
    PARALLEL_MIN_BATCH = 10 ** 12
    #: robots (B N) from which a step's large arrays are recycled (:class:`fftenv.buffers.Recycler`)
    RECYCLE_FROM = 1024

    def __init__(self, cfg, batch_size: int = 1):
        check_count("batch_size", batch_size, MAX_FORMATIONS)
        if cfg.path.spec() is None:
            raise ValueError(f"path: the simulator runs the built-in paths only ({type(cfg.path).__name__} "
                             "has no spec(); see fftenv.paths.path_eval)")
        self.cfg = cfg
        compile_notice("the simulator", "20-60", *(sys.modules[f.__module__] for f in (control_step, outputs, step_checks)))
        self.B, self.N = int(batch_size), cfg.n_robots
        self.p = cfg.robot.arrays(self.N)
        self.H = np.asarray(cfg.graph.H)
        self.pin = np.ascontiguousarray(cfg.graph.pinning, dtype=float)
        self.p_d = np.ascontiguousarray(cfg.formation, dtype=float)
        self.h = cfg.physics_dt
        self.n_sub = cfg.n_substeps
        self.adaptive = cfg.leader.mode == "adaptive"
        self.obs_builder = ObservationBuilder(cfg)
        self.w = cfg.reward_weights.vector()
        self._rw = np.append(-cfg.control_dt * self.w[:5], -self.w[5])  # rewards = terms @ _rw
        self.tau_ref = np.ascontiguousarray(cfg.tau_ref, dtype=float)
        self.tau_max = None if cfg.tau_max is None else np.asarray(cfg.tau_max)
        scale = self.tau_max if cfg.action_mode == "torque" else cfg.velocity_limits
        self._act_scale = None if scale is None else np.asarray(scale, float)  # None: raw torques, not scaled
        self._k = KernelConsts(cfg, self.p, self.H, self.pin, self.p_d, self.B)
        # (w, phi, [cos, sin](w h/2)) of the disturbance sinusoids; the rows of formations reset since the last
        # step (_fresh) are recomputed at the next step. So w and phi edited in place count from the first step
        # after a reset (the phases are carried from then on), new coefficient arrays from their first step;
        # c and A are read at every step.
        self._rot = None
        self._fresh = np.zeros(self.B, dtype=bool)
        self._quiet = contextlib.nullcontext if numba_enabled() else \
            functools.partial(np.errstate, over="ignore", invalid="ignore", divide="ignore")
        self._pcache = None  # (phi, p_r, dp_r/dphi)
        phi0 = np.array([float(cfg.init_phi)])  # every episode starts here: (phi, p_r, dp_r/dphi) there
        self._p0 = (phi0[0], cfg.path.point(phi0)[0], cfg.path.tangent(phi0)[0])
        self._chk = (np.ascontiguousarray(self.p_d, dtype=float), self._k.ps, float(cfg.max_speed),
                     float(min(cfg.arena_radius, 1e150) ** 2), float(STATE_BOUND))  # see _step_flags
        # (22) over the in-neighbour lists: e_i = s_i q_i - sum_k a_ik q_nbr(i,k) - a_i0 p_r, O(edges)
        self._nbr = self.obs_builder.nbr_idx
        self._nbr_w = np.ascontiguousarray(np.asarray(cfg.graph.adjacency, float)[np.arange(cfg.n_robots)[:, None], self._nbr]
                                           * self.obs_builder.nbr_mask)
        self._nbr = np.ascontiguousarray(self._nbr, dtype=np.int64)
        # the imperfection models (fftenv.sensing): what the robots measure and receive, what the actuators apply
        self._rand = cfg.randomize_robot
        self._imperfect = cfg.sensing is not None or cfg.comm is not None
        self._noise_rng = None  # per-episode noise and packet losses, seeded at a full reset
        # what a robot measures of itself, and sends: its pose [x, y, theta], with obs_messages also its speed v
        self._W = 4 if self.obs_builder.messages else 3
        self.sensor = Sensor(cfg.sensing, self.B, self.N, self._W) if self._imperfect else None
        self.links_model = None if cfg.comm is None else \
            Links(cfg.comm, cfg.graph, self._nbr, self.obs_builder.nbr_mask, self.B)
        self.actuator = None if cfg.actuation is None else Actuator(cfg.actuation, cfg.control_dt, self.B, self.N)
        self._rel_off = np.ascontiguousarray(cfg.formation[self._nbr] - cfg.formation[:, None, :])  # p_jd - p_id
        self._no_recv = np.zeros((1, 1, 1, 3))
        B, N = self.B, self.N
        self.s = np.zeros((B, N, 5))
        self.lead = np.zeros((B, 2))
        self.t = np.zeros(B)
        self.steps = np.zeros(B, dtype=np.int64)
        self.n_clipped = np.zeros((B, N), dtype=np.int64)
        self.tau = np.zeros((B, N, 2))  # torques applied over the last control step (mean in velocity mode)
        self.coeffs: SinusoidCoeffs | None = None
        self.terminated = np.zeros(B, dtype=bool)
        self.code = np.zeros(B, dtype=np.int64)  # fftenv.termination.Termination codes: 0 = none
        # the step count at which each formation's current episode is truncated: max_cycles from every reset; a
        # caller may shorten a running episode (e.g. desynchronised first episodes in training)
        self.limit = np.full(B, cfg.max_cycles, dtype=np.int64)
        # Part of the state: the unit vectors the integrator carries from one step to the next (no trigonometry at
        # a step's start), each with its key: [theta, cos theta, sin theta] per robot, [phi, cos k phi, sin k phi]
        # per leader, the sinusoids' [sin, cos] of their phases at the times _ph_t. A key that differs from the
        # state's (a reset: NaN; a state set from outside) makes the integrator rebuild that vector by cos/sin.
        # The robots' are rows in the integrator's order and dtype (fftenv.kernels.Carried): _rows (B, N).
        self._rows = self._k.rows
        self._hv = np.full((3, B * N), np.nan, dtype=cfg.precision)
        self._lv = np.full((B, 3), np.nan)
        self._ph = np.zeros((0, B * N), dtype=cfg.precision)
        self._ph_t = np.full(B, np.nan)
        # static obstacles and the footprint contact test (fftenv.obstacles): the discs (B, M, 3) of each
        # formation's episode and the contacts (B, N) of the last step
        self._layout, self.contact = cfg.obstacles, cfg.contact
        M = 0 if self._layout is None else self._layout.n_obstacles
        self._obst = np.zeros((B, M, 3))
        self._R_b = np.ascontiguousarray(cfg.contact.radius if cfg.contact is not None
                                         else self.p["R"] * np.ones(self.N), dtype=float)
        self._robots_collide = cfg.contact is not None and cfg.contact.robots
        self.contacts = np.zeros((B, N), dtype=np.int8)
        self._centre = np.asarray(cfg.formation, dtype=float).mean(axis=0)
        # a step's large arrays (fftenv.buffers): reused once nothing else holds them, from RECYCLE_FROM robots (a
        # step's arrays of about 1 MB: below, malloc's heap serves them without page faults and the look-ups cost more)
        self._buf = Recycler(enabled=B * N >= self.RECYCLE_FROM)

    @property
    def obstacles(self) -> np.ndarray:
        """``(B, M, 3)`` the discs ``[x, y, r]`` of each formation's episode (``M = 0`` without obstacles)."""
        return self._obst.copy()

    @property
    def footprint(self) -> np.ndarray:
        """``(N,)`` the robots' footprint radii ``R_b`` [m] of the contact test and the object slots."""
        return self._R_b.copy()

    # ------------------------------------------------------------------ reset
    def reset(self, rng: np.random.Generator, index=None) -> None:
        """Reset all formations, or those in ``index`` (ints or a boolean mask), drawing from ``rng``."""
        idx = np.arange(self.B) if index is None else np.atleast_1d(np.arange(self.B)[index])
        cfg = self.cfg
        pose = np.broadcast_to(np.asarray(cfg.init_pose, dtype=float), (len(idx), self.N, 3)).copy()
        sp, sh = cfg.init_pose_noise
        drawn = []
        for j in range(len(idx)):  # the draws only, in a fixed order per formation
            if sp > 0 or sh > 0:
                pose[j, :, :2] += sp * rng.standard_normal((self.N, 2))
                pose[j, :, 2] += sh * rng.standard_normal(self.N)
            drawn.append(cfg.disturbance.sample(rng, self.N))
        self.s[idx, :, :3] = pose
        self.s[idx, :, 3:] = 0.0  # v(0) = omega(0) = 0 (not given in the paper)
        if drawn:
            self._set_coeffs(idx, drawn)
        self._fresh[idx] = True
        self._hv[0, self._rows[idx]] = np.nan
        self._lv[idx] = np.nan
        self._ph_t[idx] = np.nan
        self.lead[idx] = (cfg.init_phi, 0.0)
        self.t[idx] = 0.0
        self.steps[idx] = 0
        self.n_clipped[idx] = 0
        self.tau[idx] = 0.0
        self.terminated[idx] = False
        self.code[idx] = 0
        self.limit[idx] = cfg.max_cycles
        c = self._pcache
        if c is not None and len(idx) < self.B:  # patch the path cache: every reset formation starts at init_phi
            c[0][idx], c[1][idx], c[2][idx] = self._p0
        else:
            self._pcache = None
        if self._rand is not None:  # domain randomization: per-robot parameters of each formation
            base = cfg.robot.arrays(self.N)
            p = self._rand.sample(rng, base, len(idx))
            if self.p["m"].ndim == 1:
                self.p = {k: np.broadcast_to(v, (self.B, self.N)).copy() for k, v in self.p.items()}
            for k in self.p:
                self.p[k][idx] = p[k]
            self._k.set_robot(p, idx)
        if self.actuator is not None:  # an actuator fault's robot and time
            self.actuator.reset(rng, idx)
        if self._imperfect:
            self._reset_sensing(rng, idx)
        if self._layout is not None:  # after every other draw: without obstacles the episodes are unchanged
            for b in idx:
                self._obst[b] = self._layout.draw(rng, cfg.path, self._centre)
        if self.contact is not None:
            self._contact_test(idx, record_events=False)  # a contact at the start counts from the first step

    def _contact_test(self, idx=None, record_events=True):
        """The footprint contact test on the true positions (of formations ``idx``, or all); in mode
        ``"fail"`` a contact terminates the formation with :attr:`Termination.COLLISION`."""
        sel = slice(None) if idx is None else idx
        flags = np.empty(self.contacts[sel].shape, dtype=np.int8)
        contact_flags(np.ascontiguousarray(self.s[sel, :, :2]), np.ascontiguousarray(self._obst[sel]), self._R_b,
                      self._robots_collide, flags)
        self.contacts[sel] = flags
        if record_events and self.contact.mode == "fail":
            hit = np.zeros(self.B, dtype=bool)
            hit[sel] = flags.any(axis=1)
            if hit.any():
                record(self.terminated, None, self.code, ((hit, Termination.COLLISION),))

    def _set_coeffs(self, idx, drawn):
        """The sinusoid coefficients of formations ``idx``; a formation with fewer sinusoids than
        the others gets zero-amplitude ones (the arrays grow, zero-padded, when one has more)."""
        K = max(c.A.shape[-1] for c in drawn)
        co = self.coeffs
        if co is None:
            shape = (self.B, self.N, 2, K)
            co = self.coeffs = SinusoidCoeffs(np.zeros(shape[:3]), np.zeros(shape), np.zeros(shape), np.zeros(shape))
        elif co.A.shape[-1] < K:
            pad = ((0, 0),) * 3 + ((0, K - co.A.shape[-1]),)
            co = self.coeffs = SinusoidCoeffs(co.c, np.pad(co.A, pad), np.pad(co.w, pad), np.pad(co.phi, pad))
        co.c[idx] = np.stack([c.c for c in drawn])
        K = co.A.shape[-1]
        for name in ("A", "w", "phi"):
            arr = getattr(co, name)
            if all(c.A.shape[-1] == K for c in drawn):  # the usual case: one assignment
                arr[idx] = np.stack([getattr(c, name) for c in drawn])
                continue
            for b, c in zip(idx, drawn):
                v = getattr(c, name)
                arr[b] = 0.0
                arr[b, ..., :v.shape[-1]] = v

    # ------------------------------------------------------------------ sensing and links
    def _reset_sensing(self, rng, idx):
        full = self._noise_rng is None or len(idx) == self.B
        if full:
            self._noise_rng = np.random.default_rng(rng.integers(2 ** 63))  # per-step noise and packet losses
        meas = self.sensor.reset(self._noise_rng, self.s[idx, :, :self._W], idx, full)
        if self.links_model is not None:
            self.links_model.reset(meas, idx, full, self._noise_rng)
        if len(idx) == self.B:
            self._meas = meas
        else:
            self._meas = self._meas.copy()  # arrays handed out earlier are never changed
            self._meas[idx] = meas

    def _advance_sensing(self):
        """After a step: new measurements (delayed, noisy) and the messages delivered over the links."""
        self._meas = self.sensor.measure(self.s[..., :self._W], self._noise_rng)
        if self.links_model is not None:
            self.links_model.deliver(self._meas, self.t, self._noise_rng)

    @property
    def _recv(self) -> np.ndarray:
        """``(B, N, K, 3)`` (``4`` with ``obs_messages``: the speed last): what each neighbour slot holds
        (the links' ``recv``)."""
        return self.links_model.recv

    def links(self) -> dict:
        """The communication state of the last step, for message routing that must honour it
        (:class:`fftenv.messages.LinkMailbox`): ``delivered (B, N, K)`` (slot k of robot i got a
        fresh message), ``delay (N, K)`` [control steps], ``weights (B, N, K)`` of the active graph,
        ``slots (N, K)`` sender indices. Ideal links when ``comm`` is None."""
        mask, lm = self.obs_builder.nbr_mask, self.links_model
        if lm is None:
            return {"delivered": np.broadcast_to(mask > 0, (self.B,) + mask.shape), "delay": np.zeros(mask.shape, np.int64),
                    "weights": np.broadcast_to(self._nbr_w, (self.B,) + mask.shape), "slots": self._nbr}
        return {"delivered": lm.delivered, "delay": lm.delay, "weights": lm.weights(self.t), "slots": self._nbr}

    # ------------------------------------------------------------------ physics
    def disturbance(self, t: np.ndarray) -> np.ndarray:
        """``(d_v, d_omega)`` at times ``t: (B,)``, ``(B, N, 2)``."""
        return evaluate(self.coeffs, t)

    def integrator_inputs(self) -> tuple:
        """The arguments of :func:`fftenv.kernels.control_step` between the step's state and its outputs:
        ``(coeffs, consts, carried)``, the disturbance coefficients and their rotation, the constants and the
        carried unit vectors (updated in place by the call). For compiled loops that compose the integrator."""
        co = self.coeffs
        if self._rot is None or self._rot[0] is not co.w or self._rot[1] is not co.phi:  # new coefficient arrays
            self._rot = (co.w, co.phi, disturbance_rotation(co.w, self.h))
            self._ph = np.zeros((4 * co.w.shape[-1], self.B * self.N), dtype=self.cfg.precision)
            self._ph_t[:] = np.nan
        elif self._fresh.any():  # formations reset since the last step: their coefficients as they are now
            self._rot[2][:, self._fresh] = disturbance_rotation(co.w[self._fresh], self.h)
        self._fresh[:] = False
        return (co.c, co.A, co.w, co.phi, self._rot[2]), self._k.arrays(), (self._hv, self._lv, self._ph, self._ph_t)

    def _integrate(self, u):
        """One control step of every formation: ``(s_new, lead_new, tau)`` (not yet checked)."""
        args = self.integrator_inputs()
        s_new, lead_new = self._buf.empty("s", self.s.shape), self._buf.empty("lead", self.lead.shape)
        tau = self._buf.empty("tau", u.shape)
        step = control_step_parallel if self._threaded(self.B) else control_step
        with self._quiet():  # interpreted, a blow-up would warn; compiled code follows IEEE silently
            step((self.s, self.lead, self.t, np.ascontiguousarray(u, dtype=float)), *args, (s_new, lead_new, tau))
        return s_new, lead_new, tau

    def _threaded(self, B) -> bool:
        """Whether a compiled call over ``B`` formations runs on numba's threads."""
        return B >= self.PARALLEL_MIN_BATCH and _threads() > 1

    def scale_action(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clip normalized actions (float64 or float32) to [-1, 1] (no clipping when ``tau_max is None``) and
        scale them to torques or velocity commands, in float64. Returns ``(u, clipped_mask (B, N))``."""
        if self.tau_max is None:
            return a.astype(float, copy=False), np.zeros(a.shape[:2], dtype=bool)
        big = a.shape[0] == self.B
        u = self._buf.empty("u", a.shape) if big else np.empty(a.shape)
        clipped = self._buf.empty("clipped", a.shape[:2], np.bool_) if big else np.empty(a.shape[:2], np.bool_)
        _clip_scale(np.ascontiguousarray(a), self._act_scale, u, clipped)
        return u, clipped

    @property
    def reason(self) -> np.ndarray:
        """``(B,)`` names of the formations' terminations (``""`` for none), from :attr:`code`."""
        return REASON_NAMES[self.code]

    def step(self, action: np.ndarray, obs_dtype=np.float64) -> StepResult:
        """Advance every formation by one control step under the (held) action ``(B, N, 2)``:
        actuators, integration, termination, then what the robots measure and receive. Returns the
        step's :class:`StepResult` (observation in ``obs_dtype``), truncation included."""
        a = np.asarray(action)
        u, clipped = self.scale_action(a if a.dtype == np.float32 else a.astype(float, copy=False))
        self.n_clipped += clipped
        if self.actuator is not None:  # actuator lag, then rate limit, from the torque applied last step
            u = self.actuator.apply(u, self.tau, self.t)
        s_new, lead_new, tau_new = self._integrate(u)
        self.steps += 1
        self.t = self.cfg.control_dt * self.steps  # exact multiples: no drift from repeated sums
        self._ph_t[:] = self.t  # the carried phases are those of the new time
        events = self._step_flags(s_new, lead_new, tau_new)
        if events:
            record(self.terminated, None, self.code, events)
        if self.contact is not None:  # after the compiled checks: their faults come first
            self._contact_test()
        if self._imperfect:
            self._advance_sensing()
        return self.result(obs_dtype=obs_dtype)

    def result(self, index=None, obs_dtype=np.float64) -> StepResult:
        """The :class:`StepResult` of the current state (after a reset: no termination or truncation),
        of the formations in ``index`` (ints or a boolean mask) or all: one compiled pass (:meth:`outputs`)."""
        e_p, obs, terms = self.outputs(index, obs_dtype)
        sel = slice(None) if index is None else np.arange(self.B)[index]
        terminated, code = self.terminated[sel].copy(), self.code[sel].copy()
        truncated = ~terminated & (self.steps[sel] >= self.limit[sel])
        return StepResult(obs, e_p, terms, self.rewards(terms, sel), terminated, truncated, code)

    def _step_flags(self, s_new, lead_new, tau_new):
        """One compiled call (:func:`fftenv.termination.step_checks`) over the new states; keeps them
        (a formation whose new state is not finite keeps its last finite one, so nothing non-finite
        leaves), caches the path at the new ``phi`` and returns the step's termination events."""
        p_d, ps, vmax, arena2, bound = self._chk
        p_r, T = self._buf.empty("p_r", (self.B, 2)), self._buf.empty("T", (self.B, 2))
        flags = self._buf.empty("flags", (self.B,), np.int8)
        n_event = step_checks(s_new, lead_new, p_d, ps, vmax, arena2, bound, p_r, T, flags)
        return self._keep(s_new, lead_new, tau_new, n_event, flags, p_r, T)

    def checks_inputs(self) -> tuple:
        """The constants of :func:`fftenv.termination.step_checks` after ``(s, lead)``: ``(p_d, ps, max_speed,
        arena2, bound)``."""
        return self._chk

    def _keep(self, s_new, lead_new, tau_new, n_event, flags, p_r, T):
        """Keep a step's new states after :func:`~fftenv.termination.step_checks` (``flags``, ``p_r`` and ``T``
        at the new ``phi``): a formation whose new state is not finite keeps its last finite one. Returns
        the step's termination events."""
        if n_event and (flags & NON_FINITE).any():
            bad = (flags & NON_FINITE) != 0
            s_new = np.where(bad[:, None, None], self.s, s_new)
            lead_new = np.where(bad[:, None], self.lead, lead_new)
            tau_new = np.where(bad[:, None, None], self.tau, tau_new)
            self._hv[0, self._rows[bad]], self._lv[bad, 0] = np.nan, np.nan  # their last finite state's vectors: rebuilt
            p_r[bad], T[bad] = self.cfg.path.point(lead_new[bad, 0]), self.cfg.path.tangent(lead_new[bad, 0])
        self.s, self.lead, self.tau = s_new, lead_new, tau_new
        self._pcache = (lead_new[:, 0].copy(), p_r, T)
        return () if n_event == 0 else flag_events(flags)

    # ------------------------------------------------------------------ outputs
    def _path_state(self):
        """``(p_r, dp_r/dphi)`` at the current ``phi``, each ``(B, 2)``; cached while ``phi`` is unchanged."""
        phi = self.lead[:, 0]
        c = self._pcache
        if c is None or c[0].shape != phi.shape or not (c[0] == phi).all():
            c = self._pcache = (phi.copy(), self.cfg.path.point(phi), self.cfg.path.tangent(phi))
        return c[1], c[2]

    def path_point(self):
        return self._path_state()[0].copy()

    def path_tangent(self):
        return self._path_state()[1].copy()

    def formation_error(self) -> np.ndarray:
        """(22) ``e_i^p`` of the true state, ``(B, N, 2)``."""
        return self.outputs()[0]

    def slot_error(self) -> np.ndarray:
        return slot_error(self.s, self.p_d, self._path_state()[0])

    def measurement(self) -> np.ndarray:
        """The measured output ``(x, y, theta)`` of each robot, ``(B, N, 3)``: the true pose,
        or with ``sensing`` its delayed, biased, noisy, quantized measurement."""
        return self._meas[..., :3] if self._imperfect else self.s[..., :3]

    def observe(self) -> np.ndarray:
        """The observation ``(B, N, D)`` of every robot (layout of :mod:`fftenv.observations`): what
        the robot knows (its measurement and its neighbours' received ones; ``e_p`` of (22) is
        rebuilt from them over the active graph)."""
        return self.outputs()[1]

    def outputs(self, index=None, obs_dtype=np.float64) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(e_p (B, N, 2), observation (B, N, D), reward terms (B, N, 6))`` of the current state in one
        compiled pass (:mod:`fftenv.outputs`). ``index`` (ints or a boolean mask): only those formations
        (e.g. the ones just reset). ``obs_dtype``: the observation's dtype (``np.float32`` is written
        directly, as ``astype`` would round)."""
        p_r, tan = self._path_state()
        sel = slice(None) if index is None else np.arange(self.B)[index]
        s, om, tau, term = self.s[sel], self.lead[sel, 1], self.tau[sel], self.terminated[sel]
        lm = self.links_model
        meas = self._meas[sel] if self._imperfect else s
        recv = lm.recv[sel] if lm is not None else self._no_recv
        Wo = np.ascontiguousarray(lm.weights(self.t)[sel]) if lm is not None else self._nbr_w[None]
        ob = self.obs_builder
        B, N = s.shape[0], self.N
        if index is None:  # a step's (or a full reset's) outputs: recycled; a partial reset's: new (their shapes vary)
            e, obs, terms = (self._buf.empty("e", (B, N, 2)), self._buf.empty("obs", (B, N, ob.base_dim), obs_dtype),
                             self._buf.empty("terms", (B, N, len(TERM_NAMES))))
        else:
            e, obs, terms = np.empty((B, N, 2)), np.empty((B, N, ob.base_dim), obs_dtype), np.empty((B, N, len(TERM_NAMES)))
        c = np.ascontiguousarray
        fn = outputs_parallel if self._threaded(B) else outputs
        fn((c(s), c(meas), c(p_r[sel]), c(tan[sel]), c(om), c(tau), c(term)),
           (c(recv), lm is not None, self._nbr, self._nbr_w, Wo, self.pin, self.p_d, self._rel_off),
           (float(self.cfg.leader.v_s), self.tau_ref, ob.full), (e, obs, terms))
        if ob.n_objects:
            obs = np.concatenate([obs, self.object_slots(meas, sel).reshape(B, N, -1).astype(obs_dtype)], axis=-1)
        if ob.messages:  # the slots' senders' speeds, from what the compiled pass read their poses from
            sent = recv[..., 3:4] if lm is not None else meas[:, self._nbr, 3:4]
            obs = np.concatenate([obs, (sent * (Wo > 0.0)[..., None]).reshape(B, N, -1).astype(obs_dtype)], axis=-1)
        return e, obs, terms

    def output_array(self, name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
        """An array (contents undefined) for a step's output ``name`` of ``shape``: one of the simulator's
        recycled arrays that nothing else refers to any more (:class:`fftenv.buffers.Recycler`), or a new one."""
        return self._buf.empty(name, shape, dtype)

    def object_slots(self, meas=None, index=None) -> np.ndarray:
        """``(B, N, K, 5)`` each robot's ``K = object_slots`` nearest objects
        (:data:`fftenv.obstacles.OBJECT_FIELDS`) seen from the measured positions ``meas`` (default: the
        current measurement): the obstacles and, with ``contact.robots``, the other robots."""
        sel = slice(None) if index is None else index
        meas = self.measurement()[sel] if meas is None else meas
        out = np.empty(meas.shape[:2] + (self.obs_builder.n_objects, OBJECT_DIM))
        nearest_objects(np.ascontiguousarray(meas[..., :2], dtype=float), np.ascontiguousarray(self._obst[sel]),
                        self._R_b, self._robots_collide, out)
        return out

    def outputs_inputs(self) -> tuple:
        """With ideal sensing and links: the arguments of :func:`fftenv.outputs.outputs` that stay the
        same every step, its ``graph`` ``(recv, received, nbr, W, Wo, pin, p_d, rel_off)`` and ``consts``
        ``(v_s, tau_ref, full)`` (for compiled loops that compose the outputs pass)."""
        if self._imperfect or self.obs_builder.n_objects or self.contact is not None or self.obs_builder.messages:
            raise ValueError("outputs_inputs: ideal sensing and links only (sensing and comm None), no obstacles, "
                             "contact or obs_messages")
        return ((self._no_recv, False, self._nbr, self._nbr_w, self._nbr_w[None], self.pin, self.p_d, self._rel_off),
                (float(self.cfg.leader.v_s), self.tau_ref, self.obs_builder.full))

    def reward_terms(self) -> np.ndarray:
        """Cost terms ``(B, N, len(TERM_NAMES))`` in the order of :data:`fftenv.rewards.TERM_NAMES`."""
        return self.outputs()[2]

    def rewards(self, terms: np.ndarray, index=slice(None)) -> np.ndarray:
        """``-control_dt * sum_k w_k term_k`` plus ``-w_failure`` on a fault, ``(B, N)``; in contact mode
        ``"penalty"`` also ``-control_dt * penalty`` per robot in contact (:attr:`contacts`; ``index``: the
        formations of ``terms``)."""
        c = self._rw  # one 2-D product: NumPy's stacked (B, N, 6) @ (6,) is 6x slower
        flat = np.ascontiguousarray(terms).reshape(-1, c.size)
        out = self._buf.empty("rewards", flat.shape[:1]) if terms.shape[0] == self.B else None
        r = np.matmul(flat, c, out=out).reshape(terms.shape[:-1])
        if self.contact is not None and self.contact.mode == "penalty":  # outside the terms: see docs/scenarios.md
            r -= self.cfg.control_dt * self.contact.penalty * self.contacts[index]
        return r

    def lumped_disturbance(self, d=None) -> np.ndarray:
        """True ``(sigma_v, sigma_omega)`` of (5)-(6) at the current time, ``(B, N, 2)``
        (``d``: the disturbance at the current time, if already evaluated)."""
        return lumped_disturbance(self.s, self.disturbance(self.t) if d is None else d, self._k.rob)
