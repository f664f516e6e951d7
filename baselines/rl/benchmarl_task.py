"""fftenv as a BenchMARL task: ``FFTEnvTask.PATH_FORMATION``, continuous actions, one group
``robot`` of N agents, the global ``state()`` for centralised critics (MAPPO, MASAC, ...).

The task's config is the env's keyword arguments (``baselines/configs/benchmarl_path_formation.yaml``
by default). Needs ``benchmarl`` (own venv: ``make clients-deps``); see docs/clients.md.

>>> from benchmarl.algorithms import MappoConfig
>>> from benchmarl.experiment import Experiment, ExperimentConfig
>>> from benchmarl.models.mlp import MlpConfig
>>> from baselines.rl.benchmarl_task import FFTEnvTask
>>> task = FFTEnvTask.PATH_FORMATION.get_from_yaml()          # or .get_task(config={...})
>>> Experiment(task=task, algorithm_config=MappoConfig.get_from_yaml(), model_config=MlpConfig.get_from_yaml(),
...            critic_model_config=MlpConfig.get_from_yaml(), seed=0, config=ExperimentConfig.get_from_yaml()).run()

``python -m baselines.benchmarl_task --algo mappo --frames 60000 --out runs/benchmarl`` runs one.
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

from benchmarl.environments.common import Task
from benchmarl.environments.pettingzoo.common import PettingZooClass
from benchmarl.utils import _read_yaml_config
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

import fftenv
from baselines.cli import run_main

__all__ = ["FFTEnvClass", "FFTEnvTask", "DEFAULT_YAML", "main"]

DEFAULT_YAML = Path(__file__).resolve().parents[1] / "configs" / "benchmarl_path_formation.yaml"


class FFTEnvClass(PettingZooClass):
    """The PettingZoo task class of BenchMARL (its specs: observation, state, info, action),
    building :func:`fftenv.parallel_env` from the task config."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        if not continuous_actions:
            raise ValueError("fftenv/path_formation has continuous actions only (torques or velocities)")
        config = copy.deepcopy(self.config)
        return lambda: PettingZooWrapper(fftenv.parallel_env(**config), return_state=True, device=device, seed=seed)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return fftenv.make_config(**self.config).max_cycles

    @staticmethod
    def env_name() -> str:
        return "fftenv"


class FFTEnvTask(Task):
    """fftenv tasks for BenchMARL."""

    PATH_FORMATION = None

    @staticmethod
    def associated_class():
        return FFTEnvClass

    def get_from_yaml(self, path: str | None = None) -> FFTEnvClass:
        """The task with the config of ``path`` (default: the yaml shipped in ``baselines/configs``)."""
        return self.get_task(config=dict(_read_yaml_config(str(path or DEFAULT_YAML))))


ALGORITHMS = ("mappo", "ippo", "masac", "maddpg", "iddpg", "isac")


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m baselines.benchmarl_task", description=(
        "Train a BenchMARL algorithm on fftenv (the task of baselines/configs/benchmarl_path_formation.yaml)."))
    p.add_argument("--algo", choices=ALGORITHMS, default="mappo", help="BenchMARL algorithm (default: mappo)")
    p.add_argument("--frames", type=int, default=60_000, help="environment frames to collect (default: 60000)")
    p.add_argument("--task-yaml", default=None, help=f"task config (default: {DEFAULT_YAML.name})")
    p.add_argument("--seed", type=int, default=0, help="experiment seed (default: 0)")
    p.add_argument("--out", default="runs/benchmarl", help="BenchMARL save folder (default: runs/benchmarl)")
    a = p.parse_args(argv)
    return run_main(p.prog, lambda: _run(a), argv)


def _run(a) -> None:
    from benchmarl import algorithms
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.models.mlp import MlpConfig

    names = {"mappo": "MappoConfig", "ippo": "IppoConfig", "masac": "MasacConfig", "maddpg": "MaddpgConfig",
             "iddpg": "IddpgConfig", "isac": "IsacConfig"}
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = a.frames
    cfg.loggers = ["csv"]
    cfg.render = False
    batch = cfg.on_policy_collected_frames_per_batch if names[a.algo] in ("MappoConfig", "IppoConfig") \
        else cfg.off_policy_collected_frames_per_batch
    cfg.evaluation_interval = batch * max(1, a.frames // (5 * batch))  # BenchMARL: a multiple of the batch
    Path(a.out).mkdir(parents=True, exist_ok=True)
    cfg.save_folder = a.out
    exp = Experiment(task=FFTEnvTask.PATH_FORMATION.get_from_yaml(a.task_yaml),
                     algorithm_config=getattr(algorithms, names[a.algo]).get_from_yaml(),
                     model_config=MlpConfig.get_from_yaml(), critic_model_config=MlpConfig.get_from_yaml(),
                     seed=a.seed, config=cfg)
    exp.run()
    print(f"wrote {exp.folder_name}")


if __name__ == "__main__":
    raise SystemExit(main())
