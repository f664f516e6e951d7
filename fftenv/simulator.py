"""The batched simulator: B independent formations integrated in one array program.

Pure NumPy, no PettingZoo or Gymnasium inside. Arrays carry a leading batch axis:
``s: (B, N, 5)`` robot states ``[x, y, theta, v, omega]``, ``lead: (B, 2)`` leader state
``[phi, omega_s]``, ``t: (B,)``. One control step holds the action (zero-order hold) and
integrates robots and leader together with fixed-step RK4 at ``physics_dt``.
The single env is the batch of one.
"""

from __future__ import annotations

import numpy as np

from .disturbances import SinusoidCoeffs, evaluate
from .dynamics import lumped_disturbance, unicycle_rhs
from .formation import formation_error, slot_error
from .leader import path_update_rate
from .observations import ObservationBuilder
from .rewards import TERM_NAMES

__all__ = ["FormationSim", "rk4_step"]

TERMINATION_REASONS = ("non_finite_state", "speed_limit", "left_arena")
#: a state entry beyond this magnitude counts as non-finite (a numerical blow-up)
STATE_BOUND = 1e12


def rk4_step(f, t, y, h):
    """One classical RK4 step of ``y' = f(t, y)`` for a tuple of arrays ``y``."""
    k1 = f(t, y)
    k2 = f(t + 0.5 * h, tuple(a + 0.5 * h * k for a, k in zip(y, k1)))
    k3 = f(t + 0.5 * h, tuple(a + 0.5 * h * k for a, k in zip(y, k2)))
    k4 = f(t + h, tuple(a + h * k for a, k in zip(y, k3)))
    return tuple(a + (h / 6.0) * (p + 2.0 * q + 2.0 * r + w) for a, p, q, r, w in zip(y, k1, k2, k3, k4))


