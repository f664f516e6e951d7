"""Per-robot observations over the graph's in-neighbours, padded to a fixed number of slots.

Layout of robot i's observation: the own block, the neighbour slots, ``v, omega`` with
``obs_mode="full"``, the nearest-object slots, and with ``obs_messages`` each neighbour slot's
:data:`MESSAGE_FIELDS` last (so every other field keeps its offset with the option on or off).
:func:`layout` returns ``{name: slice}`` for a config.
"""

from __future__ import annotations

import numpy as np

from .numerics import jit, wrap_angle
from .obstacles import OBJECT_DIM, OBJECT_FIELDS

__all__ = ["OWN_FIELDS", "SLOT_FIELDS", "MESSAGE_FIELDS", "layout", "obs_dim", "reslot_index", "neighbour_table",
           "write_own", "write_slot"]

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
#: (name, width, meaning) of each neighbour slot's message fields (``obs_messages``), after the rest: what
#: the paper's controller receives from an in-neighbour besides its pose. Its messages are (v-hat_j,
#: theta-hat_j); the heading is already in ``rel_heading``, so the speed is the one field to add. omega_j is
#: left out: (24) does not use it, and a policy given it would know more than the controller.
MESSAGE_FIELDS = (
    ("v", 1, "v_j, neighbour j's forward speed as it measured and sent it (the sensor's delay, the links' "
             "delay and losses) [m/s]"),
)
OWN_DIM = sum(w for _, w, _ in OWN_FIELDS)
SLOT_DIM = sum(w for _, w, _ in SLOT_FIELDS)
MESSAGE_DIM = sum(w for _, w, _ in MESSAGE_FIELDS)


def obs_dim(n_slots: int, obs_mode: str, object_slots: int = 0, messages: bool = False) -> int:
    return (OWN_DIM + n_slots * SLOT_DIM + (2 if obs_mode == "full" else 0) + object_slots * OBJECT_DIM
            + (n_slots * MESSAGE_DIM if messages else 0))


def layout(n_slots: int, obs_mode: str, object_slots: int = 0, messages: bool = False) -> dict[str, slice]:
    """``{name: slice}``; neighbour fields are named ``nbr{k}_{field}`` for k = 0..K-1, the nearest-object
    slots (:data:`fftenv.obstacles.OBJECT_FIELDS`) ``obj{k}_{field}``, then with ``messages`` the neighbour
    slots' :data:`MESSAGE_FIELDS` ``nbr{k}_{field}``."""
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
    for k in range(object_slots):
        for name, w, _ in OBJECT_FIELDS:
            out[f"obj{k}_{name}"] = slice(i, i + w)
            i += w
    for k in range(n_slots if messages else 0):
        for name, w, _ in MESSAGE_FIELDS:
            out[f"nbr{k}_{name}"] = slice(i, i + w)
            i += w
    return out


def reslot_index(k_from: int, k_to: int, obs_mode: str, object_slots: int = 0,
                 messages: bool = False) -> tuple[np.ndarray, np.ndarray, int]:
    """``(src, dst, D_to)``: an observation with ``k_from`` neighbour slots in the layout of ``k_to`` is
    ``out = zeros(D_to); out[..., dst] = obs[..., src]``. Every field of the same name is copied; slots
    beyond ``k_from`` stay zero and those beyond ``k_to`` are dropped. This is exact when the dropped slots
    are empty: used slots come first and empty ones are all zeros."""
    a = layout(k_from, obs_mode, object_slots, messages)
    b = layout(k_to, obs_mode, object_slots, messages)
    pairs = [(i, j) for name, sl in b.items() if name in a
             for i, j in zip(range(a[name].start, a[name].stop), range(sl.start, sl.stop))]
    src, dst = (np.array(x, dtype=np.int64) for x in zip(*pairs))
    return src, dst, obs_dim(k_to, obs_mode, object_slots, messages)


_OWN = layout(0, "output")
# the fields' offsets, for compiled code (module-level ints are compile-time constants in numba)
X, Y, THETA, COS, SIN, E_P, HEARS, LEADER_SLOT, LEADER_FF, OMEGA_S, OFFSET = (
    _OWN[name].start for name, _, _ in OWN_FIELDS)
_SLOT = {name: i for name, i in zip((n for n, _, _ in SLOT_FIELDS),
                                      np.cumsum([0] + [w for _, w, _ in SLOT_FIELDS])[:-1].tolist())}
S_MASK, S_REL_POS, S_REL_HEADING, S_REL_OFFSET = (_SLOT[n] for n in ("mask", "rel_pos", "rel_heading", "rel_offset"))


@jit(inline=True)
def write_own(row, x, y, theta, c, s, ex, ey, a_i0, slot_x, slot_y, ff_x, ff_y, omega_s, off_x, off_y):
    """The robot's own block of the observation (:data:`OWN_FIELDS`) into ``row``."""
    row[X], row[Y], row[THETA] = x, y, wrap_angle(theta)
    row[COS], row[SIN] = c, s
    row[E_P], row[E_P + 1] = ex, ey
    hear = 1.0 if a_i0 > 0.0 else 0.0
    row[HEARS] = hear
    row[LEADER_SLOT], row[LEADER_SLOT + 1] = hear * slot_x, hear * slot_y
    row[LEADER_FF], row[LEADER_FF + 1] = hear * ff_x, hear * ff_y
    row[OMEGA_S] = hear * omega_s
    row[OFFSET], row[OFFSET + 1] = off_x, off_y


@jit(inline=True)
def write_slot(row, k, m, dx, dy, cos_rel, sin_rel, off_x, off_y):
    """Neighbour slot ``k`` (:data:`SLOT_FIELDS`) into ``row``, every entry times the mask ``m`` (0 or 1)."""
    base = OWN_DIM + k * SLOT_DIM
    row[base + S_MASK] = m
    row[base + S_REL_POS], row[base + S_REL_POS + 1] = dx * m, dy * m
    row[base + S_REL_HEADING], row[base + S_REL_HEADING + 1] = cos_rel * m, sin_rel * m
    row[base + S_REL_OFFSET], row[base + S_REL_OFFSET + 1] = off_x * m, off_y * m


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
    """The observation's constants for a config: its size, layout and the neighbour slots (the
    observation itself is written by :mod:`fftenv.outputs` with :func:`write_own` and :func:`write_slot`)."""

    def __init__(self, cfg):
        self.cfg = cfg
        self.K = cfg.neighbour_slots
        self.full = cfg.obs_mode == "full"
        self.n_objects = getattr(cfg, "object_slots", 0)
        self.messages = bool(getattr(cfg, "obs_messages", False))
        self.base_dim = obs_dim(self.K, cfg.obs_mode)  # what fftenv.outputs writes; the object slots follow
        self.dim = obs_dim(self.K, cfg.obs_mode, self.n_objects, self.messages)
        # slots on the union of every graph the robots may use (a switching schedule's too)
        self.nbr_idx, self.nbr_mask = neighbour_table(getattr(cfg, "comm_adjacency", cfg.graph.adjacency), self.K)
        self.pin = cfg.graph.pinning
        self.hear = (self.pin > 0).astype(float)
        self.rel_offset = (cfg.formation[self.nbr_idx] - cfg.formation[:, None, :]) * self.nbr_mask[..., None]
        self.L = layout(self.K, cfg.obs_mode, self.n_objects, self.messages)
