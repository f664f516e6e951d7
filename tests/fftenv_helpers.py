"""Helpers shared by the fftenv test modules (import as ``from fftenv_helpers import ...``)."""

from __future__ import annotations

import builtins

import contextlib
import warnings

import numpy as np

#: a coarse but stable rate for API tests: 5 RK4 steps of 10 ms per 50 ms agent step
FAST = dict(control_dt=0.05, physics_dt=0.01)


def zero_policy(obs, infos=None):
    return {a: np.zeros(2, dtype=np.float32) for a in obs}


def run_episode(env, seed, policy=None, max_steps=None):
    """Roll out a ParallelEnv from ``reset(seed)``; return the list of per-step outputs
    ``(obs, rewards, terminations, truncations, infos)`` with step 0 the reset ``(obs, infos)``.
    ``policy(env, obs, k)`` returns the actions; default: each action space's own sampler,
    seeded from ``seed``."""
    obs, infos = env.reset(seed=seed)
    if policy is None:
        for i, a in enumerate(env.possible_agents):
            env.action_space(a).seed(seed + 1000 + i)
        policy = lambda env, obs, k: {a: env.action_space(a).sample() for a in env.agents}  # noqa: E731
    out = [(obs, infos)]
    k = 0
    while env.agents and (max_steps is None or k < max_steps):
        out.append(env.step(policy(env, obs, k)))
        obs = out[-1][0]
        k += 1
    return out


def assert_outputs_equal(a, b):
    """Bit-for-bit equality of two rollouts of :func:`run_episode` (obs, rewards, flags, infos)."""
    from gymnasium.utils.env_checker import data_equivalence

    assert len(a) == len(b), f"episode lengths differ: {len(a)} != {len(b)}"
    for k, (x, y) in enumerate(zip(a, b)):
        assert data_equivalence(x, y, exact=True), f"rollouts differ at step {k}"


#: The only warnings the strict checker runs allow: the observation boxes of positions,
#: errors and relative positions are unbounded on purpose (a robot can be anywhere in the
#: plane), and Gymnasium's and PettingZoo's checkers warn about infinite bounds.
INFINITE_BOUND_WARNINGS = (
    r".*(minimum|maximum) (observation space )?value is (-)?infinity\. This is probably too (low|high)",
    r".*A Box observation space (minimum|maximum) value is (-)?infinity\. This is probably too (low|high)",
)


@contextlib.contextmanager
def strict_warnings(allow_infinite_bounds=True):
    """Turn every warning into an error (the checkers' "strict mode"), except the documented
    infinite-bound warnings."""
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        if allow_infinite_bounds:
            for msg in INFINITE_BOUND_WARNINGS:
                warnings.filterwarnings("ignore", message=msg)
        yield


# ------------------------------------------------------------------ tolerances from the numerics
#: How many times the reference's own 1-ulp divergence two implementations may differ by. Two
#: implementations of one equation differ by a few ulps in each elementary function (NumPy's SIMD
#: exp/power/sin on AVX-512 against libm's: up to 4 ulp), at every step instead of once at the
#: start; in the stable closed loops tested here that sums to a small multiple of the divergence
#: of one perturbed start (measured on AVX-512: 0.9-1.6x, benchmarks/README.md). 16 leaves room
#: for the other kind of CPU without hiding a real error, which shows as O(1) differences.
ULP_FACTOR = 16.0


def nudge(a, direction):
    """``a`` with its finite entries moved by one ulp towards ``direction * inf`` (a new float
    array; ``direction`` 0 copies). Infinities and NaN stay as they are."""
    a = np.asarray(a, dtype=float)
    if not direction:
        return a.copy()
    return np.where(np.isfinite(a), np.nextafter(a, np.copysign(np.inf, direction)), a)


