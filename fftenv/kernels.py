"""The control-step integrator: ``n_sub`` RK4 substeps of the plant (1)-(2) and the leader (27)
for B formations, in two backends that give the same numbers (to about 1e-14).

* ``numpy``: pure NumPy, any :class:`~fftenv.paths.Path`; one array op works on all B x N robots.
* ``numba``: one compiled loop over formations (numba, a core dependency); used for the
  built-in paths when numba is importable. It removes NumPy's per-call overhead, which dominates
  at small B (the paper's single formation), and most transcendental calls: within a control
  step ``cos/sin`` of the headings, of the path angle and of the disturbance sinusoids are
  advanced by exact angle-addition rotations (``cos/sin`` of the small increment from a Taylor
  polynomial accurate to 1e-20), not recomputed.

Both backends use one decomposition, exact for the coupled RK4: within a control step the
robots do not depend on the leader (torques are held), so every robot is integrated on its own
and the leader's RK4 then uses the robots' stage states, which enter (27) only through the
weighted sum ``P = sum_j cw_j p_j`` with ``cw = a_0^T H`` (see :func:`leader_coupling`).
Cost per robot and control step is O(n_sub); the leader adds O(n_sub) per formation, so a
control step is linear in N and independent of the graph's edges.
"""

from __future__ import annotations

import numpy as np

from .disturbances import evaluate
from .numerics import compiled_loader, sig
from .paths import CirclePath, FigureEightPath, LinePath, PaperPath, SinePath

__all__ = ["path_spec", "leader_coupling", "numba_available", "step_numpy", "step_numba", "step_checks_numba",
           "BACKENDS"]

BACKENDS = ("auto", "numpy", "numba")

# path codes of the compiled kernel; params (8,)
_LINE, _PAPER, _CIRCLE, _EIGHT, _SINE = 0, 1, 2, 3, 4


def path_spec(path):
    """``(code, k, params)`` of a built-in path for the compiled kernel, or ``None``.

    Every built-in path is a function of ``phi`` and of ``cos, sin`` of the angle ``k phi``."""
    t = type(path)
    if t is PaperPath:
        return _PAPER, path.k, np.array([path.radius, 0, 0, 0, 0, 0, 0, 0], float)
    if t is CirclePath:
        return _CIRCLE, path.k, np.array([path.radius, path.center[0], path.center[1], 0, 0, 0, 0, 0], float)
    if t is FigureEightPath:
        return _EIGHT, path.k, np.array([path.a, path.center[0], path.center[1], 0, 0, 0, 0, 0], float)
    if t is SinePath:
        return _SINE, path.k, np.array([path.speed, path.amplitude, path.start[0], path.start[1], 0, 0, 0, 0], float)
    if t is LinePath:
        return _LINE, 0.0, np.array([*path.start, *path.direction, 0, 0, 0, 0], float)
    return None


def leader_coupling(H: np.ndarray, pinning: np.ndarray, p_d: np.ndarray):
    """``(cw (N,), cq (2,), pp)`` with ``sum_i a_i0 (dp_r/dphi)^T e_i^p = T . (sum_j cw_j p_j - cq) - pp T . p_r``.

    From (22), ``e = H (p - p_d) - a_0 p_r``: ``cw = a_0^T H``, ``cq = cw^T p_d``, ``pp = a_0^T a_0``."""
    cw = np.asarray(pinning, float) @ np.asarray(H, float)
    return cw, cw @ p_d, float(np.dot(pinning, pinning))


