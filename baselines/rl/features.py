"""The policy features of the RL pipeline (pure NumPy: no SB3, no torch).

:class:`FeatureBuilder` turns the env's raw per-robot observations into the features the SB3
vector envs (:mod:`baselines.rl.vec_env`) train on and :class:`~baselines.rl.policies.SB3Policy`
acts on: body-frame geometry, finite differences over the policy period, a disturbance estimate
and the last applied torque. :class:`FrameStack` keeps a policy's last feature vectors the way
SB3's ``VecFrameStack`` stacked them in training.
"""

from __future__ import annotations

import numpy as np

from fftenv.dynamics import RobotParams
from fftenv.numerics import wrap_angle
from fftenv.observations import layout

__all__ = ["FEATURE_KINDS", "FeatureBuilder", "FrameStack"]

FEATURE_KINDS = ("body", "raw")


def _rot(v, c, s):
    """World-frame vectors ``v (..., 2)`` into the body frame of heading ``(c, s) (...)``."""
    return np.stack((c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]), axis=-1)


class FeatureBuilder:
    """Policy features of every robot from the env's raw observations, batch-first.

    ``builder(raw (B, N, D), last_action (B, N, 2)) -> (B, N, F)``; the builder keeps the
    previous raw observation of each formation to form finite differences over the control
    period ``dt``, and :meth:`reset` clears that history for formations that start a new episode
    (their differences are then zero). Only what the robot's observation holds is used, so the
    features respect the graph like the raw observation does.

    ``kind="raw"``: the raw observation, plus the last action (``F = D + 2``).
    ``kind="body"`` (default), in robot i's body frame (rotation by ``-theta_i``):

    ============================ ===== ===========================================================
    feature                      width meaning
    ============================ ===== ===========================================================
    e_p                          2     formation error (22), body frame
    leader_slot, leader_ff       2+2   vector to own slot and the leader's nominal velocity (a_i0)
    hears_leader                 1     a_i0
    per slot k: mask, rel_pos,   7     neighbour j: mask, p_j - p_i (body), cos/sin(theta_j -
    rel_heading, rel_offset,     (+1)  theta_i), p_jd - p_id (body), and with the env's
    (v)                                ``obs_messages`` its sent speed v_j (the controller's message)
    vel                          2     (p_i(t) - p_i(t - dt)) / dt, body frame (about [v_i, 0])
    omega                        1     wrap(theta_i(t) - theta_i(t - dt)) / dt
    accel                        3     (vel, omega)(t) - (vel, omega)(t - dt), over dt
    sigma                        2     disturbance estimate: accel minus the nominal model's
                                       (Table 1) response to the applied torque,
                                       ``(accel_v - a1 tau_v, accel_omega - a2 tau_omega)``
    d_e_p, d_leader_slot         2+2   finite differences of e_p and leader_slot, body frame
    per slot k: d_rel_pos,       3     finite differences of p_j - p_i (body) and of
    d_rel_heading                      theta_j - theta_i
    target_vel                   2     the feed-forward of the guidance law (24) from these
                                       estimates: ``(a_i0 v_slot + sum_k mask_k v_j) / s_i`` with
                                       ``v_slot = vel + d_leader_slot`` (the own slot's velocity)
                                       and ``v_j = vel + d_rel_pos_k`` (neighbour j's), body frame
    last_action                  2     the normalized torque applied over the last step
    per object slot k: mask,     5     (with ``object_slots`` M > 0, last) the k-th nearest object:
    rel_pos, clearance, radius         mask, centre - p_i (body), clearance, radius
    ============================ ===== ===========================================================

    ``F = 23 + 10 K + 5 M`` (``+ K`` with ``obs_messages``); :attr:`layout` maps each name to its slice. The leader's ``omega_s``
    is left out: ``target_vel`` already carries the slot's actual velocity, and ``omega_s`` is
    constant 0 under a ``fixed`` leader (a curriculum stage), where its normalization would
    degenerate. ``last_action`` is what the robot applied (in residual mode: controller
    plus correction), normalized by the training torque limits ``tau_max``; the torque behind
    ``accel`` is the mean of the last two (the differences are centred one step back). The absolute position and heading are left out (the task is invariant to
    them up to the path); VecNormalize standardizes the scales.
    """

    def __init__(self, cfg, batch_size: int, kind: str = "body", dt: float | None = None):
        if kind not in FEATURE_KINDS:
            raise ValueError(f"features must be one of {FEATURE_KINDS}, got {kind!r}")
        self.kind = kind
        self.B, self.N, self.K = int(batch_size), cfg.n_robots, cfg.neighbour_slots
        self.M = int(cfg.object_slots)
        self.messages = bool(cfg.obs_messages)
        self.L = layout(self.K, cfg.obs_mode, self.M, self.messages)
        self.D = max(s.stop for s in self.L.values())
        self.dt = float(cfg.control_dt if dt is None else dt)
        self._slot_fields = ("mask", "rel_pos", "rel_heading", "rel_offset") + (("v",) if self.messages else ())
        self.dim = self.D + 2 if kind == "raw" else 23 + (10 + self.messages) * self.K + 5 * self.M
        self.layout = self._layout()
        nominal = RobotParams().arrays(self.N)  # the model knowledge of the controller: Table 1
        tmax = np.asarray(cfg.tau_ref, dtype=float)  # tau_max, or its default when None
        self._gain = np.stack((nominal["a1"] * tmax[0], nominal["a2"] * tmax[1]), axis=-1)  # (N, 2)
        self._prev_act = np.zeros((self.B, self.N, 2))
        self._prev = np.zeros((self.B, self.N, self.D))
        self._prev_vel = np.zeros((self.B, self.N, 3))
        self._have = np.zeros(self.B, dtype=bool)  # a previous observation exists (same episode)
        self._have_vel = np.zeros(self.B, dtype=bool)

    def _layout(self) -> dict:
        if self.kind == "raw":
            return {"raw": slice(0, self.D), "last_action": slice(self.D, self.D + 2)}
        names = [("e_p", 2), ("leader_slot", 2), ("leader_ff", 2), ("hears_leader", 1)]
        width = {"mask": 1, "rel_pos": 2, "rel_heading": 2, "rel_offset": 2, "v": 1}
        names += [(f"nbr{k}_{n}", width[n]) for k in range(self.K) for n in self._slot_fields]
        names += [("vel", 2), ("omega", 1), ("accel", 3), ("sigma", 2), ("d_e_p", 2), ("d_leader_slot", 2)]
        names += [(f"nbr{k}_{n}", w) for k in range(self.K) for n, w in (("d_rel_pos", 2), ("d_rel_heading", 1))]
        names += [("target_vel", 2), ("last_action", 2)]
        names += [(f"obj{k}_{n}", w) for k in range(self.M)
                  for n, w in (("mask", 1), ("rel_pos", 2), ("clearance", 1), ("radius", 1))]
        out, i = {}, 0
        for n, w in names:
            out[n] = slice(i, i + w)
            i += w
        assert i == self.dim
        return out

    def reset(self, index=None) -> None:
        """Forget the history of formations ``index`` (all when None)."""
        idx = slice(None) if index is None else index
        self._have[idx] = False
        self._have_vel[idx] = False
        self._prev_act[idx] = 0.0

    def prime(self, index, raw: np.ndarray) -> None:
        """Start the history of formations ``index`` at ``raw`` (the first observation of an episode)."""
        self._prev[index] = raw[index]
        self._have[index] = True
        self._have_vel[index] = False

    def __call__(self, raw: np.ndarray, last_action: np.ndarray, update: bool = True) -> np.ndarray:
        raw = np.asarray(raw, dtype=float)
        if self.kind == "raw":
            return np.concatenate((raw, last_action), axis=-1).astype(np.float32)
        L, K, dt = self.L, self.K, self.dt
        g = lambda name, r=raw: r[..., L[name]]  # noqa: E731
        th = g("theta")[..., 0]
        c, s = g("cos_theta")[..., 0], g("sin_theta")[..., 0]
        have = self._have[:, None, None]
        prev = np.where(have, self._prev, raw)
        cur = [_rot(g("e_p"), c, s), _rot(g("leader_slot"), c, s), _rot(g("leader_ff"), c, s),
               g("hears_leader")]
        for k in range(K):
            cur += [g(f"nbr{k}_mask"), _rot(g(f"nbr{k}_rel_pos"), c, s), g(f"nbr{k}_rel_heading"),
                    _rot(g(f"nbr{k}_rel_offset"), c, s)]
            if self.messages:  # a speed: frame-free
                cur.append(g(f"nbr{k}_v"))
        pos = raw[..., [L["x"].start, L["y"].start]]
        ppos = prev[..., [L["x"].start, L["y"].start]]
        vel = np.concatenate((_rot((pos - ppos) / dt, c, s),
                              (wrap_angle(th - prev[..., L["theta"].start]) / dt)[..., None]), axis=-1)
        hv = self._have_vel[:, None, None] & have
        accel = np.where(hv, (vel - self._prev_vel) / dt, 0.0)
        last_action = np.asarray(last_action, dtype=float)
        applied = 0.5 * (last_action + self._prev_act) * self._gain
        sigma = np.where(hv, np.stack((accel[..., 0], accel[..., 2]), axis=-1) - applied, 0.0)
        d_slot = _rot((g("leader_slot") - g("leader_slot", prev)) / dt, c, s)
        der = [vel, accel, sigma, _rot((g("e_p") - g("e_p", prev)) / dt, c, s), d_slot]
        hear = g("hears_leader")
        v_own = vel[..., :2]
        target = hear * (v_own + d_slot)
        weight = hear.copy()
        for k in range(K):
            d_rel = _rot((g(f"nbr{k}_rel_pos") - g(f"nbr{k}_rel_pos", prev)) / dt, c, s)
            m = g(f"nbr{k}_mask")
            target = target + m * (v_own + d_rel)
            weight = weight + m
        target = target / np.maximum(weight, 1.0)
        for k in range(K):
            hd = g(f"nbr{k}_rel_heading")
            phd = g(f"nbr{k}_rel_heading", prev)
            dang = np.arctan2(hd[..., 1] * phd[..., 0] - hd[..., 0] * phd[..., 1],
                              hd[..., 0] * phd[..., 0] + hd[..., 1] * phd[..., 1])
            der += [_rot((g(f"nbr{k}_rel_pos") - g(f"nbr{k}_rel_pos", prev)) / dt, c, s), (dang / dt)[..., None]]
        objs = []
        for k in range(self.M):  # last, so that a layout without objects is a prefix (a warm start's zero inputs)
            objs += [g(f"obj{k}_mask"), _rot(g(f"obj{k}_rel_pos"), c, s), g(f"obj{k}_clearance"), g(f"obj{k}_radius")]
        out = np.concatenate(cur + der + [target, last_action] + objs, axis=-1)
        if update:
            self._have_vel[:] = self._have
            self._prev_vel[:] = vel
            self._prev_act[:] = last_action
            self._prev[:] = raw
            self._have[:] = True
        return out.astype(np.float32)

    def update_rows(self, raw: np.ndarray, last_action: np.ndarray, rows) -> np.ndarray:
        """The features of every formation, like ``builder(raw, last_action)``, but only the
        formations ``rows`` (boolean ``(B,)``) advance their history; the others keep theirs (a
        policy that decides at different steps in different formations)."""
        keep = ~np.asarray(rows, dtype=bool)
        history = (self._prev, self._have, self._prev_vel, self._have_vel, self._prev_act)
        saved = [h[keep].copy() for h in history]
        out = self(raw, last_action, update=True)
        for h, s in zip(history, saved):
            h[keep] = s
        return out


