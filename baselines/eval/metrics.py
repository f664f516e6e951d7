"""One evaluator for every policy: episode rollouts from the env's per-step ``infos``, the
integral indices of Tables 2-5, formation and path-speed errors, settling times, effort, and
seed statistics with 95 % confidence intervals.

Policies are objects with ``reset(seed=None)`` and ``act(observations, infos) -> actions``.
A policy that also has ``estimates()`` (like :class:`baselines.PaperController`) gets its
velocity and disturbance estimates scored against the truth in ``infos`` (Tables 2-5).

Conventions. Row ``k`` of a recorded trajectory is time ``t_k``: the infos after ``k`` steps
(row 0 is the state after ``reset``) and the estimates the policy used when it acted at
``t_k`` (the last row: the policy's ``estimates(which="current")`` if it supports it, else NaN). ``tau[k]`` (``k >= 1``) is the torque applied over
``[t_{k-1}, t_k)``. Integrals of sampled signals use the trapezoidal rule; integrals of the
held torques are exact sums. A window ``(t0, t1)`` is clipped to the recorded horizon; its
key is ``f"{t0:g}-{t1:g}"`` with the nominal bounds (e.g. ``"0-5"``, ``"0-20"``).
"""

from __future__ import annotations

import math
import warnings

import numpy as np

import fftenv
from fftenv import disturbances as _disturbances

from baselines.cli import ClockAfterFirstUpdate

__all__ = ["ESTIMATION_SIGNALS", "INDICES", "random_sources", "rollout", "integral_indices", "settling_time", "window_key",
           "estimation_metrics", "formation_metrics", "episode_metrics", "mean_ci", "paired_difference",
           "summarize_trees", "evaluate_policy", "episode_summary"]

#: estimation-error signals of Tables 2-5: name -> (estimate key, truth column)
ESTIMATION_SIGNALS = {
    "v_tilde": ("v_hat", ("state", 3)),  # Table 2
    "omega_tilde": ("omega_hat", ("state", 4)),  # Table 3
    "sigma_v_tilde": ("sigma_v_hat", ("sigma", 0)),  # Table 4
    "sigma_omega_tilde": ("sigma_omega_hat", ("sigma", 1)),  # Table 5
}
INDICES = ("IAE", "ISE", "ITAE", "ITSE")
_EST_KEYS = ("v_hat", "omega_hat", "sigma_v_hat", "sigma_omega_hat", "theta_hat")


# ------------------------------------------------------------------ rollouts
#: the time series of :func:`rollout` (recorded by :func:`fftenv.record_episode`), in their order
_ROLLOUT_KEYS = ("t", "phi", "omega_s", "state", "sigma", "tau", "e_p", "slot_error", "along_speed", "reward")


def rollout(env, policy, seed=None, max_steps: int | None = None, progress=None) -> dict:
    """Run one episode of a parallel env under ``policy`` and return the time series.

    Returns a dict of arrays: ``t (T,)``, ``state (T, N, 5)``, ``sigma (T, N, 2)``,
    ``tau (T, N, 2)``, ``e_p (T, N, 2)``, ``slot_error (T, N, 2)``, ``along_speed (T, N)``,
    ``reward (T, N)`` (row 0 is 0), ``phi (T,)``, ``omega_s (T,)``, ``estimates`` (a dict of
    ``(T, N)`` arrays; empty if the policy has no ``estimates()``),
    ``agents``, ``control_dt``, ``tau_ref`` and ``termination_reason`` (None if truncated).
    ``progress`` is an optional object with ``update(n)`` (a tqdm bar).
    """
    has_est = callable(getattr(policy, "estimates", None))
    est = {k: [] for k in _EST_KEYS} if has_est else {}
    agents = []
    pending = [0]

    def on_reset():
        agents.extend(env.agents)
        if hasattr(policy, "reset"):
            policy.reset(seed=seed)

    def on_step():  # after the policy acted: the estimates it used at this step
        if has_est:
            e = policy.estimates()
            for k in _EST_KEYS:
                est[k].append(np.asarray(e[k])[0] if k in e else np.full(len(agents), np.nan))
        pending[0] += 1
        if progress is not None and pending[0] >= 100:
            progress.update(pending[0])
            pending[0] = 0

    act = policy.act if hasattr(policy, "act") else policy
    ep = fftenv.record_episode(env, act, seed=seed, max_steps=max_steps, on_reset=on_reset, on_step=on_step,
                               info_fields={"along_speed": "reward_along_speed"})
    steps = len(ep["t"]) - 1
    if progress is not None and pending[0]:
        progress.update(pending[0])
    if has_est and steps:  # the estimates at the final time: the observer state after the last step
        try:
            e = policy.estimates(which="current")
        except TypeError:
            e = {}
        for k in _EST_KEYS:
            est[k].append(np.asarray(e[k])[0] if k in e else np.full(len(agents), np.nan))
    out = {k: np.asarray(ep[k], dtype=float) for k in _ROLLOUT_KEYS}
    out["estimates"] = {k: np.asarray(v, dtype=float) for k, v in est.items()}
    cfg = getattr(getattr(env, "unwrapped", env), "config", None)
    out["agents"] = agents
    out["control_dt"] = float(cfg.control_dt) if cfg is not None else float(np.diff(out["t"][:2])[0])
    out["tau_ref"] = np.asarray(cfg.tau_ref if cfg is not None else (1.0, 1.0), dtype=float)
    out["v_s"] = float(cfg.leader.v_s) if cfg is not None else None
    out["termination_reason"] = ep["termination_reason"]
    return out


