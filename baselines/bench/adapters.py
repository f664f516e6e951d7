"""Checkpoint adapters: policies trained in BenchMARL or RLlib, acting in the benchmark with NumPy only.

An export step run in the library's own venv (:mod:`baselines.rl.benchmarl_export`,
:mod:`baselines.rl.rllib_export`) writes a weights-only folder; this module reads it in the main
venv, without the library, without pickles (``np.load(allow_pickle=False)``) and without running
any code from the folder:

``policy.json``
    ``format`` (``"fftenv-mlp-policy"``), ``version`` (1), ``library`` (``"benchmarl"`` or
    ``"rllib"``), ``obs_dim``, ``n_agents``, ``layers`` (``[{"in", "out"}]``, the MLP in order),
    ``activation`` (between layers; the last layer is linear), ``obs_normalization`` (``null``
    or ``{"kind": "per_robot_mean_std", "eps", "clip", "agents"}``), ``head`` (``{"kind",
    "loc": [start, stop], "low", "high"}``) and ``training`` (what the run cost: frames, robot
    transitions, wall seconds, the env's keyword arguments, the algorithm's settings).
``policy.npz``
    ``w0, b0, w1, b1, ...`` (``w_k``: ``(out, in)`` as ``torch.nn.Linear`` stores it), and with a
    normalisation ``obs_mean``, ``obs_std`` (``(n_agents, obs_dim)``).

Deterministic actions, as each library's own deterministic evaluation computes them:

- ``tanh_normal`` (BenchMARL MAPPO/IPPO, ``TanhNormal.deterministic_sample``):
  ``a = low + (high - low) (t + 1) / 2`` with ``t = clip(tanh(loc), -1 + eps, 1 - eps)``;
- ``gaussian_mean_clip`` (RLlib PPO, ``explore=False``): ``a = clip(low + (high - low) (loc + 1) / 2, low, high)``.

The policy is shared by the robots and batched over ``B * N`` robot rows; RLlib's
``MeanStdFilter`` keeps one set of statistics per robot id, so an RLlib folder acts only on teams of
its ``n_agents``.
"""

from __future__ import annotations

import json
import os

import numpy as np

from fftenv.config import make_config, min_neighbour_slots
from fftenv.observations import MESSAGE_DIM, OWN_DIM, SLOT_DIM, obs_dim, reslot_index

from baselines.rl.policies import ModelDoesNotFit
from baselines.safeio import read_nofollow

__all__ = ["FORMAT", "LIBRARIES", "ExportedPolicy", "load_exported"]

FORMAT = "fftenv-mlp-policy"
LIBRARIES = ("benchmarl", "rllib")
HEADS = ("tanh_normal", "gaussian_mean_clip")
_ACTIVATIONS = {"tanh": np.tanh, "relu": lambda x: np.maximum(x, 0.0), "identity": lambda x: x,
                "elu": lambda x: np.where(x > 0, x, np.expm1(np.minimum(x, 0.0))),
                "silu": lambda x: x / (1.0 + np.exp(-x))}
_JSON_LIMIT = 1 << 20
_NPZ_LIMIT = 64 << 20


def _fail(folder: str, msg: str):
    raise ValueError(f"exported policy {folder}: {msg}")


def _floats(folder, name, v, n):
    a = np.asarray(v, dtype=float) if isinstance(v, list) else None
    if a is None or a.shape != (n,) or not np.all(np.isfinite(a)):
        _fail(folder, f"{name} must be a list of {n} finite numbers, got {v!r}")
    return a


