"""The command tests' shared fixtures: one tiny real training run per module, and a fresh copy of
it per test (tests corrupt, poison or resume it)."""

import shutil

import pytest

from fftenv_helpers import train_tiny_run


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    pytest.importorskip("stable_baselines3")
    return train_tiny_run(str(tmp_path_factory.mktemp("runs") / "ppo"))


@pytest.fixture
def run(tiny_run, tmp_path):
    dst = str(tmp_path / "ppo")
    shutil.copytree(tiny_run, dst)
    return dst
