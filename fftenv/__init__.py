"""fftenv: path-guided finite-time formation control of nonholonomic robots, as a PettingZoo
ParallelEnv and a Gymnasium env (Fan et al., Appl. Sci. 2022, 12, 9281).

>>> import fftenv
>>> env = fftenv.parallel_env(scenario="paper")
>>> obs, infos = env.reset(seed=0)
"""

from __future__ import annotations

import gymnasium
import numpy as np

from . import path_formation_v0, path_formation_v1
from .config import EnvConfig, make_config
from .termination import TERMINATION_REASONS, TerminationCode, termination_reason
from .path_formation_v1 import env, parallel_env, raw_env
from .rendering import Renderer, save_animation
from .validation import ResetNeeded

__all__ = ["parallel_env", "env", "raw_env", "path_formation_v1", "path_formation_v0", "make_config", "EnvConfig",
           "TerminationCode", "TERMINATION_REASONS", "termination_reason", "record_episode", "Episode", "save_animation",
           "ResetNeeded", "__version__"]
__version__ = "0.1.0"

if "fftenv/PathFormation-v1" not in gymnasium.registry:
    gymnasium.register(
        id="fftenv/PathFormation-v1",
        entry_point="fftenv.gym_env:PathFormationGymEnv",
        vector_entry_point="fftenv.gym_env:PathFormationVectorEnv",
        order_enforce=False,  # the env enforces the call order itself, raising fftenv.ResetNeeded
    )
# the retired id stays known, so making it says what changed instead of "not found"
if "fftenv/PathFormation-v0" not in gymnasium.registry:
    gymnasium.register(id="fftenv/PathFormation-v0", entry_point="fftenv.path_formation_v0:gym_env",
                       vector_entry_point="fftenv.path_formation_v0:gym_env")

try:  # PettingZoo >= 1.27 has its own registry
    import pettingzoo

    if hasattr(pettingzoo, "parallel_registry") and "fftenv/PathFormation-v1" not in pettingzoo.parallel_registry:
        pettingzoo.register("parallel", "fftenv/PathFormation-v1", "fftenv.path_formation_v1:parallel_env")
        pettingzoo.register("aec", "fftenv/PathFormation-v1", "fftenv.path_formation_v1:env")
        pettingzoo.register("parallel", "fftenv/PathFormation-v0", "fftenv.path_formation_v0:parallel_env")
        pettingzoo.register("aec", "fftenv/PathFormation-v0", "fftenv.path_formation_v0:env")
except Exception:  # pragma: no cover - older PettingZoo
    pass


class Episode(dict):
    """The time series of :func:`record_episode` (a dict of arrays) that can also animate itself:
    ``record_episode(env, policy).save("episode.gif")`` (or ``.mp4`` with ffmpeg)."""

    def __init__(self, data, config):
        super().__init__(data)
        self.config = config

    def frames(self, every: int = 1, size=(6.0, 6.0), dpi=80, show_disturbance=True) -> list:
        """Every ``every``-th recorded step drawn as the env renders it (``(H, W, 3)`` uint8)."""
        r = Renderer(self.config, size=size, dpi=dpi, show_disturbance=show_disturbance)
        T, every = len(self["t"]), max(1, int(every))
        rows = list(range(0, T, every)) + ([T - 1] if (T - 1) % every else [])  # always end on the last state
        out = []
        for k in rows:  # the trail: every recorded step, not only the drawn ones
            d = self["disturbance"][k] if show_disturbance else None
            trail = self["state"][max(0, k + 1 - self.config.render_trail * every):k + 1, :, :2]
            out.append(r.frame_rgb(self["state"][k], self["phi"][k], self["t"][k], d, trail, self.get("obstacles")))
        r.close()
        return [np.asarray(f) for f in out]

    def save(self, path: str, fps: int = 10, speed: float = 1.0, every: int | None = None, size=(6.0, 6.0),
             dpi=80, show_disturbance=True) -> str:
        """Write the episode as an animation: ``.gif`` (pillow, which matplotlib brings) or
        ``.mp4`` (needs ``ffmpeg`` on PATH). It plays at ``speed`` times real time with ``fps``
        frames per second (``every``: draw every that many steps instead). Returns ``path``."""
        if every is None:
            dt = float(self["t"][1] - self["t"][0]) if len(self["t"]) > 1 else 1.0
            every = max(1, int(round(speed / (fps * dt))))
        return save_animation(self.frames(every, size, dpi, show_disturbance), path, fps=fps)


def record_episode(env, policy, seed=None, max_steps=None, *, on_reset=None, on_step=None, info_fields=None):
    """Run one episode of a parallel env under ``policy(observations, infos) -> actions`` and
    return the time series as arrays: ``t``, ``state``, ``e_p``, ``slot_error``, ``tau``,
    ``disturbance``, ``sigma``, ``phi``, ``omega_s``, ``reward`` ``(T, N)``, plus
    ``termination_reason`` (``None`` if not terminated) and, with obstacles, the episode's discs
    ``obstacles (M, 3)``. Row 0 is the state after ``reset``. The
    result is an :class:`Episode`: ``.save("episode.gif")`` animates it.

    Hooks (the evaluator's ``baselines.eval.metrics.rollout`` records through them):
    ``on_reset()`` runs after ``env.reset``, ``on_step()`` after each ``policy`` call (before
    ``env.step``), and ``info_fields`` ``{name: info key}`` records more per-robot infos as
    ``(T, N)`` series under ``name``."""
    obs, infos = env.reset(seed=seed)
    if on_reset is not None:
        on_reset()
    agents = list(env.agents)
    keys = ("state", "e_p", "slot_error", "tau", "disturbance", "sigma")
    extra = dict(info_fields or {})
    hist = {k: [] for k in ("t", "phi", "omega_s", "reward", *keys, *extra)}

    def push(infos, rew):
        first = infos[agents[0]]
        hist["t"].append(first["t"])
        hist["phi"].append(first["phi"])
        hist["omega_s"].append(first["omega_s"])
        hist["reward"].append([rew.get(a, 0.0) for a in agents])
        for k in keys:
            hist[k].append(np.stack([infos[a][k] for a in agents]))
        for name, key in extra.items():
            hist[name].append([infos[a][key] for a in agents])

    push(infos, {})
    steps, code = 0, 0
    while env.agents and (max_steps is None or steps < max_steps):
        actions = policy(obs, infos)
        if on_step is not None:
            on_step()
        obs, rew, term, trunc, infos = env.step(actions)
        push(infos, rew)
        steps += 1
        code = infos[agents[0]]["termination_code"]
    out = {k: np.asarray(v) for k, v in hist.items()}
    out["termination_reason"] = termination_reason(code)
    base = getattr(env, "unwrapped", env)
    if getattr(base.config, "obstacles", None) is not None:  # the episode's discs (M, 3), for the animation
        out["obstacles"] = base.sim.obstacles[0]
    return Episode(out, base.config)
