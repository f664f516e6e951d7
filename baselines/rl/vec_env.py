"""Stable-Baselines3 vector envs over the batched simulator, for parameter-shared and centralized RL.

:class:`SharedFormationVecEnv` (``--mode shared``)
    ``B`` formations of ``N`` robots stepped in one call of :class:`fftenv.simulator.FormationSim`;
    every robot is one SB3 sub-env slot, ``slot = b * N + i``, so one policy is shared by all
    robots. ``num_envs = B * N``, observation ``(F,)`` per robot, action ``(2,)`` per robot, reward
    the robot's own reward of the parallel env.
:class:`CentralFormationVecEnv` (``--mode central``)
    The Gymnasium vector env of ``fftenv/PathFormation-v1`` (``gym.make_vec`` with its
    ``vector_entry_point``): one slot per formation, observation the ``N`` robots' features
    concatenated, action ``(2 N,)``, reward the mean of the robots' rewards.

Both follow SB3's ``VecEnv`` contract and autoreset a formation when it ends:

* ``dones[k]`` is ``terminated or truncated``; ``infos[k]["TimeLimit.truncated"]`` is True only
  for a time-limit end (not for a fault), so SB3 bootstraps the value of the last state on
  truncation (PPO's ``collect_rollouts``, the replay buffers' ``handle_timeout_termination``)
  and not on termination. (SuperSuit's ``pettingzoo_env_to_vec_env_v1`` route reports
  ``terminated or truncated`` as one flag, so time limits look like deaths.)
* ``infos[k]["terminal_observation"]`` holds the last observation of the finished episode;
  the returned observation is already the first one of the next episode.
* ``infos[k]["termination_reason"]`` names a fault (``""`` otherwise) and, on done,
  ``infos[k]["episode_reward_terms"]`` the mean cost terms of the episode.

Observations are built by :class:`FeatureBuilder` from the env's raw per-robot observation
(``features="raw"`` passes it through; the default ``"body"`` rotates it into the robot's frame
and adds finite-difference velocity features; see its docstring). The same builder is used by
:class:`baselines.rl.policies.SB3Policy` when a trained model is scored on the parallel env, so the
features at evaluation are those seen in training.

Residual mode (``residual=True``): the policy's action is a correction added to the paper's
controller, ``a = clip(a_ctrl + residual_scale * a_policy, -1, 1)`` (normalized torques), with one
controller per formation (``baselines.control.controller``).

Wall time spent inside ``step``/``reset`` (simulator, features, controller) is accumulated in
``timers`` so training can report the share of time spent in the env.
"""

from __future__ import annotations

import time
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
try:
    from stable_baselines3.common.vec_env.base_vec_env import VecEnv
except ImportError as exc:  # the train extra
    raise ImportError("baselines.rl.vec_env needs stable-baselines3: pip install -e '.[train]'") from exc

import fftenv  # noqa: F401  (registers the gymnasium id fftenv/PathFormation-v1)
from fftenv.config import make_config
from fftenv.limits import MAX_FORMATIONS, check_count
from fftenv.rewards import TERM_NAMES
from fftenv.simulator import FormationSim
from fftenv.termination import REASON_NAMES

from baselines.rl.config import DEFAULT_N_FORMATIONS
from baselines.rl.features import FeatureBuilder
from baselines.rl.residual import RESIDUAL_SCALE, BatchedResidualController

_INFO_KEYS = (*(f"reward_{k}" for k in TERM_NAMES), "termination_code")  # all the vector env's infos this adapter reads

__all__ = ["FeatureBuilder", "SharedFormationVecEnv", "CentralFormationVecEnv", "MixtureVecEnv", "make_vec_env", "Timers"]

class Timers:
    """Accumulated wall time (s) of named sections; ``with timers("env"): ...``."""

    def __init__(self):
        self.total: dict[str, float] = {}
        self.calls: dict[str, int] = {}
        self._name = None

    def __call__(self, name: str):
        self._name = name
        return self

    def __enter__(self):
        self._t0 = time.perf_counter()
        return self

    def __exit__(self, *exc):
        dt = time.perf_counter() - self._t0
        self.total[self._name] = self.total.get(self._name, 0.0) + dt
        self.calls[self._name] = self.calls.get(self._name, 0) + 1
        return False

    def add(self, name: str, dt: float) -> None:
        self.total[name] = self.total.get(name, 0.0) + dt
        self.calls[name] = self.calls.get(name, 0) + 1

    def as_dict(self) -> dict:
        return {k: {"seconds": v, "calls": self.calls.get(k, 0)} for k, v in self.total.items()}


