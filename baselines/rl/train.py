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
                             evaluate_policy) on the parallel env every ``eval.freq`` timesteps;
                             ``wall_s`` is the run's wall time (over stages and resumes)
    DIR/timing.json          wall time (over every resume) and the share spent inside the env
    DIR/.lock                the pid of the process training there (empty when none)

The modules: :mod:`~baselines.rl.config` (the typed :class:`~baselines.rl.config.TrainConfig`,
whose defaults are the only defaults), :mod:`~baselines.rl.run_folder` (claim, lock, resume,
checkpoints), :mod:`~baselines.rl.callbacks` and :mod:`~baselines.rl.trainer` (the run's
lifecycle); this one is the CLI and :func:`train`.

Trust: ``--resume`` loads the run's own SB3 ``model.zip`` (and replay buffer), whose cloudpickle
entries run code when loaded; resume only folders you trained yourself. Loading a model folder to
score it (``SB3Policy``, ``compare``, ``sweep``, ``seeds``) runs no code from it.
"""

from __future__ import annotations

import os
import sys

try:
    import stable_baselines3  # noqa: F401
except ImportError as exc:  # the train extra
    raise ImportError("baselines.rl.train needs stable-baselines3: pip install -e '.[train]'") from exc

from baselines.cli import CLIError, RunLock, check_writable_dir, command_line, make_parser, run_main
from baselines.rl.algos import ALGO_NAMES, ALGOS
from baselines.rl.config import RunSpec, load_config
from baselines.rl.run_folder import RUN_FILES, CheckpointError, RunFolder, RunFolderError, check_checkpoint_files, \
    read_latest_checkpoint
from baselines.rl.trainer import Trainer, versions

__all__ = ["ALGOS", "load_config", "train", "main", "CheckpointError", "RunFolderError", "read_latest_checkpoint",
           "RUN_FILES"]


def train(*, algo: str = "ppo", mode: str = "shared", scenario: str = "paper", timesteps: int | None = None,
          seed: int = 0, out: str = "runs/ppo", config: str | None = None, overrides=(), residual: bool = False,
          resume: bool = False, eval_freq: int | None = None, eval_episodes: int | None = None,
          checkpoint_freq: int | None = None, n_formations: int | None = None, progress: bool = True,
          verbose: int = 1, overwrite: bool = False) -> dict:
    """Train and return the run's summary (timing, final evaluation). See the module docstring.

    ``out`` must not hold another run (:class:`RunFolderError`) unless ``resume`` (continue it;
    ``algo``, ``mode``, ``scenario``, ``seed`` and the config are the run's own then) or ``overwrite``
    (delete its files first); ``out/.lock`` keeps other processes out meanwhile
    (:class:`baselines.cli.RunLockedError`). A resume that has nothing left to train returns
    ``{"status": "nothing to do", ...}`` without touching the folder. ``timesteps``,
    ``n_formations``, ``eval_freq``, ``eval_episodes`` and ``checkpoint_freq`` (None: the config's)
    override the config after ``overrides``."""
    check_writable_dir(out)
    folder = RunFolder(out)
    lock = RunLock(out).acquire()
    try:
        if lock.stale and verbose:
            print(f"[train] {out}: took over the lock left by process {lock.stale}, which is gone "
                  "(killed or crashed)", flush=True)
        folder.claim(resume, overwrite, verbose)
        if resume:
            spec, latest, result = _resumed_spec(folder, timesteps, verbose)
            if result is not None:
                return result
            prior_wall = folder.prior_wall(latest)
        else:
            settings = {"timesteps": timesteps, "n_formations": n_formations,
                        "eval": {"freq": eval_freq, "episodes": eval_episodes}, "checkpoint": {"freq": checkpoint_freq},
                        "residual": True if residual else None}
            cfg = load_config(algo, config, mode, overrides, settings=_given(settings))
            spec = RunSpec(algo=algo, mode=mode, scenario=scenario, seed=seed, config=cfg, command=" ".join(sys.argv),
                           versions=versions())
            latest, prior_wall = None, 0.0
        trainer = Trainer(spec, folder, latest=latest, prior_wall=prior_wall, progress=progress, verbose=verbose)
        return trainer.run()
    finally:
        lock.release()


def _given(settings: dict) -> dict:
    """``settings`` without its None entries (not given: the config's)."""
    out = {}
    for k, v in settings.items():
        v = _given(v) if isinstance(v, dict) else v
        if v is not None and v != {}:
            out[k] = v
    return out


def _resumed_spec(folder: RunFolder, timesteps, verbose):
    """``(spec, latest, result)`` of the run to resume; ``result`` is the return value of
    :func:`train` when there is nothing left to do (else None)."""
    meta = folder.read_meta()
    try:
        spec = RunSpec.from_meta(meta)
    except (TypeError, ValueError) as exc:
        raise CheckpointError(f"cannot resume: run config {folder.config_path} is corrupt ({exc})") from exc
    latest = folder.latest()
    if timesteps is not None:
        spec.config.timesteps = int(timesteps)
    done = int(latest["timesteps"])
    if done < spec.config.timesteps:
        return spec, latest, None
    check_checkpoint_files(spec.algo, latest)  # "nothing to do" must not hide a broken checkpoint
    why = f"--timesteps {timesteps}" if timesteps is not None else f"its target {spec.config.timesteps}"
    timing = folder.read_timing()
    if not folder.is_finished(done, timing):
        timing = folder.finish_from_checkpoint(latest)
        if verbose:
            print(f"[train] {folder.out}: the last process stopped after its final checkpoint ({done} timesteps) "
                  "but before the final files: model.zip, vecnormalize.pkl and timing.json written from it",
                  flush=True)
    if verbose:
        print(f"[train] {folder.out}: nothing to do, the run already has {done} timesteps >= {why}; "
              f"pass a larger --timesteps to continue it", flush=True)
    return spec, latest, {"out": folder.out, "status": "nothing to do", "timesteps": done, "timing": timing,
                          "final_eval": None, "meta": spec.to_meta()}


def build_parser():
    p = make_parser("train", __doc__.split("\n\n")[0])
    p.add_argument("--algo", choices=ALGO_NAMES, default="ppo", help="SB3 algorithm")
    p.add_argument("--mode", choices=("shared", "central"), default="shared",
                   help="shared: one policy for every robot (parameter sharing); central: fftenv/PathFormation-v1")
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

    def kept():
        ck = os.path.join(a.out, "checkpoints", "latest.json")
        if os.path.exists(ck):
            return (f"the last checkpoint in {os.path.dirname(ck)} is kept; continue: "
                    f"{command_line(p.prog, ['--resume', '--out', a.out])}")
        if os.path.exists(os.path.join(a.out, "config.json")):  # the folder now holds a run that never trained
            return (f"no checkpoint was written yet; start afresh: "
                    f"{command_line(p.prog, argv, drop=('--resume',), add=('--overwrite',))}")
        return f"no checkpoint was written yet; rerun: {command_line(p.prog, argv)}"

    return run_main(p.prog, body, argv, kept=kept)


if __name__ == "__main__":
    sys.exit(main())
