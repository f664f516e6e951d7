"""The info contract shared by the four views and the global state.

Every per-agent info value is a number or a fixed-shape numeric array (what TorchRL, BenchMARL
and Tianshou stack into tensors). One rule links the views: for a per-agent key ``k`` of shape
``S`` (:data:`INFO_FIELDS`), the parallel and AEC envs give ``infos[agent][k]`` of shape ``S``,
the Gymnasium env ``info[k]`` of shape ``(N, *S)`` (robot 1 first) and the vector env
``infos[k]`` of shape ``(num_envs, N, *S)``, all with the same dtype.
"""

from __future__ import annotations

import numpy as np

from .rewards import TERM_NAMES
from .termination import TERMINATION_REASONS, Termination, TerminationCode, termination_reason

__all__ = ["TerminationCode", "TERMINATION_REASONS", "termination_reason", "INFO_FIELDS", "INFO_KEYS",
           "info_arrays", "STATE_ROBOT_FIELDS", "STATE_GLOBAL_FIELDS", "state_layout", "state_bounds", "global_state"]


_F, _I = np.dtype(np.float64), np.dtype(np.int64)
#: (key, per-agent shape, dtype, meaning), in the order the infos hold them
INFO_FIELDS = (
    ("t", (), _F, "simulated time [s]"),
    ("state", (5,), _F, "true [x, y, theta, v, omega]"),
    ("disturbance", (2,), _F, "(d_v, d_omega) at t"),
    ("sigma", (2,), _F, "true lumped disturbance (sigma_v, sigma_omega) of (5)-(6)"),
    ("tau", (2,), _F, "applied torques over the last step [N m]"),
    ("e_p", (2,), _F, "formation error (22), from true positions [m]"),
    ("slot_error", (2,), _F, "p_i - p_r - p_id [m]"),
    ("phi", (), _F, "the leader's path parameter"),
    ("omega_s", (), _F, "the leader's path-speed correction of (27) [1/s]"),
    ("n_clipped", (), _I, "actions of this agent clipped so far in the episode"),
    *((f"reward_{k}", (), _F, f"cost term c_{k} of the reward (unweighted)") for k in TERM_NAMES),
    ("termination_code", (), _I, "TerminationCode: " + ", ".join(f"{c.value} {c.reason or 'none'}" for c in Termination)),
)
INFO_KEYS = tuple(k for k, *_ in INFO_FIELDS)


_ALL_KEYS = frozenset(INFO_KEYS)


def info_arrays(sim, e_p, terms, index=None, keys=INFO_KEYS) -> dict[str, np.ndarray]:
    """The infos of the formations of ``sim`` as fresh arrays ``(B, N, *shape)`` of
    :data:`INFO_FIELDS`, from the ``e_p`` and ``terms`` that ``sim.outputs(index)`` returned (fresh arrays,
    handed out without a copy);
    ``index`` (a boolean mask): only those formations; ``keys``: only those infos (in
    :data:`INFO_KEYS` order; ``disturbance``, ``sigma`` and ``slot_error`` cost the most)."""
    N = sim.N
    want = _ALL_KEYS if keys is INFO_KEYS else frozenset(keys)
    sel = slice(None) if index is None else np.flatnonzero(index)
    fresh = index is not None  # fancy indexing copies; plain slicing gives views of what the simulator keeps
    out = {}
    if want & {"t", "phi", "omega_s"}:
        lead = sim.lead[sel]
        scal = np.empty((3, lead.shape[0], N))  # t, phi, omega_s: one fresh buffer, broadcast per robot
        scal[0] = sim.t[sel, None]
        scal[1:] = lead.T[:, :, None]
        out.update(t=scal[0], phi=scal[1], omega_s=scal[2])
    for k, v in (("state", sim.s), ("tau", sim.tau), ("n_clipped", sim.n_clipped)):  # only what is asked for
        if k in want:
            out[k] = v[sel] if fresh else v.copy()
    if "e_p" in want:
        out["e_p"] = np.asarray(e_p, dtype=float)  # fresh from sim.outputs()
    if "termination_code" in want:
        code = sim.code[sel]
        out["termination_code"] = tc = np.empty((code.shape[0], N), np.int64) if fresh else \
            sim.output_array("termination_code", (code.shape[0], N), np.int64)
        tc[:] = code[:, None]
    terms = np.asarray(terms, dtype=float)  # fresh from sim.outputs(): its slices are handed out, not copied
    for j, k in enumerate(TERM_NAMES):
        out[f"reward_{k}"] = terms[..., j]
    if want & {"disturbance", "sigma", "slot_error"}:
        out["disturbance"], out["sigma"], out["slot_error"] = (x[sel] for x in _diagnostics(sim))
    return {k: out[k] for k in keys}


