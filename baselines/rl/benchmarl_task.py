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

``python -m baselines.benchmarl_task --algo mappo --frames 60000 --out runs/benchmarl`` runs one;
``--batched`` collects through :class:`FFTEnvBatched` (all envs in one simulator), ``--task-yaml
baselines/configs/benchmarl_nominal_v1.yaml`` trains on the benchmark's nominal-v1 training env and
``--export DIR`` writes the policy for the benchmark's ``benchmarl:DIR`` spec (docs/benchmark.md).
"""

from __future__ import annotations

import argparse
import copy
from pathlib import Path

import numpy as np
import torch
from benchmarl.environments.common import Task
from benchmarl.environments.pettingzoo.common import PettingZooClass
from benchmarl.utils import _read_yaml_config
from gymnasium.utils import seeding
from tensordict import TensorDict
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase
from torchrl.envs.libs.pettingzoo import PettingZooWrapper

import fftenv
from fftenv.infos import global_state, state_bounds
from fftenv.simulator import FormationSim
from baselines.cli import run_main

__all__ = ["FFTEnvClass", "FFTEnvTask", "FFTEnvBatched", "DEFAULT_YAML", "NOMINAL_V1_YAML", "main"]

DEFAULT_YAML = Path(__file__).resolve().parents[1] / "configs" / "benchmarl_path_formation.yaml"
#: the benchmark's nominal-v1 training env (tests/bench/test_adapters.py keeps it equal to the task file)
NOMINAL_V1_YAML = Path(__file__).resolve().parents[1] / "configs" / "benchmarl_nominal_v1.yaml"


class FFTEnvBatched(EnvBase):
    """``num_envs`` formations of one :class:`~fftenv.simulator.FormationSim` as one TorchRL env
    (batch ``[num_envs]``, group ``robot``): the specs and keys of ``PettingZooWrapper(parallel_env(...),
    return_state=True)`` without the infos, stepped in one array call. TorchRL's wrapper converts each
    formation's per-robot dicts at about 5 ms a step, 50 times the simulator's own cost; this view
    steps B formations for about the price of one.

    Formation k's first episode starts as ``parallel_env(**config).reset(seed=seed + k)``; later
    episodes (partial resets through ``"_reset"``) draw from formation 0's generator, as the vector
    env's autoreset does. Observations and rewards are the parallel env's (float32)."""

    def __init__(self, config: dict, num_envs: int, seed: int | None = 0, device="cpu"):
        super().__init__(device=device, batch_size=torch.Size([num_envs]))
        self.env_kwargs = dict(config)
        proto = fftenv.parallel_env(**self.env_kwargs)
        self.cfg = proto.config
        self.num_envs, self.n = int(num_envs), self.cfg.n_robots
        self.group_map = {"robot": list(proto.possible_agents)}
        self.sim = FormationSim(self.cfg, batch_size=self.num_envs)
        obs_space = proto.observation_space(proto.possible_agents[0])
        B, N = self.num_envs, self.n
        lo, hi = state_bounds(N)
        self.observation_spec = Composite(
            robot=Composite(observation=Unbounded((B, N) + obs_space.shape, dtype=torch.float32), shape=(B, N)),
            state=Bounded(torch.as_tensor(np.broadcast_to(lo, (B,) + lo.shape).copy()),
                          torch.as_tensor(np.broadcast_to(hi, (B,) + hi.shape).copy()), (B,) + lo.shape,
                          dtype=torch.float32),
            shape=(B,))
        self.action_spec = Composite(
            robot=Composite(action=Bounded(-1.0, 1.0, (B, N, 2), dtype=torch.float32), shape=(B, N)), shape=(B,))
        self.reward_spec = Composite(
            robot=Composite(reward=Unbounded((B, N, 1), dtype=torch.float32), shape=(B, N)), shape=(B,))
        flag = lambda *s: Categorical(2, s + (1,), dtype=torch.bool)  # noqa: E731
        self.done_spec = Composite(
            done=flag(B), terminated=flag(B), truncated=flag(B),
            robot=Composite(done=flag(B, N), terminated=flag(B, N), truncated=flag(B, N), shape=(B, N)), shape=(B,))
        self._seed_value = seed
        self._rng = None

    def _set_seed(self, seed):
        self._seed_value = seed
        self._rng = None

    def _outputs(self):
        B, N = self.num_envs, self.n
        sim = self.sim
        _, obs, terms = sim.outputs(obs_dtype=np.float32)
        term = sim.terminated.copy()
        trunc = ~term & (sim.steps >= self.cfg.max_cycles)
        t = lambda x: torch.as_tensor(np.ascontiguousarray(x), device=self.device)  # noqa: E731
        f = lambda x: t(x.reshape(B, 1)).expand(B, 1)  # noqa: E731
        g = lambda x: t(np.broadcast_to(x.reshape(B, 1, 1), (B, N, 1)).copy())  # noqa: E731
        out = {"robot": {"observation": t(obs.astype(np.float32)), "done": g(term | trunc), "terminated": g(term),
                         "truncated": g(trunc)},
               "state": t(global_state(sim, self.cfg.max_cycles).astype(np.float32)),
               "done": f(term | trunc), "terminated": f(term), "truncated": f(trunc)}
        return out, sim.rewards(terms)

    def _reset(self, tensordict=None, **kwargs):
        mask = None if tensordict is None or "_reset" not in tensordict.keys() else \
            tensordict.get("_reset").reshape(self.num_envs).cpu().numpy()
        if self._rng is None:  # the first reset: formation k as parallel_env's reset(seed=seed + k)
            for k in range(self.num_envs):
                r = seeding.np_random(None if self._seed_value is None else int(self._seed_value) + k)[0]
                self.sim.reset(r, index=[k])
                if k == 0:
                    self._rng = r
        elif mask is None or mask.all():
            self.sim.reset(self._rng)
        elif mask.any():
            self.sim.reset(self._rng, index=mask)
        out, _ = self._outputs()
        return self._td(out)

    def _td(self, out: dict) -> TensorDict:
        robot = TensorDict(out.pop("robot"), batch_size=(self.num_envs, self.n), device=self.device)
        return TensorDict({**out, "robot": robot}, batch_size=self.batch_size, device=self.device)

    def _step(self, tensordict):
        a = tensordict.get(("robot", "action")).detach().cpu().numpy().astype(np.float64)
        self.sim.step(a)
        out, rew = self._outputs()
        out["robot"]["reward"] = torch.as_tensor(rew.astype(np.float32)[..., None], device=self.device)
        return self._td(out)


class FFTEnvClass(PettingZooClass):
    """The PettingZoo task class of BenchMARL (its specs: observation, state, info, action),
    building :func:`fftenv.parallel_env` from the task config."""

    def get_env_fun(self, num_envs, continuous_actions, seed, device):
        if not continuous_actions:
            raise ValueError("fftenv/path_formation has continuous actions only (torques or velocities)")
        config = copy.deepcopy(self.config)
        if config.pop("batched", False):  # num_envs formations in one simulator (FFTEnvBatched)
            return lambda: FFTEnvBatched(config, num_envs, seed=seed, device=device)
        return lambda: PettingZooWrapper(fftenv.parallel_env(**config), return_state=True, device=device, seed=seed)

    # a batched env's specs carry its batch dimension; BenchMARL wants the unbatched ones (as for VMAS)
    def _batched(self, env) -> bool:
        return env.batch_size != ()

    def observation_spec(self, env: EnvBase) -> Composite:
        if not self._batched(env):
            return super().observation_spec(env)
        spec = env.full_observation_spec_unbatched.clone()
        del spec["state"]
        return spec

    def info_spec(self, env: EnvBase):
        return None if self._batched(env) else super().info_spec(env)

    def state_spec(self, env: EnvBase):
        if not self._batched(env):
            return super().state_spec(env)
        return Composite({"state": env.full_observation_spec_unbatched["state"].clone()})

    def action_mask_spec(self, env: EnvBase):
        return None if self._batched(env) else super().action_mask_spec(env)

    def action_spec(self, env: EnvBase) -> Composite:
        return env.full_action_spec_unbatched if self._batched(env) else super().action_spec(env)

    def supports_continuous_actions(self) -> bool:
        return True

    def supports_discrete_actions(self) -> bool:
        return False

    def has_state(self) -> bool:
        return True

    def has_render(self, env: EnvBase) -> bool:
        return False

    def max_steps(self, env: EnvBase) -> int:
        return fftenv.make_config(**{k: v for k, v in self.config.items() if k != "batched"}).max_cycles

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
_CONFIGS = {"mappo": "MappoConfig", "ippo": "IppoConfig", "masac": "MasacConfig", "maddpg": "MaddpgConfig",
            "iddpg": "IddpgConfig", "isac": "IsacConfig"}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m baselines.benchmarl_task", description=(
        "Train a BenchMARL algorithm on fftenv (the task of baselines/configs/benchmarl_path_formation.yaml, or "
        "--task-yaml), optionally exporting the trained policy for the benchmark's benchmarl:DIR spec."))
    p.add_argument("--algo", choices=ALGORITHMS, default="mappo", help="BenchMARL algorithm (default: mappo)")
    p.add_argument("--frames", type=int, default=60_000, help="environment frames to collect (default: 60000)")
    p.add_argument("--task-yaml", default=None, help=f"task config (default: {DEFAULT_YAML.name})")
    p.add_argument("--seed", type=int, default=0, help="experiment seed (default: 0)")
    p.add_argument("--out", default="runs/benchmarl", help="BenchMARL save folder (default: runs/benchmarl)")
    p.add_argument("--batched", action="store_true",
                   help="step the collection envs as one FormationSim (FFTEnvBatched) instead of PettingZooWrapper")
    p.add_argument("--n-envs", type=int, default=None, help="envs (formations) per collection batch (BenchMARL: 10)")
    p.add_argument("--frames-per-batch", type=int, default=None, help="frames per iteration (BenchMARL: 6000)")
    p.add_argument("--minibatch-size", type=int, default=None, help="on-policy minibatch frames (BenchMARL: 400)")
    p.add_argument("--minibatch-iters", type=int, default=None, help="on-policy minibatches per batch (BenchMARL: 45)")
    p.add_argument("--lr", type=float, default=None, help="learning rate (BenchMARL: 5e-5)")
    p.add_argument("--evaluations", type=int, default=5, help="evaluations during training, 0 for none (default: 5)")
    p.add_argument("--hidden", default=None, help="actor and critic MLP widths, e.g. 64,64 (BenchMARL: 256,256)")
    p.add_argument("--export", default=None, metavar="DIR",
                   help="write the trained policy as a weights-only folder for --policy benchmarl:DIR")
    p.add_argument("--export-every", type=int, default=0, metavar="K",
                   help="also export every K iterations during training (0: at the end only)")
    a = p.parse_args(argv)
    return run_main(p.prog, lambda: _run(a), argv)


def _training_meta(a, exp, cfg, pre, batch, env_kwargs, wall, hidden) -> dict:
    frames = int(exp.total_frames)
    return {"library": "benchmarl", "algorithm": a.algo, "seed": a.seed, "frames": frames,
            "robot_transitions": frames * fftenv.make_config(**env_kwargs).n_robots, "iterations": int(exp.n_iters_performed),
            "wall_s": round(wall, 1), "env_kwargs": env_kwargs,
            "config": {"n_envs": getattr(cfg, f"{pre}_n_envs_per_worker"), "frames_per_batch": batch,
                       "minibatch_size": cfg.on_policy_minibatch_size, "minibatch_iters": cfg.on_policy_n_minibatch_iters,
                       "lr": cfg.lr, "gamma": cfg.gamma, "hidden": hidden, "batched_env": bool(a.batched),
                       "evaluations": a.evaluations}}


def _run(a) -> None:
    import time

    from benchmarl import algorithms
    from benchmarl.experiment import Experiment, ExperimentConfig
    from benchmarl.experiment.callback import Callback
    from benchmarl.models.mlp import MlpConfig

    for name in ("frames", "n_envs", "frames_per_batch", "minibatch_size", "minibatch_iters"):
        v = getattr(a, name)
        if v is not None and v < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1, got {v}")
    if a.evaluations < 0 or a.export_every < 0:
        raise ValueError(f"--evaluations and --export-every must be >= 0, got {a.evaluations}, {a.export_every}")
    hidden = None
    if a.hidden is not None:
        try:
            hidden = [int(x) for x in a.hidden.split(",")]
        except ValueError:
            hidden = []
        if not hidden or min(hidden) < 1:
            raise ValueError(f"--hidden must be comma-separated widths >= 1, e.g. 64,64, got {a.hidden!r}")
    on_policy = _CONFIGS[a.algo] in ("MappoConfig", "IppoConfig")
    cfg = ExperimentConfig.get_from_yaml()
    cfg.max_n_frames = a.frames
    cfg.loggers = ["csv"]
    cfg.render = False
    pre = "on_policy" if on_policy else "off_policy"
    if a.n_envs is not None:
        setattr(cfg, f"{pre}_n_envs_per_worker", a.n_envs)
    if a.frames_per_batch is not None:
        setattr(cfg, f"{pre}_collected_frames_per_batch", a.frames_per_batch)
    if a.minibatch_size is not None:
        cfg.on_policy_minibatch_size = a.minibatch_size
    if a.minibatch_iters is not None:
        cfg.on_policy_n_minibatch_iters = a.minibatch_iters
    if a.lr is not None:
        cfg.lr = a.lr
    batch = getattr(cfg, f"{pre}_collected_frames_per_batch")
    cfg.evaluation = a.evaluations > 0
    cfg.evaluation_interval = batch * max(1, a.frames // (max(1, a.evaluations) * batch))  # a multiple of the batch
    Path(a.out).mkdir(parents=True, exist_ok=True)
    cfg.save_folder = a.out
    cfg.checkpoint_at_end = True  # BenchMARL's own checkpoint beside the export (torch.load: this venv only)
    task = FFTEnvTask.PATH_FORMATION.get_from_yaml(a.task_yaml)
    env_kwargs = dict(task.config)
    if a.batched:
        task.config["batched"] = True
    models = [MlpConfig.get_from_yaml(), MlpConfig.get_from_yaml()]
    if hidden is not None:
        for m in models:
            m.num_cells = list(hidden)
    t0 = time.perf_counter()

    def export(exp):
        from baselines.rl.benchmarl_export import export_experiment

        export_experiment(exp, a.export,
                          training=_training_meta(a, exp, cfg, pre, batch, env_kwargs, time.perf_counter() - t0, hidden))

    class Exporter(Callback):
        def on_train_end(self, training_td, group):
            if a.export and a.export_every and self.experiment.n_iters_performed % a.export_every == a.export_every - 1:
                export(self.experiment)

        def __reduce__(self):  # BenchMARL pickles its callbacks into config.pkl: keep none of this closure
            return (Callback, ())

    exp = Experiment(task=task, algorithm_config=getattr(algorithms, _CONFIGS[a.algo]).get_from_yaml(),
                     model_config=models[0], critic_model_config=models[1], seed=a.seed, config=cfg,
                     callbacks=[Exporter()])
    exp.run()
    print(f"wrote {exp.folder_name} ({exp.total_frames} frames, {time.perf_counter() - t0:.0f} s)")
    if a.export:
        export(exp)
        print(f"exported the policy to {a.export}")


if __name__ == "__main__":
    raise SystemExit(main())
