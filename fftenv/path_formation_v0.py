"""The retired ``-v0`` of the env: every entry point raises, saying what changed (PettingZoo's and
Gymnasium's convention for an old version). Use :mod:`fftenv.path_formation_v1`."""

import gymnasium
from pettingzoo.utils.deprecated_module import DeprecatedEnv

__all__ = ["env", "parallel_env", "raw_env", "gym_env", "CHANGES"]

#: what a user of -v0 finds different in -v1
CHANGES = ("path_formation_v0 / fftenv/PathFormation-v0 is retired; use path_formation_v1 / fftenv/PathFormation-v1. "
           "v1 integrates the same equations with the heading, the path angle and the disturbance phases carried as "
           "unit vectors (trajectories differ from v0's within RK4's error, 2e-12 m over 20 s), and its infos are "
           "numbers only (reward_<term> and termination_code keys; the name is env.termination_reason). Spaces, "
           "rewards and episode ends are unchanged.")


def parallel_env(*args, **kwargs):
    raise DeprecatedEnv(CHANGES)


env = raw_env = parallel_env


def gym_env(*args, **kwargs):
    """The entry point of ``gymnasium.make("fftenv/PathFormation-v0")``."""
    raise gymnasium.error.DeprecatedEnv(CHANGES)