# ------------------------------------------------------------------ indices
def window_key(t0: float, t1: float | None) -> str:
    return f"{t0:g}-{'end' if t1 is None else format(t1, 'g')}"


def _window(t, t0, t1):
    t1 = t[-1] if t1 is None else min(t1, t[-1])
    return (t >= t0 - 1e-12) & (t <= t1 + 1e-12)


def integral_indices(t: np.ndarray, e: np.ndarray, t0: float = 0.0, t1: float | None = None) -> dict:
    """``IAE = int |e|``, ``ISE = int e^2``, ``ITAE = int t |e|``, ``ITSE = int t e^2`` over
    ``[t0, t1]`` (time weight ``t`` measured from 0, as the paper's window starts at 0).
    Samples with a non-finite ``e`` are dropped. Returns also the window actually used."""
    m = _window(t, t0, t1) & np.isfinite(e)
    tt, ee = t[m], e[m]
    if tt.size < 2:
        return {**dict.fromkeys(INDICES, None), "t0": float(t0), "t1": None}
    a, s = np.abs(ee), ee * ee
    return {"IAE": float(np.trapezoid(a, tt)), "ISE": float(np.trapezoid(s, tt)),
            "ITAE": float(np.trapezoid(tt * a, tt)), "ITSE": float(np.trapezoid(tt * s, tt)),
            "t0": float(tt[0]), "t1": float(tt[-1])}


def settling_time(t: np.ndarray, x: np.ndarray, tol: float) -> float | None:
    """The first time after which ``|x|`` stays at or below ``tol`` until the end; None if it
    never settles (or is above ``tol`` at the last sample)."""
    above = np.flatnonzero(~(np.abs(x) <= tol))
    if above.size == 0:
        return float(t[0])
    k = above[-1] + 1
    return None if k >= t.size else float(t[k])


def _max_after(t, x, after):
    m = t >= after - 1e-12
    return float(np.max(x[m])) if m.any() and t[-1] > after else None


# ------------------------------------------------------------------ per-episode metrics
def estimation_metrics(traj: dict, robot: int = 0, windows=((0.0, 5.0), (0.0, 20.0))) -> dict:
    """``{signal: {window: {IAE, ISE, ITAE, ITSE, t0, t1}}}`` for robot ``robot`` (0-based)
    and the signals of :data:`ESTIMATION_SIGNALS` (estimate minus truth). Empty if the
    trajectory has no estimates."""
    est = traj.get("estimates") or {}
    if not est:
        return {}
    t = traj["t"]
    out = {}
    for name, (ek, (src, col)) in ESTIMATION_SIGNALS.items():
        err = est[ek][:, robot] - traj[src][:, robot, col]
        out[name] = {window_key(a, b): integral_indices(t, err, a, b) for a, b in windows}
    return out