def _diagnostics(sim):
    """``(disturbance, sigma, slot_error)``, each ``(B, N, 2)``: the disturbances of
    :mod:`fftenv.disturbances`, (5)-(6) of :func:`fftenv.dynamics.lumped` and the slot errors."""
    d = sim.disturbance(sim.t)
    return d, sim.lumped_disturbance(d), sim.slot_error()


# ------------------------------------------------------------------ global state
#: (name, width, meaning) of each robot's block of ``state()``, robot 1 first
STATE_ROBOT_FIELDS = (
    ("x", 1, "true x_i [m]"),
    ("y", 1, "true y_i [m]"),
    ("cos_theta", 1, "cos(theta_i)"),
    ("sin_theta", 1, "sin(theta_i)"),
    ("v", 1, "true linear velocity v_i [m/s]"),
    ("omega", 1, "true angular velocity omega_i [rad/s]"),
    ("e_p", 2, "formation error e_i^p of (22) [m]"),
    ("slot_error", 2, "p_i - p_r - p_id [m]"),
)
#: (name, width, meaning) of the block after the N robot blocks
STATE_GLOBAL_FIELDS = (
    ("phi", 1, "the leader's path parameter"),
    ("omega_s", 1, "the leader's path-speed correction of (27) [1/s]"),
    ("time_fraction", 1, "steps / max_cycles, in [0, 1] (the time left before truncation)"),
)
STATE_ROBOT_DIM = sum(w for _, w, _ in STATE_ROBOT_FIELDS)


def state_layout(n_robots: int) -> dict[str, slice]:
    """``{name: slice}`` of ``state()``: ``robot{i}_{field}`` for i = 1..N, then the global fields."""
    out, i = {}, 0
    for r in range(1, n_robots + 1):
        for name, w, _ in STATE_ROBOT_FIELDS:
            out[f"robot{r}_{name}"] = slice(i, i + w)
            i += w
    for name, w, _ in STATE_GLOBAL_FIELDS:
        out[name] = slice(i, i + w)
        i += w
    return out


def state_bounds(n_robots: int) -> tuple[np.ndarray, np.ndarray]:
    """``(low, high)`` float32 of ``env.state_space``, ``Box((10 N + 3,))``: unbounded but for
    the headings' cos/sin in [-1, 1] and ``time_fraction`` in [0, 1]."""
    L = state_layout(n_robots)
    dim = max(s.stop for s in L.values())
    low, high = np.full(dim, -np.inf, np.float32), np.full(dim, np.inf, np.float32)
    for name, sl in L.items():
        if name.endswith(("cos_theta", "sin_theta")):
            low[sl], high[sl] = -1.0, 1.0
        elif name == "time_fraction":
            low[sl], high[sl] = 0.0, 1.0
    return low, high


def global_state(sim, max_cycles: int) -> np.ndarray:
    """``(B, 10 N + 3)`` float32: the layout of :func:`state_layout` for every formation."""
    s = sim.s
    th = s[..., 2]
    per = np.concatenate([s[..., :2], np.cos(th)[..., None], np.sin(th)[..., None], s[..., 3:5],
                          sim.formation_error(), sim.slot_error()], axis=-1)
    tail = np.column_stack([sim.lead, np.minimum(sim.steps / max_cycles, 1.0)])
    return np.concatenate([per.reshape(sim.B, -1), tail], axis=1).astype(np.float32)