# --------------------------------------------------------------------------- NumPy backend
def step_numpy(k, s, lead, t0, u, dist, path):
    """One control step. ``k``: the :class:`KernelConsts` of the sim; ``s (B, N, 5)``,
    ``lead (B, 2)``, ``t0 (B,)``, ``u (B, N, 2)`` scaled actions; ``dist``: the sim's
    :class:`~fftenv.disturbances.SinusoidCoeffs`. Returns ``(s_new, lead_new, tau)``; the caller
    checks finiteness."""
    h, n = k.h, k.n_sub
    times = t0[None, :] + (0.5 * h) * np.arange(2 * n + 1)[:, None]  # (2n+1, B)
    D = evaluate(dist, times)  # (2n+1, B, N, 2)
    inv = k.inv_mI  # (N, 2): 1/m, 1/I
    velocity = k.velocity
    if not velocity:
        F = k.g * u  # (B, N, 2): r/(2m) tau_v, r/(2IR) tau_omega
        A = F + inv * D if not k.damped else None  # constant part of (2), per half-step
    y = s.copy()
    B, N = s.shape[:2]
    kk = [np.empty_like(s) for _ in range(4)]
    yt = np.empty_like(s)
    P = np.empty((n, 4, B, 2))
    tau_sum = np.zeros((B, N, 2)) if velocity else None
    cw = k.cw
    hh = (0.5 * h, 0.5 * h, h)

    def rhs(z, j, out):
        c, sn = np.cos(z[..., 2]), np.sin(z[..., 2])
        np.multiply(z[..., 3], c, out=out[..., 0])  # (1)
        np.multiply(z[..., 3], sn, out=out[..., 1])
        out[..., 2] = z[..., 4]
        vel = z[..., 3:5]
        if velocity:  # inner loop on the true velocities, saturated
            tau = np.clip(k.k_inner * (u - vel) / k.a12, -k.tau_lim, k.tau_lim)
            Fz = k.g * tau
            out[..., 3:5] = Fz + inv * (D[j] - k.damp * vel)  # (2)
            return tau
        if k.damped:
            out[..., 3:5] = F + inv * (D[j] - k.damp * vel)
        else:
            out[..., 3:5] = A[j]
        return None

    for i in range(n):
        j = 2 * i
        P[i, 0] = np.matmul(cw, y[..., :2])
        tau = rhs(y, j, kk[0])
        if velocity:
            tau_sum += tau
        for st in range(3):
            np.multiply(kk[st], hh[st], out=yt)
            yt += y
            P[i, st + 1] = np.matmul(cw, yt[..., :2])
            rhs(yt, j + (1 if st < 2 else 2), kk[st + 1])
        y = y + (h / 6.0) * (kk[0] + 2.0 * kk[1] + 2.0 * kk[2] + kk[3])

    lead_new = _leader_numpy(k, lead, P, path)
    tau = u.copy() if not velocity else tau_sum / n
    return y, lead_new, tau


def _leader_numpy(k, lead, P, path):
    h, n, v_s = k.h, k.n_sub, k.v_s
    phi, om = lead[:, 0].copy(), lead[:, 1].copy()
    if not k.adaptive:  # phi-dot = v_s, omega_s-dot = 0
        for _ in range(n):
            phi = phi + (h / 6.0) * (v_s + 2.0 * v_s + 2.0 * v_s + v_s)
        return np.stack((phi, om), axis=-1)
    cq, pp, rho1, rho2, beta = k.cq, k.pp, k.rho1, k.rho2, k.beta_s

    def f(ph, w, Pst):
        T, pr = path.tangent(ph), path.point(ph)
        coup = (T[:, 0] * (Pst[:, 0] - cq[0]) + T[:, 1] * (Pst[:, 1] - cq[1])) - pp * (T[:, 0] * pr[:, 0] + T[:, 1] * pr[:, 1])
        return v_s - w, -rho1 * (sig(w, beta) + rho2 * coup)  # phi-dot, (27)

    for i in range(n):
        a1, b1 = f(phi, om, P[i, 0])
        a2, b2 = f(phi + 0.5 * h * a1, om + 0.5 * h * b1, P[i, 1])
        a3, b3 = f(phi + 0.5 * h * a2, om + 0.5 * h * b2, P[i, 2])
        a4, b4 = f(phi + h * a3, om + h * b3, P[i, 3])
        phi = phi + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        om = om + (h / 6.0) * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
    return np.stack((phi, om), axis=-1)


# --------------------------------------------------------------------------- numba backend


_load_numba = compiled_loader("fftenv._numba_kernel")  # the module, or False without numba
_load_checks = compiled_loader("fftenv._numba_checks")


def step_checks_numba():
    """The compiled step checks :func:`fftenv._numba_checks.step_checks` (numba backend only)."""
    return _load_checks().step_checks


def numba_available() -> bool:
    """Whether the compiled backend can be used (numba importable, not disabled by
    ``FFTENV_DISABLE_NUMBA=1``)."""
    return _load_numba() is not False



#: formations per call from which the compiled backend takes its vectorized kernel (measured per
#: control step: B = 1: 7 us general, 16 us vectorized; B = 4: 22 / 24 us; B = 8: 41 / 35 us)
SOA_MIN_BATCH = 8


def numba_threads() -> int:
    """numba's current thread count (``numba.set_num_threads``; 1 without numba)."""
    if _load_numba() is False:
        return 1
    import numba

    return numba.get_num_threads()


