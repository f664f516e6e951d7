"""A training run's folder: one run per folder (claim, overwrite), its lock, the checkpoints
(written atomically, read back checked) and what a resume reads (``config.json``, the learning
curve, the wall time so far).

Layout (``DIR``)::

    config.json          the run (baselines.rl.config.RunSpec.to_meta)
    model.zip            the final model; vecnormalize.json|pkl its normalization statistics
    checkpoints/         model_<steps>_steps.zip, vecnormalize_<steps>_steps.json|pkl (+ replay_buffer.pkl)
                         and latest.json, the manifest naming the newest
    tb/                  TensorBoard logs
    evaluations.csv|json the learning curve; timing.json the wall time and the share inside the env
    warm_start.json      (a warm-started run) the folder it started from and that folder's whole budget
    .lock                the pid of the process training there (empty when none)
"""

from __future__ import annotations

import json
import os
import pickle
import re
import shutil
import time

from baselines.cli import CLIError, read_json
from baselines.rl.algos import ALGOS
from baselines.rl.safe_load import load_norm_stats, save_norm_stats
from baselines.safeio import atomic_write, atomic_write_json, confined

__all__ = ["RunFolder", "CheckpointError", "RunFolderError", "RUN_FILES", "read_latest_checkpoint", "read_curve",
           "save_model", "save_vecnormalize", "write_checkpoint"]


class CheckpointError(RuntimeError):
    """A checkpoint to resume from is missing or cannot be read."""


class RunFolderError(ValueError):
    """``--out`` already holds a run and neither ``--resume`` nor ``--overwrite`` was given."""


#: what a run writes into its folder (``--overwrite`` removes exactly these)
RUN_FILES = ("config.json", "model.zip", "vecnormalize.pkl", "vecnormalize.json", "checkpoints", "tb", "evaluations.csv",
             "evaluations.json", "timing.json", "warm_start.json")
#: a torn temp file of :func:`baselines.safeio.atomic_write` (``<name>.tmp<pid>``)
_TEMP_FILE = re.compile(r"\.tmp\d+$")


def save_model(model, path: str) -> None:
    atomic_write(path, model.save)


def save_vecnormalize(vn, path: str) -> None:
    """``path`` (SB3's pickle, for SB3's own tools) and, beside it, the same statistics as JSON
    (``.json``: what :class:`~baselines.rl.policies.SB3Policy` and ``--resume`` read)."""
    atomic_write(path, lambda fh: pickle.dump(vn, fh))
    save_norm_stats(vn, os.path.splitext(path)[0] + ".json")


def write_checkpoint(model, ck_dir: str, *, keep: int, replay_buffer: bool, wall_s: float | None) -> None:
    """Model, VecNormalize (and replay buffer) at the model's timestep into ``ck_dir`` through
    temp files, then ``latest.json``; keeps the ``keep`` newest (0: all)."""
    n = int(model.num_timesteps)
    model_f, vn_f = f"model_{n}_steps.zip", f"vecnormalize_{n}_steps.pkl"
    save_model(model, os.path.join(ck_dir, model_f))
    save_vecnormalize(model.get_vec_normalize_env(), os.path.join(ck_dir, vn_f))
    latest = {"timesteps": n, "model": model_f, "vecnormalize": vn_f,
              "vecnormalize_json": f"vecnormalize_{n}_steps.json", "time": time.time()}
    if wall_s is not None:
        latest["wall_s"] = float(wall_s)
    if replay_buffer and getattr(model, "replay_buffer", None) is not None:
        rb_f = "replay_buffer.pkl"  # only the newest (it can be large)
        atomic_write(os.path.join(ck_dir, rb_f), model.save_replay_buffer)
        latest["replay_buffer"] = rb_f
    atomic_write_json(os.path.join(ck_dir, "latest.json"), latest)
    _prune(ck_dir, n, keep)


def _prune(ck_dir: str, newest: int, keep: int) -> None:
    steps = sorted(int(f[len("model_"):-len("_steps.zip")]) for f in os.listdir(ck_dir)
                   if f.startswith("model_") and f.endswith("_steps.zip"))
    for s in steps[:-keep] if keep > 0 else []:
        if s == newest:
            continue
        for f in (f"model_{s}_steps.zip", f"vecnormalize_{s}_steps.pkl", f"vecnormalize_{s}_steps.json"):
            p = os.path.join(ck_dir, f)
            if os.path.exists(p):
                os.remove(p)


