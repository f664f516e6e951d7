"""The message interface the controller and the env share: :class:`Mailbox` (ideal links
along the graph's edges) and :class:`LinkMailbox` (the env's communication model: delays,
packet losses, switching graphs). Controllers (``baselines``) and the env import it from here."""

from __future__ import annotations

import numpy as np

from .observations import neighbour_table

__all__ = ["Mailbox", "LinkMailbox"]


class Mailbox:
    """Message routing along the graph's edges: robot i reads only its in-neighbours' messages.

    Each robot publishes a message (named fields, arrays ``(B, N)``); :meth:`deliver` returns,
    per field, robot i's inbox ``(B, N, K)``: slot k holds the message of in-neighbour
    ``slots[i, k]`` (``adjacency[i, j] > 0``), empty slots hold 0 and have weight 0.
    ``weights (N, K)`` are the edge weights ``a_ij`` of the slots.

    This is the single place where information crosses between robots; subclass it (override
    :meth:`deliver`, and :meth:`reset`) to add delays, dropouts or noise on the links.
    """

    def __init__(self, adjacency: np.ndarray, n_slots: int | None = None):
        A = np.asarray(adjacency, dtype=float)
        k = max(1, int((A > 0).sum(axis=1).max(initial=0))) if n_slots is None else int(n_slots)
        self.adjacency = A
        self.slots, self.mask = neighbour_table(A, k)  # (N, K) sender index, 1 if the slot is used
        self.weights = A[np.arange(A.shape[0])[:, None], self.slots] * self.mask  # (N, K) a_ij

    def reset(self) -> None:
        """Forget any link state (nothing to forget for ideal links)."""

    def deliver(self, messages: dict[str, np.ndarray], t=None) -> dict[str, np.ndarray]:
        """Route ``{field: (B, N)}`` to the receivers: ``{field: (B, N, K)}``."""
        return {k: v[:, self.slots] * self.mask for k, v in messages.items()}


class LinkMailbox:
    """Message routing that honours the env's communication model (``comm``): the same per-edge
    delays, packet losses (the receiver keeps the last message it got) and switching graphs as
    the neighbour data in the observations. Interface of :class:`Mailbox`
    (``slots``, ``mask``, ``weights``, ``reset()``, ``deliver(messages)``); reads
    :meth:`fftenv.simulator.FormationSim.links` of ``sim`` at every call, so call ``deliver`` once
    per env step, after the step (as a controller does)."""

    def __init__(self, sim, adjacency=None):
        self.sim = sim
        self.slots = sim.obs_builder.nbr_idx
        self.mask = sim.obs_builder.nbr_mask
        self.reset()

    @property
    def weights(self) -> np.ndarray:
        return self.sim.links()["weights"]

    def reset(self) -> None:
        self._hist, self._last, self._head = None, None, 0

    def deliver(self, messages: dict, t=None) -> dict:
        links = self.sim.links()
        delay, ok = links["delay"], links["delivered"]
        L = int(delay.max(initial=0)) + 1
        if self._hist is None or any(v.shape[0] != self._hist[k].shape[1] for k, v in messages.items()):
            self._hist = {k: np.repeat(np.asarray(v, float)[None], L, axis=0) for k, v in messages.items()}
            self._last = {k: v[:, self.slots] * self.mask for k, v in messages.items()}
            self._head = 0
            return {k: v.copy() for k, v in self._last.items()}
        self._head += 1
        out = {}
        for k, v in messages.items():
            h = self._hist[k]
            h[self._head % L] = v
            cand = h[(self._head - delay) % L, np.arange(v.shape[0])[:, None, None], self.slots[None]]
            self._last[k] = np.where(ok, cand, self._last[k]) * self.mask
            out[k] = self._last[k].copy()
        return out