def step_numba(k, s, lead, t0, u, dist, rot, parallel=False):
    """As :func:`step_numpy`, compiled (built-in paths only); ``rot (2, B, N, 2, K)``: ``cos, sin``
    of ``w h / 2`` for every disturbance sinusoid."""
    mod = _load_numba()
    c = np.ascontiguousarray
    s, lead, t0, u = c(s, dtype=float), c(lead, dtype=float), c(t0, dtype=float), c(u, dtype=float)
    s_out = np.empty_like(s)
    lead_out = np.empty_like(lead)
    tau = np.empty(u.shape)
    args = (s, lead, t0, u, c(dist.c, dtype=float), c(dist.A, dtype=float), c(dist.w, dtype=float),
            c(dist.phi, dtype=float), rot, k.rob, k.fpar, k.ipar, s_out, lead_out, tau)
    # the vectorized fast path (torque mode, no damping, at most one sinusoid per channel, from
    # SOA_MIN_BATCH formations: below, its per-call setup costs more than it saves), else the general
    # kernel; either on numba's threads if asked (the same numbers)
    if k.velocity or k.damped or dist.A.shape[-1] > 1 or s.shape[0] < SOA_MIN_BATCH:
        (mod.control_step_parallel if parallel else mod.control_step)(*args)
    else:
        (mod.control_step_soa_parallel if parallel else mod.control_step_soa)(*args)
    return s_out, lead_out, tau


def outputs_numba(s, p_r, T, om_s, tau, term, nbr, W, deg, pin, p_d, template, v_s, tau_ref, full, e, obs, terms,
                  parallel=False):
    """The compiled ``FormationSim.outputs`` (writes into ``e, obs, terms``); on numba's threads if
    ``parallel`` (the same numbers)."""
    c = np.ascontiguousarray
    mod = _load_numba()
    fn = mod.outputs_parallel if parallel else mod.outputs
    fn(c(s, dtype=float), c(p_r, dtype=float), c(T, dtype=float), c(om_s, dtype=float), c(tau, dtype=float),
       c(term, dtype=np.bool_), c(nbr, dtype=np.int64), c(W, dtype=float), c(deg, dtype=float), c(pin, dtype=float),
       c(p_d, dtype=float), c(template, dtype=float), float(v_s), c(tau_ref, dtype=float), bool(full), e, obs, terms)


class KernelConsts:
    """Per-config constants of the integrator, computed once."""

    def __init__(self, cfg, p, H, pin, p_d, batch_size=1):
        self.h = float(cfg.physics_dt)
        self.n_sub = int(cfg.n_substeps)
        self.velocity = cfg.action_mode == "velocity"
        self.k_inner = float(cfg.inner_loop_gain)
        self.tau_lim = np.asarray(cfg.tau_max if cfg.tau_max is not None else (np.inf, np.inf), float)
        B = int(batch_size)
        self.g = np.empty((B, cfg.n_robots, 2))  # per formation (domain randomization), see set_robot
        self.inv_mI = np.empty((B, cfg.n_robots, 2))
        self.damp = np.empty((B, cfg.n_robots, 2))
        self.a12 = self.g  # the velocity loop divides by the same a1, a2 of (5)-(6)
        self.damped = bool(np.any(np.asarray(p["c_v"]) != 0) or np.any(np.asarray(p["c_omega"]) != 0))
        lp = cfg.leader
        self.adaptive = lp.mode == "adaptive"
        self.v_s, self.rho1, self.rho2, self.beta_s = float(lp.v_s), float(lp.rho1), float(lp.rho2), float(lp.beta_s)
        cw, cq, pp = leader_coupling(H, pin, p_d)
        self.cw, self.cq, self.pp = np.ascontiguousarray(cw), np.ascontiguousarray(cq), pp
        # packed for the compiled kernel (see fftenv._numba_kernel)
        self.rob = np.empty((B, cfg.n_robots, 7))
        self.rob[..., 6] = self.cw
        self.set_robot(p)
        spec = path_spec(cfg.path)
        code, pk, prm = spec if spec is not None else (-1, 0.0, np.zeros(8))
        self.fpar = np.array([self.k_inner, *self.tau_lim, self.h, self.v_s, self.rho1, self.rho2, self.beta_s,
                              *self.cq, self.pp, pk, *prm], dtype=float)
        self.ipar = np.array([self.n_sub, self.velocity, self.adaptive, code, self.damped], dtype=np.int64)

    def set_robot(self, p, index=slice(None)):
        """Write the per-robot parameters ``p`` (arrays ``(N,)`` or ``(len(index), N)``, keys of
        :meth:`RobotParams.arrays`) into the formations ``index``."""
        self.g[index] = np.stack((p["a1"], p["a2"]), axis=-1)
        self.inv_mI[index] = np.stack((1.0 / p["m"], 1.0 / p["I"]), axis=-1)
        self.damp[index] = np.stack((p["c_v"], p["c_omega"]), axis=-1)
        self.rob[index, :, 0:2] = self.g[index]
        self.rob[index, :, 2:4] = self.inv_mI[index]
        self.rob[index, :, 4:6] = self.damp[index]