class FrameStack:
    """The last ``n`` observation vectors of each of ``rows`` policy inputs, concatenated oldest
    first and newest last: what SB3's ``VecFrameStack`` (``StackedObservations`` over the last axis
    of a 1-D ``Box``) fed the model in training, replicated for a policy that acts outside SB3.

    As SB3 does, an episode's stack starts at zeros with its first observation last (:meth:`reset`,
    then the first :meth:`push`), and each later observation shifts the older ones towards the front
    and drops the oldest. The stack has the observations' dtype, as SB3's has the space's (float32).
    """

    def __init__(self, rows: int, dim: int, n: int, dtype=np.float32):
        self.n, self.dim = int(n), int(dim)
        self.buf = np.zeros((int(rows), self.n * self.dim), dtype=dtype)

    def reset(self, rows=None) -> None:
        """Start new episodes in ``rows`` (a boolean mask; all when None): their stacks are zeros."""
        self.buf[slice(None) if rows is None else np.asarray(rows, dtype=bool)] = 0

    def push(self, x: np.ndarray, rows=None) -> np.ndarray:
        """Append ``x (rows, dim)`` as the newest frame of ``rows`` (a boolean mask; all when None:
        the others keep their stacks, a policy that decides at different steps in different
        formations) and return every row's stack ``(rows, n * dim)`` (a copy)."""
        x = np.asarray(x).reshape(self.buf.shape[0], self.dim)
        m = slice(None) if rows is None else np.asarray(rows, dtype=bool)
        self.buf[m] = np.roll(self.buf[m], -self.dim, axis=-1)
        self.buf[m, -self.dim:] = x[m]
        return self.buf.copy()
