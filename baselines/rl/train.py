"""Train SB3 agents (PPO, SAC, TD3) on fftenv: one policy shared by the robots, or a centralized one.

Usage::

    python -m baselines.train --algo ppo --scenario paper --timesteps 2000000 --seed 0 --out runs/ppo
    python -m baselines.train --algo sac --mode central --timesteps 500000 --out runs/sac_central
    python -m baselines.train --algo ppo --residual --out runs/ppo_residual   # correction on the paper's controller
    python -m baselines.train --resume --out runs/ppo                         # continue from the last checkpoint
    python -m baselines.train --overwrite --out runs/ppo                      # replace the run held there

A run folder belongs to one run: ``train`` refuses a folder that already holds one (unless
``--resume`` continues it or ``--overwrite`` replaces it), and ``DIR/.lock`` keeps a second
process out while one trains there (a lock left by a killed process is taken over, and said so).
Resuming a run that already reached ``--timesteps`` says so and exits 0. Wall time adds up over
resumes (it is stored with every checkpoint, so a ``kill -9`` loses only the time since the last).

``--timesteps`` counts SB3 timesteps: robot transitions in ``shared`` mode (one env step of B
formations of N robots is ``B * N`` timesteps), formation transitions in ``central`` mode.

Hyper-parameters and env settings come from ``baselines/configs/<algo>.yaml`` (or ``--config
FILE``, YAML or JSON); ``--set key=value`` overrides any entry (dotted keys, YAML values), e.g.
``--set algo_kwargs.learning_rate=1e-4 --set n_formations=16``.

Reward: the env's own reward (``fftenv.rewards``: ``-control_dt * sum_k w_k c_k`` over the
formation, slot, path-speed, along-path-speed and effort terms, ``-w_failure`` on a fault) with
the env's documented default weights ``(1.0, 0.5, 1.0, 0.2, 0.01, 10.0)``, the same for every
algorithm and for scoring the baseline; ``VecNormalize`` rescales it for learning only.

Output folder ``--out DIR``::

    DIR/config.json          everything needed to rebuild env and policy (algo, mode, scenario,
                             env kwargs, features, residual flag, seed, hyper-parameters)
    DIR/model.zip            the final model
    DIR/vecnormalize.json    its observation/reward normalization statistics (numbers only: what
                             SB3Policy and --resume read); vecnormalize.pkl the same for SB3's tools
    DIR/checkpoints/         model_<steps>.zip, vecnormalize_<steps>.json|pkl (+ replay buffer for
                             SAC/TD3) and latest.json, all written atomically (temp file + rename)
    DIR/tb/                  TensorBoard logs
    DIR/evaluations.csv|json the learning curve: the shared evaluator (baselines.eval.metrics.
                             evaluate_policy) on the parallel env every ``eval.freq`` timesteps
    DIR/timing.json          wall time (over every resume) and the share spent inside the env
    DIR/.lock                the pid of the process training there (empty when none)

Trust: ``--resume`` loads the run's own SB3 ``model.zip`` (and replay buffer), whose cloudpickle
entries run code when loaded; resume only folders you trained yourself. Loading a model folder to
score it (``SB3Policy``, ``compare``, ``sweep``, ``seeds``) runs no code from it.
"""

from __future__ import annotations

import copy
import csv
import io
import json
import os
import pickle
import platform
import re
import shutil
import sys
import time

import numpy as np

try:
    from stable_baselines3.common.callbacks import BaseCallback, CallbackList
    from stable_baselines3.common.utils import get_schedule_fn
    from stable_baselines3.common.vec_env import VecMonitor, VecNormalize
except ImportError as exc:  # the train extra
    raise ImportError("baselines.rl.train needs stable-baselines3: pip install -e '.[train]'") from exc

from fftenv.files import load_yaml, read_regular_file
from fftenv.limits import MAX_FORMATIONS, check_count
from fftenv.scenarios import MAX_SCENARIO_BYTES

from baselines.cli import CLIError, RunLock, check_writable_dir, duration_text, make_parser, read_json, run_main
from baselines.eval.metrics import evaluate_policy
from baselines.rl.algos import ALGO_NAMES, ALGOS, check_algo_kwargs
from baselines.rl.policies import SB3Policy
from baselines.rl.safe_load import load_norm_stats, policy_kwargs_from_spec, save_norm_stats
from baselines.rl.vec_env import Timers, make_vec_env
from baselines.safeio import atomic_write, atomic_write_json, confined

__all__ = ["ALGOS", "load_config", "train", "main", "CheckpointError", "RunFolderError", "read_latest_checkpoint",
           "RUN_FILES"]

CONFIG_DIR = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs")
EVAL_KEYS = ("return", "return_per_agent", "formation_iae", "final_formation_error", "path_speed_error",
             "control_effort", "failure")


class CheckpointError(RuntimeError):
    """A checkpoint to resume from is missing or cannot be read."""


class RunFolderError(ValueError):
    """``--out`` already holds a run and neither ``--resume`` nor ``--overwrite`` was given."""


#: what a run writes into its folder (``--overwrite`` removes exactly these)
RUN_FILES = ("config.json", "model.zip", "vecnormalize.pkl", "vecnormalize.json", "checkpoints", "tb", "evaluations.csv",
             "evaluations.json", "timing.json")
#: PPO (shared, 16 formations) measured 3.0 M timesteps in 447 s on 2 shared cores (README): the
#: rate behind the expected duration printed at the start
PPO_TIMESTEPS_PER_S = 6700.0
#: PPO's rollout buffer (n_steps x slots transitions) is allocated at once: 2**24 transitions of
#: 33 features are ~2.2 GB with their values and advantages
MAX_ROLLOUT_TRANSITIONS = 1 << 24


