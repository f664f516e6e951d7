"""Loading a trained model without running code from its files.

SB3's ``model.zip`` keeps its settings (the policy class, schedules, spaces) as cloudpickle
entries, and ``vecnormalize.pkl`` is a pickle: loading either runs whatever the file says. A
model folder received from someone else is read here instead:

* the weights: the zip's ``policy.pth`` through ``torch.load(weights_only=True)`` (tensors only),
  into a policy rebuilt from the run's ``config.json`` (algorithm, ``policy_kwargs``) and the
  feature and action sizes of the training env;
* the observation statistics: ``vecnormalize.json`` (numbers only), written by
  :mod:`baselines.rl.train` beside ``vecnormalize.pkl`` and applied exactly as SB3's
  ``VecNormalize.normalize_obs``.

The pickled files stay loadable with ``trusted=True`` (``--trust-pickle`` on the command line) for
folders of your own. torch and SB3 are imported on first use.
"""

from __future__ import annotations

import io
import json
import math
import os
import zipfile

import numpy as np

from fftenv.files import read_regular_file

from baselines.rl.algos import ALGOS
from baselines.safeio import atomic_write_json

__all__ = ["policy_kwargs_from_spec", "read_policy_state", "fill_critic", "CRITIC_PREFIXES", "load_policy_weights", "NormStats", "save_norm_stats", "load_norm_stats",
           "norm_stats_of", "write_safe_stats", "MAX_MODEL_BYTES"]

#: a model.zip (or one of its members) larger than this is refused
MAX_MODEL_BYTES = 512 << 20

ACTIVATIONS = ("elu", "relu", "silu", "tanh")


def policy_kwargs_from_spec(spec: dict | None) -> dict:
    """SB3 ``policy_kwargs`` from a config's plain values: ``activation_fn`` by name."""
    import torch as th

    spec = dict(spec or {})
    act = spec.get("activation_fn")
    if act is not None:
        table = {"tanh": th.nn.Tanh, "relu": th.nn.ReLU, "elu": th.nn.ELU, "silu": th.nn.SiLU}
        if not isinstance(act, str) or act.lower() not in table:
            raise ValueError(f"policy_kwargs.activation_fn must be one of {sorted(table)}, got {act!r}")
        spec["activation_fn"] = table[act.lower()]
    return spec


#: the critic's entries of an SB3 actor-critic state dict: acting never reads them, so a shipped
#: folder may leave them out (tools/ship_model.py --actor-only)
CRITIC_PREFIXES = ("mlp_extractor.value_net.", "value_net.")


def fill_critic(state: dict, fresh: dict) -> dict:
    """``state`` with the critic entries it lacks taken from ``fresh`` (a new policy's own
    initialisation); in place. Only a wholly missing critic is filled: a partial one is refused by
    ``load_state_dict``."""
    critic = [k for k in fresh if k.startswith(CRITIC_PREFIXES)]
    if critic and not any(k in state for k in critic):
        state.update({k: fresh[k] for k in critic})
    return state


def read_policy_state(path: str) -> dict:
    """The state dict in ``path``'s (an SB3 ``model.zip``) ``policy.pth``, read as tensors only.
    Errors name the file."""
    import torch as th

    try:
        raw = read_regular_file(path, MAX_MODEL_BYTES, "model")
        with zipfile.ZipFile(io.BytesIO(raw)) as zf:
            info = zf.getinfo("policy.pth")
            if info.file_size > MAX_MODEL_BYTES:
                raise ValueError(f"policy.pth is {info.file_size} bytes, over {MAX_MODEL_BYTES}")
            state = th.load(io.BytesIO(zf.read(info)), map_location="cpu", weights_only=True)
    except KeyError as exc:
        raise ValueError(f"model {path} cannot be loaded: no policy.pth in the zip") from exc
    except Exception as exc:  # noqa: BLE001 - torn zip, foreign file, pickled objects refused by weights_only
        raise ValueError(f"model {path} cannot be loaded ({type(exc).__name__}: {' '.join(str(exc).split())})") from exc
    if not isinstance(state, dict):
        raise ValueError(f"model {path}: policy.pth holds a {type(state).__name__}, not a state dict")
    return state


def load_policy_weights(path: str, algo: str, algo_kwargs: dict, obs_dim: int, act_dim: int):
    """The SB3 policy of ``algo`` (``MlpPolicy``, built from ``algo_kwargs``' ``policy_kwargs``
    for observations of ``obs_dim`` and actions in ``[-1, 1]^act_dim``) with the weights of
    ``path``'s ``policy.pth`` (:func:`read_policy_state`). Errors name the file."""
    import gymnasium as gym

    state = read_policy_state(path)
    kw = policy_kwargs_from_spec((algo_kwargs or {}).get("policy_kwargs"))
    if algo in ("ppo", "sac") and (algo_kwargs or {}).get("use_sde"):
        kw["use_sde"] = True
    obs_space = gym.spaces.Box(-np.inf, np.inf, (int(obs_dim),), np.float32)
    act_space = gym.spaces.Box(-1.0, 1.0, (int(act_dim),), np.float32)
    Policy = ALGOS[algo].policy_aliases["MlpPolicy"]
    policy = Policy(obs_space, act_space, lambda _: 0.0, **kw)
    try:
        fill_critic(state, policy.state_dict())
        policy.load_state_dict(state, strict=True)
    except (RuntimeError, ValueError) as exc:
        raise ValueError(f"model {path} does not match its config.json ({' '.join(str(exc).split())[:300]})") from exc
    policy.set_training_mode(False)
    return policy


