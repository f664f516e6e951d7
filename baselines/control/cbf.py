"""A control-barrier-function safety filter for the controller's torques: obstacle and robot
avoidance on a look-ahead point of the unicycle.

The unicycle's position has relative degree 2 to the torques, and its heading makes the map from
torques to the position's acceleration singular. The point ``p_l = p + l e`` a distance ``l`` ahead
of the axle (``e = (cos theta, sin theta)``, ``n = (-sin theta, cos theta)``) has

    p_l'  = v e + l omega n
    p_l'' = e (a1 tau_v + sigma_v - l omega^2) + n (v omega + l (a2 tau_omega + sigma_omega))

with (5)-(6)'s ``v' = a1 tau_v + sigma_v``, ``omega' = a2 tau_omega + sigma_omega``: an invertible
(for ``l > 0``) affine map of the torques. Per nearby object (a disc of radius ``r`` at ``o``) the
barrier is ``h = |p_l - o|^2 - rho^2`` with ``rho = r + R_b + l + margin``: ``h >= 0`` keeps the
footprint (radius ``R_b`` around ``p``) ``margin`` clear, since ``|p - o| >= |p_l - o| - l``.
The exponential CBF condition ``h'' + 2 lam h' + lam^2 h >= 0`` (a double pole at ``-lam``) is one
linear inequality on the torques. The filter returns the normalized torque closest to the
controller's (least squares in ``[-1, 1]^2``) that satisfies every object's inequality and the
torque limits: a QP in two variables, solved exactly (:func:`qp2`). Where the limits make the
inequalities infeasible it returns the torque within the limits that violates them least.

What the robot knows, as the controller does: its measured pose, the ESO's ``v-hat, omega-hat,
sigma_v-hat, sigma_omega-hat`` and the nominal ``a1, a2``; the objects from the env's nearest-object
observation (``obstacles=``, ``object_slots``). Other robots are treated as static discs: each of a
pair filters, the usual decentralized split of the avoidance.
"""

from __future__ import annotations

import math

import numpy as np

from fftenv.numerics import jit

__all__ = ["CBF_PARAMS", "qp2", "cbf_constraints", "cbf_filter", "CBFController"]

#: look-ahead l [m], the barrier's pole lam [1/s], the clearance margin [m]: tuned on obstacle-corridor-v1's
#: training seeds (a grid of 104 sets on seeds 0-63, the best 5 on seeds 64-319; docs/benchmark.md)
CBF_PARAMS = {"lookahead": 0.2, "lam": 8.0, "margin": 0.05}
_TOL = 1e-9


@jit(inline=True)
def _worst(A, b, n, x0, x1):
    """The largest violation ``max(b_k - A_k x)`` over the first ``n`` rows (<= 0: feasible)."""
    w = -np.inf
    for k in range(n):
        w = max(w, b[k] - (A[k, 0] * x0 + A[k, 1] * x1))
    return w


@jit
def _qp2_feasible(u0, A, b, n, n_hard, relax, out):
    """``argmin |u - u0|^2`` s.t. ``A_k u >= b_k`` (hard rows ``k < n_hard``) and ``A_k u >= b_k -
    relax`` (the others), by the candidates of :func:`qp2`; False (``out`` untouched) if none is
    feasible."""
    best_cost = np.inf
    for c in range(-1, n + n * n):
        if c < 0:
            x0, x1 = u0[0], u0[1]
        elif c < n:
            a0, a1 = A[c, 0], A[c, 1]
            aa = a0 * a0 + a1 * a1
            if aa < 1e-300:
                continue
            bc = b[c] - (relax if c >= n_hard else 0.0)
            t = (bc - (a0 * u0[0] + a1 * u0[1])) / aa
            x0, x1 = u0[0] + t * a0, u0[1] + t * a1
        else:
            i, j = (c - n) // n, (c - n) % n
            if j <= i:
                continue
            det = A[i, 0] * A[j, 1] - A[i, 1] * A[j, 0]
            if abs(det) < 1e-12 * (abs(A[i, 0]) + abs(A[i, 1])) * (abs(A[j, 0]) + abs(A[j, 1])) + 1e-300:
                continue
            bi = b[i] - (relax if i >= n_hard else 0.0)
            bj = b[j] - (relax if j >= n_hard else 0.0)
            x0 = (bi * A[j, 1] - A[i, 1] * bj) / det
            x1 = (A[i, 0] * bj - bi * A[j, 0]) / det
        if _worst(A, b, n_hard, x0, x1) > _TOL:
            continue
        if n > n_hard and _worst(A[n_hard:], b[n_hard:], n - n_hard, x0, x1) > relax + _TOL:
            continue
        cost = (x0 - u0[0]) ** 2 + (x1 - u0[1]) ** 2
        if cost < best_cost:
            out[0], out[1], best_cost = x0, x1, cost
    return best_cost < np.inf


