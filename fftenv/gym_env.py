"""Gymnasium views of the same simulator: a centralized single-agent env and a batched
``VectorEnv`` (B formations in one array program, no Python loop over formations or robots
in ``step``)."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from .config import ENV_KWARGS, make_config
from .infos import INFO_KEYS, info_arrays
from .limits import MAX_FORMATIONS, check_batch, check_count
from .parallel_env import PathFormationEnv
from .simulator import FormationSim
from .spaces import central_spaces
from .termination import REASON_NAMES
from .validation import ResetNeeded, as_real_array, check_kwargs, check_options, check_seed

_KWARGS = ("scenario", *ENV_KWARGS)

__all__ = ["PathFormationGymEnv", "PathFormationVectorEnv"]


class PathFormationGymEnv(gym.Env):
    """Centralized single-agent view of :class:`~fftenv.parallel_env.PathFormationEnv`
    (registered as ``fftenv/PathFormation-v1``).

    Observation: the robots' observations concatenated, ``Box((N * D,), float32)`` (robot 1
    first). Action: the robots' actions concatenated, ``Box((N * 2,), float32)``. Reward: the
    mean of the robots' rewards. Termination and truncation as in the parallel env (truncation
    after ``max_cycles`` steps is done by the env itself). ``info`` has the parallel env's keys
    (``fftenv.infos.INFO_FIELDS``), each stacked over the robots: ``info[k][i]`` is
    ``infos[f"robot_{i + 1}"][k]`` (e.g. ``info["reward_formation"]: (N,)``,
    ``info["termination_code"]: (N,)``, all equal), numeric only. The readable termination
    reason is ``env.unwrapped.termination_reason``. Takes the parallel env's arguments; seeds,
    actions and call order are checked as there (``ValueError``/``TypeError``, ``RuntimeError``).
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 25}

    def __init__(self, render_mode=None, **kwargs):
        check_kwargs(f"{type(self).__name__}.__init__", kwargs, _KWARGS)
        self.par = PathFormationEnv(render_mode=render_mode, **kwargs)
        self.render_mode = render_mode
        self.config = self.par.config
        self.observation_space, self.action_space = central_spaces(self.config)
        self._agents = list(self.par.possible_agents)

    def _pack(self, obs):
        o = np.concatenate([obs[a] for a in self._agents]).astype(np.float32)
        return o, self.par.stacked_infos()  # (N, ...), not shared with par's infos

    @property
    def termination_reason(self) -> str | None:
        """Why the last episode terminated (``None`` if running or truncated)."""
        return self.par.termination_reason

    def state(self) -> np.ndarray:
        """The parallel env's global state (``env.par.state_space``)."""
        return self.par.state()

    def reset(self, *, seed=None, options=None):
        seed = check_seed(seed)
        super().reset(seed=seed)
        if seed is not None or not hasattr(self, "_seeded"):
            # one RNG: the parallel env's, seeded from Gymnasium's
            self.par.np_random = self.np_random
            self._seeded = True
        obs, _ = self.par.reset(options=check_options(options) or None)
        return self._pack(obs)

    def step(self, action):
        if not self.par.running:
            raise ResetNeeded("step() called on an env that is not running; call reset() first")
        a = as_real_array(action, (len(self._agents) * 2,), "action", rows=self._agents)
        acts = {ag: a[2 * i:2 * i + 2] for i, ag in enumerate(self._agents)}
        obs, rew, term, trunc, _ = self.par.step(acts)
        o, info = self._pack(obs)
        r = float(np.mean([rew[ag] for ag in self._agents]))
        return o, r, bool(term[self._agents[0]]), bool(trunc[self._agents[0]]), info

    def render(self):
        return self.par.render()

    def close(self):
        self.par.close()


