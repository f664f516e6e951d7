"""External disturbances ``d_i(t) = (d_v, d_omega)`` per robot.

Every family is a sum of sinusoids, ``d(t) = c + sum_k A_k sin(w_k t + phi_k)``, so one
vectorized evaluation serves all of them; a family only decides how the coefficients are
chosen (fixed, or drawn from the env's RNG at reset). Coefficients are arrays
``c: (N, 2)``, ``A, w, phi: (N, 2, K)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .limits import MAX_COMPONENTS, check_count
from .numerics import jit

__all__ = [
    "DISTURBANCE_TYPES",
    "SinusoidCoeffs", "Disturbance", "NoDisturbance", "PaperDisturbance", "ConstantDisturbance",
    "SinusoidDisturbance", "RandomDisturbance", "make_disturbance", "evaluate", "sinusoids", "advance",
]


@dataclass(frozen=True)
class SinusoidCoeffs:
    """``d(t) = c + sum_k A sin(w t + phi)``; ``c: (..., N, 2)``, others ``(..., N, 2, K)``."""

    c: np.ndarray
    A: np.ndarray
    w: np.ndarray
    phi: np.ndarray


@jit(inline=True)
def sinusoids(c, A, w, phi, t):
    """One channel of one robot at time ``t``: ``c + sum_k A_k sin(w_k t + phi_k)`` (``A, w, phi: (K,)``)."""
    acc = 0.0
    for k in range(A.shape[0]):
        acc += A[k] * math.sin(w[k] * t + phi[k])
    return c + acc


@jit(inline=True)
def advance(sn, cs, rc, rs):
    """The sinusoid's phase ``(sin a, cos a)`` moved on by ``dt``: ``(sin, cos)(a + w dt)`` by the
    angle-addition theorem with ``rc, rs = cos, sin(w dt)`` (so an integrator evaluates
    :func:`sinusoids` at equally spaced times without trigonometry)."""
    return sn * rc + cs * rs, cs * rc - sn * rs


@jit
def _evaluate(c, A, w, phi, t, out):
    for m in range(t.shape[0]):
        for b in range(t.shape[1]):
            for i in range(c.shape[1]):
                for ch in range(2):
                    out[m, b, i, ch] = sinusoids(c[b, i, ch], A[b, i, ch], w[b, i, ch], phi[b, i, ch], t[m, b])


def evaluate(coeffs: SinusoidCoeffs, t: np.ndarray) -> np.ndarray:
    """Disturbance at times ``t`` of shape ``(..., B)`` for coefficients batched as ``(B, N, 2[, K])``;
    returns ``(..., B, N, 2)`` (e.g. ``t: (T, B)`` evaluates T time points in one call): :func:`sinusoids`
    per robot and channel."""
    c = np.asarray(coeffs.c, float)
    lead = c.shape[:-2]  # () or (B,)
    cb = c.reshape((-1,) + c.shape[-2:])
    B = cb.shape[0]
    K = coeffs.A.shape[-1]
    Ab, wb, pb = (np.ascontiguousarray(np.asarray(x, float).reshape((B,) + cb.shape[1:] + (K,)))
                  for x in (coeffs.A, coeffs.w, coeffs.phi))
    tt = np.asarray(t, dtype=float)
    tshape = tt.shape[:-1] if lead else tt.shape
    tb = np.ascontiguousarray(np.broadcast_to(tt.reshape(tshape + (B,)) if lead else tt[..., None],
                                              tshape + (B,))).reshape(-1, B)
    out = np.empty((tb.shape[0], B) + cb.shape[1:])
    _evaluate(np.ascontiguousarray(cb), Ab, wb, pb, tb, out)
    return out.reshape(tshape + lead + cb.shape[1:])


class Disturbance:
    """Base class: ``sample(rng, n_robots)`` returns the coefficients for one formation."""

    name = "base"
    #: whether :meth:`sample` uses the RNG (documented seed semantics)
    random = False

    def sample(self, rng: np.random.Generator, n_robots: int) -> SinusoidCoeffs:  # pragma: no cover
        raise NotImplementedError

    def __repr__(self) -> str:
        fields = {k: v for k, v in vars(self).items() if not k.startswith("_")}
        return f"{type(self).__name__}({', '.join(f'{k}={v!r}' for k, v in fields.items())})"


def _zeros(n: int, k: int = 0) -> SinusoidCoeffs:
    z = np.zeros((n, 2, k))
    return SinusoidCoeffs(np.zeros((n, 2)), z, z.copy(), z.copy())


class NoDisturbance(Disturbance):
    """``d = 0``."""

    name = "none"

    def sample(self, rng, n_robots):
        return _zeros(n_robots)


class PaperDisturbance(Disturbance):
    """Section 4's four time functions, scaled by ``scale``; robot i uses ``d_{((i-1) mod 4) + 1}``.

    d1 = [4 cos t, 2 sin t], d2 = [2 + 4 sin 2t, 2 cos 2t],
    d3 = [-2 + 3 sin t, -1 + 2 cos 3t], d4 = [2 + 3 sin 4t, 1 + 2 cos 4t].
    """

    name = "paper"
    _C = np.array([[0.0, 0.0], [2.0, 0.0], [-2.0, -1.0], [2.0, 1.0]])
    _A = np.array([[4.0, 2.0], [4.0, 2.0], [3.0, 2.0], [3.0, 2.0]])
    _W = np.array([[1.0, 1.0], [2.0, 2.0], [1.0, 3.0], [4.0, 4.0]])
    # cos(x) = sin(x + pi/2)
    _P = np.array([[np.pi / 2, 0.0], [0.0, np.pi / 2], [0.0, np.pi / 2], [0.0, np.pi / 2]])

    def __init__(self, scale: float = 1.0):
        if not np.isfinite(scale) or scale < 0:
            raise ValueError(f"disturbance: scale must be finite and >= 0, got {scale!r}")
        self.scale = float(scale)

    def sample(self, rng, n_robots):
        idx = np.arange(n_robots) % 4
        return SinusoidCoeffs(self.scale * self._C[idx], self.scale * self._A[idx][..., None],
                              self._W[idx][..., None].copy(), self._P[idx][..., None].copy())


class ConstantDisturbance(Disturbance):
    """Constant ``d``: ``value`` (shape ``(2,)`` or ``(N, 2)``), or, if ``value`` is None, drawn
    uniformly from ``[-high, high]`` per robot and channel at each reset (seeded)."""

    name = "constant"

    def __init__(self, value=None, high=(2.0, 1.0)):
        self.value = None if value is None else np.asarray(value, dtype=float)
        self.high = np.asarray(high, dtype=float)
        if self.value is not None and (self.value.shape[-1:] != (2,) or self.value.ndim > 2
                                       or not np.all(np.isfinite(self.value))):
            raise ValueError(f"disturbance: constant value must be finite with shape (2,) or (N, 2), got {value!r}")
        if self.high.shape != (2,) or np.any(self.high < 0) or not np.all(np.isfinite(self.high)):
            raise ValueError(f"disturbance: high must be two finite values >= 0, got {high!r}")
        self.random = self.value is None

    def sample(self, rng, n_robots):
        out = _zeros(n_robots)
        if self.value is None:
            c = rng.uniform(-1.0, 1.0, size=(n_robots, 2)) * self.high
        else:
            if self.value.ndim == 2 and self.value.shape[0] != n_robots:
                raise ValueError(f"disturbance: constant value has {self.value.shape[0]} rows, n_robots={n_robots}")
            c = np.broadcast_to(self.value, (n_robots, 2)).copy()
        return SinusoidCoeffs(c, out.A, out.w, out.phi)


class SinusoidDisturbance(Disturbance):
    """A fixed sum of K sinusoids, the same for every robot:
    ``d = offset + sum_k amplitudes[k] * sin(freqs[k] t + phases[k])``, each entry shape ``(K, 2)``
    (``offset`` shape ``(2,)``); frequencies in rad/s."""

    name = "sinusoid"

    def __init__(self, amplitudes=((2.0, 1.0), (1.0, 0.5)), freqs=((1.0, 1.0), (3.0, 2.0)),
                 phases=None, offset=(0.0, 0.0)):
        self.amplitudes = np.atleast_2d(np.asarray(amplitudes, dtype=float))
        self.freqs = np.atleast_2d(np.asarray(freqs, dtype=float))
        self.phases = (np.zeros_like(self.amplitudes) if phases is None
                       else np.atleast_2d(np.asarray(phases, dtype=float)))
        self.offset = np.asarray(offset, dtype=float)
        for name in ("amplitudes", "freqs", "phases"):
            a = getattr(self, name)
            if a.ndim != 2 or a.shape[1] != 2 or a.shape != self.amplitudes.shape:
                raise ValueError(f"disturbance: {name} must have shape (K, 2) like amplitudes, got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise ValueError(f"disturbance: {name} must be finite")
        if self.offset.shape != (2,) or not np.all(np.isfinite(self.offset)):
            raise ValueError(f"disturbance: offset must be two finite values, got {offset!r}")

    def sample(self, rng, n_robots):
        tile = lambda a: np.broadcast_to(a.T, (n_robots, 2, a.shape[0])).copy()  # noqa: E731
        return SinusoidCoeffs(np.broadcast_to(self.offset, (n_robots, 2)).copy(),
                              tile(self.amplitudes), tile(self.freqs), tile(self.phases))


class RandomDisturbance(Disturbance):
    """Seeded band-limited random disturbance: per robot and channel a sum of
    ``n_components`` sinusoids with frequencies uniform in ``(0, f_max]`` rad/s, uniform random
    phases, and amplitudes scaled so each channel's RMS is ``std`` (plus a constant bias drawn
    from ``N(0, bias_std^2)``). Redrawn from the env's RNG at every reset."""

    name = "random"
    random = True

    def __init__(self, std=(2.0, 1.0), f_max: float = 4.0, n_components: int = 8, bias_std=(0.0, 0.0)):
        self.std = np.asarray(std, dtype=float)
        self.bias_std = np.asarray(bias_std, dtype=float)
        if self.std.shape != (2,) or np.any(self.std < 0) or not np.all(np.isfinite(self.std)):
            raise ValueError(f"disturbance: std must be two finite values >= 0, got {std!r}")
        if self.bias_std.shape != (2,) or np.any(self.bias_std < 0) or not np.all(np.isfinite(self.bias_std)):
            raise ValueError(f"disturbance: bias_std must be two finite values >= 0, got {bias_std!r}")
        if not (np.isfinite(f_max) and f_max > 0):
            raise ValueError(f"disturbance: f_max must be > 0 rad/s, got {f_max!r}")
        try:  # checked before sample() allocates (robots, 2, n_components)
            n_components = check_count("n_components", n_components, MAX_COMPONENTS)
        except (TypeError, ValueError) as exc:
            raise type(exc)(f"disturbance: {exc}") from None
        self.f_max, self.n_components = float(f_max), int(n_components)

    def sample(self, rng, n_robots):
        k = self.n_components
        w = rng.uniform(0.0, 1.0, size=(n_robots, 2, k))
        w = self.f_max * (1.0 - w)  # in (0, f_max]
        phi = rng.uniform(0.0, 2 * np.pi, size=(n_robots, 2, k))
        # each sinusoid contributes A^2/2 to the variance: A = std * sqrt(2/K)
        A = np.broadcast_to(self.std[None, :, None] * np.sqrt(2.0 / k), (n_robots, 2, k)).copy()
        c = rng.normal(size=(n_robots, 2)) * self.bias_std
        return SinusoidCoeffs(c, A, w, phi)