# ------------------------------------------------------------------ configuration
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


def load_config(algo: str, path: str | None = None, mode: str = "shared", overrides=()) -> dict:
    """The training configuration: ``configs/<algo>.yaml`` (or ``path``), its ``<mode>:`` section
    merged in, then ``overrides`` (``"a.b=value"`` strings, YAML values)."""
    if algo not in ALGO_NAMES:
        raise ValueError(f"--algo must be one of {ALGO_NAMES}, got {algo!r}")
    cfg = _read_mapping(path or os.path.join(CONFIG_DIR, f"{algo}.yaml"))
    section = cfg.pop("modes", {}).get(mode, {})
    cfg = _deep_update(cfg, section)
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
    cfg.setdefault("algo_kwargs", {})
    cfg.setdefault("env_kwargs", {})
    return cfg


def _algo_kwargs(algo: str, meta: dict, venv) -> dict:
    """SB3 constructor arguments from the config: activation names resolved, ``action_noise:
    {sigma}`` (TD3/SAC) turned into independent Gaussian noise per slot."""
    kw = dict(meta.get("algo_kwargs", {}))
    kw["policy_kwargs"] = policy_kwargs_from_spec(kw.get("policy_kwargs"))
    noise = kw.pop("action_noise", None)
    if noise and algo in ("td3", "sac"):
        from stable_baselines3.common.noise import NormalActionNoise, VectorizedActionNoise

        dim = venv.action_space.shape[0]
        base = NormalActionNoise(np.zeros(dim), float(noise.get("sigma", 0.1)) * np.ones(dim))
        kw["action_noise"] = VectorizedActionNoise(base, venv.num_envs)
    return kw


# ------------------------------------------------------------------ atomic files
def atomic_json(path: str, data) -> None:
    atomic_write_json(path, data)


def save_model(model, path: str) -> None:
    atomic_write(path, model.save)


def save_vecnormalize(vn, path: str) -> None:
    """``path`` (SB3's pickle, for SB3's own tools) and, beside it, the same statistics as JSON
    (``.json``: what :class:`~baselines.rl.policies.SB3Policy` and ``--resume`` read)."""
    atomic_write(path, lambda fh: pickle.dump(vn, fh))
    save_norm_stats(vn, os.path.splitext(path)[0] + ".json")


def read_latest_checkpoint(run_dir: str) -> dict:
    """``checkpoints/latest.json`` of a run, with its files checked; raises :class:`CheckpointError`."""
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


# ------------------------------------------------------------------ callbacks
class ProgressBar(BaseCallback):
    """A tqdm bar over timesteps (SB3's own bar needs ``rich``)."""

    def __init__(self, total: int, initial: int = 0):
        super().__init__()
        self.total, self.initial = int(total), int(initial)
        self.bar = None

    def _on_training_start(self):
        from tqdm.auto import tqdm

        if self.bar is not None:  # a later curriculum stage
            self._last = self.num_timesteps
            return
        self.bar = tqdm(total=self.total, initial=self.initial, unit="step", dynamic_ncols=True,
                        disable=not sys.stderr.isatty() and os.environ.get("FFTENV_PROGRESS") != "1")
        self._last = self.num_timesteps

    def _on_step(self):
        self.bar.update(self.num_timesteps - self._last)
        self._last = self.num_timesteps
        return True

    def _on_training_end(self):
        if self.bar is not None:
            self.bar.refresh()


