"""Helpers shared by the fftenv test modules (import as ``from fftenv_helpers import ...``)."""

from __future__ import annotations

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
