"""Export an RLlib PPO policy (new API stack) as a weights-only folder for the benchmark's ``rllib:DIR`` spec.

Runs in the RLlib venv (``.venv-rllib``); the folder is read by :mod:`baselines.bench.adapters`
with NumPy only. Written out: the actor encoder's and the pi head's layers (``policy.npz``,
``allow_pickle=False``), and ``policy.json`` with the layer sizes, the activation, the
``MeanStdFilter`` statistics per robot (RLlib's connector with ``multi_agent=True`` keeps one
running mean and std per agent id: ``x -> clip((x - mean) / (std + 1e-6), -clip, clip)``) and the
action head. The deterministic action is RLlib's ``explore=False`` one: the ``TorchDiagGaussian``
mean (the first half of ``action_dist_inputs``), unsquashed from [-1, 1] onto the action space's
bounds and clipped to them (``normalize_actions=True``, ``unsquash_action``).
"""

from __future__ import annotations

import os

import numpy as np
from torch import nn

from baselines.safeio import atomic_write_json, atomic_write_npz

__all__ = ["export_algorithm", "export_module", "mean_std_filter"]

FORMAT = "fftenv-mlp-policy"
_ACTIVATIONS = {nn.Tanh: "tanh", nn.ReLU: "relu", nn.ELU: "elu", nn.SiLU: "silu"}
_SMALL_NUMBER = 1e-6  # ray.rllib.utils.numpy.SMALL_NUMBER, MeanStdFilter's std offset


def _linear_chain(modules) -> tuple[list, set]:
    layers, acts = [], set()
    for root in modules:
        for m in root.modules():
            if isinstance(m, nn.Linear):
                layers.append((m.weight.detach().cpu().float().numpy(), m.bias.detach().cpu().float().numpy()))
            elif type(m) in _ACTIVATIONS:
                acts.add(_ACTIVATIONS[type(m)])
            elif isinstance(m, (nn.LayerNorm, nn.Dropout, nn.BatchNorm1d)):
                raise ValueError(f"export: unsupported layer {type(m).__name__} in the RLModule")
    return layers, acts


def mean_std_filter(env_runner) -> dict | None:
    """``{agent_id: {"mean", "std", "clip", "demean", "destd"}}`` of the env runner's
    ``MeanStdFilter`` (None without one)."""
    from ray.rllib.connectors.env_to_module.mean_std_filter import MeanStdFilter

    pipe = env_runner._env_to_module
    found = [c for c in pipe.connectors if isinstance(c, MeanStdFilter)]
    if not found:
        return None
    f = found[0]
    if f._filters is None:
        f._init_new_filters()
    out = {}
    for agent_id, flt in f._filters.items():
        rs = flt.running_stats
        out[str(agent_id)] = {"mean": np.asarray(rs.mean, np.float64).tolist(),
                              "std": np.asarray(rs.std, np.float64).tolist(), "n": int(rs.num_pushes),
                              "clip": None if not flt.clip else float(flt.clip),
                              "demean": bool(flt.demean), "destd": bool(flt.destd)}
    return out


def export_module(module, out: str, *, action_low, action_high, filters: dict | None, agents: list,
                  meta: dict | None = None) -> dict:
    """Write a PPO ``TorchRLModule`` (MLP encoder, MLP pi head, diagonal Gaussian) into ``out``."""
    enc = module.encoder.actor_encoder if hasattr(module.encoder, "actor_encoder") else module.encoder
    enc_layers, acts = _linear_chain([enc])
    head_layers, head_acts = _linear_chain([module.pi])
    if len(acts) > 1 or (head_acts and head_acts != acts):
        raise ValueError(f"export: one activation is supported, found {sorted(acts | head_acts)}")
    if len(head_layers) != 1:
        raise ValueError(f"export: a pi head of one linear layer is supported (head_fcnet_hiddens=[]), "
                         f"found {len(head_layers)}")
    layers = enc_layers + head_layers
    n_act = int(np.asarray(action_low).size)
    if layers[-1][0].shape[0] != 2 * n_act:
        raise ValueError(f"export: the pi head must output mean and log-std ({2 * n_act}), "
                         f"got {layers[-1][0].shape[0]} (free_log_std is not supported)")
    obs_norm = None
    if filters is not None:
        missing = [a for a in agents if a not in filters]
        if missing:
            raise ValueError(f"export: MeanStdFilter has no statistics for {missing}")
        stats = [filters[a] for a in agents]
        if any(not (s["demean"] and s["destd"]) for s in stats) or len({s["clip"] for s in stats}) != 1:
            raise ValueError("export: MeanStdFilter must de-mean and de-std with one clip value")
        obs_norm = {"kind": "per_robot_mean_std", "eps": _SMALL_NUMBER, "clip": stats[0]["clip"],
                    "agents": list(agents), "counts": [s["n"] for s in stats]}
    spec = {"format": FORMAT, "version": 1, "library": "rllib", "obs_key": "obs",
            "obs_dim": int(layers[0][0].shape[1]), "n_agents": len(agents),
            "layers": [{"in": int(w.shape[1]), "out": int(w.shape[0])} for w, _ in layers],
            "activation": (acts.pop() if acts else "identity"), "hidden_activation_only": True,
            "obs_normalization": obs_norm,
            "head": {"kind": "gaussian_mean_clip", "loc": [0, n_act],
                     "low": np.asarray(action_low, float).reshape(-1).tolist(),
                     "high": np.asarray(action_high, float).reshape(-1).tolist(),
                     "why": "explore=False: TorchDiagGaussian mean, unsquash_action onto [low, high], clipped"},
            **(meta or {})}
    arrays = {}
    for k, (w, b) in enumerate(layers):
        arrays[f"w{k}"], arrays[f"b{k}"] = w, b
    if filters is not None:
        arrays["obs_mean"] = np.array([filters[a]["mean"] for a in agents], np.float64)
        arrays["obs_std"] = np.array([filters[a]["std"] for a in agents], np.float64)
    os.makedirs(out, exist_ok=True)
    atomic_write_npz(os.path.join(out, "policy.npz"), arrays)
    atomic_write_json(os.path.join(out, "policy.json"), spec, sort_keys=True)
    return spec


def export_algorithm(algo, out: str, agents: list, module_id: str = "shared", meta: dict | None = None) -> dict:
    """Export module ``module_id`` of a built PPO ``Algorithm`` with its local env runner's filter."""
    import fftenv

    space = fftenv.parallel_env(**algo.config.env_config).action_space(agents[0])
    return export_module(algo.get_module(module_id), out, action_low=space.low, action_high=space.high,
                         filters=mean_std_filter(algo.env_runner), agents=list(agents), meta=meta)
