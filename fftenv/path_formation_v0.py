"""Versioned module of the path-guided formation env (PettingZoo convention)."""

from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from .parallel_env import PathFormationEnv
from .validation import as_real_array

__all__ = ["env", "parallel_env", "raw_env", "PathFormationEnv"]


class _AECEnv(parallel_to_aec_wrapper):
    """PettingZoo's conversion, with each agent's action checked when it is given (as the
    parallel env checks it), not only when the last agent has acted."""

    def step(self, action):
        a = self.agent_selection
        if not (self.terminations[a] or self.truncations[a]):
            as_real_array(action, (2,), f"actions[{a!r}]")
        super().step(action)


class _OrderEnforcing(OrderEnforcingWrapper):
    """PettingZoo's order enforcing, with ``RuntimeError`` (as in the other views) instead of
    ``AssertionError`` for ``step``, ``observe`` and ``state`` before ``reset``."""

    def _check_reset(self, what):
        if not self._has_reset:
            raise RuntimeError(f"{what}() called before reset(); call reset() first")

    def step(self, action):
        self._check_reset("step")
        super().step(action)

    def observe(self, agent):
        self._check_reset("observe")
        return super().observe(agent)

    def state(self):
        self._check_reset("state")
        return super().state()


def parallel_env(**kwargs) -> PathFormationEnv:
    """The ParallelEnv; see :class:`~fftenv.parallel_env.PathFormationEnv` for the arguments."""
    return PathFormationEnv(**kwargs)


def raw_env(**kwargs):
    """The AEC form (agents act in turn; the parallel step runs when the last one has acted),
    order enforcing included. ``state()`` and ``state_space`` are the parallel env's."""
    return _OrderEnforcing(_AECEnv(parallel_env(**kwargs)))


env = raw_env  # like parallel_to_aec, raw_env already applies the order enforcing
