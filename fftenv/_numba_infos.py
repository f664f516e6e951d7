"""The compiled physics diagnostics of the infos (numba): ``disturbance``, ``sigma`` and
``slot_error`` of every robot in one pass, the formulas of :func:`fftenv.disturbances.evaluate`,
:func:`fftenv.dynamics.lumped_disturbance` (with :func:`~fftenv.dynamics.model_terms`) and
:func:`fftenv.formation.slot_error` in their order of operations. NumPy builds them with inner
loops of length 2 (or K = 1 sinusoid), a quarter of a step at ``num_envs=4096``; this pass costs
a few percent. Import fails without numba (:func:`fftenv.infos.info_arrays` then uses NumPy)."""

from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def diagnostics(s, t, c, A, w, phi, p_d, p_r, m, inertia, c_v, c_omega, d, sig, slot):
    """``s (B, N, 5)``, ``t (B,)``, coefficients ``c (B, N, 2)``, ``A, w, phi (B, N, 2, K)``,
    ``p_d (N, 2)``, ``p_r (B, 2)``, robot parameters ``(B, N)``; writes ``d, sig, slot (B, N, 2)``."""
    B, N, K = s.shape[0], s.shape[1], A.shape[3]
    for b in range(B):
        tb = t[b]
        for i in range(N):
            for j in range(2):
                acc = 0.0
                for k in range(K):
                    acc += A[b, i, j, k] * math.sin(w[b, i, j, k] * tb + phi[b, i, j, k])
                d[b, i, j] = c[b, i, j] + acc
            sig[b, i, 0] = (-c_v[b, i] * s[b, i, 3] + d[b, i, 0]) / m[b, i]
            sig[b, i, 1] = (-c_omega[b, i] * s[b, i, 4] + d[b, i, 1]) / inertia[b, i]
            slot[b, i, 0] = s[b, i, 0] - p_d[i, 0] - p_r[b, 0]
            slot[b, i, 1] = s[b, i, 1] - p_d[i, 1] - p_r[b, 1]