DISTURBANCE_TYPES = {"none": NoDisturbance, "paper": PaperDisturbance, "constant": ConstantDisturbance,
             "sinusoid": SinusoidDisturbance, "random": RandomDisturbance}


def make_disturbance(spec) -> Disturbance:
    """``spec``: a family name, ``{"type": name, **kwargs}``, or a :class:`Disturbance` instance."""
    if isinstance(spec, Disturbance):
        return spec
    if spec is None:
        return NoDisturbance()
    if isinstance(spec, str):
        if spec not in DISTURBANCE_TYPES:
            raise ValueError(f"disturbance: unknown family {spec!r}; choose one of {sorted(DISTURBANCE_TYPES)} or pass an instance")
        return DISTURBANCE_TYPES[spec]()
    if isinstance(spec, dict):
        spec = dict(spec)
        kind = spec.pop("type", None)
        if kind not in DISTURBANCE_TYPES:
            raise ValueError(f"disturbance: 'type' must be one of {sorted(DISTURBANCE_TYPES)}, got {kind!r}")
        try:
            return DISTURBANCE_TYPES[kind](**spec)
        except (TypeError, ValueError) as exc:
            if str(exc).startswith("disturbance:"):
                raise
            # a value numpy or float() cannot read: name the family and the arguments
            raise TypeError(f"disturbance: bad arguments for {kind!r} {spec!r}: {exc}") from None
    raise TypeError(f"disturbance: expected a name, a dict or a Disturbance instance, got {type(spec).__name__}")
