"""Export a trained BenchMARL policy as a weights-only folder for the benchmark's ``benchmarl:DIR`` spec.

Runs in the BenchMARL venv (``.venv-clients``); the folder is read by
:mod:`baselines.bench.adapters` with NumPy only. What the deterministic forward needs is written
out: the actor MLP's layers (``policy.npz``, ``allow_pickle=False``) and ``policy.json`` (layer
sizes, activation, observation key, the action head). BenchMARL's continuous PPO head is
``NormalParamExtractor`` (loc, scale) under a ``TanhNormal`` on the action spec's bounds; its
deterministic action (``ExplorationType.DETERMINISTIC``, BenchMARL's evaluation) is
``TanhNormal.deterministic_sample``: the safe tanh of ``loc``, mapped affinely from (-1, 1)
onto ``[low, high]``.
"""

from __future__ import annotations

import os

import numpy as np
import torch
from torch import nn

from baselines.safeio import atomic_write_json, atomic_write_npz

__all__ = ["FORMAT", "export_policy", "export_experiment", "actor_net"]

FORMAT = "fftenv-mlp-policy"
_ACTIVATIONS = {nn.Tanh: "tanh", nn.ReLU: "relu", nn.ELU: "elu", nn.Identity: "identity"}


def actor_net(policy) -> tuple[nn.Module, object]:
    """``(mlp, multi_agent_net)``: the stateful MLP of the policy's one ``MultiAgentMLP``."""
    from torchrl.modules import MultiAgentMLP

    nets = [m for m in policy.modules() if isinstance(m, MultiAgentMLP)]
    if len(nets) != 1:
        raise ValueError(f"export: the policy must hold exactly one MultiAgentMLP (the actor), found {len(nets)}")
    ma = nets[0]
    if not ma.share_params or ma.centralized:
        raise ValueError("export: only a decentralised actor with shared parameters (BenchMARL's "
                         "share_policy_params=True, MAPPO/IPPO) is supported")
    return ma.get_stateful_net(copy=True), ma


def _layers(mlp: nn.Module) -> tuple[list[tuple[np.ndarray, np.ndarray]], str]:
    layers, acts = [], set()
    for m in mlp.modules():
        if isinstance(m, nn.Linear):
            layers.append((m.weight.detach().cpu().float().numpy(), m.bias.detach().cpu().float().numpy()))
        elif type(m) in _ACTIVATIONS:
            acts.add(_ACTIVATIONS[type(m)])
        elif not isinstance(m, (nn.Sequential, nn.ModuleList)) and m is not mlp and list(m.children()) == [] \
                and any(True for _ in m.parameters(recurse=False)):
            raise ValueError(f"export: unsupported layer {type(m).__name__} in the actor")
    acts.discard("identity")
    if len(acts) > 1:
        raise ValueError(f"export: one activation between layers is supported, found {sorted(acts)}")
    return layers, (acts.pop() if acts else "identity")


def export_policy(policy, out: str, *, action_low, action_high, obs_key: str = "observation",
                  meta: dict | None = None) -> dict:
    """Write ``policy`` (a BenchMARL MAPPO/IPPO ``ProbabilisticActor`` with a ``TanhNormal`` head)
    into folder ``out``; returns the ``policy.json`` dict."""
    mlp, ma = actor_net(policy)
    layers, act = _layers(mlp)
    low = np.broadcast_to(np.asarray(action_low, float), (ma.n_agent_outputs // 2,))
    high = np.broadcast_to(np.asarray(action_high, float), (ma.n_agent_outputs // 2,))
    spec = {"format": FORMAT, "version": 1, "library": "benchmarl",
            "obs_key": obs_key, "obs_dim": int(ma.n_agent_inputs), "n_agents": int(ma.n_agents),
            "layers": [{"in": int(w.shape[1]), "out": int(w.shape[0])} for w, _ in layers],
            "activation": act, "obs_normalization": None,
            "head": {"kind": "tanh_normal", "loc": [0, int(low.size)],
                     "low": low.tolist(), "high": high.tolist(),
                     "safe_tanh_eps": float(torch.finfo(torch.float32).resolution),
                     "why": "TanhNormal.deterministic_sample: affine((-1, 1) -> [low, high]) of safetanh(loc)"},
            **(meta or {})}
    arrays = {}
    for k, (w, b) in enumerate(layers):
        arrays[f"w{k}"], arrays[f"b{k}"] = w, b
    os.makedirs(out, exist_ok=True)
    atomic_write_npz(os.path.join(out, "policy.npz"), arrays)
    atomic_write_json(os.path.join(out, "policy.json"), spec, sort_keys=True)
    return spec


def export_experiment(exp, out: str, training: dict | None = None, group: str = "robot") -> dict:
    """Export the policy of a BenchMARL ``Experiment`` (its group ``group``)."""
    policy = exp.algorithm.get_policy_for_loss(group)
    space = exp.action_spec[group, "action"].space
    return export_policy(policy, out, action_low=space.low.reshape(-1, space.low.shape[-1])[0].cpu().numpy(),
                         action_high=space.high.reshape(-1, space.high.shape[-1])[0].cpu().numpy(),
                         meta={"training": training or {}})
