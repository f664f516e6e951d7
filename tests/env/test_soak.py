"""Soak test (opt-in: ``pytest -m slow tests/env/test_soak.py -s``): 10^6 env steps across
resets with the resident memory measured after a warm-up and at the end, under warnings as
errors. Bound: the resident set may grow by at most ``RSS_BOUND_MB`` between the two.

Phase A steps the batched ``PathFormationVectorEnv`` (500 formations x 2000 calls = 10^6
formation-steps, 50-step episodes, so about 20 000 autoresets); phase B steps the PettingZoo
``ParallelEnv`` itself (the per-step Python path: dicts, infos) for 20 000 steps across 400
episodes. The figures are printed (run with ``-s``) and recorded in tests/README.md.
"""

from __future__ import annotations

import gc
import os
import time

import numpy as np
import pytest

import fftenv
from fftenv.gym_env import PathFormationVectorEnv
from fftenv_helpers import FAST, strict_warnings

RSS_BOUND_MB = 25.0
KW = dict(FAST, max_cycles=50, disturbance="random", init_pose_noise=(0.3, 0.1))


def rss_mb() -> float:
    """Resident set size of this process [MB] (Linux /proc)."""
    with open("/proc/self/statm") as fh:
        pages = int(fh.read().split()[1])
    return pages * os.sysconf("SC_PAGE_SIZE") / 2**20


def measure():
    gc.collect()
    return rss_mb()


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs Linux /proc to read the RSS")
def test_soak_vector_env_one_million_steps():
    B, calls, warmup = 500, 2000, 100
    vec = PathFormationVectorEnv(num_envs=B, **KW)
    rng = np.random.default_rng(0)
    steps = resets = 0
    t0 = time.perf_counter()
    with strict_warnings(allow_infinite_bounds=False):
        vec.reset(seed=0)
        for k in range(calls):
            if k == warmup:
                start = measure()
            obs, rew, term, trunc, info = vec.step(rng.uniform(-1.2, 1.2, (B, 8)))
            steps += B
            resets += int(np.sum(term | trunc))
            if k % 100 == 0:
                assert np.all(np.isfinite(obs)) and np.all(np.isfinite(rew))
    end = measure()
    print(f"\nsoak A (VectorEnv): {steps} formation-steps, {resets} autoresets, "
          f"RSS {start:.1f} MB after {warmup * B} steps -> {end:.1f} MB at the end "
          f"(+{end - start:.2f} MB, bound {RSS_BOUND_MB} MB), {time.perf_counter() - t0:.0f} s")
    assert steps == 10**6 and resets >= 19000
    assert end - start < RSS_BOUND_MB


@pytest.mark.slow
@pytest.mark.skipif(not os.path.exists("/proc/self/statm"), reason="needs Linux /proc to read the RSS")
def test_soak_parallel_env_across_resets():
    total, warmup = 20_000, 1_000
    env = fftenv.parallel_env(**KW)
    rng = np.random.default_rng(1)
    episodes = 0
    t0 = time.perf_counter()
    with strict_warnings(allow_infinite_bounds=False):
        env.reset(seed=0)
        for k in range(total):
            if k == warmup:
                start = measure()
            if not env.agents:
                env.reset()
                episodes += 1
            obs, rew, *_ = env.step({a: rng.uniform(-1.2, 1.2, 2) for a in env.agents})
            if k % 500 == 0:
                assert all(np.all(np.isfinite(o)) for o in obs.values())
    end = measure()
    print(f"\nsoak B (ParallelEnv): {total} steps, {episodes} resets, RSS {start:.1f} MB -> {end:.1f} MB "
          f"(+{end - start:.2f} MB, bound {RSS_BOUND_MB} MB), {time.perf_counter() - t0:.0f} s")
    assert episodes >= 390
    assert end - start < RSS_BOUND_MB
