"""The env's version: -v1 is the env, the retired -v0 is refused with what changed, in every entry point."""

import subprocess
import sys

import gymnasium as gym
import pytest
from pettingzoo.utils.deprecated_module import DeprecatedEnv

import fftenv
from fftenv import path_formation_v0, path_formation_v1


def test_v1_is_the_env():
    assert fftenv.parallel_env is path_formation_v1.parallel_env
    assert fftenv.parallel_env().metadata["name"] == "path_formation_v1"
    assert gym.spec("fftenv/PathFormation-v1").entry_point == "fftenv.gym_env:PathFormationGymEnv"


@pytest.mark.parametrize("entry", ["env", "raw_env", "parallel_env"])
def test_v0_module_says_what_changed(entry):
    with pytest.raises(DeprecatedEnv, match="retired; use path_formation_v1.*unit vectors"):
        getattr(path_formation_v0, entry)(scenario="paper")


def test_v0_gymnasium_id_says_what_changed():
    with pytest.warns(DeprecationWarning), pytest.raises(gym.error.DeprecatedEnv, match="fftenv/PathFormation-v1"):
        gym.make("fftenv/PathFormation-v0")
    with pytest.warns(DeprecationWarning), pytest.raises(gym.error.DeprecatedEnv, match="infos are numbers only"):
        gym.make_vec("fftenv/PathFormation-v0", num_envs=2, vectorization_mode="vector_entry_point")


def test_ids_resolve_without_importing_fftenv_first():
    code = ("import gymnasium as gym\nenv = gym.make('fftenv:fftenv/PathFormation-v1')\n"
            "print(env.spec.id)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "fftenv/PathFormation-v1"
