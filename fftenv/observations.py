"""Per-robot observations over the graph's in-neighbours, padded to a fixed number of slots.

Layout of robot i's observation (``obs_mode="output"``; ``"full"`` appends ``v, omega``).
``OBS_FIELDS`` names every slice; :func:`layout` returns ``{name: slice}`` for a config.
"""

from __future__ import annotations

import numpy as np

from .numerics import wrap_angle

__all__ = ["OWN_FIELDS", "SLOT_FIELDS", "layout", "obs_dim", "neighbour_table"]

#: (name, width, meaning) of the robot's own block, in order
OWN_FIELDS = (
    ("x", 1, "measured x_i [m]"),
    ("y", 1, "measured y_i [m]"),
    ("theta", 1, "measured heading theta_i wrapped to [-pi, pi) [rad]"),
    ("cos_theta", 1, "cos(theta_i)"),
    ("sin_theta", 1, "sin(theta_i)"),
    ("e_p", 2, "formation error e_i^p of (22) [m]"),
    ("hears_leader", 1, "a_i0 (1 if robot i hears the virtual leader)"),
    ("leader_slot", 2, "a_i0 (p_r(phi) + p_id - p_i): vector to the own slot [m] (0 if a_i0 = 0)"),
    ("leader_ff", 2, "a_i0 (dp_r/dphi) v_s: the leader's nominal velocity, the feed-forward of (24) [m/s]"),
    ("omega_s", 1, "a_i0 omega_s: the leader's path-speed correction of (27) [1/s]"),
    ("offset", 2, "own formation offset p_id [m]"),
)
#: (name, width, meaning) of each neighbour slot
SLOT_FIELDS = (
    ("mask", 1, "1 if the slot holds an in-neighbour j, else 0 (and the slot is all zeros)"),
    ("rel_pos", 2, "p_j - p_i [m]"),
    ("rel_heading", 2, "cos(theta_j - theta_i), sin(theta_j - theta_i)"),
    ("rel_offset", 2, "p_jd - p_id, the desired p_j - p_i [m]"),
)
FULL_FIELDS = (("v", 1, "true linear velocity v_i [m/s] (obs_mode='full' only)"),
               ("omega", 1, "true angular velocity omega_i [rad/s] (obs_mode='full' only)"))
OWN_DIM = sum(w for _, w, _ in OWN_FIELDS)
SLOT_DIM = sum(w for _, w, _ in SLOT_FIELDS)


def obs_dim(n_slots: int, obs_mode: str) -> int:
    return OWN_DIM + n_slots * SLOT_DIM + (2 if obs_mode == "full" else 0)


def layout(n_slots: int, obs_mode: str) -> dict[str, slice]:
    """``{name: slice}``; neighbour fields are named ``nbr{k}_{field}`` for k = 0..K-1."""
    out, i = {}, 0
    for name, w, _ in OWN_FIELDS:
        out[name] = slice(i, i + w)
        i += w
    for k in range(n_slots):
        for name, w, _ in SLOT_FIELDS:
            out[f"nbr{k}_{name}"] = slice(i, i + w)
            i += w
    if obs_mode == "full":
        for name, w, _ in FULL_FIELDS:
            out[name] = slice(i, i + w)
            i += w
    return out


def neighbour_table(adjacency: np.ndarray, n_slots: int) -> tuple[np.ndarray, np.ndarray]:
    """Padded in-neighbour indices ``(N, K)`` (padding points at the robot itself) and mask ``(N, K)``."""
    n = adjacency.shape[0]
    idx = np.tile(np.arange(n)[:, None], (1, n_slots))
    mask = np.zeros((n, n_slots))
    for i in range(n):
        nb = np.flatnonzero(adjacency[i] > 0)
        idx[i, :len(nb)] = nb
        mask[i, :len(nb)] = 1.0
    return idx, mask


class ObservationBuilder:
    """Builds ``(B, N, D)`` observations from measurements; constants are precomputed once."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.K = cfg.neighbour_slots
        self.full = cfg.obs_mode == "full"
        self.dim = obs_dim(self.K, cfg.obs_mode)
        # slots on the union of every graph the robots may use (a switching schedule's too)
        self.nbr_idx, self.nbr_mask = neighbour_table(getattr(cfg, "comm_adjacency", cfg.graph.adjacency), self.K)
        self.pin = cfg.graph.pinning
        self.hear = (self.pin > 0).astype(float)
        self.rel_offset = (cfg.formation[self.nbr_idx] - cfg.formation[:, None, :]) * self.nbr_mask[..., None]
        self.L = layout(self.K, cfg.obs_mode)
        self._any_hear = bool(np.any(self.hear))
        self._template = self._make_template()

    def __call__(self, pose, vel, e_p, p_r, tangent, omega_s, out=None, nbr_pose=None, nbr_mask=None):
        """pose: ``(B, N, 3)`` measured ``[x, y, theta]``; vel: ``(B, N, 2)`` true ``[v, omega]``;
        e_p: ``(B, N, 2)``; p_r, tangent: ``(B, 2)``; omega_s: ``(B,)``; nbr_pose: ``(B, N, K, 3)``
        the neighbours' poses as received (default: ``pose`` of the slot's robot); nbr_mask:
        ``(B, N, K)`` the slots whose link is active (default: the graph's)."""
        B, N = pose.shape[:2]
        if out is None:
            out = np.empty((B, N, self.dim))
        out[...] = self._template  # the constant entries: hears_leader, offset, masks, rel_offset
        K, hear = self.K, self.hear[None, :, None]
        th = pose[..., 2]
        out[..., 0:2] = pose[..., :2]
        out[..., 2] = wrap_angle(th)
        np.cos(th, out=out[..., 3])
        np.sin(th, out=out[..., 4])
        out[..., 5:7] = e_p
        if self._any_hear:
            out[..., 8:10] = hear * (p_r[:, None, :] + self.cfg.formation - pose[..., :2])
            out[..., 10:12] = hear * (self.cfg.leader.v_s * tangent[:, None, :])
            out[..., 12] = self.hear * omega_s[:, None]
        # neighbour slots, (B, N, K, 7)
        slots = out[..., OWN_DIM:OWN_DIM + K * SLOT_DIM].reshape(B, N, K, SLOT_DIM)
        m = self.nbr_mask if nbr_mask is None else nbr_mask.astype(float)
        if nbr_mask is not None:
            slots[..., 0] = m
            slots[..., 5:7] = self.rel_offset * m[..., None]
        pj = pose[:, self.nbr_idx, :] if nbr_pose is None else nbr_pose  # (B, N, K, 3)
        slots[..., 1:3] = (pj[..., :2] - pose[:, :, None, :2]) * m[..., None]
        dth = pj[..., 2] - th[..., None]
        np.multiply(np.cos(dth), m, out=slots[..., 3])
        np.multiply(np.sin(dth), m, out=slots[..., 4])
        if self.full:
            out[..., -2:] = vel
        return out

    def _make_template(self):
        t = np.zeros((self.cfg.n_robots, self.dim))
        t[:, 7] = self.hear
        t[:, 13:15] = self.cfg.formation
        slots = t[:, OWN_DIM:OWN_DIM + self.K * SLOT_DIM].reshape(self.cfg.n_robots, self.K, SLOT_DIM)
        slots[..., 0] = self.nbr_mask
        slots[..., 5:7] = self.rel_offset
        return t