@jit
def qp2(u0, A, b, n, n_hard, out):
    """``argmin |u - u0|^2`` s.t. ``A_k u >= b_k`` (k < n) in two variables, exactly: the optimum of
    a strictly convex QP in the plane is ``u0``, the projection of ``u0`` on one constraint line, or
    the crossing of two lines; of these candidates the feasible one nearest ``u0`` is it. Rows
    ``k < n_hard`` are hard (the torque limits: a box around 0, never empty). If the other rows
    cannot all hold, they are relaxed by the least common amount that makes them feasible (found
    by bisection to 1e-9 of its bound), and the nearest point of that set is returned. Writes
    ``out (2,)``; returns the relaxation (0 when feasible)."""
    if _qp2_feasible(u0, A, b, n, n_hard, 0.0, out):
        return 0.0
    x0 = min(1.0, max(-1.0, u0[0]))
    x1 = min(1.0, max(-1.0, u0[1]))
    lo, hi = 0.0, max(0.0, _worst(A[n_hard:], b[n_hard:], n - n_hard, x0, x1)) + _TOL
    for _ in range(60):
        if hi - lo <= 1e-9 * max(1.0, hi):
            break
        mid = 0.5 * (lo + hi)
        if _qp2_feasible(u0, A, b, n, n_hard, mid, out):
            hi = mid
        else:
            lo = mid
    if not _qp2_feasible(u0, A, b, n, n_hard, hi, out):
        out[0], out[1] = x0, x1
    return hi


@jit(inline=True)
def cbf_constraints(x, y, th, v, om, s_v, s_om, a1, a2, tmax_v, tmax_om, objs, R_b, l, lam, margin, A, b):
    """The torque limits and one ECBF row per object of ``objs (K, 5)`` (``mask, dx, dy, clearance,
    radius``: the nearest-object slots) in the normalized torques ``u = tau / tau_max``; returns the
    number of rows written to ``A (4 + K, 2)``, ``b``."""
    A[0, 0], A[0, 1], b[0] = 1.0, 0.0, -1.0   # u_v >= -1
    A[1, 0], A[1, 1], b[1] = -1.0, 0.0, -1.0  # u_v <= 1
    A[2, 0], A[2, 1], b[2] = 0.0, 1.0, -1.0   # u_omega >= -1
    A[3, 0], A[3, 1], b[3] = 0.0, -1.0, -1.0  # u_omega <= 1
    c, s = math.cos(th), math.sin(th)
    pdx, pdy = v * c - l * om * s, v * s + l * om * c                    # p_l'
    fe, fn = s_v - l * om * om, v * om + l * s_om                         # p_l'' without the torques
    n = 4
    for k in range(objs.shape[0]):
        if objs[k, 0] == 0.0:
            continue
        qx, qy = l * c - objs[k, 1], l * s - objs[k, 2]                   # p_l - o
        rho = objs[k, 4] + R_b + l + margin
        h = qx * qx + qy * qy - rho * rho
        hd = 2.0 * (qx * pdx + qy * pdy)
        qe, qn = qx * c + qy * s, -qx * s + qy * c                        # q . e, q . n
        # h'' = 2 |p_l'|^2 + 2 q . p_l''; h'' + 2 lam h' + lam^2 h >= 0, linear in u
        A[n, 0] = 2.0 * qe * a1 * tmax_v
        A[n, 1] = 2.0 * qn * l * a2 * tmax_om
        b[n] = -(2.0 * (pdx * pdx + pdy * pdy) + 2.0 * (qe * fe + qn * fn) + 2.0 * lam * hd + lam * lam * h)
        n += 1
    return n


@jit
def cbf_filter(u0, pose, vel, sigma, a1, a2, tau_max, objs, R_b, l, lam, margin, out, viol):
    """Filter the normalized torques ``u0 (B, N, 2)``: ``pose (B, N, 3)`` measured ``x, y, theta``,
    ``vel``/``sigma (B, N, 2)`` the ESO's ``(v-hat, omega-hat)`` and ``(sigma_v-hat,
    sigma_omega-hat)``, ``a1, a2, R_b (N,)``, ``tau_max (2,)``, ``objs (B, N, K, 5)``. Writes
    ``out (B, N, 2)`` and the remaining violation per robot ``viol (B, N)``."""
    B, N, K = objs.shape[0], objs.shape[1], objs.shape[2]
    A = np.empty((4 + K, 2))
    bb = np.empty(4 + K)
    for bi in range(B):
        for i in range(N):
            n = cbf_constraints(pose[bi, i, 0], pose[bi, i, 1], pose[bi, i, 2], vel[bi, i, 0], vel[bi, i, 1],
                                sigma[bi, i, 0], sigma[bi, i, 1], a1[i], a2[i], tau_max[0], tau_max[1], objs[bi, i],
                                R_b[i], l, lam, margin, A, bb)
            viol[bi, i] = qp2(u0[bi, i], A, bb, n, 4, out[bi, i])


