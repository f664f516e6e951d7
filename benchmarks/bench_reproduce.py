"""The paper's 20 s closed-loop run (Section 4: 4 robots, FFTESO, paper gains, no torque limits)
integrated by fftenv at fixed steps vs the same closed loop integrated as one ODE by
``scipy.integrate.solve_ivp`` (RK45, rtol 1e-3, atol 1e-6, as the paper's ode45).

* continuous (the target): ``baselines.control.continuous.simulate_continuous``, the continuous closed
  loop (plant (1)-(2), leader (27), both ESO channels, the three tracking differentiators, the
  laws (24)-(35)) as one ODE, classical RK4 at h = 0.5 ms with the controller evaluated at every
  stage (``baselines.control.continuous.integrate``, compiled by numba).
* sampled-data: ``FormationSim`` (control_dt = physics_dt = 1 ms, RK4 plant + leader (27))
  driven by ``baselines.PaperController`` (observers (7), (15) and the tracking
  differentiators advanced by forward Euler, the laws (24)-(35)), zero-order hold: the loop a
  robot would run. Its distance to the continuous loop is first order in control_dt. Timed as
  ``baselines.control.sampled.run_sampled`` (all 20 000 control steps in one compiled call) and, for
  the record, as the Python loop ``sim.step(ctrl.act_batch(sim.observe()))`` (the same numbers).
* solve_ivp: ``baselines.control.continuous.ClosedLoop``, the same right-hand side as the RK4's (one
  compiled call per evaluation: ``solve_ivp``'s own Python overhead is most of its cost).

Printed: wall times and their ratios to RK45 (same process); the final-state errors (positions and headings, velocities) of the sampled-data
loop, the continuous RK4 and RK45 against a tight reference, ``solve_ivp`` DOP853 (rtol 1e-8,
atol 1e-9) on the compiled right-hand side (without numba only with ``--reference``, slow); and the
target line, judging the continuous mode's speed AND accuracy (both error figures within RK45's). ``--reference`` adds
the continuous RK4's error at h = 4 ms ... 1/16 ms with its observed order in h, and separates
the sampled-data loop's two error sources: its distance to the continuous loop at control_dt =
2 ms ... 1/32 ms (forward-Euler observers and differentiators, held torques) and its
plant/leader integration error at 1 ms control (physics_dt 1 ms vs 0.1 ms).
Target: the continuous RK4 at least 3x faster than RK45 on the same compiled right-hand side at equal or
better accuracy (measured 5-7.5x).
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


def run_fftenv(t_end=T_END, dt=1e-3, B=1, physics_dt=None, python_loop=False):
    """Returns the final plant state ``(N, 5)`` and leader ``(2,)`` of the fixed-step loop (compiled, or
    with ``python_loop`` one ``act_batch`` and one ``step`` call per control step)."""
    from baselines.control.controller import PaperController
    from baselines.control.sampled import run_sampled
    from fftenv.simulator import FormationSim

    cfg = paper_config(dt, physics_dt, t_end)
    sim = FormationSim(cfg, B)
    sim.reset(np.random.default_rng(0))
    ctrl = PaperController("fftESO", gains="paper", config=cfg)
    ctrl.reset()
    n = int(round(t_end / dt))
    if python_loop:
        for _ in range(n):
            sim.step(ctrl.act_batch(sim.observe()))
    else:
        run_sampled(sim, ctrl, n)
    return sim.s[0].copy(), sim.lead[0].copy()


def _start(cfg):
    from fftenv.simulator import FormationSim

    sim = FormationSim(cfg, 1)
    sim.reset(np.random.default_rng(0))
    return sim


def run_ivp(t_end=T_END, method="RK45", rtol=1e-3, atol=1e-6):
    """``solve_ivp`` on the closed loop (``ClosedLoop``, the RK4's right-hand side)."""
    from scipy.integrate import solve_ivp

    from baselines.control.continuous import ClosedLoop

    cfg = paper_config()
    sim = _start(cfg)
    f = ClosedLoop(cfg, "fftESO", "paper", coeffs=sim.coeffs)
    y0 = f.initial(sim.s, sim.lead).ravel()
    sol = solve_ivp(f, (0.0, t_end), y0, method=method, rtol=rtol, atol=atol)
    if not sol.success:
        raise RuntimeError(f"solve_ivp failed: {sol.message}")
    s, lead, _, _ = f.unpack(sol.y[:, -1])
    return s[0].copy(), lead[0].copy(), f.n_calls


def run_continuous(t_end=T_END, h=1e-3):
    """The continuous closed loop by fixed-step RK4: final plant ``(N, 5)``, leader ``(2,)``, how it ran."""
    from baselines.control.continuous import simulate_continuous
    from fftenv.numerics import numba_enabled

    r = simulate_continuous(paper_config(), "fftESO", "paper", t_end=t_end, h=h)
    return r.s[-1, 0].copy(), r.lead[-1, 0].copy(), "numba" if numba_enabled() else "interpreted"


def _timed(fn, repeat=1):
    best, out = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return out, best


def _err(a, b):
    (s1, l1), (s2, l2) = a[:2], b[:2]
    return float(np.max(np.abs(s1[:, :3] - s2[:, :3]))), float(np.max(np.abs(s1[:, 3:] - s2[:, 3:]))), float(abs(l1[0] - l2[0]))


def _order(hs, errs):
    """Observed orders ``log2(e(h) / e(h/2))`` of successive halvings and the least-squares slope."""
    hs, errs = np.asarray(hs), np.asarray(errs)
    local = np.log2(errs[:-1] / errs[1:]) / np.log2(hs[:-1] / hs[1:])
    fit = np.polyfit(np.log(hs), np.log(errs), 1)[0]
    return local, float(fit)


H_CONT = 5e-4  # the continuous RK4's step in the target figure: the largest power-of-two fraction of
# 4 ms whose position AND velocity errors are within RK45's over 20 s (1 ms: position 7.0e-7 vs
# 4.7e-6, velocity 6.0e-8 vs 5.7e-8; benchmarks/README.md)


def main(reference=False, t_end=None):
    from fftenv.numerics import numba_enabled

    t_end = (2.0 if quick() else T_END) if t_end is None else t_end
    nb = numba_enabled()
    print(f"# bench_reproduce on {machine()}; horizon {t_end} s")
    run_fftenv(0.01)  # warm-up (numba compilation, imports)
    run_continuous(0.01)
    run_fftenv(0.01, python_loop=True)
    ours, t_ours = _timed(lambda: run_fftenv(t_end), repeat=3)
    py, t_py = _timed(lambda: run_fftenv(t_end, python_loop=True))
    cont, t_cont = _timed(lambda: run_continuous(t_end, H_CONT), repeat=3)
    (s_ivp, l_ivp, n_f), t_ivp = _timed(lambda: run_ivp(t_end))
    ivp = (s_ivp, l_ivp)
    out = [line(f"paper closed loop {t_end:g} s, wall time, sampled-data", f"fftenv 1 kHz fixed-step (compiled loop) {t_ours:.3f} s",
                f"solve_ivp RK45 rtol 1e-3 {t_ivp:.2f} s ({n_f} RHS calls)", t_ivp / t_ours)]
    line(f"paper closed loop {t_end:g} s, wall time, sampled-data in one compiled call vs the Python loop",
         f"run_sampled {t_ours:.3f} s", f"sim.step(ctrl.act_batch(...)) {t_py:.3f} s "
         f"({'the same' if all(np.array_equal(a, b) for a, b in zip(ours, py)) else 'OTHER'} final state)", t_py / t_ours)
    line(f"paper closed loop {t_end:g} s, wall time, continuous", f"fftenv RK4 h = {H_CONT * 1e3:g} ms "
         f"({cont[2]}) {t_cont:.3f} s", f"solve_ivp RK45 rtol 1e-3 {t_ivp:.2f} s", t_ivp / t_cont)
    dp, dv, dphi = _err(ours, ivp)
    print(f"final-state difference sampled-data vs RK45: position/heading {dp:.2e}, velocities {dv:.2e}, phi {dphi:.2e}")
    dp, dv, dphi = _err(cont, ivp)
    print(f"final-state difference continuous RK4 vs RK45: position/heading {dp:.2e}, velocities {dv:.2e}, phi {dphi:.2e}")
    if not (nb or reference):
        print("accuracy: no reference without numba (the NumPy DOP853 is slow): pass --reference")
        out.append(line(f"continuous RK4 h = {H_CONT * 1e3:g} ms vs RK45 (speed only)", f"{t_cont:.3f} s",
                        f"{t_ivp:.2f} s", t_ivp / t_cont, "3x at <= RK45's error (accuracy not measured)", False))
        return out
    # the reference: DOP853 rtol 1e-8 on the same right-hand side
    (s_ref, l_ref, n_ref), t_ref = _timed(lambda: run_ivp(t_end, "DOP853", 1e-8, 1e-9))
    ref = (s_ref, l_ref)
    ref_name = "DOP853 rtol 1e-8"
    print(f"reference {ref_name}, atol 1e-9, {'compiled' if nb else 'interpreted'} RHS ({t_ref:.1f} s, {n_ref} RHS calls)")
    e_ours, e_ivp, e_cont = _err(ours, ref), _err(ivp, ref), _err(cont, ref)
    print(f"final-state error vs reference: sampled-data 1 kHz {e_ours[0]:.2e} m/rad, {e_ours[1]:.2e} vel; "
          f"continuous RK4 h = {H_CONT * 1e3:g} ms {e_cont[0]:.2e} m/rad, {e_cont[1]:.2e} vel; "
          f"RK45 {e_ivp[0]:.2e} m/rad, {e_ivp[1]:.2e} vel")
    ok = t_ivp / t_cont >= 3 and e_cont[0] <= e_ivp[0] and e_cont[1] <= e_ivp[1]
    out.append(line(f"continuous RK4 h = {H_CONT * 1e3:g} ms vs RK45, time (error pos/heading, vel vs {ref_name})",
                    f"{t_cont:.3f} s ({e_cont[0]:.2e}, {e_cont[1]:.2e})",
                    f"{t_ivp:.2f} s ({e_ivp[0]:.2e}, {e_ivp[1]:.2e})", t_ivp / t_cont,
                    "3x at <= RK45's error", ok))
    if reference:
        # the continuous RK4's convergence in h
        hs = 4e-3 / 2.0 ** np.arange(7)  # 4 ms ... 1/16 ms
        errs, largest = [], None
        for h in hs:
            r, wall = _timed(lambda: run_continuous(t_end, h), repeat=2)
            e = _err(r, ref)
            errs.append(e[0])
            print(f"continuous RK4 h = {h * 1e3:g} ms: error vs reference {e[0]:.2e} m/rad, {e[1]:.2e} vel, "
                  f"phi {e[2]:.2e} ({wall:.3f} s, {t_ivp / wall:.0f}x RK45)")
            if largest is None and e[0] <= e_ivp[0] and e[1] <= e_ivp[1]:
                largest = (h, wall)
        local, fit = _order(hs, errs)
        print(f"continuous RK4: observed order in h (pos/heading) {fit:.2f} (least squares over 4 ms ... 1/16 ms; "
              f"successive halvings {', '.join(f'{o:.2f}' for o in local)})")
        if largest is not None:
            print(f"continuous RK4: largest h within RK45's error {largest[0] * 1e3:g} ms, {t_ivp / largest[1]:.0f}x RK45")
        # the sampled-data loop's error sources: sampling (control_dt) and integration (physics_dt)
        dts = 2e-3 / 2.0 ** np.arange(7)  # 2 ms ... 0.03125 ms
        errs, equal = [], None
        for dt in dts:
            r, wall = _timed(lambda: run_fftenv(t_end, dt))
            e = _err(r, ref)[0]
            errs.append(e)
            print(f"sampling: control_dt = physics_dt = {dt * 1e3:g} ms: error vs reference {e:.2e} m/rad ({wall:.2f} s)")
            if equal is None and e <= e_ivp[0]:
                equal = (dt, e, wall)
        print(f"sampling: observed order in control_dt {_order(dts, errs)[1]:.2f}")
        if equal is not None:
            line("sampled-data at equal accuracy vs reference (pos/heading)", f"fftenv at control_dt {equal[0] * 1e3:g} ms "
                 f"{equal[2]:.2f} s ({equal[1]:.2e})", f"RK45 {t_ivp:.2f} s ({e_ivp[0]:.2e})", t_ivp / equal[2])
        else:
            print(f"sampled-data at equal accuracy vs reference: not reached down to control_dt {dts[-1] * 1e3:g} ms")
        e_int = _err(ours, run_fftenv(t_end, 1e-3, physics_dt=1e-4))[0]
        print(f"integration: control_dt 1 ms, physics_dt 1 ms vs 0.1 ms: {e_int:.2e} m/rad")
    return out


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reference", action="store_true", help="also integrate a tight DOP853 reference (slow)")
    ap.add_argument("--t-end", type=float, default=None)
    a = ap.parse_args()
    main(reference=a.reference, t_end=a.t_end)
