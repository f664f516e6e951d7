"""SB3 callbacks of a training run: a progress bar, periodic checkpoints, the learning curve
(the shared evaluator) and the env's cost terms and time share in TensorBoard.

One instance of each serves every curriculum stage (each stage is one ``model.learn`` call);
``wall`` clocks are the run's (:class:`RunClock`), so times keep growing over stages and resumes.
"""

from __future__ import annotations

import copy
import csv
import io
import os
import sys
import time

from stable_baselines3.common.callbacks import BaseCallback

from baselines.eval.metrics import evaluate_policy
from baselines.rl.policies import SB3Policy
from baselines.rl.run_folder import read_curve, write_checkpoint
from baselines.safeio import atomic_write, atomic_write_json

__all__ = ["ProgressBar", "Checkpoint", "Evaluate", "EnvStats", "RunClock", "EVAL_KEYS", "say"]

#: the evaluator's summary entries logged per evaluation (mean and 95 % interval)
EVAL_KEYS = ("return", "return_per_agent", "formation_iae", "final_formation_error", "path_speed_error",
             "control_effort", "failure")


def say(text: str) -> None:
    """A line on stdout that does not break the progress bar (tqdm clears and redraws it)."""
    from tqdm.auto import tqdm

    tqdm.write(text, file=sys.stdout)
    sys.stdout.flush()


class RunClock:
    """The wall time of a run: ``prior`` seconds of earlier processes (a resume) plus this one's."""

    def __init__(self, prior: float = 0.0):
        self.prior = float(prior)
        self.t0 = time.perf_counter()

    def __call__(self) -> float:
        return self.prior + time.perf_counter() - self.t0


class ProgressBar(BaseCallback):
    """A tqdm bar over timesteps (SB3's own bar needs ``rich``)."""

    def __init__(self, total: int, initial: int = 0):
        super().__init__()
        self.total, self.initial = int(total), int(initial)
        self.bar = None

    def _on_training_start(self):
        from tqdm.auto import tqdm

        if self.bar is None:  # the first stage (a later one continues the bar)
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

    def close(self):
        """End the bar's line (before an interrupt's note)."""
        if self.bar is not None:
            self.bar.close()


class Checkpoint(BaseCallback):
    """Every ``freq`` timesteps (0: never; the final one is written by the trainer):
    :func:`baselines.rl.run_folder.write_checkpoint` into ``ck_dir``, with the run's wall time."""

    def __init__(self, ck_dir: str, freq: int, *, keep: int = 3, replay_buffer: bool = False, timers=None,
                 wall=None):
        super().__init__()
        self.dir = ck_dir
        self.freq, self.keep, self.replay = int(freq), int(keep), bool(replay_buffer)
        self.timers = timers
        self.wall = wall  # () -> wall seconds of the run so far (every process): kept with the checkpoint
        self._next = None

    def _on_training_start(self):
        os.makedirs(self.dir, exist_ok=True)
        self._next = (self.num_timesteps // self.freq + 1) * self.freq if self.freq > 0 else None

    def _on_step(self):
        if self.freq > 0 and self.num_timesteps >= self._next:
            self.save()
            self._next = (self.num_timesteps // self.freq + 1) * self.freq
        return True

    def save(self):
        t0 = time.perf_counter()
        write_checkpoint(self.model, self.dir, keep=self.keep, replay_buffer=self.replay,
                         wall_s=None if self.wall is None else self.wall())
        if self.timers is not None:
            self.timers.add("checkpoint", time.perf_counter() - t0)


class Evaluate(BaseCallback):
    """Every ``freq`` timesteps (and at the start and end): the shared evaluator
    (:func:`baselines.eval.metrics.evaluate_policy`) on the parallel env with the current policy
    and normalization; appends a row to ``evaluations.csv`` and ``evaluations.json``. A row's
    ``wall_s`` is the run's wall time (``wall``), monotone over curriculum stages and resumes."""

    def __init__(self, run_dir: str, freq: int, seeds, env_kwargs: dict, *, wall, timers=None):
        super().__init__()
        self.run_dir, self.freq, self.seeds = run_dir, int(freq), list(seeds)
        self.env_kwargs = env_kwargs  # the parallel env's, scenario included
        self.wall = wall
        self.timers = timers
        self.json_path = os.path.join(run_dir, "evaluations.json")
        self.csv_path = os.path.join(run_dir, "evaluations.csv")
        self.rows = []
        self._next = None

    def _on_training_start(self):
        if os.path.exists(self.json_path):
            self.rows = [r for r in read_curve(self.json_path) if r["timesteps"] <= self.num_timesteps]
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

        def factory(env):
            return SB3Policy(self.run_dir, env=env, model=self.model, vecnorm=vn)

        s = evaluate_policy(self.env_kwargs, factory, seeds=self.seeds)["summary"]
        row = {"timesteps": int(self.num_timesteps), "wall_s": float(self.wall())}
        for k in EVAL_KEYS:
            row[k] = s[k]["mean"]
            row[f"{k}_ci95"] = s[k]["ci95"]
            self.logger.record(f"eval/{k}", s[k]["mean"])
        self.rows.append(row)
        atomic_write_json(self.json_path, self.rows)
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
            say(f"[eval] {row['timesteps']:>9d} steps: return {row['return_per_agent']:.3f}/robot, "
                f"final ||e_p|| {row['final_formation_error']:.3f} m, path-speed err "
                f"{row['path_speed_error']:.4f}, failure {row['failure']:.2f}")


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