class CBFController:
    """A batched controller (e.g. :class:`~baselines.control.controller.PaperController`) with its
    torques passed through :func:`cbf_filter`: ``act_batch(obs)`` asks the controller, reads its ESO
    estimates of that call (``estimates("last")``), the measured pose and the nearest-object slots
    of ``obs`` and returns the filtered normalized torques; the controller's observer is told the
    torque that was applied (``eso.correct``), so it does not learn the filter as a disturbance and
    fight it. ``reset`` passes through.

    ``config`` is the env's :class:`~fftenv.config.EnvConfig`: torque mode with ``tau_max``; without
    object slots (no obstacles, no contact) the filter passes the controller's torques. The footprint is ``contact.radius`` (Table 1's ``R`` without contact), the
    input gains the nominal ``a1, a2`` of (5)-(6). ``lookahead``, ``lam``, ``margin``: see
    :data:`CBF_PARAMS`."""

    def __init__(self, ctrl, config, lookahead=None, lam=None, margin=None):
        if config.action_mode != "torque" or config.tau_max is None:
            raise ValueError("CBFController: needs action_mode 'torque' with tau_max set (normalized torques)")
        self.ctrl, self.config = ctrl, config
        self.l = float(CBF_PARAMS["lookahead"] if lookahead is None else lookahead)
        self.lam = float(CBF_PARAMS["lam"] if lam is None else lam)
        self.margin = float(CBF_PARAMS["margin"] if margin is None else margin)
        for name, v in (("lookahead", self.l), ("lam", self.lam), ("margin", self.margin)):
            if not (math.isfinite(v) and (v > 0 or (name == "margin" and v >= 0))):
                raise ValueError(f"CBFController: {name} must be finite and {'>= 0' if name == 'margin' else '> 0'}, "
                                 f"got {v!r}")
        from fftenv.observations import layout

        N = config.n_robots
        p = config.robot.arrays(N)
        self.a1, self.a2 = (np.ascontiguousarray(np.broadcast_to(p[k], (N,)), dtype=float) for k in ("a1", "a2"))
        R = config.contact.radius if config.contact is not None else p["R"]
        self.R_b = np.ascontiguousarray(np.broadcast_to(R, (N,)), dtype=float)
        self.tau_max = np.asarray(config.tau_max, dtype=float)
        L = layout(config.neighbour_slots, config.obs_mode, config.object_slots)
        self._pose = (L["x"].start, L["y"].start, L["theta"].start)
        K = config.object_slots  # none (no obstacles, no contact): nothing to avoid, the controller's torques
        self._obj = slice(L["obj0_mask"].start, L[f"obj{K - 1}_radius"].stop) if K else None
        self.violation = None  # (B, N) the last call's remaining CBF violation (0: every barrier holds)

    def reset(self, seed=None, index=None) -> None:
        self.ctrl.reset(seed, index)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        u0 = np.ascontiguousarray(self.ctrl.act_batch(obs), dtype=float)
        est = self.ctrl.estimates("last") if self._obj is not None else None
        if not est:
            return u0
        obs = np.asarray(obs, dtype=float)
        B, N = obs.shape[:2]
        pose = np.ascontiguousarray(obs[..., list(self._pose)])
        vel = np.ascontiguousarray(np.stack([est["v_hat"], est["omega_hat"]], axis=-1), dtype=float)
        sigma = np.ascontiguousarray(np.stack([est["sigma_v_hat"], est["sigma_omega_hat"]], axis=-1), dtype=float)
        objs = np.ascontiguousarray(obs[..., self._obj]).reshape(B, N, self.config.object_slots, -1)
        out, viol = np.empty((B, N, 2)), np.empty((B, N))
        cbf_filter(u0, pose, vel, sigma, self.a1, self.a2, self.tau_max, objs, self.R_b, self.l, self.lam,
                   self.margin, out, viol)
        self.violation = viol
        # the ESO advanced with the controller's torque: tell it the filtered one was applied (forward Euler:
        # only the velocity estimates take the torque, v-hat' = a1 tau_v + ..., omega-hat' = a2 tau_omega + ...)
        du = (out - u0) * self.tau_max
        if np.any(du):
            ctrl, dt = self.ctrl, float(self.config.control_dt)
            ctrl.eso.correct(v_hat=dt * np.asarray(ctrl.a1) * du[..., 0], omega_hat=dt * np.asarray(ctrl.a2) * du[..., 1])
        return out

    def __getattr__(self, name):  # the controller's introspection (estimates, commands, gains, ...)
        if name == "ctrl":
            raise AttributeError(name)
        return getattr(self.ctrl, name)