def formation_metrics(traj: dict, after: float = 5.0, settle_tol: float = 0.05) -> dict:
    """Per robot ``{"robot_k": {...}}`` (see :func:`episode_metrics` for the keys)."""
    t, dt = traj["t"], traj["control_dt"]
    e = np.linalg.norm(traj["e_p"], axis=-1)  # (T, N)
    slot = np.linalg.norm(traj["slot_error"], axis=-1)
    along = traj["along_speed"]
    tau = traj["tau"][1:]  # held over each step
    tau_ref = traj["tau_ref"]
    out = {}
    for i, a in enumerate(traj["agents"]):
        out[a] = {
            "final_e_p": float(e[-1, i]),
            "max_e_p_after": _max_after(t, e[:, i], after),
            "IAE_e_p": float(np.trapezoid(e[:, i], t)),
            "settling_time": settling_time(t, e[:, i], settle_tol),
            "final_slot_error": float(slot[-1, i]),
            "max_slot_error_after": _max_after(t, slot[:, i], after),
            "settling_time_slot": settling_time(t, slot[:, i], settle_tol),
            "final_along_speed_error": float(along[-1, i]),
            "max_along_speed_error_after": _max_after(t, along[:, i], after),
            "effort": float(np.sum(tau[:, i] ** 2) * dt),
            "effort_normalized": float(np.sum((tau[:, i] / tau_ref) ** 2) * dt),
            "peak_tau_v": float(np.max(np.abs(tau[:, i, 0]), initial=0.0)),
            "peak_tau_omega": float(np.max(np.abs(tau[:, i, 1]), initial=0.0)),
            "peak_tau_v_after": _max_after(t[1:], np.abs(tau[:, i, 0]), after),
            "peak_tau_omega_after": _max_after(t[1:], np.abs(tau[:, i, 1]), after),
        }
    return out


def episode_metrics(traj: dict, windows=((0.0, 5.0), (0.0, 20.0)), after: float = 5.0,
                    settle_tol: float = 0.05, estimation_robot: int = 0) -> dict:
    """All metrics of one episode, a JSON-ready tree.

    Schema::

        {"estimation": {signal: {window: {"IAE", "ISE", "ITAE", "ITSE", "t0", "t1"}}},
            # robot `estimation_robot` (robot_1 by default); signals v_tilde, omega_tilde,
            # sigma_v_tilde, sigma_omega_tilde (estimate - truth); windows e.g. "0-5", "0-20"
         "formation": {"robot_k": {
            "final_e_p"              ||e_k^p(T)|| [m] (22)
            "max_e_p_after"          max over t >= after of ||e_k^p|| [m] (None if T <= after)
            "IAE_e_p"                int_0^T ||e_k^p|| dt [m s]
            "settling_time"          first t after which ||e_k^p|| <= settle_tol for good [s] (None: never)
            "final_slot_error", "max_slot_error_after", "settling_time_slot"
                                     the same for ||p_k - p_r - p_kd|| [m]
            "final_along_speed_error", "max_along_speed_error_after"
                                     the robot's own along-path speed error |t . p_k' - |dp_r/dphi| phi'| [m/s]
            "effort"                 int ||tau_k||^2 dt [N^2 m^2 s]
            "effort_normalized"      int ||tau_k / tau_ref||^2 dt [s]
            "peak_tau_v", "peak_tau_omega"             max |tau| over the run [N m]
            "peak_tau_v_after", "peak_tau_omega_after" max |tau| over t >= after [N m]}},
         "leader": {
            "final_path_speed_error"        |phi'(T) - v_s| = |omega_s(T)| [1/s]
            "max_path_speed_error_after"    max over t >= after
            "max_path_speed_error"          max over the run
            "settling_time_path_speed"      first t after which |omega_s| <= 0.01 v_s for good
            "final_phi"},
         "episode": {"t_end", "steps", "return" (sum over robots), "termination_reason",
                     "failed", "after", "settle_tol", "estimation_robot"}}
    """
    t = traj["t"]
    om = np.abs(traj["omega_s"])
    v_s = traj.get("v_s") or 0.5
    return {
        "estimation": estimation_metrics(traj, estimation_robot, windows),
        "formation": formation_metrics(traj, after, settle_tol),
        "leader": {
            "final_path_speed_error": float(om[-1]),
            "max_path_speed_error_after": _max_after(t, om, after),
            "max_path_speed_error": float(np.max(om)),
            "settling_time_path_speed": settling_time(t, om, 0.01 * abs(v_s)),
            "final_phi": float(traj["phi"][-1]),
        },
        "episode": {
            "t_end": float(t[-1]), "steps": int(t.size - 1), "return": float(np.sum(traj["reward"])),
            "termination_reason": traj["termination_reason"],
            "failed": traj["termination_reason"] is not None,
            "after": float(after), "settle_tol": float(settle_tol),
            "estimation_robot": traj["agents"][estimation_robot],
        },
    }


