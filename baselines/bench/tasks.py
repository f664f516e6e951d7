"""Benchmark tasks: frozen data, one JSON file per versioned task in ``baselines/bench/tasks/``.

A task fixes everything an evaluation depends on: the env (scenario, keyword overrides,
``control_dt``, ``tau_max``, team size, horizon), what training may change on top of it, three
disjoint seed lists (training suggestions, 32 validation, 100 test) and the metric (the
per-episode cost J of :mod:`baselines.bench.scoring`). A task never changes: a change is a new
file with the next version (``nominal-v2``), and the old file stays loadable.

    >>> from baselines.bench.tasks import load_task
    >>> task = load_task("nominal-v1")
    >>> task.env_kwargs()["control_dt"], len(task.seeds("test"))
    (0.02, 100)
"""

from __future__ import annotations

import json
import os
import re
from dataclasses import dataclass, field

from fftenv.config import make_config

__all__ = ["Task", "TASKS_DIR", "SPLITS", "TRACKS", "load_task", "list_tasks", "task_ids"]

TASKS_DIR = os.path.join(os.path.dirname(os.path.abspath(__file__)), "tasks")
SPLITS = ("train", "validation", "test")
TRACKS = ("A", "B")
#: the sizes the benchmark's rules fix: 32 validation and 100 test episodes per task
SPLIT_SIZES = {"validation": 32, "test": 100}
_ID = re.compile(r"^(?P<name>[a-z0-9]+(?:-[a-z0-9]+)*)-v(?P<version>[1-9][0-9]*)$")
#: the keys of a task file; anything else is a typo, refused
_KEYS = {"id", "name", "version", "track", "description", "env", "training", "seeds", "metric", "reference"}
_ENV_KEYS = {"scenario", "kwargs", "control_dt", "tau_max", "n_robots", "horizon"}
_METRIC_KEYS = {"name", "failure_cap", "effort_weight"}


@dataclass(frozen=True)
class Task:
    """One versioned benchmark task (see the module docstring and docs/benchmark.md)."""

    id: str
    name: str
    version: int
    track: str
    description: str
    env: dict
    training: dict
    seed_ranges: dict
    metric: dict
    reference: dict
    path: str = field(default="", compare=False)

    def env_kwargs(self, split: str = "test") -> dict:
        """``fftenv.parallel_env`` keyword arguments of the evaluation env (every split evaluates
        on it; ``split="train"`` adds the training-only overrides of ``training.env_kwargs``)."""
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        e = self.env
        kw = {"scenario": e["scenario"], **json.loads(json.dumps(e.get("kwargs", {})))}
        kw["control_dt"] = float(e["control_dt"])
        kw["tau_max"] = None if e["tau_max"] is None else [float(x) for x in e["tau_max"]]
        kw["n_robots"] = int(e["n_robots"])
        kw["max_cycles"] = int(round(float(e["horizon"]) / kw["control_dt"]))
        if split == "train":
            kw.update(json.loads(json.dumps(self.training.get("env_kwargs", {}))))
        return kw

    def training_overrides(self, init: str | None = None) -> tuple[str, list[str]]:
        """The scenario and the ``--set`` entries of :mod:`baselines.rl.train` that put a run on this
        task's training env (and warm-start it from ``init``); they come before a user's own."""
        kw = self.env_kwargs("train")
        scenario = kw.pop("scenario")
        sets = [f"env_kwargs={json.dumps(kw)}", f"task={self.id}"]
        if init is not None:
            sets.append(f"init_from={init}")
        return scenario, sets

    def config(self, split: str = "test"):
        """The task's :class:`fftenv.config.EnvConfig`."""
        kw = self.env_kwargs(split)
        return make_config(kw.pop("scenario"), **kw)

    def seeds(self, split: str) -> list[int]:
        """The seed list of ``split`` (``"train"``: the suggested training seeds)."""
        if split not in SPLITS:
            raise ValueError(f"split must be one of {SPLITS}, got {split!r}")
        r = self.seed_ranges[split]
        return list(range(int(r["start"]), int(r["start"]) + int(r["count"])))

    @property
    def horizon(self) -> float:
        return float(self.env["horizon"])

    def to_dict(self) -> dict:
        return {"id": self.id, "name": self.name, "version": self.version, "track": self.track,
                "description": self.description, "env": self.env, "training": self.training,
                "seeds": self.seed_ranges, "metric": self.metric, "reference": self.reference}


def _require(cond: bool, path: str, msg: str) -> None:
    if not cond:
        raise ValueError(f"task file {path}: {msg}")


