"""The paper's 20 s closed-loop run (Section 4: 4 robots, FFTESO, paper gains, no torque limits)
with fftenv's fixed-step simulator at 1 kHz vs the same closed loop integrated as one ODE by
``scipy.integrate.solve_ivp`` (RK45, rtol 1e-3, atol 1e-6, as the paper's ode45).

* fftenv: ``FormationSim`` (control_dt = physics_dt = 1 ms, RK4 plant + leader (27)) driven by
  ``baselines.PaperController.act_batch`` (observers (7), (15) and the tracking differentiators
  advanced by forward Euler, the laws (24)-(35)), zero-order hold: the sampled-data loop a
  robot would run. With numba installed the simulator (integrator, step checks, observation)
  and the controller (``backend="auto"``) run their compiled paths.
* solve_ivp: one right-hand side holding the plant (1)-(2), the leader (27), both ESO channels,
  the three tracking differentiators and the laws, built from the same pure functions
  (``baselines.observers.eso_rhs``, ``baselines.differentiator.td_rhs``, ``baselines.laws``,
  ``fftenv.dynamics.unicycle_rhs``, ``fftenv.leader.path_update_rate``); ``theta_id`` is unwrapped
  against the theta differentiator's own state.

Printed: wall times and their ratio; the final-state difference between the two runs; and the
error of each against a tight reference (solve_ivp DOP853, rtol 1e-8, atol 1e-9) when
``--reference`` is given (slow). ``--reference`` also separates the fixed-step loop's two error
sources: its distance to the continuous loop at control_dt = 2 ms ... 1/32 ms (the sampled-data
controller's discretization: forward-Euler observers and differentiators, held torques; the
first control_dt at which it is within RK45's error, and that run's wall time, give the speed at
equal accuracy) and its plant/leader integration error at 1 ms control (physics_dt 1 ms vs 0.1 ms).
Target: fftenv at least 20x faster at equal or better accuracy.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from _common import line, machine, quick

T_END = 20.0


def paper_config(dt=1e-3, physics_dt=None, t_end=T_END):
    from fftenv.config import make_config

    return make_config("paper", control_dt=dt, physics_dt=dt if physics_dt is None else physics_dt, tau_max=None,
                       max_cycles=int(round(max(t_end, T_END) / dt)) + 10)


def run_fftenv(t_end=T_END, dt=1e-3, B=1, physics_dt=None):
    """Returns the final plant state ``(N, 5)`` and leader ``(2,)`` of the fixed-step loop."""
    from baselines.controller import PaperController
    from fftenv.simulator import FormationSim

    cfg = paper_config(dt, physics_dt, t_end)
    sim = FormationSim(cfg, B)
    sim.reset(np.random.default_rng(0))
    ctrl = PaperController("fftESO", gains="paper", config=cfg)
    ctrl.reset()
    for _ in range(int(round(t_end / dt))):
        sim.step(ctrl.act_batch(sim.observe()))
    return sim.s[0].copy(), sim.lead[0].copy()


class ClosedLoop:
    """The continuous closed loop of Section 4 as ``y' = f(t, y)`` for ``solve_ivp``.

    ``y`` = plant ``(N, 5)``, leader ``(2,)``, ESO ``(6, N)`` [theta-hat, omega-hat, sigma_w-hat,
    q-hat, v-hat, sigma_v-hat], differentiators ``(6, N)`` [z1, z2 of v_id, theta_id, omega_id]."""

    def __init__(self, cfg, observer="fftESO"):
        from baselines.controller import make_gains
        from fftenv.dynamics import RobotParams
        from fftenv.observations import neighbour_table

        self.cfg, self.N = cfg, cfg.n_robots
        self.g = make_gains("paper")
        self.obs = observer
        self.p = cfg.robot.arrays(self.N)
        nominal = RobotParams().arrays(self.N)
        self.a1, self.a2 = nominal["a1"], nominal["a2"]
        A = np.asarray(cfg.graph.adjacency)
        self.slots, mask = neighbour_table(A, max(1, cfg.graph.max_in_degree))
        self.w = A[np.arange(self.N)[:, None], self.slots] * mask
        self.pin = np.asarray(cfg.graph.pinning, float)
        self.s_i = np.asarray(cfg.graph.s, float)
        self.H = np.asarray(cfg.graph.H)
        dist = cfg.disturbance.sample(np.random.default_rng(0), self.N)
        from fftenv.disturbances import SinusoidCoeffs

        self.dist = SinusoidCoeffs(*(x[None] for x in (dist.c, dist.A, dist.w, dist.phi)))
        self.n_calls = 0

    def unpack(self, y):
        N = self.N
        s = y[:5 * N].reshape(1, N, 5)
        lead = y[5 * N:5 * N + 2].reshape(1, 2)
        eso = y[5 * N + 2:11 * N + 2].reshape(6, 1, N)
        td = y[11 * N + 2:].reshape(6, 1, N)
        return s, lead, eso, td

    def laws(self, s, lead, eso, td):
        from baselines.laws import (guidance, neighbour_velocity_sum, omega_id_law, tau_omega_law, tau_v_law)
        from baselines.observers import eso_rhs, q_lever, q_output
        from fftenv.formation import formation_error
        from fftenv.numerics import wrap_angle

        cfg, og, cg = self.cfg, self.g.observer, self.g.control
        x, y, th = s[..., 0], s[..., 1], s[..., 2]
        phi = lead[:, 0]
        p_r, T = cfg.path.point(phi), cfg.path.tangent(phi)
        e_p = formation_error(s[..., :2], cfg.formation, p_r, self.H, self.pin)
        th_h, om_h, sw_h, q_h, v_h, sv_h = eso
        zero = 0.0
        d_th, d_om, d_sw, g1t, g2t, _ = eso_rhs(th_h, om_h, sw_h, th, zero, zero, og.b1, og.b2, og.b3, self.obs, og.alpha)
        d_q, d_v, d_sv, g1q, g2q, _ = eso_rhs(q_h, v_h, sv_h, q_output(x, y, th), zero, om_h * q_lever(x, y, th),
                                              og.gamma1, og.gamma2, og.gamma3, self.obs, og.alpha)
        nbr = neighbour_velocity_sum(v_h[:, self.slots] * (self.w > 0), th_h[:, self.slots], self.w)
        leader_ff = np.broadcast_to(cfg.leader.v_s * T[:, None, :], e_p.shape)
        vt = guidance(e_p, nbr, leader_ff, self.pin, self.s_i, cg.k_p, cg.beta_p)  # (24)
        v_id = np.hypot(vt[..., 0], vt[..., 1])  # (26)
        z1v, z2v, z1t, z2t, z1w, z2w = td
        th_id = z1t + wrap_angle(np.arctan2(vt[..., 1], vt[..., 0]) - z1t)  # (25), unwrapped
        th_id = np.where(v_id < self.g.v_eps, z1t, th_id)
        e_v = v_h - v_id
        tau_v = tau_v_law(e_v, g2q, sv_h, z2v, self.a1, og.gamma2, cg.k_v, cg.beta_v)  # (30)
        e_th = th_h - th_id
        om_id = omega_id_law(e_th, g1t, z2t, og.b1, cg.k_theta, cg.beta_theta)  # (33)
        tau_w = tau_omega_law(om_h - om_id, e_th, g2t, sw_h, z2w, self.a2, og.b2, cg.k_omega, cg.beta_omega)  # (35)
        return (v_id, th_id, om_id, tau_v, tau_w, e_p, T,
                (d_th, d_om, d_sw, d_q, d_v, d_sv))

    def initial(self, s0, lead0):
        from baselines.observers import q_output

        N = self.N
        eso = np.zeros((6, 1, N))
        eso[0] = s0[..., 2]
        eso[3] = q_output(s0[..., 0], s0[..., 1], s0[..., 2])
        td = np.zeros((6, 1, N))
        td[2] = s0[..., 2]  # theta_id's branch nearest theta(0)
        v_id, th_id, _, _, _, _, _, _ = self.laws(s0, lead0, eso, td)
        td[0], td[2] = v_id, th_id
        _, _, om_id, _, _, _, _, _ = self.laws(s0, lead0, eso, td)
        td[4] = om_id
        return np.concatenate((s0.ravel(), lead0.ravel(), eso.ravel(), td.ravel()))

    def __call__(self, t, y):
        from baselines.differentiator import td_rhs
        from fftenv.disturbances import evaluate
        from fftenv.dynamics import unicycle_rhs
        from fftenv.leader import path_update_rate

        self.n_calls += 1
        s, lead, eso, td = self.unpack(y)
        v_id, th_id, om_id, tau_v, tau_w, e_p, T, rates = self.laws(s, lead, eso, td)
        tau = np.stack((tau_v, tau_w), axis=-1)
        ds = unicycle_rhs(s, tau, evaluate(self.dist, np.array([t])), self.p)
        dl = np.array([self.cfg.leader.v_s - lead[0, 1],
                       path_update_rate(lead[:, 1], T, e_p, self.pin, self.cfg.leader)[0]])
        d_th, d_om, d_sw, d_q, d_v, d_sv = rates
        deso = np.stack((d_th, d_om + self.a2 * tau_w, d_sw, d_q, d_v + self.a1 * tau_v, d_sv))
        p = self.g.td
        dtd = np.stack((*td_rhs(td[0], td[1], v_id, p), *td_rhs(td[2], td[3], th_id, p), *td_rhs(td[4], td[5], om_id, p)))
        return np.concatenate((ds.ravel(), dl, deso.ravel(), dtd.ravel()))


def run_ivp(t_end=T_END, method="RK45", rtol=1e-3, atol=1e-6):
    from scipy.integrate import solve_ivp

    from fftenv.simulator import FormationSim

    cfg = paper_config()
    sim = FormationSim(cfg, 1)
    sim.reset(np.random.default_rng(0))
    f = ClosedLoop(cfg)
    y0 = f.initial(sim.s.copy(), sim.lead.copy())
    sol = solve_ivp(f, (0.0, t_end), y0, method=method, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    s, lead, _, _ = f.unpack(sol.y[:, -1])
    return s[0].copy(), lead[0].copy(), f.n_calls


def _err(a, b):
    (s1, l1), (s2, l2) = a, b
    return float(np.max(np.abs(s1[:, :3] - s2[:, :3]))), float(np.max(np.abs(s1[:, 3:] - s2[:, 3:]))), float(abs(l1[0] - l2[0]))


def main(reference=False, t_end=None):
    t_end = (2.0 if quick() else T_END) if t_end is None else t_end
    print(f"# bench_reproduce on {machine()}; horizon {t_end} s")
    run_fftenv(0.01)  # warm-up (numba compilation, imports)
    t0 = time.perf_counter()
    ours = run_fftenv(t_end)
    t_ours = time.perf_counter() - t0
    t0 = time.perf_counter()
    s_ivp, l_ivp, n_f = run_ivp(t_end)
    t_ivp = time.perf_counter() - t0
    ivp = (s_ivp, l_ivp)
    out = [line(f"paper closed loop {t_end:g} s, wall time", f"fftenv 1 kHz fixed-step {t_ours:.2f} s",
                f"solve_ivp RK45 rtol 1e-3 {t_ivp:.2f} s ({n_f} RHS calls)", t_ivp / t_ours, "20x", t_ivp / t_ours >= 20)]
    dp, dv, dphi = _err(ours, ivp)
    print(f"final-state difference fftenv vs RK45: position/heading {dp:.2e}, velocities {dv:.2e}, phi {dphi:.2e}")
    if reference:
        t0 = time.perf_counter()
        s_ref, l_ref, n_ref = run_ivp(t_end, method="DOP853", rtol=1e-8, atol=1e-9)
        ref = (s_ref, l_ref)
        e_ours, e_ivp = _err(ours, ref), _err(ivp, ref)
        print(f"reference DOP853 rtol 1e-8 ({time.perf_counter() - t0:.1f} s, {n_ref} RHS calls): "
              f"error fftenv {e_ours[0]:.2e} m/rad, {e_ours[1]:.2e} vel; RK45 {e_ivp[0]:.2e} m/rad, {e_ivp[1]:.2e} vel")
        out.append(line("final-state error vs reference (pos/heading)", f"fftenv {e_ours[0]:.2e}", f"RK45 {e_ivp[0]:.2e}",
                        e_ivp[0] / max(e_ours[0], 1e-300), "<= RK45's error", e_ours[0] <= e_ivp[0]))
        # the fixed-step loop's error sources: sampling (control_dt) and integration (physics_dt)
        dts = 2e-3 / 2.0 ** np.arange(7)  # 2 ms ... 0.03125 ms
        errs, equal = [], None
        for dt in dts:
            t0 = time.perf_counter()
            e = _err(run_fftenv(t_end, dt), ref)[0]
            wall = time.perf_counter() - t0
            errs.append(e)
            print(f"sampling: control_dt = physics_dt = {dt * 1e3:g} ms: error vs reference {e:.2e} m/rad ({wall:.2f} s)")
            if equal is None and e <= e_ivp[0]:
                equal = (dt, e, wall)
        order = np.log2(errs[0] / errs[-1]) / np.log2(dts[0] / dts[-1])
        print(f"sampling: observed order in control_dt {order:.2f}")
        if equal is not None:
            out.append(line("equal accuracy vs reference (pos/heading)", f"fftenv at control_dt {equal[0] * 1e3:g} ms "
                            f"{equal[2]:.2f} s ({equal[1]:.2e})", f"RK45 {t_ivp:.2f} s ({e_ivp[0]:.2e})", t_ivp / equal[2]))
        else:
            print(f"equal accuracy vs reference: not reached down to control_dt {dts[-1] * 1e3:g} ms")
        e_int = _err(ours, run_fftenv(t_end, 1e-3, physics_dt=1e-4))[0]
        print(f"integration: control_dt 1 ms, physics_dt 1 ms vs 0.1 ms: {e_int:.2e} m/rad")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reference", action="store_true", help="also integrate a tight DOP853 reference (slow)")
    ap.add_argument("--t-end", type=float, default=None)
    a = ap.parse_args()
    main(reference=a.reference, t_end=a.t_end)