class Checkpoint(BaseCallback):
    """Every ``freq`` timesteps: model, VecNormalize (and replay buffer) into
    ``checkpoints/`` through temp files, then ``latest.json``; keeps the ``keep`` newest."""

    def __init__(self, run_dir: str, freq: int, keep: int = 3, replay_buffer: bool = False, timers=None,
                 wall=None):
        super().__init__()
        self.dir = os.path.join(run_dir, "checkpoints")
        self.freq, self.keep, self.replay = int(freq), int(keep), replay_buffer
        self.timers = timers
        self.wall = wall  # () -> wall seconds of the run so far (every segment): kept with the checkpoint
        self._next = None

    def _on_training_start(self):
        os.makedirs(self.dir, exist_ok=True)
        # freq <= 0: no periodic checkpoints (the final one is still written)
        self._next = (self.num_timesteps // self.freq + 1) * self.freq if self.freq > 0 else None

    def _on_step(self):
        if self.freq > 0 and self.num_timesteps >= self._next:
            self.save()
            self._next = (self.num_timesteps // self.freq + 1) * self.freq
        return True

    def save(self):
        t0 = time.perf_counter()
        n = self.num_timesteps
        model_f, vn_f = f"model_{n}_steps.zip", f"vecnormalize_{n}_steps.pkl"
        save_model(self.model, os.path.join(self.dir, model_f))
        vn = self.model.get_vec_normalize_env()
        save_vecnormalize(vn, os.path.join(self.dir, vn_f))
        latest = {"timesteps": int(n), "model": model_f, "vecnormalize": vn_f,
                  "vecnormalize_json": f"vecnormalize_{n}_steps.json", "time": time.time()}
        if self.wall is not None:
            latest["wall_s"] = float(self.wall())
        if self.replay and hasattr(self.model, "replay_buffer") and self.model.replay_buffer is not None:
            rb_f = "replay_buffer.pkl"  # only the newest (it can be large)
            atomic_write(os.path.join(self.dir, rb_f), self.model.save_replay_buffer)
            latest["replay_buffer"] = rb_f
        atomic_json(os.path.join(self.dir, "latest.json"), latest)
        self._prune(n)
        if self.timers is not None:
            self.timers.add("checkpoint", time.perf_counter() - t0)

    def _prune(self, newest):
        steps = sorted(int(f[len("model_"):-len("_steps.zip")]) for f in os.listdir(self.dir)
                       if f.startswith("model_") and f.endswith("_steps.zip"))
        for s in steps[:-self.keep] if self.keep > 0 else []:
            if s == newest:
                continue
            for f in (f"model_{s}_steps.zip", f"vecnormalize_{s}_steps.pkl", f"vecnormalize_{s}_steps.json"):
                p = os.path.join(self.dir, f)
                if os.path.exists(p):
                    os.remove(p)


class Evaluate(BaseCallback):
    """Every ``freq`` timesteps (and at the start and end): the shared evaluator
    (:func:`baselines.eval.metrics.evaluate_policy`) on the parallel env with the current policy
    and normalization; appends a row to ``evaluations.csv`` and ``evaluations.json``."""

    def __init__(self, run_dir: str, meta: dict, freq: int, seeds, env_kwargs: dict, timers=None,
                 start_wall: float = 0.0):
        super().__init__()
        self.run_dir, self.meta, self.freq, self.seeds = run_dir, meta, int(freq), list(seeds)
        self.env_kwargs = env_kwargs
        self.timers = timers
        self.json_path = os.path.join(run_dir, "evaluations.json")
        self.csv_path = os.path.join(run_dir, "evaluations.csv")
        self.rows = []
        self.start_wall = start_wall
        self._next = None

    def _on_training_start(self):
        if os.path.exists(self.json_path):
            self.rows = [r for r in read_curve(self.json_path) if r["timesteps"] <= self.num_timesteps]
        self._t_start = time.perf_counter()
        self._next = (self.num_timesteps // self.freq + 1) * self.freq if self.freq > 0 else None
        if self.seeds and self.freq > 0 and not self.rows:
            self.evaluate()

    def _on_step(self):
        if self._next is not None and self.num_timesteps >= self._next:
            self.evaluate()
            self._next = (self.num_timesteps // self.freq + 1) * self.freq
        return True

    def _on_training_end(self):
        if self.seeds and (not self.rows or self.rows[-1]["timesteps"] != self.num_timesteps):
            self.evaluate()

    def evaluate(self):
        t0 = time.perf_counter()
        vn = copy.deepcopy(self.model.get_vec_normalize_env())
        if vn is not None:
            vn.venv = None
            vn.training, vn.norm_reward = False, False
        env_kwargs = {"scenario": self.meta["scenario"], **self.env_kwargs}

        def factory(env):
            return SB3Policy(self.run_dir, env=env, model=self.model, vecnorm=vn)

        res = evaluate_policy(env_kwargs, factory, seeds=self.seeds)
        s = res["summary"]
        row = {"timesteps": int(self.num_timesteps),
               "wall_s": self.start_wall + time.perf_counter() - self._t_start}
        for k in EVAL_KEYS:
            row[k] = s[k]["mean"]
            row[f"{k}_ci95"] = s[k]["ci95"]
            self.logger.record(f"eval/{k}", s[k]["mean"])
        self.rows.append(row)
        atomic_json(self.json_path, self.rows)
        fields = list(row)

        def write_csv(fh):
            buf = io.StringIO()
            w = csv.DictWriter(buf, fieldnames=fields)
            w.writeheader()
            w.writerows(self.rows)
            fh.write(buf.getvalue().encode())

        atomic_write(self.csv_path, write_csv)
        if self.timers is not None:
            self.timers.add("evaluation", time.perf_counter() - t0)
        if self.verbose:
            print(f"[eval] {row['timesteps']:>9d} steps: return {row['return_per_agent']:.3f}/robot, "
                  f"final ||e_p|| {row['final_formation_error']:.3f} m, path-speed err "
                  f"{row['path_speed_error']:.4f}, failure {row['failure']:.2f}", flush=True)


class EnvStats(BaseCallback):
    """TensorBoard: the episodes' mean cost terms, and the share of time inside the env."""

    def __init__(self, get_core):
        super().__init__()
        self.get_core = get_core
        self._acc = {}
        self._n = 0

    def _on_training_start(self):
        self._t0 = time.perf_counter()
        self._env0 = self.get_core().timers.total.get("env_step", 0.0)

    def _on_step(self):
        for info in self.locals.get("infos", ()):
            terms = info.get("episode_reward_terms")
            if terms:
                for k, v in terms.items():
                    self._acc[k] = self._acc.get(k, 0.0) + v
                self._n += 1
        return True

    def _on_rollout_end(self):
        if self._n:
            for k, v in self._acc.items():
                self.logger.record(f"episode_terms/{k}", v / self._n)
            self._acc, self._n = {}, 0
        wall = time.perf_counter() - self._t0
        if wall > 0:
            env = self.get_core().timers.total.get("env_step", 0.0) - self._env0
            self.logger.record("time/env_share", env / wall)


# ------------------------------------------------------------------ training
#: env arguments a curriculum stage may not change (the policy's interface and rate)
_FIXED_BY_STAGE = ("n_robots", "graph", "neighbour_slots", "obs_mode", "action_mode", "control_dt", "physics_dt",
                   "tau_max", "formation")


def curriculum_stages(meta: dict) -> list:
    """``[(until_timesteps, env_kwargs), ...]``: the config's ``curriculum`` stages (each
    ``{"until": T, "env_kwargs": {...}}`` merged over the run's ``env_kwargs``), then the run's
    own env up to ``timesteps``. Stages may change the task (e.g. ``leader``, ``disturbance``,
    ``arena_radius``) but not the policy's interface (:data:`_FIXED_BY_STAGE`). A run shorter
    than the curriculum ends inside it (the stages are cut at ``timesteps``)."""
    total = int(meta["timesteps"])
    out, last = [], 0
    for st in meta.get("curriculum") or []:
        until = int(st["until"])
        bad = set(st.get("env_kwargs", {})) & set(_FIXED_BY_STAGE)
        if bad:
            raise ValueError(f"curriculum: a stage may not change {sorted(bad)}")
        if until <= last:
            raise ValueError("curriculum: stages must have increasing 'until' timesteps")
        last = until
        if out and out[-1][0] >= total:
            continue
        out.append((min(until, total), {**meta["env_kwargs"], **st.get("env_kwargs", {})}))
    if not out or out[-1][0] < total:
        out.append((total, dict(meta["env_kwargs"])))
    return out


def stage_learning_rates(meta: dict, stages: list) -> list:
    """The learning rate of each stage of :func:`curriculum_stages`: a stage's own
    ``learning_rate`` (e.g. a lower one once the task is the run's own), else the previous
    stage's, starting from ``algo_kwargs.learning_rate``."""
    lr = meta.get("algo_kwargs", {}).get("learning_rate")
    given = [st.get("learning_rate") for st in meta.get("curriculum") or []]
    given += [meta.get("final_learning_rate")]  # the run's own env, after the curriculum
    out = []
    for k in range(len(stages)):
        if k < len(given) and given[k] is not None:
            lr = given[k]
            if isinstance(lr, bool) or not isinstance(lr, (int, float)) or not 0 < lr < float("inf"):
                raise ValueError(f"curriculum: learning_rate must be a number > 0, got {lr!r}")
            lr = float(lr)
        out.append(lr)
    return out


def _versions() -> dict:
    import gymnasium
    import pettingzoo
    import stable_baselines3
    import torch

    return {"python": platform.python_version(), "numpy": np.__version__, "torch": torch.__version__,
            "stable_baselines3": stable_baselines3.__version__, "gymnasium": gymnasium.__version__,
            "pettingzoo": pettingzoo.__version__}


def _make_venv(meta: dict, seed):
    return make_vec_env(meta["mode"], scenario=meta["scenario"], n_formations=meta["n_formations"],
                        env_kwargs=meta["env_kwargs"], features=meta["features"], residual=meta["residual"],
                        residual_scale=meta["residual_scale"], controller_kwargs=meta["controller_kwargs"],
                        seed=seed, desync=meta["desync"])


def _held_run(out: str) -> list:
    """The files of a run already in ``out`` (empty: the folder holds none)."""
    return [f for f in ("config.json", "model.zip", os.path.join("checkpoints", "latest.json"))
            if os.path.exists(os.path.join(out, f))]


def _remove_torn_temp_files(out: str) -> None:
    """Temp files of atomic writes cut short by a kill (``*.tmp<pid>``); we hold the lock, so no
    live writer owns them. The files they were replacing are intact."""
    for d in (out, os.path.join(out, "checkpoints")):
        if os.path.isdir(d):
            for f in os.listdir(d):
                if re.search(r"\.tmp\d+$", f):
                    os.remove(os.path.join(d, f))


def _claim_folder(out: str, resume: bool, overwrite: bool, verbose) -> None:
    """One run per folder: refuse a folder holding a run unless resuming it or replacing it."""
    if resume and overwrite:
        raise CLIError("--resume and --overwrite exclude each other (continue the run, or replace it)")
    held = _held_run(out)
    if resume:
        _remove_torn_temp_files(out)
    if resume or not held:
        return
    if not overwrite and held == ["config.json"]:  # nothing to resume from: do not advise --resume
        raise RunFolderError(f"--out {out} holds a run that stopped before its first checkpoint (config.json "
                             "only): --overwrite starts it again, or choose another folder")
    if not overwrite:
        raise RunFolderError(f"--out {out} already holds a run ({', '.join(held)}); add --resume to continue it, "
                             "--overwrite to replace it, or choose another folder")
    for f in RUN_FILES:
        p = os.path.join(out, f)
        if os.path.isdir(p):
            shutil.rmtree(p)
        elif os.path.exists(p):
            os.remove(p)
    if verbose:
        print(f"[train] --overwrite: removed the previous run's files from {out}", flush=True)


def train(algo: str = "ppo", mode: str = "shared", scenario: str = "paper", timesteps: int | None = None,
          seed: int = 0, out: str = "runs/ppo", config: str | None = None, overrides=(), residual: bool = False,
          resume: bool = False, eval_freq: int | None = None, eval_episodes: int | None = None,
          checkpoint_freq: int | None = None, n_formations: int | None = None, progress: bool = True,
          verbose: int = 1, overwrite: bool = False) -> dict:
    """Train and return the run's summary (timing, final evaluation). See the module docstring.

    ``out`` must not hold another run (:class:`RunFolderError`) unless ``resume`` (continue it)
    or ``overwrite`` (delete its files first); ``out/.lock`` keeps other processes out meanwhile
    (:class:`baselines.cli.RunLockedError`). A resume that has nothing left to train returns
    ``{"status": "nothing to do", ...}`` without touching the folder."""
    check_writable_dir(out)
    lock = RunLock(out).acquire()
    try:
        if lock.stale and verbose:
            print(f"[train] {out}: took over the lock left by process {lock.stale}, which is gone "
                  "(killed or crashed)", flush=True)
        _claim_folder(out, resume, overwrite, verbose)
        return _train(algo, mode, scenario, timesteps, seed, out, config, overrides, residual, resume, eval_freq,
                      eval_episodes, checkpoint_freq, n_formations, progress, verbose)
    finally:
        lock.release()


def _finish_from_checkpoint(out: str, latest: dict, timing_path: str) -> dict:
    """The final files of a run from its last checkpoint (a kill between the two)."""
    pairs = [(latest["paths"]["model"], "model.zip"), (latest["paths"]["vecnormalize"], "vecnormalize.pkl")]
    if "vecnormalize_json" in latest["paths"]:
        pairs.append((latest["paths"]["vecnormalize_json"], "vecnormalize.json"))
    for src, dst in pairs:
        with open(src, "rb") as fh:
            data = fh.read()
        atomic_write(os.path.join(out, dst), lambda f, d=data: f.write(d))
    timing = {"timesteps": int(latest["timesteps"]), "wall_total_s": float(latest.get("wall_s", 0.0)),
              "completed_from_checkpoint": True}
    atomic_json(timing_path, timing)
    return timing


def _check_checkpoint_files(algo: str, latest: dict) -> None:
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


def _rounded_total(algo: str, model, num_envs: int, start: int, stages) -> tuple[int, int]:
    """The timesteps SB3 will actually reach (it trains whole rollouts / whole env steps) and
    the granularity: PPO ``n_steps * num_envs``, SAC/TD3 ``train_freq * num_envs``."""
    if algo == "ppo":
        chunk = int(model.n_steps) * num_envs
    else:
        tf = getattr(model, "train_freq", None)
        freq = getattr(tf, "frequency", 1) if getattr(getattr(tf, "unit", None), "value", "step") == "step" else 1
        chunk = int(freq) * num_envs
    t = start
    for until, _ in stages:
        if t < until:
            t += -(-(until - t) // chunk) * chunk
    return t, chunk


def _resume_meta(out, timesteps, verbose, meta_path, timing_path):
    """``(meta, latest, result)`` of a run to resume; ``result`` is the return value of
    :func:`train` when there is nothing left to do (else None)."""
    if not os.path.exists(meta_path):
        raise CheckpointError(f"cannot resume: {meta_path} does not exist")
    meta = read_json(meta_path, "run config")
    if not isinstance(meta, dict) or not {"algo", "mode", "timesteps"} <= set(meta):
        raise CheckpointError(f"cannot resume: run config {meta_path} is corrupt (no algo/mode/timesteps)")
    latest = read_latest_checkpoint(out)
    if os.path.exists(os.path.join(out, "evaluations.json")):  # checked before SB3 writes anything
        read_curve(os.path.join(out, "evaluations.json"))
    if timesteps is not None:
        meta["timesteps"] = int(timesteps)
    done = int(latest["timesteps"])
    if done < int(meta["timesteps"]):
        return meta, latest, None
    _check_checkpoint_files(meta["algo"], latest)  # "nothing to do" must not hide a broken checkpoint
    why = (f"--timesteps {timesteps}" if timesteps is not None else f"its target {meta['timesteps']}")
    timing = read_json(timing_path, "timing") if os.path.exists(timing_path) else None
    if not os.path.exists(os.path.join(out, "model.zip")) or not isinstance(timing, dict) \
            or int(timing.get("timesteps", -1)) < done:
        timing = _finish_from_checkpoint(out, latest, timing_path)
        if verbose:
            print(f"[train] {out}: the last process stopped after its final checkpoint ({done} timesteps) "
                  "but before the final files: model.zip, vecnormalize.pkl and timing.json written from it",
                  flush=True)
    if verbose:
        print(f"[train] {out}: nothing to do, the run already has {done} timesteps >= {why}; "
              f"pass a larger --timesteps to continue it", flush=True)
    return meta, latest, {"out": out, "status": "nothing to do", "timesteps": done, "timing": timing,
                          "final_eval": None, "meta": meta}


def _new_meta(algo, mode, scenario, timesteps, seed, config, overrides, residual, eval_freq, eval_episodes,
              checkpoint_freq, n_formations) -> dict:
    """The ``config.json`` of a new run: the config file, its overrides and the arguments."""
    cfg = load_config(algo, config, mode, overrides)
    if n_formations is not None:
        cfg["n_formations"] = n_formations
    if eval_freq is not None:
        cfg.setdefault("eval", {})["freq"] = int(eval_freq)
    if eval_episodes is not None:
        cfg.setdefault("eval", {})["episodes"] = int(eval_episodes)
    if checkpoint_freq is not None:
        cfg.setdefault("checkpoint", {})["freq"] = int(checkpoint_freq)
    norm = {"obs": True, "reward": True, "clip_obs": 10.0, "clip_reward": 10.0, "stage_count": None,
            **cfg.get("normalize", {})}
    check_algo_kwargs(algo, cfg.get("algo_kwargs", {}))
    check_count("n_formations", cfg.get("n_formations", 16), MAX_FORMATIONS)
    return {
        "algo": algo, "mode": mode, "scenario": scenario, "seed": int(seed),
        "timesteps": int(timesteps if timesteps is not None else cfg.get("timesteps", 1_000_000)),
        "env_kwargs": cfg.get("env_kwargs", {}), "n_formations": int(cfg.get("n_formations", 16)),
        "features": cfg.get("features", "body"), "desync": bool(cfg.get("desync", True)),
        "residual": bool(residual or cfg.get("residual", False)),
        "residual_scale": float(cfg.get("residual_scale", 0.5)),
        "controller_kwargs": cfg.get("controller_kwargs", {}),
        "normalize": norm, "algo_kwargs": cfg.get("algo_kwargs", {}),
        "eval": {"freq": 200_000, "episodes": 2, "seed0": 10_000, "env_kwargs": {}, **cfg.get("eval", {})},
        "checkpoint": {"freq": 200_000, "keep": 3, "replay_buffer": algo != "ppo", **cfg.get("checkpoint", {})},
        "torch_threads": int(cfg.get("torch_threads", 1)),
        "curriculum": cfg.get("curriculum", []),
        "final_learning_rate": cfg.get("final_learning_rate"),
        "command": " ".join(sys.argv), "versions": _versions(),
    }


def _prior_wall(latest: dict, timing_path: str) -> float:
    """The wall time of a resumed run so far: the checkpoint's (it survives a kill -9), else
    timing.json's (only a finished segment), else 0."""
    if "wall_s" in latest:
        return float(latest["wall_s"])
    if os.path.exists(timing_path):
        t = read_json(timing_path, "timing")
        try:
            return float(t.get("wall_total_s", 0.0))
        except (AttributeError, TypeError, ValueError) as exc:
            raise ValueError(f"timing {timing_path} is corrupt (no number 'wall_total_s'); restore it or "
                             "delete it") from exc
    return 0.0


class _StageEnvs:
    """Builds the monitored vector env of a curriculum stage; remembers the current one (its core
    env, env arguments and stage number). One set of timers over all stages."""

    def __init__(self, meta: dict, timers):
        self.meta, self.timers = meta, timers
        self.core = self.kwargs = self.stage = None

    def __call__(self, stage_kwargs, stage_no, seed_offset):
        m = dict(self.meta, env_kwargs=stage_kwargs)
        core = _make_venv(m, seed=self.meta["seed"] + seed_offset)
        core.timers = self.timers
        self.core, self.kwargs, self.stage = core, stage_kwargs, stage_no
        return VecMonitor(core)


def _normalized(venv, meta: dict):
    norm = meta["normalize"]
    return VecNormalize(venv, norm_obs=norm["obs"], norm_reward=norm["reward"], clip_obs=norm["clip_obs"],
                        clip_reward=norm["clip_reward"], gamma=meta["algo_kwargs"].get("gamma", 0.99))


def _resumed_model(Algo, venv, latest: dict, tb_dir: str):
    """The checkpoint's normalization and model (and replay buffer) on ``venv``."""
    try:
        if "vecnormalize_json" in latest["paths"]:
            stats = load_norm_stats(latest["paths"]["vecnormalize_json"], venv.observation_space.shape[0])
            venv = VecNormalize(venv, norm_obs=stats.norm_obs, norm_reward=stats.norm_reward, clip_obs=stats.clip_obs,
                                clip_reward=stats.clip_reward, gamma=stats.gamma, epsilon=stats.epsilon)
            stats.apply_to(venv)
        else:  # a checkpoint written before the JSON statistics: SB3's pickle of the run's own folder
            venv = VecNormalize.load(latest["paths"]["vecnormalize"], venv)
    except Exception as exc:  # noqa: BLE001
        bad = latest["paths"].get("vecnormalize_json", latest["paths"]["vecnormalize"])
        raise CheckpointError(f"cannot resume: {bad} is corrupt ({exc})") from exc
    venv.training = True
    try:
        model = Algo.load(latest["paths"]["model"], env=venv, device="cpu", tensorboard_log=tb_dir)
    except Exception as exc:  # noqa: BLE001
        raise CheckpointError(f"cannot resume: {latest['paths']['model']} is corrupt ({exc})") from exc
    if "replay_buffer" in latest["paths"]:
        try:
            model.load_replay_buffer(latest["paths"]["replay_buffer"])
        except Exception as exc:  # noqa: BLE001
            raise CheckpointError(f"cannot resume: {latest['paths']['replay_buffer']} is corrupt ({exc})") from exc
    if model.num_timesteps != latest["timesteps"]:
        model.num_timesteps = int(latest["timesteps"])
    return model


def _print_start(algo, mode, meta, model, core, start, stages, out) -> None:
    print(f"[train] {algo} {mode}{' residual' if meta['residual'] else ''}: {core.B} formations x "
          f"{core.N} robots = {core.num_envs} slots, obs {core.observation_space.shape}, "
          f"{max(0, meta['timesteps'] - start)} timesteps from {start} -> {out}", flush=True)
    reach, chunk = _rounded_total(algo, model, core.num_envs, start, stages)
    if reach != meta["timesteps"]:
        unit = "rollouts" if algo == "ppo" else "env steps"
        print(f"[train] note: --timesteps {meta['timesteps']} rounds up to {reach}: SB3 trains whole {unit} "
              f"of {chunk} timesteps ({core.num_envs} slots{' x n_steps ' + str(model.n_steps) if algo == 'ppo' else ''})",
              flush=True)
    eta = max(0, reach - start) / PPO_TIMESTEPS_PER_S
    slower = "" if algo == "ppo" else " (SAC/TD3 take several times longer)"
    print(f"[train] expected duration: about {duration_text(eta)} at PPO's ~{PPO_TIMESTEPS_PER_S:.0f} "
          f"timesteps/s measured on 2 cores{slower}, plus evaluations", flush=True)


def _learn_stages(model, meta, stages, stage_lr, envs: _StageEnvs, cb_list, verbose) -> None:
    """Train through the curriculum stages not yet done; a new stage gets a new env with the
    normalization statistics carried over."""
    norm = meta["normalize"]
    for k, (until, stage_kwargs) in enumerate(stages):
        if model.num_timesteps >= until:
            continue
        if stage_kwargs != envs.kwargs:  # next curriculum stage: new env, same normalization statistics
            old = model.get_vec_normalize_env()
            venv = _normalized(envs(stage_kwargs, k, 104729 * (k + 1)), meta)
            venv.obs_rms, venv.ret_rms = copy.deepcopy(old.obs_rms), copy.deepcopy(old.ret_rms)
            cap = norm.get("stage_count")
            if cap:  # let the statistics follow the new stage's distribution within a few rollouts
                venv.obs_rms.count = min(venv.obs_rms.count, float(cap))
                venv.ret_rms.count = min(venv.ret_rms.count, float(cap))
            model.set_env(venv)
        if stage_lr[k] is not None and stage_lr[k] != model.learning_rate:
            model.learning_rate = stage_lr[k]
            model.lr_schedule = get_schedule_fn(stage_lr[k])
        if verbose and len(stages) > 1:
            print(f"[train] stage {k + 1}/{len(stages)} until {until} timesteps: env_kwargs {stage_kwargs}, "
                  f"learning rate {model.learning_rate}", flush=True)
        model.learn(total_timesteps=until - model.num_timesteps, callback=cb_list, reset_num_timesteps=False,
                    tb_log_name="run", progress_bar=False)


def _timing(model, start, learn_s, wall_total, env_s, timers, threads) -> dict:
    eval_s = timers.total.get("evaluation", 0.0)
    ckpt_s = timers.total.get("checkpoint", 0.0)
    return {
        "timesteps": int(model.num_timesteps), "timesteps_this_run": int(model.num_timesteps - start),
        "wall_total_s": wall_total, "wall_learn_s": learn_s, "env_s": env_s,
        "evaluation_s": eval_s, "checkpoint_s": ckpt_s,
        "env_share": env_s / learn_s if learn_s > 0 else None,
        "env_share_excluding_eval": env_s / max(learn_s - eval_s - ckpt_s, 1e-9),
        "timesteps_per_s": (model.num_timesteps - start) / max(learn_s - eval_s - ckpt_s, 1e-9),
        "torch_threads": threads, "cpu_count": os.cpu_count(), "timers": timers.as_dict(),
    }


def _train(algo, mode, scenario, timesteps, seed, out, config, overrides, residual, resume, eval_freq,
           eval_episodes, checkpoint_freq, n_formations, progress, verbose) -> dict:
    import torch as th

    wall0 = time.perf_counter()
    meta_path = os.path.join(out, "config.json")
    timing_path = os.path.join(out, "timing.json")
    latest = None
    if resume:
        meta, latest, result = _resume_meta(out, timesteps, verbose, meta_path, timing_path)
        if result is not None:
            return result
        algo, mode = meta["algo"], meta["mode"]
    else:
        meta = _new_meta(algo, mode, scenario, timesteps, seed, config, overrides, residual, eval_freq,
                         eval_episodes, checkpoint_freq, n_formations)
    th.set_num_threads(max(1, int(meta.get("torch_threads", 1))))
    prior_wall = _prior_wall(latest, timing_path) if resume else 0.0

    stages = curriculum_stages(meta)
    stage_lr = stage_learning_rates(meta, stages)
    if verbose and meta.get("curriculum") and int(meta["curriculum"][-1]["until"]) >= meta["timesteps"]:
        print(f"[train] note: {meta['timesteps']} timesteps end inside the curriculum (last stage until "
              f"{meta['curriculum'][-1]['until']}): the run's own env is never trained on", flush=True)
    tb_dir = os.path.join(out, "tb")
    Algo = ALGOS[algo]
    timers = Timers()
    envs = _StageEnvs(meta, timers)
    steps0 = latest["timesteps"] if resume else 0
    k0 = next((k for k, (until, _) in enumerate(stages) if until > steps0), len(stages) - 1)
    venv = envs(stages[k0][1], k0, 0 if not resume else 7919 * (steps0 + 1))
    if resume:
        model = _resumed_model(Algo, venv, latest, tb_dir)
    else:
        venv = _normalized(venv, meta)
        venv.seed(meta["seed"])
        n_steps = int(meta["algo_kwargs"].get("n_steps", 2048)) if algo == "ppo" else 0
        if n_steps * venv.num_envs > MAX_ROLLOUT_TRANSITIONS:  # PPO allocates its rollout buffer at once
            raise ValueError(f"algo_kwargs.n_steps={n_steps} x {venv.num_envs} slots (n_formations="
                             f"{meta['n_formations']}) is over {MAX_ROLLOUT_TRANSITIONS} transitions per rollout")
        try:
            model = Algo("MlpPolicy", venv, seed=meta["seed"], device="cpu", tensorboard_log=tb_dir,
                         verbose=0, **_algo_kwargs(algo, meta, venv))
        except AssertionError as exc:  # SB3 checks some settings with assert: name them in one line
            raise ValueError(f"algo_kwargs {meta['algo_kwargs']}: rejected by SB3's {Algo.__name__} "
                             f"({' '.join(str(exc).split()) or 'assertion failed'})") from exc
        # written once env and model are built: a bad scenario or hyper-parameter leaves no
        # half-made run that the next `train` would refuse as "already holds a run"
        atomic_json(meta_path, meta)

    ev, ck = meta["eval"], meta["checkpoint"]
    seeds = [ev["seed0"] + k for k in range(int(ev["episodes"]))]
    cb_eval = Evaluate(out, meta, ev["freq"], seeds, {**meta["env_kwargs"], **ev.get("env_kwargs", {})},
                       timers=timers, start_wall=prior_wall)
    cb_eval.verbose = verbose
    cb_ck = Checkpoint(out, ck["freq"], ck["keep"], replay_buffer=ck.get("replay_buffer", False), timers=timers,
                       wall=lambda: prior_wall + time.perf_counter() - wall0)
    callbacks = [cb_eval, cb_ck, EnvStats(lambda: envs.core)]
    start = model.num_timesteps
    if progress:
        callbacks.insert(0, ProgressBar(meta["timesteps"], start))
    if verbose:
        _print_start(algo, mode, meta, model, envs.core, start, stages, out)
    t_learn = time.perf_counter()
    _learn_stages(model, meta, stages, stage_lr, envs, CallbackList(callbacks), verbose)
    learn_s = time.perf_counter() - t_learn
    cb_ck.save()
    save_model(model, os.path.join(out, "model.zip"))
    save_vecnormalize(model.get_vec_normalize_env(), os.path.join(out, "vecnormalize.pkl"))

    env_s = envs.core.env_seconds  # shared timers: every stage's env time
    timing = _timing(model, start, learn_s, prior_wall + time.perf_counter() - wall0, env_s, timers,
                     th.get_num_threads())
    atomic_json(timing_path, timing)
    final = cb_eval.rows[-1] if cb_eval.rows else None
    if verbose:
        print(f"[train] done: {timing['timesteps']} timesteps, learn {learn_s:.1f} s "
              f"(eval {timing['evaluation_s']:.1f} s); "
              f"time inside the env: {env_s:.1f} s = {100 * timing['env_share_excluding_eval']:.1f} % of "
              f"training (excluding evaluation), {timing['timesteps_per_s']:.0f} timesteps/s", flush=True)
    model.get_env().close()
    if verbose:
        print(f"[train] wrote {os.path.join(out, 'model.zip')}, vecnormalize.pkl, evaluations.csv/json, timing.json "
              f"and checkpoints/ in {os.path.abspath(out)}", flush=True)
    return {"out": out, "status": "trained", "timing": timing, "final_eval": final, "meta": meta}


def build_parser():
    p = make_parser("train", __doc__.split("\n\n")[0])
    p.add_argument("--algo", choices=ALGO_NAMES, default="ppo", help="SB3 algorithm")
    p.add_argument("--mode", choices=("shared", "central"), default="shared",
                   help="shared: one policy for every robot (parameter sharing); central: fftenv/PathFormation-v0")
    p.add_argument("--scenario", default="paper", help="fftenv scenario name or file")
    p.add_argument("--timesteps", type=int, default=None,
                   help="total SB3 timesteps, rounded up to whole rollouts (default: the config's)")
    p.add_argument("--seed", type=int, default=0, help="seed of the env, the policy and SB3")
    p.add_argument("--out", required=True, help="output folder (one run per folder)")
    p.add_argument("--config", default=None, help="YAML/JSON config (default: baselines/configs/<algo>.yaml)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override a config entry, e.g. algo_kwargs.learning_rate=1e-4 (repeatable; default: none)")
    p.add_argument("--residual", action="store_true", help="learn a correction added to PaperController's torques")
    p.add_argument("--resume", action="store_true", help="continue the run in --out from its last checkpoint "
                   "(loads SB3's pickled model.zip and replay buffer: only folders you trained yourself)")
    p.add_argument("--overwrite", action="store_true", help="delete the run held in --out and start afresh")
    p.add_argument("--n-formations", type=int, default=None, help="formations stepped side by side (default: the config's)")
    p.add_argument("--eval-freq", type=int, default=None,
                   help="evaluate every K timesteps, 0: only at the end (default: the config's)")
    p.add_argument("--eval-episodes", type=int, default=None, help="episodes per evaluation (default: the config's)")
    p.add_argument("--checkpoint-freq", type=int, default=None,
                   help="checkpoint every K timesteps, 0: only at the end (default: the config's)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    return p


def main(argv=None) -> int:
    p = build_parser()
    a = p.parse_args(argv)

    def body():
        for name, v, lo in (("--timesteps", a.timesteps, 1), ("--n-formations", a.n_formations, 1),
                            ("--eval-freq", a.eval_freq, 0), ("--eval-episodes", a.eval_episodes, 0),
                            ("--checkpoint-freq", a.checkpoint_freq, 0)):
            if v is not None and v < lo:
                raise CLIError(f"{name} must be >= {lo}, got {v}")
        train(algo=a.algo, mode=a.mode, scenario=a.scenario, timesteps=a.timesteps, seed=a.seed, out=a.out,
              config=a.config, overrides=a.overrides, residual=a.residual, resume=a.resume, overwrite=a.overwrite,
              eval_freq=a.eval_freq, eval_episodes=a.eval_episodes, checkpoint_freq=a.checkpoint_freq,
              n_formations=a.n_formations, progress=not a.no_progress)

    return run_main(p.prog, body, argv)


if __name__ == "__main__":
    sys.exit(main())
