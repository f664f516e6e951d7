"""The training configuration as typed dataclasses: :class:`TrainConfig` and its parts, whose field
defaults are the only defaults of :mod:`baselines.rl.train`.

``baselines/configs/<algo>.yaml`` (or ``--config FILE``, YAML or JSON), its ``modes: {<mode>: ...}``
section and ``--set a.b=value`` override them, in that order (:func:`load_config`). An unknown key,
a value of the wrong type or out of range raises ``ValueError`` naming its key path. The open
mappings ``env_kwargs`` (checked by the env), ``algo_kwargs`` (:func:`~baselines.rl.algos.check_algo_kwargs`
and SB3) and ``controller_kwargs`` (the controller) are passed through as given.

:class:`RunSpec` is a run's identity (algorithm, mode, scenario, seed, config): what ``config.json``
holds, with the keys it always had, so that old run folders and the shipped models still load.

Pure Python (no SB3, no torch): :mod:`baselines.rl.policies` may import it.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import os
from dataclasses import dataclass, field

from fftenv.files import load_yaml, read_regular_file
from fftenv.limits import MAX_FORMATIONS, check_count
from fftenv.scenarios import MAX_SCENARIO_BYTES

from baselines.rl.algos import ALGO_NAMES, check_algo_kwargs
from baselines.rl.residual import RESIDUAL_SCALE

__all__ = ["TrainConfig", "EvalConfig", "CheckpointConfig", "NormalizeConfig", "CurriculumStage", "MixturePart", "RunSpec",
           "load_config", "curriculum_stages", "stage_learning_rates", "CONFIG_DIR", "DEFAULT_N_FORMATIONS",
           "MODES", "FIXED_BY_STAGE", "RESIDUAL_INITS", "MAX_FRAME_STACK"]

CONFIG_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs")
MODES = ("shared", "central")
#: formations stepped side by side in one simulator call (x 4 robots = 32 SB3 slots); ppo.yaml
#: raises it to 32 (PPO's rollouts are cheap per slot, SAC/TD3 train per env step)
DEFAULT_N_FORMATIONS = 8
#: env arguments a curriculum stage may not change (the policy's interface and rate)
FIXED_BY_STAGE = ("n_robots", "graph", "neighbour_slots", "obs_mode", "obs_messages", "action_mode", "control_dt",
                  "physics_dt", "tau_max", "formation")
#: how the residual policy's action-mean layer starts: SB3's initialization, or zero weights and bias (the
#: deterministic correction is then 0 for every input: the run starts exactly at the controller)
RESIDUAL_INITS = ("default", "zero")
#: the most feature vectors a policy may see at once (``frame_stack``): 16 policy periods of memory,
#: and a first layer 16 times as wide, is already far beyond what the delayed-link tasks need
MAX_FRAME_STACK = 16


# ------------------------------------------------------------------ typed values
def _number(path: str, v, kind: str, low=None, *, low_open: bool = False, none: bool = False):
    """``v`` as ``kind`` ("int", "float"), checked against ``low``; ``ValueError`` naming ``path``."""
    if v is None and none:
        return None
    what = "an integer" if kind == "int" else "a number"
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (
            kind == "int" and not float(v).is_integer()):
        raise ValueError(f"{path} must be {what}{' or null' if none else ''}, got {v!r}")
    if low is not None and (v <= low if low_open else v < low):
        raise ValueError(f"{path} must be {what} {'>' if low_open else '>='} {low}, got {v!r}")
    return int(v) if kind == "int" else float(v)


def _flag(path: str, v) -> bool:
    if not isinstance(v, bool):
        raise ValueError(f"{path} must be true or false, got {v!r}")
    return v


def _mapping(path: str, v) -> dict:
    if not isinstance(v, dict):
        raise ValueError(f"{path} must be a mapping, got {v!r}")
    return copy.deepcopy(v)


def _text(path: str, v) -> str:
    if not isinstance(v, str):
        raise ValueError(f"{path} must be a string, got {v!r}")
    return v


def _fields(cls, data, path: str) -> dict:
    """``data``'s entries for the dataclass ``cls``; an unknown key raises ``ValueError`` naming its path."""
    if not isinstance(data, dict):
        raise ValueError(f"{path or 'config'} must be a mapping, got {data!r}")
    known = [f.name for f in dataclasses.fields(cls)]
    for k in data:
        if k not in known:
            where = f"{path}.{k}" if path else str(k)
            raise ValueError(f"unknown config key {where!r} (known{' in ' + path if path else ''}: {', '.join(known)})")
    return data