def ulp_tolerances(run, factor=ULP_FACTOR, time_major=("actions",)):
    """Absolute tolerances for comparing another implementation with the reference ``run``.

    ``run(direction)`` runs the reference with its inputs nudged by one ulp (``direction`` 0, +1
    or -1, see :func:`nudge`) and returns a dict of arrays. The tolerance of each key is
    ``factor`` times the largest divergence of the nudged runs from the plain one, plus 8 ulp of
    the key's scale (so a quantity the nudge does not reach still gets rounding room). Keys in
    ``time_major`` (step on axis 0) get a tolerance per step, the divergence so far (its running
    maximum): a late event, such as a float32 observation rounding the other way, does not loosen
    the early steps. Returns ``(reference, tolerances)``."""
    ref = {k: np.asarray(v, float) for k, v in run(0).items()}
    div = {k: np.zeros(v.shape[:1]) if k in time_major else np.zeros(()) for k, v in ref.items()}
    for d in (+1, -1):
        other = run(d)
        for k, v in ref.items():
            with np.errstate(invalid="ignore"):
                gap = np.abs(np.asarray(other[k], float) - v)
            gap = np.where(np.isnan(gap), 0.0, gap)
            div[k] = np.maximum(div[k], gap.reshape(len(v), -1).max(1) if k in time_major else gap.max(initial=0.0))
    tol = {}
    for k, v in ref.items():
        scale = float(np.max(np.abs(v[np.isfinite(v)]), initial=0.0))
        t = factor * (np.maximum.accumulate(div[k]) if k in time_major else div[k])
        tol[k] = (t + 8.0 * np.finfo(float).eps * scale).reshape(t.shape + (1,) * (v.ndim - t.ndim))
    return ref, tol


def assert_close_within(ref, got, tol):
    """Every key of ``got`` within its (broadcast) tolerance of ``ref``; NaN where NaN."""
    assert set(ref) == set(got), (sorted(ref), sorted(got))
    for k in ref:
        a, b = np.asarray(got[k], float), np.asarray(ref[k], float)
        assert a.shape == b.shape, (k, a.shape, b.shape)
        with np.errstate(invalid="ignore"):
            bad = ~((np.abs(a - b) <= tol[k]) | (np.isnan(a) & np.isnan(b)) | (a == b))
        if bad.any():
            i = np.argwhere(bad)[0]
            raise AssertionError(f"{k}: {int(bad.sum())} of {a.size} entries beyond the 1-ulp-derived tolerance; "
                                 f"first at {tuple(i)}: got {a[tuple(i)]!r}, reference {b[tuple(i)]!r}, "
                                 f"tolerance {np.broadcast_to(tol[k], a.shape)[tuple(i)]:.3g}")


#: the smallest real PPO run (``baselines.train``'s overrides and CLI flags): 256 timesteps, 2 formations
TINY_TRAIN = ["env_kwargs.control_dt=0.02", "env_kwargs.physics_dt=0.01", "env_kwargs.max_cycles=20",
              "algo_kwargs.n_steps=16", "algo_kwargs.batch_size=64", "algo_kwargs.n_epochs=1",
              "algo_kwargs.policy_kwargs.net_arch=[8]"]
TINY_TRAIN_ARGS = [a for kv in TINY_TRAIN for a in ("--set", kv)] + ["--n-formations", "2", "--eval-freq", "0",
                                                                   "--eval-episodes", "1", "--checkpoint-freq", "128",
                                                                   "--no-progress"]


def train_tiny_run(out: str) -> str:
    """Train the :data:`TINY_TRAIN` run into ``out`` (needs the train extra) and return ``out``."""
    from baselines.rl import train

    train.train(algo="ppo", timesteps=256, out=out, n_formations=2, eval_freq=0, eval_episodes=1,
                checkpoint_freq=128, progress=False, verbose=0, overrides=TINY_TRAIN)
    return out


class Payload:
    """Unpickling it calls ``open(marker, "w")``: proof that loading ran code."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (builtins.open, (self.marker, "w"))


def poison_zip(path, marker) -> None:
    """Rewrite SB3's ``model.zip`` at ``path`` with a :class:`Payload` in the cloudpickle entry its ``load`` decodes."""
    import base64
    import json
    import pickle
    import zipfile

    with zipfile.ZipFile(path) as zf:
        members = {n: zf.read(n) for n in zf.namelist()}
    data = json.loads(members["data"])
    data["policy_class"][":serialized:"] = base64.b64encode(pickle.dumps(Payload(marker))).decode()
    members["data"] = json.dumps(data).encode()
    with zipfile.ZipFile(path, "w") as zf:
        for n, b in members.items():
            zf.writestr(n, b)
