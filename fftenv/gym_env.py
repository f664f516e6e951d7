"""Gymnasium views of the same simulator: a centralized single-agent env and a batched
``VectorEnv`` (B formations in one array program, no Python loop over formations or robots
in ``step``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .parallel_env import PathFormationEnv
from .rewards import TERM_NAMES
from .simulator import TERMINATION_REASONS, FormationSim

_REASON_DTYPE = f"<U{max(map(len, TERMINATION_REASONS))}"

__all__ = ["PathFormationGymEnv", "PathFormationVectorEnv"]


def _central_spaces(par: PathFormationEnv):
    n = par.config.n_robots
    o = par.observation_space(par.possible_agents[0])
    a = par.action_space(par.possible_agents[0])
    obs = spaces.Box(np.tile(o.low, n), np.tile(o.high, n), (n * o.shape[0],), np.float32)
    act = spaces.Box(np.tile(a.low, n), np.tile(a.high, n), (n * 2,), np.float32)
    return obs, act


class PathFormationGymEnv(gym.Env):
    """Centralized single-agent view of :class:`~fftenv.parallel_env.PathFormationEnv`
    (registered as ``fftenv/PathFormation-v0``).

    Observation: the robots' observations concatenated, ``Box((N * D,), float32)`` (robot 1
    first). Action: the robots' actions concatenated, ``Box((N * 2,), float32)``. Reward: the
    mean of the robots' rewards. Termination and truncation as in the parallel env (truncation
    after ``max_cycles`` steps is done by the env itself). ``info`` holds the robots' infos
    under ``info["robots"]`` and the mean cost terms under ``info["reward_terms"]``. Takes the
    parallel env's arguments.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}

    def __init__(self, render_mode=None, **kwargs):
        self.par = PathFormationEnv(render_mode=render_mode, **kwargs)
        self.render_mode = render_mode
        self.config = self.par.config
        self.observation_space, self.action_space = _central_spaces(self.par)
        self._agents = list(self.par.possible_agents)

    def _pack(self, obs, infos):
        o = np.concatenate([obs[a] for a in self._agents]).astype(np.float32)
        terms = {k: float(np.mean([infos[a]["reward_terms"][k] for a in self._agents])) for k in TERM_NAMES}
        return o, {"robots": infos, "reward_terms": terms,
                   "termination_reason": infos[self._agents[0]]["termination_reason"]}

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        if seed is not None or not hasattr(self, "_seeded"):
            # one RNG: the parallel env's, seeded from Gymnasium's
            self.par.np_random = self.np_random
            self._seeded = True
        obs, infos = self.par.reset(options=options)
        return self._pack(obs, infos)

    def step(self, action):
        a = np.asarray(action)
        if a.shape != (len(self._agents) * 2,):
            raise ValueError(f"action must have shape ({len(self._agents) * 2},), got {a.shape}")
        acts = {ag: a[2 * i:2 * i + 2] for i, ag in enumerate(self._agents)}
        obs, rew, term, trunc, infos = self.par.step(acts)
        o, info = self._pack(obs, infos)
        r = float(np.mean([rew[ag] for ag in self._agents]))
        return o, r, bool(term[self._agents[0]]), bool(trunc[self._agents[0]]), info

    def render(self):
        return self.par.render()

    def close(self):
        self.par.close()


class PathFormationVectorEnv(VectorEnv):
    """``num_envs`` independent formations stepped in one call of the batched simulator.

    Spaces are the centralized ones of :class:`PathFormationGymEnv`, batched. Autoreset mode
    (``autoreset_mode``, an :class:`~gymnasium.vector.AutoresetMode` or its value):
    ``SAME_STEP`` (default): a finished formation is reset inside ``step`` and its last
    observation is in ``infos["final_obs"]`` (with ``infos["_final_obs"]`` the mask);
    ``NEXT_STEP`` (what Gymnasium's vector observation wrappers need): the ``step`` after a
    formation finished resets it, ignores its action and returns its first observation with
    reward 0. ``infos`` also holds ``termination_reason`` (``""`` when none), the per-robot
    cost terms ``reward_terms: (num_envs, N, 6)`` and the per-robot clipped-action counts
    ``n_clipped: (num_envs, N)``. Reward: the mean over robots.
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, autoreset_mode=AutoresetMode.SAME_STEP, **kwargs):
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            mode = None
        if mode not in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP):
            raise ValueError(f"autoreset_mode must be AutoresetMode.SAME_STEP or NEXT_STEP, got {autoreset_mode!r}")
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        kwargs.pop("render_mode", None)
        proto = PathFormationEnv(**kwargs)
        self.config = proto.config
        self.num_envs = int(num_envs)
        self._pending = np.zeros(self.num_envs, dtype=bool)  # NEXT_STEP: formations to reset at the next step
        self.sim = FormationSim(self.config, batch_size=self.num_envs)
        self.single_observation_space, self.single_action_space = _central_spaces(proto)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.n = self.config.n_robots
        self._rng = np.random.default_rng()

    def reset(self, *, seed=None, options=None):
        if seed is not None:
            self._rng = np.random.default_rng(seed)
        self.sim.reset(self._rng)
        self._pending[:] = False
        return self._obs(), {}

    def _obs(self):
        return self.sim.outputs(obs_dtype=np.float32)[1].reshape(self.num_envs, -1)

    def step(self, actions):
        a = np.asarray(actions, dtype=float)
        if a.shape != (self.num_envs, 2 * self.n):
            raise ValueError(f"actions must have shape ({self.num_envs}, {2 * self.n}), got {a.shape}")
        if not np.all(np.isfinite(a)):
            bad = np.flatnonzero(~np.all(np.isfinite(a), axis=1)).tolist()
            raise ValueError(f"actions of formations {bad} are not finite")
        sim = self.sim
        sim.step(a.reshape(self.num_envs, self.n, 2))
        _, obs, terms = sim.outputs(obs_dtype=np.float32)  # formation_error, observe, reward_terms in one call
        obs = obs.reshape(self.num_envs, -1)
        rew = sim.rewards(terms).mean(axis=1)
        term = sim.terminated.copy()
        trunc = ~term & (sim.steps >= self.config.max_cycles)
        reason = np.full(self.num_envs, "", dtype=_REASON_DTYPE)  # non-empty only where terminated
        if term.any():
            reason[term] = sim.reason[term].astype(str)
        infos = {"termination_reason": reason, "reward_terms": terms,
                 "n_clipped": sim.n_clipped.copy()}
        done = term | trunc
        if self.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP:
            reset = self._pending.copy()
            if reset.any():  # formations that finished at the last step start over; their step is void
                sim.reset(self._rng, reset)
                obs[reset] = sim.outputs(reset, np.float32)[1].reshape(int(reset.sum()), -1)  # only the reset formations
                rew[reset] = 0.0
                terms[reset] = 0.0
                term[reset] = trunc[reset] = False
                infos["termination_reason"][reset] = ""
                infos["n_clipped"][reset] = 0
            self._pending = (term | trunc) & ~reset
            return obs, rew, term, trunc, infos
        if done.any():
            infos["final_obs"] = obs.copy()
            infos["_final_obs"] = done
            sim.reset(self._rng, done)
            obs[done] = sim.outputs(done, np.float32)[1].reshape(int(done.sum()), -1)  # only the reset formations
        return obs, rew, term, trunc, infos