class PathFormationVectorEnv(VectorEnv):
    """``num_envs`` independent formations stepped in one call of the batched simulator,
    following Gymnasium 1.x's ``VectorEnv`` contract.

    Spaces are the centralized ones of :class:`PathFormationGymEnv`, batched. Reward: the mean
    over robots. ``infos`` (at ``reset`` and every ``step``) hold the Gymnasium env's keys
    batched, ``infos[k]: (num_envs, N, ...)`` (``fftenv.infos.INFO_FIELDS``: e.g.
    ``reward_formation: (num_envs, N)``, ``termination_code: (num_envs, N)`` int64), each with
    its boolean mask ``infos["_" + k]: (num_envs,)``. Autoreset mode
    (``metadata["autoreset_mode"]``; argument ``autoreset_mode``, an
    :class:`~gymnasium.vector.AutoresetMode` or its value):

    * ``SAME_STEP`` (default): a finished formation is reset inside ``step``; ``obs`` and
      ``infos`` are its first ones, its last observation is ``infos["final_obs"]`` and its last
      infos ``infos["final_info"]`` (same keys and masks), with the masks ``infos["_final_obs"]``
      and ``infos["_final_info"]``; their rows of formations that did not finish are zeros.
    * ``NEXT_STEP`` (what Gymnasium's vector observation wrappers need): the ``step`` after a
      formation finished resets it, ignores its action and returns its first observation and
      infos with reward 0.

    ``info_keys``: a subset of the keys to report (default: all). At ``num_envs=4096`` all the
    infos cost about 0.9 ms a step (10-15 % of it; ``disturbance``, ``sigma`` and ``slot_error``
    most), the reward terms and the termination code alone 0.2 ms: a learner that reads only
    those can ask for them.

    Seeds: ``None`` or one integer >= 0 (one generator for all formations). Actions: a real
    ``(num_envs, 2 N)`` array, clipped as in the parallel env; other dtypes or shapes and
    NaN/inf raise ``ValueError``, ``step()`` before ``reset()`` ``RuntimeError``.
    ``env.termination_reasons`` names the last step's terminations (``""`` for none).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.SAME_STEP}

    def __init__(self, num_envs: int = 1, autoreset_mode=AutoresetMode.SAME_STEP, info_keys=INFO_KEYS, **kwargs):
        check_kwargs(f"{type(self).__name__}.__init__", kwargs, (*_KWARGS, "render_mode"))
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs must be an integer >= 1, got {num_envs!r}")
        check_count("num_envs", num_envs, MAX_FORMATIONS)
        if kwargs.get("render_mode") is not None:
            raise ValueError(f"render_mode must be None for the vector env (it does not render; render one "
                             f"formation with fftenv.parallel_env(render_mode=...)), got {kwargs['render_mode']!r}")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            mode = None
        if mode not in (AutoresetMode.SAME_STEP, AutoresetMode.NEXT_STEP):
            raise ValueError(f"autoreset_mode must be AutoresetMode.SAME_STEP or NEXT_STEP, got {autoreset_mode!r}")
        self.metadata = {**type(self).metadata, "autoreset_mode": mode}
        self.autoreset_mode = mode  # as Gymnasium's own vector envs (TorchRL's GymWrapper reads it)
        if isinstance(info_keys, str) or not all(isinstance(k, str) and k in INFO_KEYS for k in info_keys):
            raise ValueError(f"info_keys must be a collection of keys of {list(INFO_KEYS)}, got {info_keys!r}")
        self.info_keys = tuple(k for k in INFO_KEYS if k in set(info_keys))
        kwargs.pop("render_mode", None)
        self.config = make_config(**kwargs)
        self.single_observation_space, self.single_action_space = central_spaces(self.config)
        obs_size = self.single_observation_space.shape[0] // self.config.n_robots
        self.num_envs = check_batch("num_envs", num_envs, self.config.n_robots, obs_size)
        self._pending = np.zeros(self.num_envs, dtype=bool)  # NEXT_STEP: formations to reset at the next step
        self.sim = FormationSim(self.config, batch_size=self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.n = self.config.n_robots
        self._rng = np.random.default_rng()
        self._needs_reset = True
        self._last_codes = np.zeros(self.num_envs, dtype=np.int64)

    @property
    def termination_reasons(self) -> np.ndarray:
        """``(num_envs,)`` names of the last step's terminations (``""`` for none)."""
        return REASON_NAMES[self._last_codes].astype(str)

    def truncate_at(self, steps) -> None:
        """End the running episodes early: formation b's current episode is truncated once it has run
        ``steps[b]`` steps (``(num_envs,)`` integers in 1..max_cycles; the next episodes have max_cycles
        again). E.g. desynchronised first episodes in training."""
        steps = np.asarray(steps)
        if steps.shape != (self.num_envs,) or steps.dtype.kind not in "iu" or np.any(steps < 1) \
                or np.any(steps > self.config.max_cycles):
            raise ValueError(f"steps must be ({self.num_envs},) integers in 1..max_cycles={self.config.max_cycles}")
        self.sim.limit[:] = steps

    def _infos(self, res) -> dict:
        infos = info_arrays(self.sim, res.e_p, res.terms, keys=self.info_keys)
        for k in list(infos):
            infos["_" + k] = np.ones(self.num_envs, dtype=bool)
        return infos

    def reset(self, *, seed=None, options=None):
        seed = check_seed(seed)
        check_options(options)  # no reset_mask: every formation restarts (autoreset handles finished ones)
        if seed is not None:
            self._rng = np.random.default_rng(seed)
            self._np_random, self._np_random_seed = self._rng, seed
        self.sim.reset(self._rng)
        self._pending[:] = False
        self._needs_reset = False
        self._last_codes[:] = 0
        res = self.sim.result(obs_dtype=np.float32)
        return res.obs.reshape(self.num_envs, -1), self._infos(res)

    def _reset_rows(self, mask, obs, infos):
        """Reset the formations of ``mask``; write their first observation and infos in place."""
        sim = self.sim
        sim.reset(self._rng, mask)
        res = sim.result(mask, np.float32)  # only the reset formations
        obs[mask] = res.obs.reshape(int(mask.sum()), -1)
        for k, v in info_arrays(sim, res.e_p, res.terms, mask, self.info_keys).items():
            infos[k][mask] = v

    def step(self, actions):
        if self._needs_reset:
            raise ResetNeeded("step() called before reset(); call reset() first")
        a = as_real_array(actions, (self.num_envs, 2 * self.n), "actions", rows="formations", keep_float32=True)
        res = self.sim.step(a.reshape(self.num_envs, self.n, 2), obs_dtype=np.float32)
        obs = res.obs.reshape(self.num_envs, -1)
        rew = res.rewards.mean(axis=1)
        term, trunc = res.terminated, res.truncated
        self._last_codes = res.code
        infos = self._infos(res)
        done = term | trunc
        if self.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP:
            reset = self._pending.copy()
            if reset.any():  # formations that finished at the last step start over; their step is void
                self._reset_rows(reset, obs, infos)
                rew[reset] = 0.0
                term[reset] = trunc[reset] = False
                self._last_codes[reset] = 0
            self._pending = (term | trunc) & ~reset
            return obs, rew, term, trunc, infos
        if done.any():  # the finished rows only, zeros elsewhere (as Gymnasium's numeric infos)
            rows = np.flatnonzero(done)
            final = {k: self._rows_of(k, v, rows) if k[0] != "_" else done.copy() for k, v in infos.items()}
            final_obs = self._rows_of("obs", obs, rows)
            self._reset_rows(done, obs, infos)
            infos.update(final_obs=final_obs, _final_obs=done, final_info=final, _final_info=done.copy())
        return obs, rew, term, trunc, infos

    def _rows_of(self, name: str, x: np.ndarray, rows: np.ndarray) -> np.ndarray:
        """An array of ``x``'s shape and dtype, not referenced elsewhere, with ``x``'s ``rows`` and zeros elsewhere
        (a recycled one, :meth:`FormationSim.output_array`: ``np.zeros`` of a large array maps and unmaps its
        pages at every step, about 25 us each)."""
        out = self.sim.output_array("final_" + name, x.shape, x.dtype)
        out.fill(0)
        out[rows] = x[rows]
        return out