class FormationSim:
    """B formations of one :class:`~fftenv.config.EnvConfig`.

    Actions are the env's normalized actions ``(B, N, 2)`` in ``[-1, 1]`` (or raw torques in
    N m when ``tau_max is None``); out-of-range values are clipped and counted.
    """

    def __init__(self, cfg, batch_size: int = 1):
        if int(batch_size) != batch_size or batch_size < 1:
            raise ValueError(f"batch_size must be an integer >= 1, got {batch_size!r}")
        self.cfg = cfg
        self.B, self.N = int(batch_size), cfg.n_robots
        self.p = cfg.robot.arrays(self.N)
        self.H = np.asarray(cfg.graph.H)
        self.pin = np.asarray(cfg.graph.pinning)
        self.p_d = cfg.formation
        self.h = cfg.physics_dt
        self.n_sub = cfg.n_substeps
        self.adaptive = cfg.leader.mode == "adaptive"
        self.obs_builder = ObservationBuilder(cfg)
        self.w = cfg.reward_weights.vector()
        self.tau_ref = np.asarray(cfg.tau_ref)
        self.tau_max = None if cfg.tau_max is None else np.asarray(cfg.tau_max)
        B, N = self.B, self.N
        self.s = np.zeros((B, N, 5))
        self.lead = np.zeros((B, 2))
        self.t = np.zeros(B)
        self.steps = np.zeros(B, dtype=np.int64)
        self.n_clipped = np.zeros((B, N), dtype=np.int64)
        self.tau = np.zeros((B, N, 2))  # torques applied over the last control step (mean in velocity mode)
        self.coeffs: SinusoidCoeffs | None = None
        self.terminated = np.zeros(B, dtype=bool)
        self.reason = np.full(B, "", dtype=object)

    # ------------------------------------------------------------------ reset
    def reset(self, rng: np.random.Generator, index=None) -> None:
        """Reset all formations, or those in ``index`` (ints or a boolean mask), drawing from ``rng``."""
        idx = np.arange(self.B) if index is None else np.atleast_1d(np.arange(self.B)[index])
        cfg = self.cfg
        for b in idx:  # loop over formations being reset only; draws stay in a fixed order per formation
            pose = np.array(cfg.init_pose, dtype=float)
            sp, sh = cfg.init_pose_noise
            if sp > 0 or sh > 0:
                pose[:, :2] += sp * rng.standard_normal((self.N, 2))
                pose[:, 2] += sh * rng.standard_normal(self.N)
            self.s[b, :, :3] = pose
            self.s[b, :, 3:] = 0.0  # v(0) = omega(0) = 0 (not given in the paper)
            c = cfg.disturbance.sample(rng, self.N)
            if self.coeffs is None or self.coeffs.A.shape[-1] != c.A.shape[-1]:
                K = c.A.shape[-1]
                self.coeffs = SinusoidCoeffs(np.zeros((self.B, self.N, 2)), np.zeros((self.B, self.N, 2, K)),
                                             np.zeros((self.B, self.N, 2, K)), np.zeros((self.B, self.N, 2, K)))
            self.coeffs.c[b], self.coeffs.A[b], self.coeffs.w[b], self.coeffs.phi[b] = c.c, c.A, c.w, c.phi
        self.lead[idx] = (cfg.init_phi, 0.0)
        self.t[idx] = 0.0
        self.steps[idx] = 0
        self.n_clipped[idx] = 0
        self.tau[idx] = 0.0
        self.terminated[idx] = False
        self.reason[idx] = ""

    # ------------------------------------------------------------------ physics
    def disturbance(self, t: np.ndarray) -> np.ndarray:
        """``(d_v, d_omega)`` at times ``t: (B,)``, ``(B, N, 2)``."""
        return evaluate(self.coeffs, t)

    def _torque(self, s, u):
        if self.cfg.action_mode == "torque":
            return u
        # velocity mode: inner loop tau = k (cmd - vel) / a, saturated at tau_max
        k = self.cfg.inner_loop_gain
        tau = np.empty_like(u)
        tau[..., 0] = k * (u[..., 0] - s[..., 3]) / self.p["a1"]
        tau[..., 1] = k * (u[..., 1] - s[..., 4]) / self.p["a2"]
        return np.clip(tau, -self.tau_max, self.tau_max)

    def _rhs(self, u):
        cfg, path, pin, H, p_d = self.cfg, self.cfg.path, self.pin, self.H, self.p_d
        v_s = cfg.leader.v_s

        def f(t, y):
            s, lead = y
            ds = unicycle_rhs(s, self._torque(s, u), self.disturbance(t), self.p)
            dl = np.empty_like(lead)
            if self.adaptive:
                phi, om = lead[:, 0], lead[:, 1]
                e_p = formation_error(s[..., :2], p_d, path.point(phi), H, pin)
                dl[:, 0] = v_s - om  # phi-dot = v_s - omega_s
                dl[:, 1] = path_update_rate(om, path.tangent(phi), e_p, pin, cfg.leader)  # (27)
            else:
                dl[:, 0] = v_s
                dl[:, 1] = 0.0
            return ds, dl

        return f

    def scale_action(self, a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Clip normalized actions to [-1, 1] (no clipping when ``tau_max is None``) and scale
        them to torques or velocity commands. Returns ``(u, clipped_mask (B, N))``."""
        if self.tau_max is None:
            return a, np.zeros(a.shape[:2], dtype=bool)
        clipped = np.any(np.abs(a) > 1.0, axis=-1)
        a = np.clip(a, -1.0, 1.0)
        scale = self.tau_max if self.cfg.action_mode == "torque" else np.asarray(self.cfg.velocity_limits)
        return a * scale, clipped

    def step(self, action: np.ndarray) -> None:
        """Advance every formation by one control step under the (held) action ``(B, N, 2)``."""
        u, clipped = self.scale_action(action)
        self.n_clipped += clipped
        f = self._rhs(u)
        y = (self.s, self.lead)
        t = self.t.copy()
        tau_sum = np.zeros_like(self.tau)
        with np.errstate(over="ignore", invalid="ignore"):  # a blow-up is reported below, not warned about
            for _ in range(self.n_sub):
                if self.cfg.action_mode == "velocity":
                    tau_sum += self._torque(y[0], u)
                y = rk4_step(f, t, y, self.h)
                t = t + self.h
        tau_new = u if self.cfg.action_mode == "torque" else tau_sum / self.n_sub
        s_new, lead_new = y
        self.steps += 1
        self.t = self.cfg.control_dt * self.steps  # exact multiples: no drift from repeated sums
        # non-finite, or so large that float32 observations or squared norms would overflow
        finite = (np.all(np.abs(s_new) <= STATE_BOUND, axis=(1, 2))
                  & np.all(np.abs(lead_new) <= STATE_BOUND, axis=1))
        # keep the last finite state of a formation that blew up, so nothing non-finite leaves
        self.s = np.where(finite[:, None, None], s_new, self.s)
        self.lead = np.where(finite[:, None], lead_new, self.lead)
        self.tau = np.where(finite[:, None, None], tau_new, self.tau)
        speed = np.max(np.abs(self.s[..., 3:]), axis=(1, 2)) > self.cfg.max_speed
        far = np.max(np.linalg.norm(self.slot_error(), axis=-1), axis=1) > self.cfg.arena_radius
        for mask, why in ((~finite, "non_finite_state"), (speed, "speed_limit"), (far, "left_arena")):
            new = mask & ~self.terminated
            self.reason[new] = why
            self.terminated |= mask

    # ------------------------------------------------------------------ outputs
    def path_point(self):
        return self.cfg.path.point(self.lead[:, 0])

    def path_tangent(self):
        return self.cfg.path.tangent(self.lead[:, 0])

    def formation_error(self) -> np.ndarray:
        """(22) ``e_i^p``, ``(B, N, 2)``."""
        return formation_error(self.s[..., :2], self.p_d, self.path_point(), self.H, self.pin)

    def slot_error(self) -> np.ndarray:
        return slot_error(self.s[..., :2], self.p_d, self.path_point())

    def measurement(self) -> np.ndarray:
        """The measured output ``(x, y, theta)`` of each robot, ``(B, N, 3)``."""
        return self.s[..., :3]

    def observe(self, e_p=None) -> np.ndarray:
        e_p = self.formation_error() if e_p is None else e_p
        return self.obs_builder(self.measurement(), self.s[..., 3:], e_p, self.path_point(),
                                self.path_tangent(), self.lead[:, 1])

    def reward_terms(self, e_p=None) -> np.ndarray:
        """Cost terms ``(B, N, len(TERM_NAMES))`` in the order of :data:`fftenv.rewards.TERM_NAMES`."""
        e_p = self.formation_error() if e_p is None else e_p
        out = np.empty((self.B, self.N, len(TERM_NAMES)))
        out[..., 0] = np.linalg.norm(e_p, axis=-1)
        out[..., 1] = np.linalg.norm(self.slot_error(), axis=-1)
        om = self.lead[:, 1]
        out[..., 2] = np.abs(om)[:, None]  # |phi-dot - v_s| = |omega_s|
        tan = self.path_tangent()
        tnorm = np.maximum(np.linalg.norm(tan, axis=-1), 1e-12)
        th, v = self.s[..., 2], self.s[..., 3]
        along = v * (np.cos(th) * tan[:, None, 0] + np.sin(th) * tan[:, None, 1]) / tnorm[:, None]
        out[..., 3] = np.abs(along - (tnorm * (self.cfg.leader.v_s - om))[:, None])
        out[..., 4] = np.sum((self.tau / self.tau_ref) ** 2, axis=-1)
        out[..., 5] = self.terminated[:, None].astype(float)
        return out

    def rewards(self, terms: np.ndarray) -> np.ndarray:
        """``-control_dt * sum_k w_k term_k`` plus ``-w_failure`` on a fault, ``(B, N)``."""
        w = self.w
        return -self.cfg.control_dt * (terms[..., :5] @ w[:5]) - w[5] * terms[..., 5]

    def lumped_disturbance(self) -> np.ndarray:
        """True ``(sigma_v, sigma_omega)`` of (5)-(6) at the current time, ``(B, N, 2)``."""
        return lumped_disturbance(self.s, self.disturbance(self.t), self.p)
