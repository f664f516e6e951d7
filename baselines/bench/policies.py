"""Policy specs of the benchmark runner: one string names any entry.

=============================== ===============================================================
spec                            policy
=============================== ===============================================================
``zero``                        zero torque (the J0 reference)
``reference``                   each task's score-1 reference (``reference.policy`` of its file)
``random[:SEED]``               uniform normalized torques, seeded (default seed 0)
``controller:GAINS[:OBSERVER]`` :class:`~baselines.control.controller.PaperController` with a
                                gain set (``auto``, ``paper``, ``rl``, ...; observer ``fftESO``),
                                its messages routed through the env's links
                                (:class:`fftenv.messages.LinkMailbox`); ``GAINS+ADDON``
                                adds a classical add-on (:data:`ADDONS`), e.g.
                                ``controller:auto+predictor``
``sb3:DIR`` or ``DIR``          a training folder of ``python -m baselines.train``
                                (:class:`~baselines.rl.policies.SB3Policy`, deterministic);
                                a residual's ``sb3:DIR+gate=ALPHA`` applies the share ALPHA
                                of its correction, ``sb3:DIR+gate`` each task's share from
                                ``DIR/gate.json`` (:mod:`baselines.bench.gate`)
``benchmarl:DIR``               a BenchMARL MAPPO/IPPO policy exported by ``python -m
                                baselines.benchmarl_task ... --export DIR``
                                (:class:`~baselines.bench.adapters.ExportedPolicy`, NumPy only)
``rllib:DIR``                   an RLlib PPO policy exported by ``python -m baselines.train_rllib
                                ... --export DIR`` (the same adapter)
``pkg.module:factory``          ``factory(config, batch_size)`` returning an object with
                                ``act_batch(obs (B, N, D)) -> (B, N, 2)`` (and optionally
                                ``reset()``); e.g. an adapter around another library's checkpoint
=============================== ===============================================================

Every policy is batched: the runner steps the B test episodes of a task in one simulator call and
asks the policy once per step for all of them.
"""

from __future__ import annotations

import os

import numpy as np

from fftenv.messages import LinkMailbox

from baselines.bench.adapters import ExportedPolicy
from baselines.bench.gate import read_gate
from baselines.cli import load_factory
from baselines.control.cbf import CBFController
from baselines.control.controller import PaperController, auto_gains, make_gains
from baselines.control.governor import command_governor
from baselines.control.predictor import PredictorMailbox
from baselines.rl.algos import set_torch_threads
from baselines.rl.policies import ModelDoesNotFit, SB3Policy

__all__ = ["ADDONS", "GATE_SUFFIX", "ModelDoesNotFit", "ZeroPolicy", "RandomPolicy", "make_policy", "describe_spec", "sb3_spec"]

#: the controller's classical add-ons (``controller:GAINS+ADDON``)
ADDONS = {
    "predictor": "delay and loss compensation: the neighbours' positions propagated over the packets' age "
                 "(baselines.control.predictor.PredictorMailbox)",
    "governor": "command governor: speed and turn-rate commands bounded by the torque limits "
                "(baselines.control.governor.command_governor)",
    "cbf": "obstacle and robot avoidance: an exponential control-barrier-function filter on a look-ahead point, "
           "an exact 2-variable QP on the torques (baselines.control.cbf.CBFController)",
}


def _controller_spec(spec: str, rest: str) -> tuple[str, list[str], str]:
    """``(gains, add-ons, observer)`` of ``controller:GAINS[+ADDON...][:OBSERVER]``."""
    gains, _, observer = rest.partition(":")
    gains, *addons = (gains or "auto").split("+")
    bad = [a for a in addons if a not in ADDONS]
    if bad or len(set(addons)) != len(addons):
        raise ValueError(f"--policy {spec!r}: add-ons must be distinct names of {sorted(ADDONS)}, got {addons}")
    return gains or "auto", addons, observer or "fftESO"


class ZeroPolicy:
    """Zero torque for every robot: what the env does when nothing acts."""

    def reset(self, seed=None, index=None) -> None:
        pass

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        return np.zeros(obs.shape[:2] + (2,))


class RandomPolicy:
    """Uniform normalized torques in ``[-1, 1]``, from one seeded generator."""

    def __init__(self, seed: int = 0):
        self.seed = int(seed)
        self.rng = np.random.default_rng(self.seed)

    def reset(self, seed=None, index=None) -> None:
        if index is None:
            self.rng = np.random.default_rng(self.seed)

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        return self.rng.uniform(-1.0, 1.0, obs.shape[:2] + (2,))


