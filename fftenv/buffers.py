"""Recycled step arrays: a step's large fresh arrays come from a few kept buffers that nothing else holds.

At B = 4096 a step allocates about 4 MB of fresh arrays (the new state, the observation, the reward terms).
glibc gives the freed pages back to the system between steps and the next step maps them afresh: about
450 minor page faults a step, 1.5-2 ms of a 10 ms step on the AMD kind (``benchmarks/README.md``). A
:class:`Recycler` hands out such an array again only when its own reference is the only one left
(CPython's reference count; a view, a tensor made by ``torch.from_numpy`` or a memoryview each hold
one): an array handed out is never changed while anything refers to it. The contents of a recycled
array are stale, as ``np.empty``'s are undefined: every caller writes all of it.
"""

from __future__ import annotations

import sys

import numpy as np

__all__ = ["Recycler"]


def _counts(ring: list) -> list[int]:
    """The reference count of each array of ``ring``, seen from one place (the ring's slot, the loop's name
    and the call's argument)."""
    return [sys.getrefcount(a) for a in ring]


_UNHELD = _counts([np.empty(0)])[0]  # the count of an array only the ring holds


class Recycler:
    """Per key, up to ``depth`` arrays of one shape and dtype; :meth:`empty` returns one that only the
    recycler holds, or a new one (kept if there is room). ``enabled=False``: always a new one (small
    arrays come from malloc's heap without page faults, and the look-up would cost more than it saves)."""

    def __init__(self, depth: int = 3, enabled: bool = True):
        self.depth = int(depth)
        self.enabled = bool(enabled)
        self._rings: dict[tuple, list[np.ndarray]] = {}

    def __getstate__(self):  # a copied or pickled simulator takes no kept arrays along
        return {"depth": self.depth, "enabled": self.enabled, "_rings": {}}

    def empty(self, name: str, shape: tuple, dtype=np.float64) -> np.ndarray:
        """An array of ``shape`` and ``dtype`` that nothing outside this recycler refers to (contents undefined)."""
        if not self.enabled:
            return np.empty(shape, dtype)
        key = (name, shape, dtype)
        ring = self._rings.get(key)
        if ring is None:
            ring = self._rings[key] = []
        for a, n in zip(ring, _counts(ring)):
            if n <= _UNHELD:
                return a
        a = np.empty(shape, dtype)
        if len(ring) < self.depth:
            ring.append(a)
        return a