def _at(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


# ------------------------------------------------------------------ the configuration
@dataclass
class NormalizeConfig:
    """SB3's ``VecNormalize`` of observations and rewards (for learning only)."""

    obs: bool = True
    reward: bool = True
    clip_obs: float = 10.0
    clip_reward: float = 10.0
    #: at a curriculum stage switch, cap the statistics' weight at this many samples so they follow
    #: the new stage within a few rollouts; None (or 0) carries them over with their full weight
    stage_count: float | None = None

    @classmethod
    def from_mapping(cls, data, path: str = "normalize") -> NormalizeConfig:
        d = _fields(cls, data, path)
        kw = {k: _flag(_at(path, k), d[k]) for k in ("obs", "reward") if k in d}
        kw.update({k: _number(_at(path, k), d[k], "float", 0.0, low_open=True) for k in ("clip_obs", "clip_reward")
                   if k in d})
        if "stage_count" in d:
            kw["stage_count"] = _number(_at(path, "stage_count"), d["stage_count"], "float", 0.0, none=True)
        return cls(**kw)


@dataclass
class EvalConfig:
    """The learning curve: the shared evaluator on the parallel env every ``freq`` timesteps."""

    freq: int = 200_000  # timesteps; 0: only at the end
    episodes: int = 2  # 0: no evaluation
    seed0: int = 10_000  # episode seeds seed0, seed0 + 1, ... (apart from the benchmark's test seeds)
    env_kwargs: dict = field(default_factory=dict)  # on top of the run's env_kwargs

    @classmethod
    def from_mapping(cls, data, path: str = "eval") -> EvalConfig:
        d = _fields(cls, data, path)
        kw = {k: _number(_at(path, k), d[k], "int", 0) for k in ("freq", "episodes", "seed0") if k in d}
        if "env_kwargs" in d:
            kw["env_kwargs"] = _mapping(_at(path, "env_kwargs"), d["env_kwargs"])
        return cls(**kw)


@dataclass
class CheckpointConfig:
    """Checkpoints every ``freq`` timesteps (0: only the final one), the ``keep`` newest kept (0: all)."""

    freq: int = 200_000
    keep: int = 3
    #: save the replay buffer too; None: the algorithm's (SAC/TD3 yes, PPO has none)
    replay_buffer: bool | None = None

    @classmethod
    def from_mapping(cls, data, path: str = "checkpoint") -> CheckpointConfig:
        d = _fields(cls, data, path)
        kw = {k: _number(_at(path, k), d[k], "int", 0) for k in ("freq", "keep") if k in d}
        if d.get("replay_buffer") is not None:
            kw["replay_buffer"] = _flag(_at(path, "replay_buffer"), d["replay_buffer"])
        return cls(**kw)


@dataclass
class CurriculumStage:
    """Train on the run's ``env_kwargs`` updated by ``env_kwargs`` until ``until`` timesteps."""

    until: int
    env_kwargs: dict = field(default_factory=dict)
    learning_rate: float | None = None  # None: the previous stage's

    @classmethod
    def from_mapping(cls, data, path: str) -> CurriculumStage:
        d = _fields(cls, data, path)
        if "until" not in d:
            raise ValueError(f"{path}.until is missing (the timesteps the stage ends at)")
        env = _mapping(_at(path, "env_kwargs"), d.get("env_kwargs", {}))
        bad = set(env) & set(FIXED_BY_STAGE)
        if bad:
            raise ValueError(f"curriculum: a stage may not change {sorted(bad)}")
        lr = d.get("learning_rate")
        if lr is not None and (isinstance(lr, bool) or not isinstance(lr, (int, float)) or not 0 < lr < float("inf")):
            raise ValueError(f"curriculum: learning_rate must be a number > 0, got {lr!r}")
        return cls(until=_number(_at(path, "until"), d["until"], "int", 1), env_kwargs=env,
                   learning_rate=None if lr is None else float(lr))

    def to_dict(self) -> dict:
        out = {"until": self.until, "env_kwargs": copy.deepcopy(self.env_kwargs)}
        if self.learning_rate is not None:
            out["learning_rate"] = self.learning_rate
        return out


@dataclass
class MixturePart:
    """More formations trained beside the run's own, on another scenario: ``n_formations`` of
    ``scenario`` with the run's (stage's) ``env_kwargs`` updated by ``env_kwargs``, their rewards
    times ``reward_scale``; ``task`` records the benchmark task whose training settings they are."""

    scenario: str
    env_kwargs: dict = field(default_factory=dict)
    n_formations: int = 1
    task: str | None = None
    reward_scale: float = 1.0  # the part's rewards times this (e.g. to weigh the tasks as a score does)

    @classmethod
    def from_mapping(cls, data, path: str) -> MixturePart:
        d = _fields(cls, data, path)
        if "scenario" not in d:
            raise ValueError(f"{path}.scenario is missing (the scenario of the part's formations)")
        task = d.get("task")
        return cls(scenario=_text(_at(path, "scenario"), d["scenario"]),
                   env_kwargs=_mapping(_at(path, "env_kwargs"), d.get("env_kwargs", {})),
                   n_formations=check_count(_at(path, "n_formations"),
                                            _number(_at(path, "n_formations"), d.get("n_formations", 1), "int", 1),
                                            MAX_FORMATIONS),
                   task=None if task is None else _text(_at(path, "task"), task),
                   reward_scale=_number(_at(path, "reward_scale"), d.get("reward_scale", 1.0), "float", 0.0,
                                        low_open=True))


@dataclass
class TrainConfig:
    """Everything of a training run besides its algorithm, mode, scenario and seed (:class:`RunSpec`).

    The fields are in ``config.json``'s order; :meth:`to_dict` writes them there.
    """

    timesteps: int = 1_000_000  # SB3 timesteps: robot transitions (shared), formation transitions (central)
    env_kwargs: dict = field(default_factory=dict)  # fftenv.parallel_env arguments on top of the scenario
    n_formations: int = DEFAULT_N_FORMATIONS
    features: str = "body"  # baselines.rl.features.FeatureBuilder kind
    frame_stack: int = 1  # the policy sees its last frame_stack feature vectors (SB3's VecFrameStack); 1: none
    desync: bool = True  # spread the first episodes over the horizon
    residual: bool = False  # learn a correction added to PaperController's torques
    residual_scale: float = RESIDUAL_SCALE  # a = clip(a_ctrl + residual_scale * a_policy, -1, 1)
    residual_init: str = "default"  # RESIDUAL_INITS: "zero" starts the correction's mean at 0 (needs residual)
    controller_kwargs: dict = field(default_factory=dict)  # the residual's PaperController
    normalize: NormalizeConfig = field(default_factory=NormalizeConfig)
    algo_kwargs: dict = field(default_factory=dict)  # SB3 constructor arguments
    eval: EvalConfig = field(default_factory=EvalConfig)
    checkpoint: CheckpointConfig = field(default_factory=CheckpointConfig)
    torch_threads: int = 1  # one thread: no contention on shared cores, and a fixed reduction order
    curriculum: list = field(default_factory=list)  # [CurriculumStage], increasing ``until``
    final_learning_rate: float | None = None  # the run's own env after the curriculum; None: the last stage's
    init_from: str | None = None  # warm start: a run folder whose policy weights and observation statistics start this run
    task: str | None = None  # the benchmark task whose training settings env_kwargs are (a record; python -m baselines.bench train)
    mixture: list = field(default_factory=list)  # [MixturePart]: formations of other scenarios in the same rollouts (shared mode)

    def __post_init__(self):
        self.frame_stack = _number("frame_stack", self.frame_stack, "int", 1)
        if self.frame_stack > MAX_FRAME_STACK:
            raise ValueError(f"frame_stack must be an integer <= {MAX_FRAME_STACK}, got {self.frame_stack!r}")
        if self.residual_init not in RESIDUAL_INITS:
            raise ValueError(f"residual_init must be one of {RESIDUAL_INITS}, got {self.residual_init!r}")
        if self.residual_init == "zero" and not self.residual:
            raise ValueError("residual_init: 'zero' needs residual: true (it starts the correction added to the "
                             "controller at 0; without a controller the policy would start at zero torques)")
        last = 0
        for st in self.curriculum:
            if st.until <= last:
                raise ValueError("curriculum: stages must have increasing 'until' timesteps")
            last = st.until

    @classmethod
    def from_mapping(cls, data, path: str = "") -> TrainConfig:
        """A config from a parsed mapping (a config file's, or ``config.json``'s entries)."""
        d = _fields(cls, data, path)
        kw = {}
        for k in ("timesteps", "n_formations", "torch_threads"):
            if k in d:
                kw[k] = _number(_at(path, k), d[k], "int", 1)
        if "n_formations" in kw:
            kw["n_formations"] = check_count("n_formations", kw["n_formations"], MAX_FORMATIONS)
        for k in ("env_kwargs", "controller_kwargs", "algo_kwargs"):
            if k in d:
                kw[k] = _mapping(_at(path, k), d[k])
        if "features" in d:
            kw["features"] = _text(_at(path, "features"), d["features"])
        if "frame_stack" in d:  # an integer in [1, MAX_FRAME_STACK]: checked by __post_init__
            kw["frame_stack"] = d["frame_stack"]
        if "residual_init" in d:  # one of RESIDUAL_INITS: checked with the residual flag by __post_init__
            kw["residual_init"] = _text(_at(path, "residual_init"), d["residual_init"])
        for k in ("desync", "residual"):
            if k in d:
                kw[k] = _flag(_at(path, k), d[k])
        if "residual_scale" in d:
            kw["residual_scale"] = _number(_at(path, "residual_scale"), d["residual_scale"], "float", 0.0,
                                           low_open=True)
        for k, part in (("normalize", NormalizeConfig), ("eval", EvalConfig), ("checkpoint", CheckpointConfig)):
            if k in d:
                kw[k] = part.from_mapping(d[k] if d[k] is not None else {}, _at(path, k))
        if "curriculum" in d:
            stages = d["curriculum"] if d["curriculum"] is not None else []
            if not isinstance(stages, list):
                raise ValueError(f"{_at(path, 'curriculum')} must be a list of stages, got {stages!r}")
            kw["curriculum"] = [CurriculumStage.from_mapping(st, f"{_at(path, 'curriculum')}[{i}]")
                                for i, st in enumerate(stages)]
        if d.get("mixture") is not None:
            parts = d["mixture"]
            if not isinstance(parts, list):
                raise ValueError(f"{_at(path, 'mixture')} must be a list of parts, got {parts!r}")
            kw["mixture"] = [MixturePart.from_mapping(m, f"{_at(path, 'mixture')}[{i}]") for i, m in enumerate(parts)]
        for k in ("init_from", "task"):
            if d.get(k) is not None:
                kw[k] = _text(_at(path, k), d[k])
        lr = d.get("final_learning_rate")
        if lr is not None:
            if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not 0 < lr < float("inf"):
                raise ValueError(f"curriculum: learning_rate must be a number > 0, got {lr!r}")
            kw["final_learning_rate"] = float(lr)
        return cls(**kw)

    def to_dict(self) -> dict:
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "curriculum":
                v = [st.to_dict() for st in v]
            elif f.name == "mixture":
                v = [dataclasses.asdict(m) for m in v]
            elif dataclasses.is_dataclass(v):
                v = dataclasses.asdict(v)
            out[f.name] = copy.deepcopy(v)
        return out

    @property
    def eval_env_kwargs(self) -> dict:
        """The evaluation's env arguments: the run's, updated by ``eval.env_kwargs``."""
        return {**self.env_kwargs, **self.eval.env_kwargs}


# ------------------------------------------------------------------ the run's identity
#: config.json's keys besides the TrainConfig's: who trained what, and with which versions
_RUN_KEYS = ("algo", "mode", "scenario", "seed")
_RECORD_KEYS = ("command", "versions")


@dataclass
class RunSpec:
    """A run's identity and configuration: what ``config.json`` holds (:meth:`to_meta`)."""

    algo: str
    mode: str
    scenario: str
    seed: int
    config: TrainConfig
    command: str = ""
    versions: dict = field(default_factory=dict)

    def __post_init__(self):
        if self.algo not in ALGO_NAMES:
            raise ValueError(f"--algo must be one of {ALGO_NAMES}, got {self.algo!r}")
        if self.mode not in MODES:
            raise ValueError(f"mode must be one of {MODES}, got {self.mode!r}")
        self.seed = _number("seed", self.seed, "int")
        if self.config.checkpoint.replay_buffer is None:  # off-policy algorithms keep theirs
            self.config.checkpoint.replay_buffer = self.algo != "ppo"
        check_algo_kwargs(self.algo, self.config.algo_kwargs)

    def to_meta(self) -> dict:
        """``config.json``: everything needed to rebuild env and policy."""
        return {"algo": self.algo, "mode": self.mode, "scenario": self.scenario, "seed": self.seed,
                **self.config.to_dict(), "command": self.command, "versions": copy.deepcopy(self.versions)}

    @classmethod
    def from_meta(cls, meta: dict) -> RunSpec:
        """A run from its ``config.json``; entries it lacks (older runs) take the defaults."""
        cfg = {k: v for k, v in meta.items() if k not in _RUN_KEYS + _RECORD_KEYS}
        return cls(algo=meta["algo"], mode=meta["mode"], scenario=meta.get("scenario", "paper"),
                   seed=meta.get("seed", 0), config=TrainConfig.from_mapping(cfg),
                   command=meta.get("command", ""), versions=meta.get("versions", {}))


# ------------------------------------------------------------------ loading
def _deep_update(base: dict, upd: dict) -> dict:
    out = copy.deepcopy(base)
    for k, v in (upd or {}).items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_update(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def _read_mapping(path: str) -> dict:
    raw = read_regular_file(path, MAX_SCENARIO_BYTES, "config")
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ValueError(f"config {path} is not UTF-8 text ({exc})") from exc
    if path.endswith(".json"):
        try:
            data = json.loads(text)
        except ValueError as exc:
            raise ValueError(f"config {path} is not valid JSON ({exc})") from exc
    else:
        data = load_yaml(text, f"config {path}")
    if not isinstance(data, dict):
        raise ValueError(f"config {path}: expected a mapping")
    return data


def _yaml_value(text: str):
    """A YAML scalar/list/map; numbers such as ``1e-4`` (a string in YAML 1.1) become floats."""
    v = load_yaml(text, f"--set value {text!r}")
    if isinstance(v, str):
        try:
            return float(v)
        except ValueError:
            return v
    return v


def _apply_overrides(cfg: dict, overrides) -> dict:
    for item in overrides or ():
        if "=" not in item:
            raise ValueError(f"--set expects key=value, got {item!r}")
        key, val = item.split("=", 1)
        node = cfg
        parts = key.strip().split(".")
        for p in parts[:-1]:
            node = node.setdefault(p, {})
            if not isinstance(node, dict):
                raise ValueError(f"--set {key}: {p} is not a mapping")
        node[parts[-1]] = _yaml_value(val)
    return cfg


def load_config(algo: str, path: str | None = None, mode: str = "shared", overrides=(), *,
                settings: dict | None = None) -> TrainConfig:
    """The training configuration: :class:`TrainConfig`'s defaults, overridden by
    ``configs/<algo>.yaml`` (or ``path``), its ``modes: {<mode>: ...}`` section, ``overrides``
    (``"a.b=value"`` strings, YAML values) and ``settings`` (a mapping, e.g. from CLI flags)."""
    if algo not in ALGO_NAMES:
        raise ValueError(f"--algo must be one of {ALGO_NAMES}, got {algo!r}")
    cfg = _read_mapping(path or os.path.join(CONFIG_DIR, f"{algo}.yaml"))
    modes = cfg.pop("modes", None) or {}
    if not isinstance(modes, dict) or not all(isinstance(v, dict) for v in modes.values()):
        raise ValueError("config key 'modes' must map mode names to mappings")
    if set(modes) - set(MODES):
        raise ValueError(f"unknown config key 'modes.{sorted(set(modes) - set(MODES))[0]}' (known in modes: "
                         f"{', '.join(MODES)})")
    cfg = _deep_update(cfg, modes.get(mode, {}))
    cfg = _apply_overrides(cfg, overrides)
    cfg = _deep_update(cfg, settings or {})
    return TrainConfig.from_mapping(cfg)


# ------------------------------------------------------------------ curriculum
def curriculum_stages(cfg: TrainConfig) -> list:
    """``[(until_timesteps, env_kwargs), ...]``: the config's ``curriculum`` stages (each stage's
    ``env_kwargs`` merged over the run's), then the run's own env up to ``timesteps``. Stages may
    change the task (e.g. ``leader``, ``disturbance``, ``arena_radius``) but not the policy's
    interface (:data:`FIXED_BY_STAGE`). A run shorter than the curriculum ends inside it (the
    stages are cut at ``timesteps``)."""
    total = int(cfg.timesteps)
    out = []
    for st in cfg.curriculum:
        if out and out[-1][0] >= total:
            continue
        out.append((min(st.until, total), {**cfg.env_kwargs, **st.env_kwargs}))
    if not out or out[-1][0] < total:
        out.append((total, dict(cfg.env_kwargs)))
    return out


def stage_learning_rates(cfg: TrainConfig, stages: list) -> list:
    """The learning rate of each stage of :func:`curriculum_stages`: a stage's own
    ``learning_rate`` (e.g. a lower one once the task is the run's own), else the previous
    stage's, starting from ``algo_kwargs.learning_rate``."""
    lr = cfg.algo_kwargs.get("learning_rate")
    given = [st.learning_rate for st in cfg.curriculum] + [cfg.final_learning_rate]
    out = []
    for k in range(len(stages)):
        if k < len(given) and given[k] is not None:
            lr = given[k]
        out.append(lr)
    return out
