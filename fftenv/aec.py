"""The AEC form of the env: PettingZoo's conversion and order enforcing, with the checks and
errors of the parallel env."""

from pettingzoo.utils.conversions import parallel_to_aec_wrapper
from pettingzoo.utils.wrappers import OrderEnforcingWrapper

from .parallel_env import PathFormationEnv
from .validation import ResetNeeded, as_real_array

__all__ = ["AECEnv", "OrderEnforcing", "make_aec"]


class AECEnv(parallel_to_aec_wrapper):
    """PettingZoo's conversion, with each agent's action checked when it is given (as the
    parallel env checks it), not only when the last agent has acted."""

    def step(self, action):
        a = self.agent_selection
        if not (self.terminations[a] or self.truncations[a]):
            as_real_array(action, (2,), f"actions[{a!r}]")
        super().step(action)


class OrderEnforcing(OrderEnforcingWrapper):
    """PettingZoo's order enforcing, with :class:`~fftenv.validation.ResetNeeded` (as in the other
    views) instead of ``AssertionError`` for ``step``, ``observe``, ``state`` and ``render`` before
    ``reset``, and instead of a warning for ``step`` after every agent is done."""

    def _check_reset(self, what):
        if not self._has_reset:
            raise ResetNeeded(f"{what}() called before reset(); call reset() first")

    def step(self, action):
        self._check_reset("step")
        if not self.agents:
            raise ResetNeeded("step() called after the episode ended (every agent is done); call reset() first")
        super().step(action)

    def render(self):
        if self.render_mode is not None:
            self._check_reset("render")
        return super().render()

    def observe(self, agent):
        self._check_reset("observe")
        return super().observe(agent)

    def state(self):
        self._check_reset("state")
        return super().state()


def make_aec(env: PathFormationEnv) -> OrderEnforcing:
    """The AEC form of a parallel env (agents act in turn; the parallel step runs when the last one
    has acted), order enforcing included."""
    return OrderEnforcing(AECEnv(env))