def read_latest_checkpoint(run_dir: str) -> dict:
    """``checkpoints/latest.json`` of a run, with its files checked (``latest["paths"]``: the files
    by role); raises :class:`CheckpointError`."""
    ck = os.path.join(run_dir, "checkpoints")
    manifest = os.path.join(ck, "latest.json")
    if not os.path.isdir(ck) or not os.path.exists(manifest):
        if not os.path.exists(os.path.join(run_dir, "config.json")):
            raise CheckpointError(f"cannot resume: no checkpoint in {ck} (missing latest.json); "
                                  "train without --resume first")
        saved = os.path.isdir(ck) and any(f.startswith("model_") for f in os.listdir(ck))
        if not saved:  # the run stopped before its first checkpoint: there is nothing to resume
            raise CheckpointError(f"cannot resume: the run in {run_dir} stopped before its first checkpoint "
                                  "(config.json only); start it again with --overwrite")
        raise CheckpointError(f"cannot resume: no checkpoint in {ck} (missing latest.json); restore it, or "
                              "start the run again with --overwrite")
    try:
        with open(manifest, encoding="utf-8") as fh:
            latest = json.load(fh)
        names = {k: latest[k] for k in ("model", "vecnormalize")}
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise CheckpointError(f"cannot resume: checkpoint manifest {manifest} is corrupt ({exc})") from exc
    for k in ("replay_buffer", "vecnormalize_json"):
        if latest.get(k):
            names[k] = latest[k]
    try:  # the manifest names files of this run's checkpoints/ only (it is data, not a pointer elsewhere)
        files = {k: confined(ck, v, f"checkpoint manifest {manifest}: {k}") for k, v in names.items()}
    except ValueError as exc:
        raise CheckpointError(f"cannot resume: {exc}") from exc
    for k, p in files.items():
        if not os.path.exists(p):
            raise CheckpointError(f"cannot resume: the checkpoint's {k} file {p} is missing")
    latest["paths"] = files
    return latest


def read_curve(path: str) -> list:
    """A run's ``evaluations.json`` rows; a corrupt file raises ``ValueError`` naming it."""
    rows = read_json(path, "learning curve")
    if not isinstance(rows, list) or not all(isinstance(r, dict) and "timesteps" in r for r in rows):
        raise ValueError(f"learning curve {path} is corrupt (expected a list of rows with 'timesteps'); "
                         "restore it or start afresh")
    return rows


def check_checkpoint_files(algo: str, latest: dict) -> None:
    """The checkpoint's model and statistics load (without building an env)."""
    path = latest["paths"]["model"]
    try:
        ALGOS[algo].load(path, device="cpu")
    except Exception as exc:  # noqa: BLE001 - SB3 raises many types for a torn zip
        raise CheckpointError(f"cannot resume: {path} is corrupt ({exc})") from exc
    path = latest["paths"].get("vecnormalize_json", latest["paths"]["vecnormalize"])
    try:
        if path.endswith(".json"):
            load_norm_stats(path)
        else:  # a checkpoint written before the JSON statistics (the run's own folder)
            with open(path, "rb") as fh:
                pickle.load(fh)
    except Exception as exc:  # noqa: BLE001 - any unpickling failure means a torn or foreign file
        raise CheckpointError(f"cannot resume: {path} is corrupt ({exc})") from exc