def load_exported(folder: str, library: str | None = None) -> tuple[dict, dict]:
    """``(spec, arrays)`` of an exported folder, checked: ``ValueError`` names the folder and the rule."""
    if not os.path.isdir(folder):
        raise ValueError(f"exported policy {folder!r}: not a folder")
    try:
        spec = json.loads(read_nofollow(os.path.join(folder, "policy.json"), _JSON_LIMIT, "policy.json"))
    except (OSError, ValueError) as exc:
        _fail(folder, f"policy.json: {exc}")
    if not isinstance(spec, dict) or spec.get("format") != FORMAT or spec.get("version") != 1:
        _fail(folder, f"policy.json must have format {FORMAT!r} and version 1")
    if spec.get("library") not in LIBRARIES or (library is not None and spec["library"] != library):
        _fail(folder, f"library must be {library or LIBRARIES!r}, got {spec.get('library')!r}")
    layers = spec.get("layers")
    if not isinstance(layers, list) or not layers or not all(
            isinstance(L, dict) and isinstance(L.get("in"), int) and isinstance(L.get("out"), int)
            and L["in"] > 0 and L["out"] > 0 for L in layers):
        _fail(folder, "layers must be a non-empty list of {'in': int > 0, 'out': int > 0}")
    for a, b in zip(layers, layers[1:]):
        if a["out"] != b["in"]:
            _fail(folder, f"layers must chain (a layer's out is the next one's in), got {a} then {b}")
    if spec.get("obs_dim") != layers[0]["in"]:
        _fail(folder, f"obs_dim must equal the first layer's in ({layers[0]['in']}), got {spec.get('obs_dim')!r}")
    if spec.get("activation") not in _ACTIVATIONS:
        _fail(folder, f"activation must be one of {sorted(_ACTIVATIONS)}, got {spec.get('activation')!r}")
    n_agents = spec.get("n_agents")
    if not isinstance(n_agents, int) or n_agents < 1:
        _fail(folder, f"n_agents must be an integer >= 1, got {n_agents!r}")
    head = spec.get("head")
    if not isinstance(head, dict) or head.get("kind") not in HEADS:
        _fail(folder, f"head.kind must be one of {HEADS}")
    loc = head.get("loc")
    if not (isinstance(loc, list) and len(loc) == 2 and all(isinstance(x, int) for x in loc)
            and 0 <= loc[0] and loc[1] - loc[0] == 2 and loc[1] <= layers[-1]["out"]):
        _fail(folder, f"head.loc must be [start, start + 2] within the last layer's {layers[-1]['out']} outputs, got {loc!r}")
    low, high = _floats(folder, "head.low", head.get("low"), 2), _floats(folder, "head.high", head.get("high"), 2)
    if not np.all(high > low):
        _fail(folder, f"head.high must be > head.low, got {high.tolist()} and {low.tolist()}")
    if head["kind"] == "tanh_normal":
        eps = head.get("safe_tanh_eps", 0.0)
        if not isinstance(eps, (int, float)) or not 0.0 <= eps < 0.5:
            _fail(folder, f"head.safe_tanh_eps must be in [0, 0.5), got {eps!r}")
    norm = spec.get("obs_normalization")
    if norm is not None:
        if not isinstance(norm, dict) or norm.get("kind") != "per_robot_mean_std":
            _fail(folder, "obs_normalization must be null or {'kind': 'per_robot_mean_std', ...}")
        if not isinstance(norm.get("eps"), (int, float)) or norm["eps"] < 0:
            _fail(folder, f"obs_normalization.eps must be a number >= 0, got {norm.get('eps')!r}")
        if norm.get("clip") is not None and (not isinstance(norm["clip"], (int, float)) or norm["clip"] <= 0):
            _fail(folder, f"obs_normalization.clip must be null or > 0, got {norm.get('clip')!r}")
    try:
        raw = read_nofollow(os.path.join(folder, "policy.npz"), _NPZ_LIMIT, "policy.npz")
        import io

        with np.load(io.BytesIO(raw), allow_pickle=False) as z:
            arrays = {k: np.asarray(z[k], dtype=np.float64) for k in z.files}
    except (OSError, ValueError) as exc:
        _fail(folder, f"policy.npz: {exc}")
    want = {f"w{k}": (L["out"], L["in"]) for k, L in enumerate(layers)} | {f"b{k}": (L["out"],) for k, L in enumerate(layers)}
    if norm is not None:
        want |= {"obs_mean": (n_agents, spec["obs_dim"]), "obs_std": (n_agents, spec["obs_dim"])}
    if set(arrays) != set(want):
        _fail(folder, f"policy.npz must hold exactly {sorted(want)}, got {sorted(arrays)}")
    for k, shape in want.items():
        if arrays[k].shape != shape or not np.all(np.isfinite(arrays[k])):
            _fail(folder, f"policy.npz: {k} must be finite of shape {shape}, got {arrays[k].shape}")
    if norm is not None and np.any(arrays["obs_std"] < 0):
        _fail(folder, "policy.npz: obs_std must be >= 0")
    return spec, arrays