def _kind(spec: str) -> tuple[str, str]:
    if not isinstance(spec, str) or not spec.strip():
        raise ValueError(f"--policy must be a non-empty spec (zero, random, controller:GAINS, sb3:DIR, DIR, "
                         f"benchmarl:DIR, rllib:DIR or pkg.module:factory), got {spec!r}")
    head, _, rest = spec.partition(":")
    if spec == "reference":
        return "reference", ""
    if head in ("zero", "random", "controller", "sb3", "benchmarl", "rllib"):
        return head, rest
    if os.path.isdir(spec):
        return "sb3", spec
    if rest:
        return "factory", spec
    raise ValueError(f"--policy {spec!r}: not a known spec (zero, random[:SEED], controller:GAINS[:OBSERVER], "
                     "sb3:DIR, an existing training folder, benchmarl:DIR, rllib:DIR, or pkg.module:factory)")


#: the suffix of a gated residual's spec (``sb3:DIR+gate`` or ``sb3:DIR+gate=ALPHA``)
GATE_SUFFIX = "+gate"


def sb3_spec(spec: str, rest: str) -> tuple[str, float | str | None]:
    """``(DIR, gate)`` of ``sb3:DIR[+gate[=ALPHA]]``: gate None (the model as trained), a share in
    ``[0, 1]``, or ``"file"`` (each task's share from ``DIR/gate.json``)."""
    head, sep, tail = rest.rpartition(GATE_SUFFIX)
    if not sep or (tail and not tail.startswith("=")):
        return rest, None
    if not tail:
        return head, "file"
    try:
        alpha = float(tail[1:])
    except ValueError:
        alpha = float("nan")
    if not 0.0 <= alpha <= 1.0:
        raise ValueError(f"--policy {spec!r}: the gate must be a share in [0, 1], got {tail[1:]!r}")
    return head, alpha


def describe_spec(spec: str) -> dict:
    """What the spec is, for ``meta.json``: ``{"kind", "spec", ...}`` (no policy is built)."""
    kind, rest = _kind(spec)
    out = {"kind": kind, "spec": spec}
    if kind == "controller":
        gains, addons, observer = _controller_spec(spec, rest)
        out.update(gains=gains, observer=observer)
        if addons:
            out["add_ons"] = {a: ADDONS[a] for a in addons}
    elif kind == "sb3":
        out["run_dir"], gate = sb3_spec(spec, rest)
        if gate is not None:
            out["gate"] = gate
    elif kind in ("benchmarl", "rllib"):
        out["folder"] = rest
    return out


def make_policy(spec: str, config, sim, task_id: str | None = None):
    """The batched policy of ``spec`` for the task's ``config``, acting in simulator ``sim``
    (``task_id``: the task, which a gate file's per-task share needs)."""
    kind, rest = _kind(spec)
    if kind == "reference":
        raise ValueError("--policy reference: the runner resolves it to each task's reference.policy")
    if kind == "zero":
        return ZeroPolicy()
    if kind == "random":
        try:
            seed = int(rest) if rest else 0
        except ValueError:
            raise ValueError(f"--policy {spec!r}: random's seed must be an integer") from None
        return RandomPolicy(seed)
    if kind == "controller":
        gains, addons, observer = _controller_spec(spec, rest)
        mailbox = (lambda adjacency: LinkMailbox(sim)) if config.comm is not None else None
        if "predictor" in addons:
            mailbox = lambda adjacency: PredictorMailbox(sim)  # noqa: E731
        if "governor" in addons:
            gains = command_governor(auto_gains(config, observer) if gains == "auto" else make_gains(gains), config)
        ctrl = PaperController(observer, gains=gains, config=config, mailbox=mailbox)
        return CBFController(ctrl, config) if "cbf" in addons else ctrl
    if kind == "sb3":
        folder, gate = sb3_spec(spec, rest)
        if not os.path.isdir(folder):
            raise ValueError(f"--policy {spec!r}: {folder!r} is not a folder")
        if gate == "file":
            gate = read_gate(folder).alpha(task_id)
        set_torch_threads(1)
        pol = SB3Policy(folder, config=config, gate=1.0 if gate is None else gate)
        if pol.residual and config.comm is not None:  # the base controller's messages share the env's links
            pol.ctrl_kwargs["mailbox"] = lambda adjacency: LinkMailbox(sim)
        return pol
    if kind in ("benchmarl", "rllib"):
        if not rest:
            raise ValueError(f"--policy {spec!r}: {kind}:DIR needs the exported policy's folder")
        return ExportedPolicy(rest, config, library=kind)
    pol = load_factory(rest if kind == "factory" else spec)(config, sim.B)
    if not callable(getattr(pol, "act_batch", None)):
        raise TypeError(f"--policy {spec!r}: the factory must return an object with act_batch(obs) -> actions, "
                        f"got {type(pol).__name__}")
    return pol