class RunFolder:
    """The files of the run in ``out`` (see the module docstring)."""

    def __init__(self, out: str):
        self.out = out
        self.config_path = os.path.join(out, "config.json")
        self.timing_path = os.path.join(out, "timing.json")
        self.warm_start_path = os.path.join(out, "warm_start.json")
        self.curve_path = os.path.join(out, "evaluations.json")
        self.checkpoints = os.path.join(out, "checkpoints")
        self.tb = os.path.join(out, "tb")
        self.model_path = os.path.join(out, "model.zip")

    # ------------------------------------------------------------ claim
    def held_run(self) -> list:
        """The files of a run already in the folder (empty: it holds none)."""
        return [f for f in ("config.json", "model.zip", os.path.join("checkpoints", "latest.json"))
                if os.path.exists(os.path.join(self.out, f))]

    def remove_torn_temp_files(self) -> None:
        """Temp files of atomic writes cut short by a kill; we hold the lock, so no live writer
        owns them. The files they were replacing are intact."""
        for d in (self.out, self.checkpoints):
            if os.path.isdir(d):
                for f in os.listdir(d):
                    if _TEMP_FILE.search(f):
                        os.remove(os.path.join(d, f))

    def claim(self, resume: bool, overwrite: bool, verbose) -> None:
        """One run per folder: refuse a folder holding a run unless resuming it or replacing it
        (call it holding the folder's lock)."""
        if resume and overwrite:
            raise CLIError("--resume and --overwrite exclude each other (continue the run, or replace it)")
        held = self.held_run()
        if resume:
            self.remove_torn_temp_files()
        if resume or not held:
            return
        if not overwrite and held == ["config.json"]:  # nothing to resume from: do not advise --resume
            raise RunFolderError(f"--out {self.out} holds a run that stopped before its first checkpoint (config.json "
                                 "only): --overwrite starts it again, or choose another folder")
        if not overwrite:
            raise RunFolderError(f"--out {self.out} already holds a run ({', '.join(held)}); add --resume to continue "
                                 "it, --overwrite to replace it, or choose another folder")
        for f in RUN_FILES:
            p = os.path.join(self.out, f)
            if os.path.isdir(p):
                shutil.rmtree(p)
            elif os.path.exists(p):
                os.remove(p)
        if verbose:
            print(f"[train] --overwrite: removed the previous run's files from {self.out}", flush=True)

    # ------------------------------------------------------------ resume
    def read_meta(self) -> dict:
        """``config.json`` of the run to resume; raises :class:`CheckpointError` if absent or corrupt."""
        if not os.path.exists(self.config_path):
            raise CheckpointError(f"cannot resume: {self.config_path} does not exist")
        meta = read_json(self.config_path, "run config")
        if not isinstance(meta, dict) or not {"algo", "mode", "timesteps"} <= set(meta):
            raise CheckpointError(f"cannot resume: run config {self.config_path} is corrupt (no algo/mode/timesteps)")
        return meta

    def latest(self) -> dict:
        """The newest checkpoint (:func:`read_latest_checkpoint`), the learning curve checked too."""
        latest = read_latest_checkpoint(self.out)
        if os.path.exists(self.curve_path):  # checked before SB3 writes anything
            read_curve(self.curve_path)
        return latest

    def read_timing(self):
        return read_json(self.timing_path, "timing") if os.path.exists(self.timing_path) else None

    def prior_wall(self, latest: dict) -> float:
        """The wall time of a resumed run so far: the checkpoint's (it survives a kill -9), else
        timing.json's (only a finished segment), else 0."""
        if "wall_s" in latest:
            return float(latest["wall_s"])
        t = self.read_timing()
        if t is None:
            return 0.0
        try:
            return float(t.get("wall_total_s", 0.0))
        except (AttributeError, TypeError, ValueError) as exc:
            raise ValueError(f"timing {self.timing_path} is corrupt (no number 'wall_total_s'); restore it or "
                             "delete it") from exc

    def finish_from_checkpoint(self, latest: dict) -> dict:
        """The final files of a run from its last checkpoint (a kill between the two)."""
        pairs = [(latest["paths"]["model"], "model.zip"), (latest["paths"]["vecnormalize"], "vecnormalize.pkl")]
        if "vecnormalize_json" in latest["paths"]:
            pairs.append((latest["paths"]["vecnormalize_json"], "vecnormalize.json"))
        for src, dst in pairs:
            with open(src, "rb") as fh:
                data = fh.read()
            atomic_write(os.path.join(self.out, dst), lambda f, d=data: f.write(d))
        timing = {"timesteps": int(latest["timesteps"]), "wall_total_s": float(latest.get("wall_s", 0.0)),
                  "completed_from_checkpoint": True}
        atomic_write_json(self.timing_path, timing)
        return timing

    def is_finished(self, done: int, timing) -> bool:
        """The final files are there for ``done`` timesteps (else the last process was killed between
        its final checkpoint and them); ``timing``: :meth:`read_timing`'s."""
        return os.path.exists(self.model_path) and isinstance(timing, dict) and int(timing.get("timesteps", -1)) >= done

    # ------------------------------------------------------------ final files
    def save_final(self, model) -> None:
        save_model(model, self.model_path)
        save_vecnormalize(model.get_vec_normalize_env(), os.path.join(self.out, "vecnormalize.pkl"))
