"""Versioned module of the path-guided formation env (PettingZoo convention)."""

from pettingzoo.utils.conversions import parallel_to_aec

from .parallel_env import PathFormationEnv

__all__ = ["env", "parallel_env", "raw_env", "PathFormationEnv"]


def parallel_env(**kwargs) -> PathFormationEnv:
    """The ParallelEnv; see :class:`~fftenv.parallel_env.PathFormationEnv` for the arguments."""
    return PathFormationEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC form (agents act in turn; the parallel step runs when the last one has acted)."""
    return parallel_to_aec(parallel_env(**kwargs))


env = raw_env  # parallel_to_aec already applies PettingZoo's OrderEnforcingWrapper