class ExportedPolicy:
    """The deterministic batched policy of an exported folder (see the module docstring).

    ``config``: the env's :class:`~fftenv.config.EnvConfig`. A folder whose training env had more
    neighbour slots than the env acts on the env's observation with the unused slots appended as
    zeros (a shared policy's empty slots are all zeros, used ones first), as the SB3 adapter does;
    :class:`ModelDoesNotFit` when the env's graph needs more slots than the policy has, its control
    period differs, or (per-robot statistics) its team size differs."""

    def __init__(self, folder: str, config, library: str | None = None):
        self.folder = folder
        self.spec, arrays = load_exported(folder, library)
        s = self.spec
        self.layers = [(arrays[f"w{k}"].T.copy(), arrays[f"b{k}"]) for k in range(len(s["layers"]))]
        self.act_fn = _ACTIVATIONS[s["activation"]]
        self.head = s["head"]
        self.low, self.high = np.asarray(self.head["low"], float), np.asarray(self.head["high"], float)
        norm = s.get("obs_normalization")
        self.norm = None if norm is None else (arrays["obs_mean"], arrays["obs_std"] + float(norm["eps"]), norm.get("clip"))
        self.config = config
        self._reslot = self._fit(config)

    def _fit(self, config):
        s, d = self.spec, self.spec["obs_dim"]
        train_kw = (s.get("training") or {}).get("env_kwargs")
        tail = 2 if config.obs_mode == "full" else 0
        msg = config.obs_messages
        k_train = (d - OWN_DIM - tail) // (SLOT_DIM + (MESSAGE_DIM if msg else 0))
        if train_kw:
            kw = dict(train_kw)
            tc = make_config(kw.pop("scenario", "paper"), **kw)
            for f in ("obs_mode", "obs_messages"):
                if getattr(tc, f) != getattr(config, f):
                    raise ModelDoesNotFit(f"model {self.folder} does not fit the env: trained with {f}="
                                          f"{getattr(tc, f)}, the env has {f}={getattr(config, f)}")
            if abs(float(tc.control_dt) - float(config.control_dt)) > 1e-12:
                raise ModelDoesNotFit(f"model {self.folder} does not fit the env: trained with control_dt={tc.control_dt}, "
                                      f"the env has control_dt={config.control_dt}")
            k_train = tc.neighbour_slots
        if obs_dim(k_train, config.obs_mode, messages=msg) != d:
            raise ModelDoesNotFit(f"model {self.folder} does not fit the env: its obs_dim {d} is no observation layout "
                                  f"of obs_mode={config.obs_mode!r}, obs_messages={msg}")
        if self.norm is not None and config.n_robots != s["n_agents"]:
            raise ModelDoesNotFit(f"model {self.folder} does not fit the env: its observation statistics are per robot "
                                  f"for n_robots={s['n_agents']}, the env has n_robots={config.n_robots}")
        k_env = config.neighbour_slots
        if k_env == k_train:
            return None
        if min_neighbour_slots(config.graph, config.comm) > k_train:
            raise ModelDoesNotFit(f"model {self.folder} does not fit the env: trained with neighbour_slots={k_train}, "
                                  f"the env has neighbour_slots={k_env}")
        return reslot_index(k_env, k_train, config.obs_mode, 0, msg)

    def reset(self, seed=None, index=None) -> None:
        pass  # memoryless

    def _reslotted(self, obs):
        src, dst, d_train = self._reslot  # fftenv.observations.reslot_index: every field by name
        out = np.zeros(obs.shape[:-1] + (d_train,))
        out[..., dst] = obs[..., src]
        return out

    def forward(self, obs: np.ndarray) -> np.ndarray:
        """The last layer's outputs ``(B, N, out)`` for observations ``(B, N, obs_dim)``
        (normalised first when the folder has statistics)."""
        x = np.asarray(obs, dtype=np.float64)
        if self.norm is not None:
            mean, std, clip = self.norm
            x = (x - mean) / std  # (B, N, D) against (N, D): robot i's own statistics
            if clip:
                x = np.clip(x, -clip, clip)
        for k, (w, b) in enumerate(self.layers):
            x = x @ w + b
            if k < len(self.layers) - 1:
                x = self.act_fn(x)
        return x

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=np.float64)
        if self._reslot is not None:
            obs = self._reslotted(obs)
        if obs.ndim != 3 or obs.shape[-1] != self.spec["obs_dim"]:
            raise ValueError(f"exported policy {self.folder}: observations must be (B, N, {self.spec['obs_dim']}), "
                             f"got {obs.shape}")
        i0, i1 = self.head["loc"]
        loc = self.forward(obs)[..., i0:i1]
        lo, hi = self.low, self.high
        if self.head["kind"] == "tanh_normal":
            eps = float(self.head.get("safe_tanh_eps", 0.0))
            t = np.clip(np.tanh(loc), -1.0 + eps, 1.0 - eps)
            return lo + (hi - lo) * (t + 1.0) / 2.0
        return np.clip(lo + (hi - lo) * (loc + 1.0) / 2.0, lo, hi)

    def __repr__(self):
        return f"ExportedPolicy({self.folder!r}, library={self.spec['library']!r})"
