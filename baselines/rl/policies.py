"""Trained SB3 models as policies of the parallel env, and the paper's controller as a residual base.

:class:`SB3Policy` loads a training output folder (``model.zip``, ``vecnormalize.json``,
``config.json``; see :mod:`baselines.rl.train`) without running code from it
(:mod:`baselines.rl.safe_load`: tensors only from the zip's ``policy.pth``, numbers only from the
statistics); ``trusted=True`` loads SB3's pickles instead (``model.zip``'s cloudpickle entries,
``vecnormalize.pkl``), for folders of your own only, and exposes the policy interface every controller
of ``baselines`` shares: ``reset(seed)`` and ``act(observations, infos) -> actions`` (dicts keyed
by agent), plus ``act_batch(obs (B, N, D)) -> (B, N, 2)``. It rebuilds the training features
(:class:`baselines.rl.features.FeatureBuilder`) and the observation normalization, so the shared
evaluator scores it on exactly the observations it was trained on. A model trained with
``frame_stack`` > 1 (SB3's ``VecFrameStack``) sees its last ``frame_stack`` feature vectors;
:class:`~baselines.rl.features.FrameStack` keeps them per robot (shared) or per formation (central)
in SB3's order, so the stacked input equals the training's.

Rates. The policy acts at the control period it was trained at (``policy_dt``, the training
env's ``control_dt``). In an env with a shorter ``control_dt`` (e.g. the paper's 1 kHz setting)
it decides every ``hold = policy_dt / control_dt`` steps and holds its action in between; in
residual mode the paper's controller still runs at every env step and the held correction is
added to its torques. In an env without torque limits (``tau_max=None``, the paper's
reproduction) the normalized action is scaled by the training env's limits.

:class:`BatchedResidualController` is the paper's controller for B formations, as used by the
residual mode of the vector envs: ``act(raw_obs (B, N, D)) -> (B, N, 2)`` normalized torques, and
:meth:`BatchedResidualController.applied` tells its observers the torque actually applied
(controller + correction), so the ESOs do not mistake the correction for a disturbance.
"""

from __future__ import annotations

import os
import pickle
from dataclasses import replace

import numpy as np

from fftenv.config import make_config, min_neighbour_slots
from fftenv.observations import reslot_index

from baselines.cli import read_json
from baselines.rl.algos import ALGO_NAMES, ALGOS
from baselines.rl.features import FeatureBuilder, FrameStack
from baselines.rl.residual import RESIDUAL_SCALE, BatchedResidualController
from baselines.rl.safe_load import load_norm_stats, load_policy_weights

__all__ = ["BatchedResidualController", "ModelDoesNotFit", "SB3Policy", "load_policy", "check_model_fits",
           "read_run_config"]


def _load_json(path):
    return read_json(path)


def read_run_config(run_dir: str) -> dict:
    """``run_dir/config.json`` of a training run; a missing, corrupt or incomplete file is named."""
    path = os.path.join(run_dir, "config.json")
    if not os.path.exists(path):
        raise FileNotFoundError(f"model folder {run_dir}: config.json not found (not a baselines.train output folder?)")
    meta = read_json(path, "run config")
    missing = [k for k in ("algo", "mode", "scenario") if not isinstance(meta, dict) or k not in meta]
    if missing:
        raise ValueError(f"run config {path} is corrupt: missing {missing}")
    if meta["algo"] not in ALGO_NAMES:
        raise ValueError(f"run config {path}: algo must be one of {list(ALGO_NAMES)}, got {meta['algo']!r}")
    if meta["mode"] not in MODES:
        raise ValueError(f"run config {path}: mode must be one of {list(MODES)}, got {meta['mode']!r}")
    return meta


#: the policy modes of :mod:`baselines.rl.train`: one network per robot (shared) or for the team
MODES = ("shared", "central")


#: what the trained network's input and rate depend on: the env must match the training env here
#: (a parameter-shared policy acts per robot: any team size with the same neighbour slots)
FIT_FIELDS = ("n_robots", "neighbour_slots", "obs_mode", "object_slots", "obs_messages")


class ModelDoesNotFit(ValueError):
    """A trained model cannot act in an env (see :func:`check_model_fits`)."""


