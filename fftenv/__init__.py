"""fftenv: path-guided finite-time formation control of nonholonomic robots, as a PettingZoo
ParallelEnv and a Gymnasium env (Fan et al., Appl. Sci. 2022, 12, 9281).

>>> import fftenv
>>> env = fftenv.parallel_env(scenario="paper")
>>> obs, infos = env.reset(seed=0)
"""

from __future__ import annotations

import gymnasium

from . import path_formation_v0
from .config import EnvConfig, make_config
from .infos import TERMINATION_REASONS, TerminationCode, termination_reason
from .path_formation_v0 import env, parallel_env, raw_env

__all__ = ["parallel_env", "env", "raw_env", "path_formation_v0", "make_config", "EnvConfig",
           "TerminationCode", "TERMINATION_REASONS", "termination_reason", "record_episode", "__version__"]
__version__ = "0.1.0"

if "fftenv/PathFormation-v0" not in gymnasium.registry:
    gymnasium.register(
        id="fftenv/PathFormation-v0",
        entry_point="fftenv.gym_env:PathFormationGymEnv",
        vector_entry_point="fftenv.gym_env:PathFormationVectorEnv",
    )

try:  # PettingZoo >= 1.27 has its own registry
    import pettingzoo

    if hasattr(pettingzoo, "parallel_registry") and "fftenv/PathFormation-v0" not in pettingzoo.parallel_registry:
        pettingzoo.register("parallel", "fftenv/PathFormation-v0", "fftenv.path_formation_v0:parallel_env")
        pettingzoo.register("aec", "fftenv/PathFormation-v0", "fftenv.path_formation_v0:env")
except Exception:  # pragma: no cover - older PettingZoo
    pass


def record_episode(env, policy, seed=None, max_steps=None):
    """Run one episode of a parallel env under ``policy(observations, infos) -> actions`` and
    return the time series as arrays: ``t``, ``state``, ``e_p``, ``slot_error``, ``tau``,
    ``disturbance``, ``sigma``, ``phi``, ``omega_s``, ``reward`` ``(T, N)``, plus
    ``termination_reason`` (``None`` if not terminated). Row 0 is the state after ``reset``."""
    import numpy as np

    obs, infos = env.reset(seed=seed)
    agents = list(env.agents)
    keys = ("state", "e_p", "slot_error", "tau", "disturbance", "sigma")
    hist = {k: [] for k in ("t", "phi", "omega_s", "reward", *keys)}

    def push(infos, rew):
        first = infos[agents[0]]
        hist["t"].append(first["t"])
        hist["phi"].append(first["phi"])
        hist["omega_s"].append(first["omega_s"])
        hist["reward"].append([rew.get(a, 0.0) for a in agents])
        for k in keys:
            hist[k].append(np.stack([infos[a][k] for a in agents]))

    push(infos, {})
    steps, code = 0, 0
    while env.agents and (max_steps is None or steps < max_steps):
        actions = policy(obs, infos)
        obs, rew, term, trunc, infos = env.step(actions)
        push(infos, rew)
        steps += 1
        code = infos[agents[0]]["termination_code"]
    out = {k: np.asarray(v) for k, v in hist.items()}
    out["termination_reason"] = termination_reason(code)
    return out
