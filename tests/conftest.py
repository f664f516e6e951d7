"""Shared fixtures and the hypothesis profiles of the test suite.

Hypothesis profiles: ``ci`` (loaded by default: few examples, no deadline, so the suite stays
fast on 2 cores), ``dev`` (more examples) and ``thorough`` (many, for a nightly run). Choose
one with ``FFTENV_HYPOTHESIS_PROFILE=thorough pytest``. Helpers shared by the test modules
live in ``tests/fftenv_helpers.py``.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from fftenv_helpers import FAST

_common = dict(deadline=None, suppress_health_check=[HealthCheck.too_slow], print_blob=True)
settings.register_profile("ci", max_examples=8, **_common)
settings.register_profile("dev", max_examples=40, **_common)
settings.register_profile("thorough", max_examples=300, **_common)
settings.load_profile(os.environ.get("FFTENV_HYPOTHESIS_PROFILE", "ci"))


@pytest.fixture
def fast_kwargs():
    """Env keyword arguments for short, cheap episodes (20 agent steps = 1 s)."""
    return dict(FAST, max_cycles=20)


@pytest.fixture
def par_env(fast_kwargs):
    """A fresh paper-scenario ParallelEnv with short episodes; closed after the test."""
    import fftenv

    env = fftenv.parallel_env(**fast_kwargs)
    yield env
    env.close()


@pytest.fixture
def rng():
    return np.random.default_rng(12345)