def episode_summary(traj: dict) -> dict:
    """The scalar scores used to compare policies (see :func:`evaluate_policy`)."""
    t, dt = traj["t"], traj["control_dt"]
    e = np.linalg.norm(traj["e_p"], axis=-1)
    T = max(float(t[-1] - t[0]), dt)
    tau = traj["tau"][1:]
    return {
        "return": float(np.sum(traj["reward"])),
        "return_per_agent": float(np.sum(traj["reward"]) / e.shape[1]),
        "formation_iae": float(np.trapezoid(e.mean(axis=1), t)),
        "final_formation_error": float(e[-1].mean()),
        "final_formation_error_max": float(e[-1].max()),
        "path_speed_error": float(np.trapezoid(np.abs(traj["omega_s"]), t) / T),
        "final_path_speed_error": float(abs(traj["omega_s"][-1])),
        "control_effort": float(np.sum((tau / traj["tau_ref"]) ** 2) * dt),
        "failure": float(traj["termination_reason"] is not None),
        "t_end": float(t[-1]),
    }


# ------------------------------------------------------------------ statistics
_T975 = {1: 12.706, 2: 4.303, 3: 3.182, 4: 2.776, 5: 2.571, 6: 2.447, 7: 2.365, 8: 2.306, 9: 2.262,
         10: 2.228, 12: 2.179, 15: 2.131, 20: 2.086, 25: 2.060, 30: 2.042, 40: 2.021, 60: 2.000, 120: 1.980}


def _t_quantile(df: int) -> float:
    try:
        from scipy.stats import t as student_t

        return float(student_t.ppf(0.975, df))
    except ImportError:  # pragma: no cover - scipy is optional
        keys = sorted(_T975)
        return next((_T975[k] for k in keys if df <= k), 1.960)


def mean_ci(values) -> dict:
    """``{"mean", "ci95", "std", "n"}``: mean and the half-width of the Student-t 95 %
    confidence interval of the mean (``None`` for n < 2). Non-finite values and None are
    dropped and counted in ``"n_missing"``."""
    v = np.array([np.nan if x is None else x for x in values], dtype=float)
    ok = v[np.isfinite(v)]
    n = int(ok.size)
    out = {"mean": float(ok.mean()) if n else None, "n": n, "n_missing": int(v.size - n)}
    if n >= 2:
        sd = float(ok.std(ddof=1))
        out["std"] = sd
        out["ci95"] = _t_quantile(n - 1) * sd / math.sqrt(n)
    else:
        out["std"] = None
        out["ci95"] = None
    return out


def paired_difference(a_rows, b_rows, key: str) -> dict:
    """:func:`mean_ci` of the paired difference ``a - b`` of one score over the seeds both ran:
    rows are :func:`evaluate_policy`'s ``per_seed`` (matched by ``"seed"``); a seed with a missing
    (None) score on either side is left out. The paired statistic of the studies (compare's
    differences against its reference): the seed's shared start poses and disturbances cancel in it."""
    by_seed = {r["seed"]: r[key] for r in b_rows}
    return mean_ci([r[key] - by_seed[r["seed"]] for r in a_rows
                    if r["seed"] in by_seed and r[key] is not None and by_seed[r["seed"]] is not None])


def summarize_trees(trees: list) -> tuple:
    """Element-wise mean and 95 % CI half-width of a list of same-shaped metric trees.
    Returns ``(mean_tree, ci95_tree)``; non-numeric leaves keep the first tree's value (mean)
    and None (CI); booleans average to a rate."""
    first = trees[0]
    if isinstance(first, dict):
        pairs = {k: summarize_trees([tr[k] for tr in trees]) for k in first}
        return {k: p[0] for k, p in pairs.items()}, {k: p[1] for k, p in pairs.items()}
    if isinstance(first, (bool, np.bool_)):
        return float(np.mean([bool(x) for x in trees])), None
    if first is None or isinstance(first, (int, float, np.integer, np.floating)):
        s = mean_ci(trees)
        return s["mean"], s["ci95"]
    return first, None


# ------------------------------------------------------------------ evaluate any policy
def _make_env(env_fn_or_kwargs):
    if callable(env_fn_or_kwargs):
        return env_fn_or_kwargs()

    kw = dict(env_fn_or_kwargs or {})
    return fftenv.parallel_env(**kw)


def random_sources(cfg) -> list[str]:
    """What a scenario draws from the seed (``reset(seed)``): a subset of ``"init_pose_noise"``,
    ``"disturbance"``, ``"sensing"`` (noise or bias), ``"comm.dropout"``, ``"randomize_robot"``.
    Empty: every seed gives the same episode under a deterministic policy. A disturbance class not
    defined in :mod:`fftenv.disturbances` counts as random (it may draw at ``sample``)."""
    out = []
    if any(float(x) > 0 for x in cfg.init_pose_noise):
        out.append("init_pose_noise")
    d = cfg.disturbance
    if getattr(d, "random", False) or type(d).__module__ != _disturbances.__name__:
        out.append("disturbance")
    if cfg.sensing is not None and cfg.sensing.random:
        out.append("sensing")
    if cfg.comm is not None and cfg.comm.dropout > 0:
        out.append("comm.dropout")
    if cfg.randomize_robot is not None:
        out.append("randomize_robot")
    return out