class NormStats:
    """Observation statistics of a ``VecNormalize`` in evaluation mode: ``normalize_obs`` is SB3's
    ``clip((obs - mean) / sqrt(var + epsilon), -clip_obs, clip_obs)`` as float32."""

    def __init__(self, mean, var, count, clip_obs, epsilon, norm_obs=True, ret=None, clip_reward=10.0,
                 gamma=0.99, norm_reward=False):
        self.mean = np.asarray(mean, dtype=np.float64)
        self.var = np.asarray(var, dtype=np.float64)
        self.count = float(count)
        self.clip_obs, self.epsilon, self.norm_obs = float(clip_obs), float(epsilon), bool(norm_obs)
        self.ret = ret  # {"mean", "var", "count"} of the return statistics (for a resumed run)
        self.clip_reward, self.gamma, self.norm_reward = float(clip_reward), float(gamma), bool(norm_reward)

    def normalize_obs(self, obs: np.ndarray) -> np.ndarray:
        if not self.norm_obs:
            return obs
        return np.clip((obs - self.mean) / np.sqrt(self.var + self.epsilon), -self.clip_obs,
                       self.clip_obs).astype(np.float32)

    def to_dict(self) -> dict:
        return {"format": "fftenv.vecnormalize/1", "norm_obs": self.norm_obs, "norm_reward": self.norm_reward,
                "clip_obs": self.clip_obs, "clip_reward": self.clip_reward, "gamma": self.gamma,
                "epsilon": self.epsilon,
                "obs_rms": {"mean": self.mean.tolist(), "var": self.var.tolist(), "count": self.count},
                "ret_rms": self.ret}

    def apply_to(self, vn) -> None:
        """Copy these statistics into an SB3 ``VecNormalize`` (resuming a run)."""
        vn.obs_rms.mean, vn.obs_rms.var, vn.obs_rms.count = self.mean.copy(), self.var.copy(), self.count
        if self.ret is not None:
            vn.ret_rms.mean = np.float64(self.ret["mean"])
            vn.ret_rms.var = np.float64(self.ret["var"])
            vn.ret_rms.count = float(self.ret["count"])


def norm_stats_of(vn) -> NormStats:
    """The statistics of an SB3 ``VecNormalize``."""
    r = vn.ret_rms
    return NormStats(vn.obs_rms.mean, vn.obs_rms.var, vn.obs_rms.count, vn.clip_obs, vn.epsilon, vn.norm_obs,
                     {"mean": float(np.asarray(r.mean)), "var": float(np.asarray(r.var)), "count": float(r.count)},
                     vn.clip_reward, vn.gamma, vn.norm_reward)


def save_norm_stats(vn, path: str) -> None:
    atomic_write_json(path, norm_stats_of(vn).to_dict())


def _finite(x, name, path, positive=False):
    a = np.asarray(x, dtype=np.float64)
    if a.dtype.kind != "f" or not np.all(np.isfinite(a)) or (positive and not np.all(a >= 0)):
        raise ValueError(f"VecNormalize statistics {path}: {name} must be finite{' and >= 0' if positive else ''}")
    return a


def load_norm_stats(path: str, obs_dim: int | None = None) -> NormStats:
    """``vecnormalize.json`` (numbers only); a missing, corrupt or mis-sized file is named."""
    if not os.path.lexists(path):
        raise FileNotFoundError(f"VecNormalize statistics not found: {path} (a run trained before the JSON "
                                "statistics existed: load it with trusted=True / --trust-pickle)")
    try:
        d = json.loads(read_regular_file(path, 64 << 20, "VecNormalize statistics").decode("utf-8"))
        o = d["obs_rms"]
        mean = _finite(o["mean"], "obs_rms.mean", path)
        var = _finite(o["var"], "obs_rms.var", path, positive=True)
        ret = d.get("ret_rms")
        if ret is not None:
            ret = {k: float(_finite(ret[k], f"ret_rms.{k}", path)) for k in ("mean", "var", "count")}
        stats = NormStats(mean, var, float(_finite(o["count"], "obs_rms.count", path)),
                          float(_finite(d["clip_obs"], "clip_obs", path, True)),
                          float(_finite(d["epsilon"], "epsilon", path, True)), bool(d.get("norm_obs", True)), ret,
                          float(_finite(d.get("clip_reward", 10.0), "clip_reward", path, True)),
                          float(_finite(d.get("gamma", 0.99), "gamma", path)), bool(d.get("norm_reward", False)))
    except (KeyError, TypeError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ValueError(f"VecNormalize statistics {path} are corrupt ({type(exc).__name__}: {exc})") from exc
    if mean.ndim != 1 or mean.shape != var.shape or (obs_dim is not None and mean.shape != (int(obs_dim),)):
        raise ValueError(f"VecNormalize statistics {path}: shape {mean.shape} does not fit observations of "
                         f"size {obs_dim}")
    if not math.isfinite(stats.count):
        raise ValueError(f"VecNormalize statistics {path}: obs_rms.count must be finite")
    return stats


def write_safe_stats(run_dir: str) -> str:
    """``run_dir/vecnormalize.json`` from the folder's ``vecnormalize.pkl`` (unpickled: a folder
    of your own only), for runs trained before the JSON statistics existed. Returns its path."""
    import pickle

    src, dst = os.path.join(run_dir, "vecnormalize.pkl"), os.path.join(run_dir, "vecnormalize.json")
    with open(src, "rb") as fh:
        vn = pickle.load(fh)  # trusted by the caller
    save_norm_stats(vn, dst)
    return dst
