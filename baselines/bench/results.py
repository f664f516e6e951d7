"""Benchmark results on disk: per-episode numbers in marl-eval's JSON layout, and ``meta.json``.

``results.json`` (read unchanged by marl-eval, rliable's loaders and BenchMARL's tools)::

    {"fftenv": {TASK_ID: {ENTRY: {RUN: {
        "absolute_metrics": {"J": [100 floats], "score": [...], "final_formation_error": [...], ...},
        "step_K": {"step_count": int, "J": [...], "score": [...]}, ...}}}}}

One list element per test episode, in the task's test-seed order; a RUN is one training seed
(``seed_0``, ...), or ``seed_0`` for a policy that has none. ``step_K`` entries (optional) are
the learning curve: scores of checkpoints during training, with ``step_count`` in env transitions
and ``wall_s``.

``meta.json`` (:func:`make_meta`): suite version, the sha256 of the frozen references, the fftenv
commit, the protocol, and per run its policy, budget (env steps, wall seconds, hardware, tuning or
hyper-parameter trials) and the information it used (observation, messages).
"""

from __future__ import annotations

import datetime
import json
import math
import os
import platform
import subprocess

from baselines.cli import atomic_write_json, read_json
from baselines.bench.runner import EPISODE_FIELDS

__all__ = ["ENV_NAME", "PROTOCOLS", "RESULTS_FILE", "META_FILE", "add_run", "validate_results", "validate_meta",
           "load_submission", "make_meta", "git_commit", "hardware"]

ENV_NAME = "fftenv"
RESULTS_FILE, META_FILE = "results.json", "meta.json"
#: the seeds a result may be on: the test seeds (a submission), the validation seeds (selection)
RESULT_SPLITS = ("test", "validation")
PROTOCOLS = ("robustness", "per-task", "multi-task")
_META_KEYS = {"suite", "references_sha256", "entry", "protocol", "fftenv_commit", "date", "runs", "description"}
_RUN_KEYS = {"policy", "budget", "information"}
_BUDGET_KEYS = {"env_steps", "wall_s", "hardware", "tuning_trials", "budget_track"}