def _check_seeds(seeds, path):
    _require(isinstance(seeds, dict) and set(seeds) == set(SPLITS), path,
             f"'seeds' must have exactly the keys {list(SPLITS)}")
    spans = []
    for split in SPLITS:
        r = seeds[split]
        _require(isinstance(r, dict) and set(r) == {"start", "count"}, path,
                 f"seeds.{split} must be {{'start': int, 'count': int}}")
        start, count = r["start"], r["count"]
        _require(all(isinstance(x, int) and not isinstance(x, bool) for x in (start, count)) and start >= 0 and count > 0,
                 path, f"seeds.{split}: start >= 0 and count > 0 must be integers")
        if split in SPLIT_SIZES:
            _require(count == SPLIT_SIZES[split], path, f"seeds.{split}.count must be {SPLIT_SIZES[split]}, got {count}")
        spans.append((start, start + count, split))
    spans.sort()
    for (a0, a1, sa), (b0, b1, sb) in zip(spans, spans[1:]):
        _require(a1 <= b0, path, f"seeds.{sa} and seeds.{sb} overlap (the three seed lists must be disjoint)")


def _parse(data, path: str) -> Task:
    _require(isinstance(data, dict), path, "a task is a JSON object")
    unknown = set(data) - _KEYS
    _require(not unknown, path, f"unknown keys {sorted(unknown)} (allowed: {sorted(_KEYS)})")
    missing = _KEYS - set(data)
    _require(not missing, path, f"missing keys {sorted(missing)}")
    m = _ID.match(str(data["id"]))
    _require(m is not None, path, f"id {data['id']!r} must be NAME-vK (lower case, K >= 1)")
    _require(m["name"] == data["name"] and int(m["version"]) == data["version"], path,
             f"id {data['id']!r} must be name-v{{version}} ({data['name']!r}, {data['version']!r})")
    _require(data["track"] in TRACKS, path, f"track must be one of {TRACKS}, got {data['track']!r}")
    env = data["env"]
    _require(isinstance(env, dict) and set(env) <= _ENV_KEYS and {"scenario", "control_dt", "tau_max", "n_robots",
                                                                   "horizon"} <= set(env), path,
             f"env must have the keys scenario, control_dt, tau_max, n_robots, horizon (and optionally kwargs)")
    _require(not ({"control_dt", "tau_max", "n_robots", "max_cycles"} & set(env.get("kwargs", {}))), path,
             "env.kwargs must not repeat control_dt, tau_max, n_robots or max_cycles (they are env's own keys)")
    _require(isinstance(env["horizon"], (int, float)) and env["horizon"] > 0, path, "env.horizon must be > 0 s")
    _check_seeds(data["seeds"], path)
    metric = data["metric"]
    _require(isinstance(metric, dict) and set(metric) == _METRIC_KEYS, path, f"metric must have the keys {sorted(_METRIC_KEYS)}")
    _require(metric["name"] == "formation_iae", path, f"metric.name must be 'formation_iae', got {metric['name']!r}")
    _require(isinstance(metric["failure_cap"], (int, float)) and metric["failure_cap"] > 0, path, "metric.failure_cap must be > 0")
    _require(isinstance(metric["effort_weight"], (int, float)) and metric["effort_weight"] >= 0, path,
             "metric.effort_weight must be >= 0")
    _require(isinstance(data["training"], dict) and isinstance(data["reference"], dict), path,
             "training and reference must be objects")
    _require(isinstance(data["reference"].get("policy"), str), path, "reference.policy must name the score-1 policy")
    return Task(id=data["id"], name=data["name"], version=int(data["version"]), track=data["track"],
                description=str(data["description"]), env=env, training=data["training"], seed_ranges=data["seeds"],
                metric=metric, reference=data["reference"], path=path)


def _no_duplicates(pairs):
    keys = [k for k, _ in pairs]
    dup = sorted({k for k in keys if keys.count(k) > 1})
    if dup:
        raise ValueError(f"duplicate keys {dup}")
    return dict(pairs)


def task_ids(track: str | None = None) -> list[str]:
    """The ids of the shipped tasks (sorted; every version), optionally of one track."""
    ids = sorted(f[:-5] for f in os.listdir(TASKS_DIR) if f.endswith(".json"))
    return [i for i in ids if track is None or load_task(i).track == track]


def load_task(task_id: str) -> Task:
    """The shipped task ``task_id`` (e.g. ``"nominal-v1"``)."""
    if not isinstance(task_id, str) or _ID.match(task_id) is None:
        raise ValueError(f"task: {task_id!r} is not a task id (NAME-vK, e.g. 'nominal-v1'); "
                         f"`python -m baselines.bench list` prints them")
    path = os.path.join(TASKS_DIR, task_id + ".json")
    if not os.path.isfile(path):
        known = task_ids()
        near = [k for k in known if k.split("-v")[0] == task_id.rsplit("-v", 1)[0]]
        hint = f"; versions of it: {near}" if near else f"; known: {known}"
        raise ValueError(f"task: unknown task {task_id!r}{hint}")
    with open(path, encoding="utf-8") as f:
        try:
            data = json.load(f, object_pairs_hook=_no_duplicates)
        except ValueError as exc:
            raise ValueError(f"task file {path}: {exc}") from exc
    task = _parse(data, path)
    _require(task.id == task_id, path, f"the file name says {task_id!r}, its id {task.id!r}")
    return task


def list_tasks(track: str | None = None) -> list[Task]:
    return [load_task(i) for i in task_ids(track)]
