"""Versioned module of the path-guided formation env (PettingZoo convention): it only
re-exports ``env``, ``parallel_env`` and ``raw_env``."""

from .aec import make_aec
from .parallel_env import PathFormationEnv

__all__ = ["env", "parallel_env", "raw_env"]


def parallel_env(**kwargs) -> PathFormationEnv:
    return PathFormationEnv(**kwargs)


# help(fftenv.parallel_env) is the env's reference; the package attribute ``fftenv.parallel_env`` is
# this function (it hides the module of that name), so it also carries the class
parallel_env.__doc__ = ("The PettingZoo ParallelEnv ``PathFormationEnv(**kwargs)`` (``from fftenv.parallel_env "
                        "import PathFormationEnv``).\n\n" + (PathFormationEnv.__doc__ or "").lstrip("\n"))
parallel_env.PathFormationEnv = PathFormationEnv


def raw_env(**kwargs):
    """The AEC form (agents act in turn; the parallel step runs when the last one has acted),
    order enforcing included. ``state()`` and ``state_space`` are the parallel env's."""
    return make_aec(parallel_env(**kwargs))


env = raw_env  # like parallel_to_aec, raw_env already applies the order enforcing