class _Slot:
    """What ``get_attr`` / ``set_attr`` / ``env_method`` see as one sub-env: robot ``robot`` of
    formation ``formation``. Unknown attributes are looked up on the vector env."""

    def __init__(self, venv, formation: int, robot: int | None):
        self._venv = venv
        self.formation = formation
        self.robot = robot
        self.agent = None if robot is None else f"robot_{robot + 1}"
        self.render_mode = None

    def __getattr__(self, name):  # only called when normal lookup fails
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._venv, name)

    def state(self) -> np.ndarray:
        """True ``[x, y, theta, v, omega]`` of this robot (all robots of the formation if central)."""
        s = self._venv.sim.s[self.formation]
        return (s if self.robot is None else s[self.robot]).copy()

    def formation_error(self) -> np.ndarray:
        e = self._venv.sim.formation_error()[self.formation]
        return e if self.robot is None else e[self.robot]


class _FormationVecEnvBase(VecEnv):
    """Shared machinery: the simulator, the features, the residual controller, timers, autoreset."""

    central = False

    def __init__(self, scenario="paper", n_formations: int = DEFAULT_N_FORMATIONS, env_kwargs: dict | None = None,
                 features: str = "body", residual: bool = False, residual_scale: float = RESIDUAL_SCALE,
                 controller_kwargs: dict | None = None, seed: int | None = None,
                 desync: bool = True):
        self.scenario = scenario
        self.env_kwargs = dict(env_kwargs or {})
        self.env_kwargs.pop("render_mode", None)
        self.B = check_count("n_formations", n_formations, MAX_FORMATIONS)
        self._build_backend()
        self.cfg = self.sim.cfg
        self.N = self.cfg.n_robots
        if self.cfg.tau_max is None:
            raise ValueError("the SB3 vector envs need bounded actions: tau_max must not be None")
        self.features = FeatureBuilder(self.cfg, self.B, features)
        self.feature_kind = features
        self.residual = bool(residual)
        self.residual_scale = float(residual_scale)
        self.controller_kwargs = dict(controller_kwargs or {})
        self.controller = None
        if self.residual:
            self.controller = BatchedResidualController(self.cfg, self.B, **self.controller_kwargs)
        self.timers = Timers()
        self._rng = np.random.default_rng(seed)
        self._pending_seed = seed
        self.desync = bool(desync)
        self._last_action = np.zeros((self.B, self.N, 2))
        self._ep_terms = np.zeros((self.B, self.N, len(TERM_NAMES)))
        self._actions = None
        self._ctrl_action = np.zeros((self.B, self.N, 2))
        n = self.B if self.central else self.B * self.N
        self._slots = [_Slot(self, k, None) if self.central else _Slot(self, k // self.N, k % self.N)
                       for k in range(n)]
        obs_space, act_space = self._spaces()
        super().__init__(n, obs_space, act_space)

    # -- backend hooks ------------------------------------------------------------------
    def _build_backend(self):  # sets self.sim
        raise NotImplementedError

    def _spaces(self):
        raise NotImplementedError

    def _backend_reset(self, index, reset_raw=None, reset_mask=None):
        """Reset formations ``index`` (bool mask, or None for all) and return the raw
        observation ``(B, N, D)`` (rows outside ``index`` are unspecified). Formations in
        ``reset_mask`` were already reset by the backend, with observation ``reset_raw``."""
        raise NotImplementedError

    def _backend_step(self, a):
        """Step all formations under normalized actions ``(B, N, 2)``; return a dict of the raw
        last observation ``raw (B, N, D)``, cost ``terms (B, N, T)``, rewards ``rew (B, N)``,
        ``term (B,)``, ``trunc (B,)`` (the simulator's), ``steps (B,)`` and ``reason (B,)`` of the step, and,
        if the backend reset formations itself, ``reset_mask (B,)`` and ``reset_raw (B, N, D)``."""
        raise NotImplementedError

    def _backend_truncate_at(self, steps):
        """Truncate the running episodes after ``steps (B,)`` steps (the desynchronised first episodes)."""
        raise NotImplementedError

    # -- helpers --------------------------------------------------------------------------
    def _obs_to_slots(self, feat):  # (B, N, F) -> SB3 observation
        raise NotImplementedError

    def _actions_from_slots(self, actions):  # SB3 actions -> (B, N, 2)
        raise NotImplementedError

    def _rewards_to_slots(self, rew):
        raise NotImplementedError

    def _start(self, mask):
        """Bookkeeping for formations (bool mask) that start an episode."""
        self.features.reset(mask)
        self._last_action[mask] = 0.0
        self._ep_terms[mask] = 0.0
        if self.controller is not None:
            self.controller.reset(mask)

    # -- VecEnv API ---------------------------------------------------------------------------
    def seed(self, seed: int | None = None):
        """Seed the env's one RNG at the next :meth:`reset` (slot k reports ``seed + k``)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        self._pending_seed = seed
        self._seeds = [seed + k for k in range(self.num_envs)]
        return self._seeds

    def reset(self):
        t0 = time.perf_counter()
        if self._pending_seed is not None:
            self._rng = np.random.default_rng(self._pending_seed)
            self._pending_seed = None
        self._reset_seeds()
        self._reset_options()
        mask = np.ones(self.B, dtype=bool)
        raw = self._backend_reset(None)
        self._start(mask)
        self.features.prime(mask, raw)
        if self.desync and self.B > 1:
            # spread the first episodes over the horizon (truncated early, so they bootstrap):
            # otherwise every formation is at the same time of its episode in every rollout
            limit = self._rng.integers(max(1, self.cfg.max_cycles // 4), self.cfg.max_cycles + 1, self.B)
            limit[0] = self.cfg.max_cycles
            self._backend_truncate_at(limit)
        if self.controller is not None:
            self._ctrl_action = self.controller.act(raw)
        feat = self.features(raw, self._last_action, update=False)
        self.timers.add("env_reset", time.perf_counter() - t0)
        return self._obs_to_slots(feat)

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        t0 = time.perf_counter()
        a = self._actions_from_slots(self._actions)
        if not np.all(np.isfinite(a)):
            raise ValueError("actions are not finite")
        a = np.clip(a, -1.0, 1.0)
        if self.controller is not None:
            applied = np.clip(self._ctrl_action + self.residual_scale * a, -1.0, 1.0)
            self.controller.applied(applied)
        else:
            applied = a
        out = self._backend_step(applied)
        raw, terms, rew, term, trunc, steps, reasons = (out["raw"], out["terms"], out["rew"], out["term"],
                                                          out["trunc"], out["steps"], out["reason"])
        self._ep_terms += terms
        done = term | trunc
        self._last_action = applied.copy()
        feat = self.features(raw, self._last_action)
        infos: list[dict[str, Any]] = [{"TimeLimit.truncated": False} for _ in range(self.num_envs)]
        if done.any():
            t_reset = time.perf_counter()
            for b in np.flatnonzero(done):
                ep = (self._ep_terms[b] / max(int(steps[b]), 1)).mean(axis=0)
                ep_terms = dict(zip(TERM_NAMES, ep.tolist()))
                for k in self._slot_range(b):
                    infos[k]["TimeLimit.truncated"] = bool(trunc[b])
                    infos[k]["terminal_observation"] = self._slot_obs(feat, b, k)
                    infos[k]["termination_reason"] = str(reasons[b])
                    infos[k]["episode_reward_terms"] = ep_terms
            raw_new = self._backend_reset(done, out.get("reset_raw"), out.get("reset_mask"))
            self._start(done)
            feat[done] = self.features(raw_new, self._last_action, update=False)[done]
            raw = raw.copy()
            raw[done] = raw_new[done]
            self.features.prime(done, raw_new)
            self.timers.add("env_autoreset", time.perf_counter() - t_reset)
        if self.controller is not None:
            t_c = time.perf_counter()
            self._ctrl_action = self.controller.act(raw)
            self.timers.add("controller", time.perf_counter() - t_c)
        obs = self._obs_to_slots(feat)
        rews = self._rewards_to_slots(rew)
        dones = np.repeat(done, 1 if self.central else self.N)
        self.timers.add("env_step", time.perf_counter() - t0)
        return obs, rews, dones, infos

    def close(self) -> None:
        pass

    def _get_indices(self, indices):
        if indices is None:
            return range(self.num_envs)
        if isinstance(indices, (int, np.integer)):
            return [int(indices)]
        return indices

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self._slots[k], attr_name) for k in self._get_indices(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for k in self._get_indices(indices):
            setattr(self._slots[k], attr_name, value)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [getattr(self._slots[k], method_name)(*method_args, **method_kwargs) for k in self._get_indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._get_indices(indices)]

    def get_images(self):
        return [None for _ in range(self.num_envs)]

    # -- info ---------------------------------------------------------------------------------
    @property
    def env_seconds(self) -> float:
        """Wall time spent in :meth:`reset` and :meth:`step_wait` so far."""
        return self.timers.total.get("env_step", 0.0) + self.timers.total.get("env_reset", 0.0)

    def describe(self) -> dict:
        """What is needed to rebuild this env (saved in ``config.json``)."""
        return {"scenario": self.scenario, "env_kwargs": self.env_kwargs, "n_formations": self.B,
                "features": self.feature_kind, "residual": self.residual,
                "residual_scale": self.residual_scale, "controller_kwargs": self.controller_kwargs,
                "central": self.central}


class SharedFormationVecEnv(_FormationVecEnvBase):
    """Parameter sharing: every robot of every formation is a slot, ``slot = b * N + i``.

    Parameters
    ----------
    scenario, env_kwargs
        As for :func:`fftenv.parallel_env` (``scenario="paper"``; ``env_kwargs`` override it).
    n_formations : int
        ``B``, formations stepped together; ``num_envs = B * N``.
    features : {"body", "raw"}
        See :class:`FeatureBuilder`.
    residual : bool
        Add the policy's action, times ``residual_scale``, to the paper's controller.
    seed : int or None
        Seeds the env's one RNG at the first reset (``seed()`` re-seeds at the next reset).
    desync : bool
        Truncate the first episode of formation b > 0 at a random step in
        ``[max_cycles / 4, max_cycles]`` so the formations are not in lock-step (PPO's rollouts
        then cover all phases of an episode). Only the first episode; later ones are full.
    """

    central = False

    def _build_backend(self):
        self.sim = FormationSim(make_config(self.scenario, **self.env_kwargs), batch_size=self.B)

    def _spaces(self):
        F = self.features.dim
        return (spaces.Box(-np.inf, np.inf, (F,), np.float32), spaces.Box(-1.0, 1.0, (2,), np.float32))

    # raw observations are rounded to float32, as the parallel env returns them, so the
    # features in training equal those the policy computes from the parallel env
    def _backend_reset(self, index, reset_raw=None, reset_mask=None):
        self.sim.reset(self._rng, index)
        return self.sim.observe().astype(np.float32).astype(float)

    def _backend_step(self, a):
        res = self.sim.step(a, obs_dtype=np.float32)
        return {"raw": res.obs.astype(float), "terms": res.terms, "rew": res.rewards, "term": res.terminated,
                "trunc": res.truncated, "steps": self.sim.steps.copy(), "reason": REASON_NAMES[res.code]}

    def _backend_truncate_at(self, steps):
        self.sim.limit[:] = steps

    def _slot_range(self, b):
        return range(b * self.N, (b + 1) * self.N)

    def _slot_obs(self, feat, b, k):
        return feat[b, k - b * self.N].copy()

    def _obs_to_slots(self, feat):
        return feat.reshape(self.B * self.N, -1)

    def _actions_from_slots(self, actions):
        return np.asarray(actions, dtype=float).reshape(self.B, self.N, 2)

    def _rewards_to_slots(self, rew):
        return rew.reshape(-1).astype(np.float32)


class CentralFormationVecEnv(_FormationVecEnvBase):
    """A centralized policy on ``fftenv/PathFormation-v1``: one slot per formation.

    Built on ``gym.make_vec("fftenv/PathFormation-v1", num_envs=B, vectorization_mode=
    "vector_entry_point")`` (the registered batched :class:`fftenv.gym_env.PathFormationVectorEnv`).
    Observation: the robots' features (:class:`FeatureBuilder`) concatenated, robot 1 first;
    action ``(2 N,)``; reward: the mean of the robots' rewards, as in the Gymnasium env. The
    vector env's same-step autoreset (``final_obs``) is translated into SB3's
    ``terminal_observation``; the ``desync`` first-episode limits are the vector env's
    (``truncate_at``), so every episode end and reset is the vector env's own.
    """

    central = True

    def _build_backend(self):
        kw = dict(self.env_kwargs)
        self.gym_vec = gym.make_vec("fftenv/PathFormation-v1", num_envs=self.B,
                                    vectorization_mode="vector_entry_point", scenario=self.scenario,
                                    info_keys=_INFO_KEYS, **kw)
        self.sim = self.gym_vec.unwrapped.sim
        self._D = self.gym_vec.unwrapped.single_observation_space.shape[0] // self.sim.N

    def _spaces(self):
        F = self.features.dim * self.N
        return (spaces.Box(-np.inf, np.inf, (F,), np.float32),
                spaces.Box(-1.0, 1.0, (2 * self.N,), np.float32))

    def _backend_reset(self, index, reset_raw=None, reset_mask=None):
        if index is None:
            obs, _ = self.gym_vec.reset(seed=int(self._rng.integers(2**31)))
            return obs.reshape(self.B, self.N, self._D).astype(float)
        # every episode that ended (time limit, desync limit or fault) was reset by the vector env itself
        assert reset_mask is not None and not (index & ~reset_mask).any()
        return reset_raw

    def _backend_truncate_at(self, steps):
        self.gym_vec.unwrapped.truncate_at(steps)

    def _backend_step(self, a):
        sim = self.sim
        steps = sim.steps + 1  # the vector env may reset a formation inside step
        obs, rew, term, trunc, info = self.gym_vec.step(a.reshape(self.B, 2 * self.N).astype(np.float32))
        terms = np.stack([info[f"reward_{k}"] for k in TERM_NAMES], axis=-1)  # (B, N, 6)
        code = info["termination_code"][:, 0]
        if "final_info" in info:  # SAME_STEP: the finished formations' last-step infos
            m, fin = np.asarray(info["_final_info"], dtype=bool), info["final_info"]
            terms[m] = np.stack([fin[f"reward_{k}"][m] for k in TERM_NAMES], axis=-1)
            code = np.where(m, fin["termination_code"][:, 0], code)
        reason = REASON_NAMES[code]
        shape = (self.B, self.N, self._D)
        out = {"terms": terms, "term": np.asarray(term, dtype=bool), "trunc": np.asarray(trunc, dtype=bool),
               "steps": steps, "reason": reason}
        out["rew"] = sim.rewards(out["terms"])
        if "final_obs" in info:  # SAME_STEP autoreset: final_obs is the last obs, obs the new one
            mask = np.asarray(info["_final_obs"], dtype=bool)
            raw = obs.reshape(shape).astype(float)
            out["reset_raw"] = raw.copy()
            out["reset_mask"] = mask
            raw[mask] = np.asarray(info["final_obs"]).reshape(shape)[mask]
            out["raw"] = raw
        else:
            out["raw"] = obs.reshape(shape).astype(float)
        return out

    def _slot_range(self, b):
        return range(b, b + 1)

    def _slot_obs(self, feat, b, k):
        return feat[b].reshape(-1).copy()

    def _obs_to_slots(self, feat):
        return feat.reshape(self.B, -1)

    def _actions_from_slots(self, actions):
        return np.asarray(actions, dtype=float).reshape(self.B, self.N, 2)

    def _rewards_to_slots(self, rew):
        return rew.mean(axis=1).astype(np.float32)


class MixtureVecEnv(VecEnv):
    """Parameter-shared vector envs of several scenarios side by side, as one SB3 ``VecEnv``: part
    k's slots follow part k-1's, so one rollout holds every part's robots (a multi-task batch).

    The parts must share the observation and action spaces (the same features and neighbour slots;
    the team size may differ: every robot is a slot). Each part keeps its own simulator, RNG,
    autoreset and residual controller; :attr:`timers` is one set over all parts. Part k's rewards
    are multiplied by ``reward_scales[k]`` (default 1: as the part returns them).
    """

    def __init__(self, parts, reward_scales=None):
        parts = list(parts)
        scales = [1.0] * len(parts) if reward_scales is None else [float(x) for x in reward_scales]
        if len(scales) != len(parts) or not all(0.0 < x < float("inf") for x in scales):
            raise ValueError(f"mixture: reward_scales must be one number > 0 per part, got {reward_scales!r}")
        self.reward_scales = scales
        if not parts or any(p.central for p in parts):
            raise ValueError("mixture: needs at least one part, all parameter-shared (mode 'shared')")
        for p in parts[1:]:
            if p.observation_space != parts[0].observation_space or p.action_space != parts[0].action_space:
                raise ValueError(f"mixture: part {p.scenario!r} has observation {p.observation_space.shape} and action "
                                 f"{p.action_space.shape}, the first part {parts[0].observation_space.shape} and "
                                 f"{parts[0].action_space.shape} (same features and neighbour_slots needed)")
        self.parts = parts
        self.bounds = np.cumsum([0] + [p.num_envs for p in parts])
        first = parts[0]
        self.B, self.N, self.cfg = first.B, first.N, first.cfg  # the run's own part (the log's team line)
        self.central = False
        super().__init__(int(self.bounds[-1]), first.observation_space, first.action_space)

    @property
    def timers(self):
        return self.parts[0].timers

    @timers.setter
    def timers(self, value):
        for p in self.parts:
            p.timers = value

    def _split(self, x):
        return [x[lo:hi] for lo, hi in zip(self.bounds[:-1], self.bounds[1:])]

    def seed(self, seed: int | None = None):
        """Part k's stream starts at ``seed`` plus its first slot (slot j reports ``seed + j``)."""
        if seed is None:
            seed = int(np.random.randint(0, np.iinfo(np.uint32).max, dtype=np.uint32))
        return [s for k, p in enumerate(self.parts) for s in p.seed(seed + int(self.bounds[k]))]

    def reset(self):
        return np.concatenate([p.reset() for p in self.parts])

    def step_async(self, actions: np.ndarray) -> None:
        for p, a in zip(self.parts, self._split(np.asarray(actions))):
            p.step_async(a)

    def step_wait(self):
        out = [p.step_wait() for p in self.parts]
        rews = [o[1] if c == 1.0 else (o[1] * np.float32(c)) for o, c in zip(out, self.reward_scales)]
        return (np.concatenate([o[0] for o in out]), np.concatenate(rews),
                np.concatenate([o[2] for o in out]), [i for o in out for i in o[3]])

    def close(self) -> None:
        for p in self.parts:
            p.close()

    def _where(self, indices):
        ks = range(self.num_envs) if indices is None else [int(indices)] if isinstance(indices, (int, np.integer)) \
            else indices
        for k in ks:
            j = int(np.searchsorted(self.bounds, k, side="right")) - 1
            yield self.parts[j], k - int(self.bounds[j])

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [p.get_attr(attr_name, k)[0] for p, k in self._where(indices)]

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for p, k in self._where(indices):
            p.set_attr(attr_name, value, k)

    def env_method(self, method_name: str, *method_args, indices=None, **method_kwargs) -> list[Any]:
        return [p.env_method(method_name, *method_args, indices=k, **method_kwargs)[0] for p, k in self._where(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False for _ in self._where(indices)]

    def get_images(self):
        return [None for _ in range(self.num_envs)]

    @property
    def env_seconds(self) -> float:
        return self.parts[0].env_seconds  # the timers are shared: every part's time is in them

    def describe(self) -> dict:
        return {**self.parts[0].describe(), "mixture": [{**p.describe(), "reward_scale": c}
                                                        for p, c in zip(self.parts[1:], self.reward_scales[1:])]}


def make_vec_env(mode: str = "shared", **kwargs) -> _FormationVecEnvBase:
    """``mode="shared"`` -> :class:`SharedFormationVecEnv`, ``"central"`` -> :class:`CentralFormationVecEnv`."""
    if mode == "shared":
        return SharedFormationVecEnv(**kwargs)
    if mode == "central":
        return CentralFormationVecEnv(**kwargs)
    raise ValueError(f"mode must be 'shared' or 'central', got {mode!r}")