def check_model_fits(run_dir: str, train_cfg, config, mode: str = "central") -> None:
    """Raise ``ValueError`` naming the model folder, the trained and the requested values if a
    model trained on ``train_cfg`` (in ``mode``, the run's ``config.json``) cannot act in an env of
    ``config`` (team size unless shared, neighbour slots, observation mode, or a control period it
    cannot hold its action over)."""
    fields = [f for f in FIT_FIELDS if not (mode == "shared" and f == "n_robots")]
    bad = [f for f in fields if getattr(config, f) != getattr(train_cfg, f)]
    ratio = float(train_cfg.control_dt) / float(config.control_dt)
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6:
        bad.append("control_dt")
    if bad:
        trained = ", ".join(f"{f}={getattr(train_cfg, f)}" for f in bad)
        wanted = ", ".join(f"{f}={getattr(config, f)}" for f in bad)
        rule = " (the training control_dt must be a whole multiple of the env's)" if "control_dt" in bad else ""
        raise ModelDoesNotFit(f"model {run_dir} does not fit the env: trained with {trained}, the env has {wanted}{rule}")


def load_vecnormalize(path):
    """The pickled :class:`~stable_baselines3.common.vec_env.VecNormalize` statistics (no venv
    attached), in evaluation mode. Unpickling runs code: trusted files only. Raises a clear
    error if the file is missing or unreadable."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"VecNormalize statistics not found: {path}")
    try:
        with open(path, "rb") as fh:
            vn = pickle.load(fh)
    except Exception as exc:  # noqa: BLE001
        raise RuntimeError(f"cannot read VecNormalize statistics {path}: {exc}") from exc
    vn.training = False
    vn.norm_reward = False
    return vn


class SB3Policy:
    """A trained SB3 model, with its observation normalization and features, as a policy.

    Parameters
    ----------
    run_dir : str
        A training output folder (``config.json``, ``model.zip``, ``vecnormalize.pkl``).
    env, config
        The env it will act in (or its ``EnvConfig``): its ``control_dt`` sets the action hold,
        its layout must match the training env's.
    model_path, vecnormalize_path : str, optional
        Another model / statistics than the folder's (e.g. a checkpoint; ``.json`` statistics
        unless ``trusted``).
    trusted : bool
        Load SB3's pickles (the zip's cloudpickle entries, ``vecnormalize.pkl``): they run code
        when loaded, so only for folders you trust. Default: the safe path, weights and numbers only.
    deterministic : bool
        Use the policy's mean action (default) rather than sampling.
    observer, gains
        Residual models only: the controller under the correction (default: the training
        controller's observer and the ``"auto"`` gains for the env's rate).
    gate : float
        Residual models only: the share ``alpha`` in ``[0, 1]`` of the trained correction that is
        applied, ``clip(a_ctrl + alpha * residual_scale * a_policy)``; 0 is the base controller
        exactly, 1 (default) the model as trained (:mod:`baselines.bench.gate` selects it per task).
    """

    def __init__(self, run_dir: str, env=None, config=None, model_path=None, vecnormalize_path=None,
                 deterministic: bool = True, observer=None, gains=None, name=None, model=None, vecnorm=None,
                 trusted: bool = False, gate: float = 1.0):
        self.run_dir = run_dir
        self.meta = read_run_config(run_dir)
        m = self.meta
        self.train_cfg = make_config(m["scenario"], **m.get("env_kwargs", {}))
        if config is None:
            if env is None:
                config = self.train_cfg
            else:
                base = getattr(env, "unwrapped", env)
                config = getattr(env, "config", None) or getattr(base, "config")
        self.config = config
        # a shared model sees each robot's slots: an env with more slots that stay empty (or fewer)
        # gives exactly the training layout once re-slotted (empty slots are all zeros, used ones first)
        self._reslot = None
        k_env, k_train = config.neighbour_slots, self.train_cfg.neighbour_slots
        if m.get("mode") == "shared" and k_env != k_train and min_neighbour_slots(config.graph, config.comm) <= k_train:
            self._reslot = reslot_index(k_env, k_train, config.obs_mode, config.object_slots, config.obs_messages)
            config = replace(config, neighbour_slots=k_train)
        self.feature_config = config
        check_model_fits(run_dir, self.train_cfg, config, m.get("mode", "central"))
        self.N = config.n_robots
        self.agents = [f"robot_{i + 1}" for i in range(self.N)]
        if env is not None and getattr(env, "possible_agents", None):
            self.agents = list(env.possible_agents)
        self.central = m["mode"] == "central"
        self.policy_dt = float(self.train_cfg.control_dt)
        ratio = self.policy_dt / config.control_dt
        self.hold = int(round(ratio))
        self.features_kind = m.get("features", "body")
        self.residual = bool(m.get("residual", False))
        self.residual_scale = float(m.get("residual_scale", RESIDUAL_SCALE))
        gate = float(gate)
        if not 0.0 <= gate <= 1.0:  # also refuses NaN
            raise ValueError(f"gate must be in [0, 1] (the applied share of the correction), got {gate}")
        if gate != 1.0 and not self.residual:
            raise ValueError(f"gate applies to residual models only; {run_dir} is not one")
        self.gate = gate
        self.deterministic = deterministic
        self.name = name or m.get("name") or os.path.basename(os.path.normpath(run_dir))
        self.trusted = bool(trusted)
        n_train = self.train_cfg.n_robots
        dim = FeatureBuilder(self.train_cfg, 1, self.features_kind, dt=self.policy_dt).dim
        self.frame_stack = int(m.get("frame_stack", 1))
        self.frame_dim = n_train * dim if self.central else dim  # one frame of one policy input
        self.obs_dim, self.act_dim = self.frame_stack * self.frame_dim, (2 * n_train if self.central else 2)
        self.model = model if model is not None else self._load_model(model_path or os.path.join(run_dir, "model.zip"))
        stats = "vecnormalize.pkl" if self.trusted else "vecnormalize.json"
        self.vecnorm = vecnorm if vecnorm is not None else (
            self._load_stats(vecnormalize_path or os.path.join(run_dir, stats))
            if m.get("normalize", {}).get("obs", True) else None)
        self._FeatureBuilder = FeatureBuilder
        # scale from normalized actions to the env's units
        tmax = np.asarray(self.train_cfg.tau_max, dtype=float)
        self.scale = tmax / np.asarray(config.tau_max, dtype=float) if config.tau_max is not None else tmax
        self.bounded = config.tau_max is not None
        # env units -> the training's normalized torques (the features' ``last_action``)
        self.to_train = 1.0 / self.scale
        if self.residual:
            ctrl_kw = dict(m.get("controller_kwargs", {}))
            if observer is not None:
                ctrl_kw["observer"] = observer
            ctrl_kw["gains"] = gains  # the env's rate decides (None -> "auto")
            self.ctrl_kwargs = ctrl_kw
        self._B = None
        self.reset()

    def _load_stats(self, path):
        if self.trusted:
            return load_vecnormalize(path)
        return load_norm_stats(path, self.obs_dim)

    def _load_model(self, path):
        algo = self.meta["algo"]
        if not os.path.exists(path):
            raise FileNotFoundError(f"model not found: {path}")
        if not self.trusted:
            return load_policy_weights(path, algo, self.meta.get("algo_kwargs", {}), self.obs_dim, self.act_dim)
        try:
            return ALGOS[algo].load(path, device="cpu")
        except Exception as exc:  # noqa: BLE001 - a torn or foreign zip: name the file
            raise ValueError(f"model {path} cannot be loaded ({type(exc).__name__}: {exc})") from exc

    def reset(self, seed=None, index=None) -> None:
        """Start new episodes (all formations, or those in the boolean ``index``)."""
        if index is None or self._B is None:
            self._B = None
            self._t_act = None  # the env time of the last act() call
            return
        mask = np.asarray(index, dtype=bool)
        self.features.reset(mask)
        self._k[mask] = 0
        self._a[mask] = 0.0
        self._applied[mask] = 0.0
        self._n_applied[mask] = 0
        if self.frames is not None:
            self.frames.reset(self._input_rows(mask))
        if self.residual:
            self.ctrl.reset(mask)

    def _input_rows(self, mask: np.ndarray) -> np.ndarray:
        """The policy inputs (rows of the model's batch) of the formations in ``mask``."""
        return mask if self.central else np.repeat(mask, self.N)

    def _setup(self, B):
        self._B = B
        self.features = self._FeatureBuilder(self.feature_config, B, self.features_kind, dt=self.policy_dt)
        self._k = np.zeros(B, dtype=np.int64)  # env steps since the episode started
        self._a = np.zeros((B, self.N, 2))  # held normalized policy action
        self._applied = np.zeros((B, self.N, 2))  # sum of the applied torques since the last decision
        self._n_applied = np.zeros(B, dtype=np.int64)
        self.frames = None if self.frame_stack == 1 else FrameStack(B if self.central else B * self.N,
                                                                    self.frame_dim, self.frame_stack)
        if self.residual:
            self.ctrl = BatchedResidualController(self.config, B, **self.ctrl_kwargs)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(B, N, 2)`` in the env's units for raw observations ``(B, N, D)``."""
        obs = np.asarray(obs, dtype=float)
        raw = obs
        if self._reslot is not None:
            obs = self._reslotted(obs)
        B = obs.shape[0]
        if self._B != B:
            self._setup(B)
        decide = (self._k % self.hold) == 0
        if decide.any():
            # the torque applied over the last policy period, in training units
            last = self._applied / np.maximum(self._n_applied, 1)[:, None, None]
            self._last = last
            # the feature history advances only at decision steps (differences over policy_dt)
            feat = self.features(obs, last) if decide.all() else self.features.update_rows(obs, last, decide)
            self._applied[decide] = 0.0
            self._n_applied[decide] = 0
            self.last_features = feat
            x = feat.reshape(B, -1) if self.central else feat.reshape(B * self.N, -1)
            if self.frames is not None:  # only the deciding formations' stacks advance
                x = self.frames.push(x, None if decide.all() else self._input_rows(decide))
            self.last_input = x  # what the normalization and the model get (stacked, before normalization)
            if self.vecnorm is not None:
                x = self.vecnorm.normalize_obs(x)
            a, _ = self.model.predict(x, deterministic=self.deterministic)
            a = np.clip(np.asarray(a, dtype=float).reshape(B, self.N, 2), -1.0, 1.0)
            self._a[decide] = a[decide]
        self._k += 1
        u = self._a * self.scale
        if self.residual:
            base = self.ctrl.act(raw)
            share = self.gate * self.residual_scale  # gate 1: the trained scale, bit for bit
            if self.bounded:
                u = np.clip(base + share * u, -1.0, 1.0)
            else:
                u = base + share * u
            self.ctrl.applied(u)
        self._applied += u * self.to_train
        self._n_applied += 1
        return u

    def _reslotted(self, obs: np.ndarray) -> np.ndarray:
        """The env's observation ``(B, N, D_env)`` in the training layout (:func:`fftenv.observations.reslot_index`:
        every field by name, the first ``k_train`` slots, zero slots appended)."""
        src, dst, d_train = self._reslot
        out = np.zeros(obs.shape[:-1] + (d_train,))
        out[..., dst] = obs[..., src]
        return out

    def act(self, observations: dict, infos: dict | None = None) -> dict:
        """``{agent: obs (D,)} -> {agent: action (2,)}`` for one env. When the time ``t`` of
        ``infos`` does not advance past the last call's (the env was reset), the policy starts a new
        episode itself (feature history, held action), so one policy can drive episode after episode."""
        first = (infos or {}).get(self.agents[0])
        t = float(first["t"]) if isinstance(first, dict) and "t" in first else None
        if t is not None and self._t_act is not None and t <= self._t_act:
            self.reset()
        obs = np.stack([np.asarray(observations[a], dtype=float) for a in self.agents])[None]
        u = self.act_batch(obs)[0]
        self._t_act = t
        return {a: u[i].astype(np.float32) for i, a in enumerate(self.agents)}

    __call__ = act

    def __repr__(self):
        return (f"SB3Policy({self.name!r}, algo={self.meta['algo']!r}, mode={self.meta['mode']!r}, "
                f"residual={self.residual}, hold={self.hold})")


def load_policy(run_dir: str, env=None, **kwargs) -> SB3Policy:
    """Shorthand for :class:`SB3Policy`."""
    return SB3Policy(run_dir, env=env, **kwargs)