def git_commit(root: str | None = None) -> str | None:
    """The fftenv checkout's commit (with ``-dirty`` if tracked files outside ``submissions/`` and
    ``docs/`` have changes), None outside git."""
    root = root or os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
    try:
        rev = subprocess.run(["git", "-C", root, "rev-parse", "HEAD"], capture_output=True, text=True, timeout=10,
                             check=True).stdout.strip()
        # results and docs being written do not make the code dirty
        dirty = subprocess.run(["git", "-C", root, "status", "--porcelain", "--untracked-files=no", "--", ".",
                                ":!submissions", ":!docs"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return None
    return rev + ("-dirty" if dirty else "")


def hardware() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as f:
            names = [ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")]
        if names:
            cpu = names[0]
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores"


def make_meta(entry: str, protocol: str, runs: dict, references_sha256: str, suite: str, description: str = "",
              split: str = "test") -> dict:
    meta = {"suite": suite, "references_sha256": references_sha256, "entry": entry, "protocol": protocol,
            "fftenv_commit": git_commit(), "date": datetime.date.today().isoformat(), "description": description,
            "runs": runs}
    if split != "test":  # a selection run (validation seeds): never a leaderboard entry
        meta["split"] = split
    validate_meta(meta, "meta.json")
    return meta


def add_run(results: dict, task_id: str, entry: str, run: str, episodes: dict, scores) -> dict:
    """``results`` with one run's per-episode metrics of one task (absolute_metrics) added."""
    # J and the score exactly (the leaderboard recomputes the score from J); the logged metrics to 6 digits
    absm = {k: [float(x) if k == "J" else float(f"{x:.6g}") for x in episodes[k]] for k in EPISODE_FIELDS}
    absm["score"] = [float(s) for s in scores]
    results.setdefault(ENV_NAME, {}).setdefault(task_id, {}).setdefault(entry, {}).setdefault(run, {})[
        "absolute_metrics"] = absm
    return results


def _fail(where: str, msg: str):
    raise ValueError(f"{where}: {msg}")


def _floats(v, where, n=None):
    if not isinstance(v, list) or not v or not all(isinstance(x, (int, float)) and not isinstance(x, bool)
                                                   and math.isfinite(x) for x in v):
        _fail(where, "must be a non-empty list of finite numbers")
    if n is not None and len(v) != n:
        _fail(where, f"must hold {n} values (one per test episode), has {len(v)}")


def validate_results(results, where: str, n_episodes: dict | None = None) -> None:
    """Schema check of a ``results.json`` tree; ``n_episodes``: ``{task_id: test episodes}``."""
    if not isinstance(results, dict) or set(results) != {ENV_NAME}:
        _fail(where, f"the top level must be {{{ENV_NAME!r}: ...}}")
    for task, entries in results[ENV_NAME].items():
        if not isinstance(entries, dict) or len(entries) != 1:
            _fail(f"{where} [{task}]", "must hold exactly one entry")
        for entry, runs in entries.items():
            if not isinstance(runs, dict) or not runs:
                _fail(f"{where} [{task}][{entry}]", "must hold at least one run")
            for run, data in runs.items():
                w = f"{where} [{task}][{entry}][{run}]"
                if not isinstance(data, dict) or "absolute_metrics" not in data:
                    _fail(w, "must have absolute_metrics")
                am = data["absolute_metrics"]
                n = None if n_episodes is None else n_episodes.get(task)
                for k in ("J", "score", *EPISODE_FIELDS):
                    if k not in am:
                        _fail(w, f"absolute_metrics lacks {k!r}")
                    _floats(am[k], f"{w}.absolute_metrics.{k}", n)
                for key, step in data.items():
                    if key == "absolute_metrics":
                        continue
                    if not key.startswith("step_") or not isinstance(step, dict) or "step_count" not in step:
                        _fail(f"{w}.{key}", "must be step_K with step_count")
                    for k in ("J", "score"):
                        if k in step:
                            _floats(step[k], f"{w}.{key}.{k}")


def validate_meta(meta, where: str) -> None:
    if not isinstance(meta, dict):
        _fail(where, "must be a JSON object")
    missing, unknown = _META_KEYS - set(meta), set(meta) - _META_KEYS - {"split"}
    if missing or unknown:
        _fail(where, f"missing keys {sorted(missing)}, unknown keys {sorted(unknown)}")
    if meta.get("split", "test") not in RESULT_SPLITS:
        _fail(where, f"split must be one of {RESULT_SPLITS}, got {meta['split']!r}")
    if meta["protocol"] not in PROTOCOLS:
        _fail(where, f"protocol must be one of {PROTOCOLS}, got {meta['protocol']!r}")
    if not isinstance(meta["runs"], dict) or not meta["runs"]:
        _fail(where, "runs must be a non-empty object")
    for run, r in meta["runs"].items():
        if not isinstance(r, dict) or not _RUN_KEYS <= set(r) or set(r) - _RUN_KEYS - {"not_scored"}:
            _fail(f"{where} runs.{run}", f"must have the keys {sorted(_RUN_KEYS)} (and optionally not_scored)")
        if not isinstance(r["budget"], dict) or not set(r["budget"]) >= _BUDGET_KEYS:
            _fail(f"{where} runs.{run}.budget", f"must state {sorted(_BUDGET_KEYS)} (null where none)")
        info = r["information"]
        if not isinstance(info, dict) or not {"observation", "messages"} <= set(info):
            _fail(f"{where} runs.{run}.information", "must state observation and messages")


def load_submission(folder: str) -> tuple[dict, dict]:
    """``(meta, results)`` of a submission folder, schema-checked (plain JSON: nothing executes)."""
    meta = read_json(os.path.join(folder, META_FILE), "submission meta")
    results = read_json(os.path.join(folder, RESULTS_FILE), "submission results")
    validate_meta(meta, os.path.join(folder, META_FILE))
    validate_results(results, os.path.join(folder, RESULTS_FILE))
    runs_meta = set(meta["runs"])
    for task, entries in results[ENV_NAME].items():
        (entry, runs), = entries.items()
        if entry != meta["entry"]:
            _fail(os.path.join(folder, RESULTS_FILE), f"[{task}] names entry {entry!r}, meta.json {meta['entry']!r}")
        if set(runs) - runs_meta:
            _fail(os.path.join(folder, RESULTS_FILE), f"[{task}] has runs {sorted(set(runs) - runs_meta)} "
                                                      "that meta.json does not describe")
    return meta, results


def write_json(path: str, data) -> None:
    atomic_write_json(path, data, indent=None, separators=(",", ":"))