def evaluate_policy(env_fn_or_kwargs, policy, seeds=(0,), max_steps: int | None = None,
                    progress: bool = False, return_trajectories: bool = False) -> dict:
    """Score a policy on the same seeds as any other: the common evaluator of baselines and RL.

    Parameters
    ----------
    env_fn_or_kwargs : callable or dict
        ``env_fn() -> parallel env``, or keyword arguments of ``fftenv.parallel_env``.
    policy : object or callable
        An object with ``reset(seed=None)`` and ``act(observations, infos) -> actions``, or a
        factory ``policy(env) -> such an object`` (e.g. ``lambda env: PaperController(env=env)``),
        called once with the first env.
    seeds : iterable of int
        One episode per seed; ``env.reset(seed)`` and ``policy.reset(seed)``.
    progress : bool or object
        ``True``: a bar over the episodes (:class:`baselines.cli.ClockAfterFirstUpdate`); an
        object with ``update(n)``: the caller's bar, advanced by env steps (a bar over several
        evaluations, as the reproduction's).

    Returns
    -------
    dict with schema::

        {"per_seed": [{"seed": int,
                       "return": float,               # sum over robots and steps of the env reward
                       "return_per_agent": float,
                       "formation_iae": float,        # int_0^T mean_i ||e_i^p|| dt [m s]
                       "final_formation_error": float,      # mean_i ||e_i^p(T)|| [m]
                       "final_formation_error_max": float,  # max_i ||e_i^p(T)|| [m]
                       "path_speed_error": float,     # (1/T) int_0^T |phi' - v_s| dt [1/s]
                       "final_path_speed_error": float,
                       "control_effort": float,       # int sum_i ||tau_i / tau_ref||^2 dt [s]
                       "failure": 0.0 | 1.0,          # the episode terminated on a fault
                       "t_end": float,
                       "termination_reason": str | None}, ...],
         "summary": {metric: {"mean", "ci95", "std", "n", "n_missing"}},  # ci95: Student-t half-width
         "seeds": [...],
         "deterministic": bool,       # the scenario draws nothing from the seed (random_sources empty)
         "random_sources": [...],
         "trajectories": [...]}   # only with return_trajectories=True (see :func:`rollout`)
    """
    seeds = list(seeds)
    env = _make_env(env_fn_or_kwargs)
    pol = policy if hasattr(policy, "act") else policy(env)
    steps = progress if hasattr(progress, "update") else None
    bar = ClockAfterFirstUpdate(total=len(seeds), desc="evaluate", unit="episode") if progress is True else None
    per_seed, trajs = [], []
    try:
        for seed in seeds:
            traj = rollout(env, pol, seed=seed, max_steps=max_steps, progress=steps)
            row = {"seed": int(seed), **episode_summary(traj), "termination_reason": traj["termination_reason"]}
            per_seed.append(row)
            if return_trajectories:
                trajs.append(traj)
            if bar is not None:
                bar.update(1)
    finally:
        if bar is not None:
            bar.close()
    keys = [k for k in per_seed[0] if k not in ("seed", "termination_reason")]
    summary = {k: mean_ci([r[k] for r in per_seed]) for k in keys}
    cfg = getattr(getattr(env, "unwrapped", env), "config", None)
    sources = random_sources(cfg) if cfg is not None else None
    deterministic = sources == []
    if deterministic and len(seeds) > 1:
        same = [k for k in keys if len({repr(r[k]) for r in per_seed}) == 1]
        for k in same:  # n copies of one episode: no spread to estimate, not a spread of 0
            summary[k]["ci95"] = summary[k]["std"] = None
        warnings.warn(f"evaluate_policy: scenario {getattr(cfg, 'scenario', '?')!r} is deterministic (no initial-pose "
                      f"noise, random disturbance, sensor noise, dropout or robot randomization), so the {len(seeds)} "
                      f"seeds {'gave identical episodes' if len(same) == len(keys) else 'differ only by the policy'}; "
                      "ci95 is None where the values are identical. Set init_pose_noise (or another random source) "
                      "for a spread over seeds.", stacklevel=2)
    out = {"per_seed": per_seed, "summary": summary, "seeds": seeds, "deterministic": deterministic,
           "random_sources": sources}
    if return_trajectories:
        out["trajectories"] = trajs
    return out

