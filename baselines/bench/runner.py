"""Batched evaluation of one policy on one task: B episodes in one simulator call.

Episode k of a split is formation k of one :class:`fftenv.simulator.FormationSim` whose
formations start from ``reset(seed)`` of the split's k-th seed (the start poses, disturbance
draws and robot randomisation of ``parallel_env(...).reset(seed=s)``), and the policy is asked
once per step for all formations. Observations and actions pass through the parallel env's
float32 observation dtype, so on a task without per-step randomness (sensor noise, packet
losses) episode k equals the sequential ``parallel_env`` episode of seed k. Sensor noise and
packet losses come from the simulator's one per-step stream (seeded by the split's first
seed): with them, an episode is defined by the split's whole seed list, which is why a split
always runs as one batch.

Per episode it records J (:mod:`baselines.bench.scoring`) and beside it the final formation
error, the path-speed error, the effort, the time in saturation and the failure.
"""

from __future__ import annotations

import time

import numpy as np
from gymnasium.utils import seeding

from fftenv.simulator import FormationSim

from baselines.bench.policies import make_policy
from baselines.bench.scoring import episode_cost

__all__ = ["EPISODE_FIELDS", "run_task"]

#: per-episode records of :func:`run_task` (name -> meaning)
EPISODE_FIELDS = {
    "J": "the task's cost: formation IAE (+ effort_weight * effort_normalized); failure_cap on a fault [m s]",
    "formation_iae": "int_0^T mean_i ||e_i^p|| dt over the episode as run [m s]",
    "final_formation_error": "mean_i ||e_i^p|| at the episode's last step [m]",
    "path_speed_error": "(1/T) int_0^T |phi' - v_s| dt [1/s]",
    "effort": "int_0^T sum_i ||tau_i||^2 dt [N^2 m^2 s]",
    "effort_normalized": "int_0^T sum_i ||tau_i / tau_ref||^2 dt [s]",
    "saturation_time": "time a robot spends with a torque at its limit, mean over robots [s]",
    "failure": "1 if the episode ended on a fault, else 0",
    "t_end": "simulated time at the episode's end [s]",
}


def _f32(x: np.ndarray) -> np.ndarray:
    return x.astype(np.float32).astype(np.float64)  # the parallel env's observation dtype


def run_task(task, spec: str, split: str = "test", seeds=None, policy=None) -> dict:
    """Run ``spec`` (see :mod:`baselines.bench.policies`) on ``split`` of ``task``.

    Returns ``{"seeds", "episodes": {field: list}, "termination_reason": list, "wall_s",
    "env_steps"}`` with the fields of :data:`EPISODE_FIELDS`. ``policy``: an already built batched
    policy instead of ``spec`` (tests)."""
    if spec == "reference":
        spec = task.reference["policy"]
    cfg = task.config(split="test")
    seeds = task.seeds(split) if seeds is None else [int(s) for s in seeds]
    B, N, dt, T = len(seeds), cfg.n_robots, float(cfg.control_dt), int(cfg.max_cycles)
    t0 = time.perf_counter()
    sim = FormationSim(cfg, B)
    sim.reset(seeding.np_random(seeds[0])[0])  # the per-step noise stream (sensing, packet losses)
    for k, s in enumerate(seeds):  # each formation's start as reset(seed) draws it
        sim.reset(seeding.np_random(s)[0], index=[k])
    pol = make_policy(spec, cfg, sim, task.id) if policy is None else policy
    if callable(getattr(pol, "reset", None)):
        pol.reset()
    tau_ref = np.asarray(cfg.tau_ref, float)
    sat = None if cfg.tau_max is None else np.asarray(cfg.tau_max, float) * (1.0 - 1e-9)
    e_p, obs, _ = sim.outputs()
    err = np.linalg.norm(e_p, axis=-1).mean(axis=1)  # (B,)
    om = np.abs(sim.lead[:, 1])
    iae, om_int = np.zeros(B), np.zeros(B)
    effort, effort_n, sat_t = np.zeros(B), np.zeros(B), np.zeros(B)
    alive = np.ones(B, dtype=bool)
    final_err, t_end = err.copy(), np.zeros(B)
    for _ in range(T):
        a = np.asarray(pol.act_batch(_f32(obs)), dtype=float)
        if a.shape != (B, N, 2):
            raise ValueError(f"policy {spec!r}: act_batch returned shape {a.shape}, expected {(B, N, 2)}")
        if not np.all(np.isfinite(a[alive])):
            raise ValueError(f"policy {spec!r}: non-finite action (NaN or inf) in a running episode")
        res = sim.step(a)  # the step's record: (22) and the observation of the new state
        e_p, obs = res.e_p, res.obs
        err_new, om_new = np.linalg.norm(e_p, axis=-1).mean(axis=1), np.abs(sim.lead[:, 1])
        tau = sim.tau
        w = alive * dt
        iae += 0.5 * w * (err + err_new)  # trapezoids, as the shared evaluator integrates
        om_int += 0.5 * w * (om + om_new)
        effort += w * np.sum(tau ** 2, axis=(1, 2))
        effort_n += w * np.sum((tau / tau_ref) ** 2, axis=(1, 2))
        if sat is not None:
            sat_t += w * np.mean(np.any(np.abs(tau) >= sat, axis=-1), axis=1)
        t_end[alive] = sim.t[alive]
        final_err[alive] = err_new[alive]
        err, om = err_new, om_new
        alive &= ~sim.terminated
        if not alive.any():
            break
    failed = sim.terminated.copy()
    J = episode_cost(iae, effort_n, failed, task.metric)
    eps = {"J": J, "formation_iae": iae, "final_formation_error": final_err,
           "path_speed_error": om_int / np.maximum(t_end, dt), "effort": effort, "effort_normalized": effort_n,
           "saturation_time": sat_t, "failure": failed.astype(float), "t_end": t_end}
    return {"seeds": seeds, "episodes": {k: [float(x) for x in v] for k, v in eps.items()},
            "termination_reason": [r or None for r in sim.reason.tolist()],
            "wall_s": time.perf_counter() - t0, "env_steps": int(np.sum(np.round(t_end / dt)))}
