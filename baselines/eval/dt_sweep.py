"""The control-period sweep (``python -m baselines.evaluate --sweep-control-dt 0.001,0.002,...``):
the coarsest stable control period of each observer, each run scored by the shared evaluator.

Every run is the scenario's 20 s (or ``--horizon``) with physics at <= 1 ms and the observers and
differentiators advanced by forward Euler at ``control_dt``; :func:`classify` names it converged,
oscillating or diverged. :func:`write_sweep` writes ``dt_sweep.json`` and ``dt_sweep.md``.
"""

from __future__ import annotations

import os

import numpy as np

from fftenv.limits import cycles_for

from baselines.cli import ClockAfterFirstUpdate, ResultParts, atomic_write_bytes, atomic_write_json
from baselines.control.controller import PaperController
from baselines.eval.metrics import episode_metrics
from baselines.eval.paper import env_kwargs_for, evaluate_episodes, fmt
from baselines.safeio import content_key

__all__ = ["classify", "dt_sweep", "write_sweep"]


def classify(m: dict, converged_tol=0.1) -> str:
    """``"diverged"`` (the episode terminated on a fault), ``"converged"`` (max ||e_i^p|| over
    t >= 5 s below ``converged_tol`` m for every robot) or ``"oscillating"`` (finite but not converged)."""
    if m["episode"]["failed"]:
        return "diverged"
    mx = max((f["max_e_p_after"] or np.inf) for f in m["formation"].values())
    return "converged" if mx < converged_tol else "oscillating"


def dt_sweep(observers, dts, gains="paper", scenario="paper", horizon=20.0, tau_max=None, extra=None,
             progress=True, converged_tol=0.1, parts: ResultParts | None = None) -> dict:
    """Run each observer at each control period; returns ``{observer: {dt: summary}}`` plus
    ``"coarsest_stable_control_dt"``: the largest dt such that it and every finer dt tried
    converged (:func:`classify` with ``converged_tol``)."""
    out = {}
    total = sum(cycles_for(horizon, dt, "--horizon") for dt in dts) * len(observers)
    bar = ClockAfterFirstUpdate(total=total, unit="step", desc="dt sweep") if progress else None
    for o in observers:
        out[o] = {}
        for dt in dts:
            kw = env_kwargs_for(scenario, dt, None, horizon, tau_max, extra)
            key = {"observer": o, "gains": gains, "env_kwargs": kw, "converged_tol": converged_tol,
                   "content": content_key(kw)}
            stored = parts.get(f"dt_sweep_{o}_{dt:g}", key) if parts is not None else None
            if stored is not None:
                out[o][f"{dt:g}"] = stored
                if bar is not None:
                    bar.update(cycles_for(horizon, dt, "--horizon"))
                continue
            if bar is not None:
                bar.set_description(f"{o} dt={dt:g}")
            (traj,) = evaluate_episodes(kw, lambda env, o=o: PaperController(o, gains, env=env), seeds=(0,),
                                        progress=bar)
            m = episode_metrics(traj, windows=((0.0, 5.0),))
            f = m["formation"]
            out[o][f"{dt:g}"] = {
                "control_dt": dt, "status": classify(m, converged_tol), "termination_reason": m["episode"]["termination_reason"],
                "t_end": m["episode"]["t_end"],
                "final_e_p": [f[r]["final_e_p"] for r in f], "max_e_p_after_5s": [f[r]["max_e_p_after"] for r in f],
                "max_abs_omega_after_5s": (float(np.max(np.abs(traj["state"][traj["t"] >= 5.0, :, 4])))
                                           if traj["t"][-1] > 5.0 else None),
            }
            if parts is not None:
                parts.put(f"dt_sweep_{o}_{dt:g}", key, out[o][f"{dt:g}"])
    if bar is not None:
        bar.close()
    for o in out:
        ok = [v["control_dt"] for v in out[o].values() if v["status"] == "converged"]
        # the coarsest dt such that it and every finer dt tried converged
        coarsest = None
        for dt in sorted(v["control_dt"] for v in out[o].values()):
            if dt in ok:
                coarsest = dt
            else:
                break
        out[o]["coarsest_stable_control_dt"] = coarsest
    return out


def write_sweep(res: dict, out: str, gains: str, converged_tol: float = 0.1) -> str:
    atomic_write_json(os.path.join(out, "dt_sweep.json"), res)
    L = [f"# control_dt stability sweep (gains `{gains}`)", "",
         "Each run: the scenario's 20 s (or --horizon), physics at <= 1 ms, observers and differentiators advanced by "
         "forward Euler at control_dt. final ‖e^p‖: at the end of the run (at the termination for diverged runs). "
         f"converged: max ||e_i^p|| over t >= 5 s < {converged_tol:g} m for every robot; oscillating: finite but not; "
         "diverged: the episode terminated (non-finite state, speed or arena limit).", "",
         "| Observer | control_dt [s] | status | t_end [s] | max ‖e^p‖ after 5 s (robots 1..N) [m] | final ‖e^p‖ [m] | "
         "max abs(ω) after 5 s [rad/s] |",
         "|---|---|---|---|---|---|---|"]
    for o, rows in res.items():
        for k, v in rows.items():
            if k == "coarsest_stable_control_dt":
                continue
            fm = lambda xs: ", ".join(fmt(x) for x in xs)  # noqa: E731
            L.append(f"| {o} | {v['control_dt']:g} | {v['status']} | {v['t_end']:.3g} | {fm(v['max_e_p_after_5s'])} | "
                     f"{fm(v['final_e_p'])} | "
                     f"{fmt(v['max_abs_omega_after_5s'])} |")
    L += ["", "| Observer | coarsest stable control_dt [s] |", "|---|---|"]
    L += [f"| {o} | {rows['coarsest_stable_control_dt']} |" for o, rows in res.items()]
    text = "\n".join(L) + "\n"
    atomic_write_bytes(os.path.join(out, "dt_sweep.md"), text.encode())
    return text
