"""Train one shared PPO policy over the robots with Ray RLlib, on a local or an existing Ray cluster.

Usage::

    python -m baselines.train_rllib --scenario paper --num-env-runners 2 --iterations 50 --out runs/rllib
    python -m baselines.train_rllib --address ray://head:10001 --num-env-runners 64 --iterations 500 --out runs/rllib

The env is ``fftenv.parallel_env(...)`` unchanged, wrapped by RLlib's own PettingZoo adapter
(``ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv``); every robot maps to the one
policy ``"shared"`` (parameter sharing), observations pass through RLlib's ``MeanStdFilter``.
Without ``--address`` a local Ray cluster is started; with it, the run joins that cluster
(``ray.init(address=...)``), so the same command scales from a laptop to many machines by
raising ``--num-env-runners``.

Needs the ``rllib`` extra (``ray[rllib]`` with the CPU torch). ``ray[rllib]`` 2.61 pins
``gymnasium==1.2.2``; install it into its own venv so the main one keeps its gymnasium (see
docs/rl.md). Writes ``OUT/progress.json`` (per iteration: env steps, mean episode return,
wall time) and ``OUT/checkpoint/`` (``Algorithm.save_to_path``).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

__all__ = ["build_config", "train", "main", "ENV_NAME"]

ENV_NAME = "fftenv_parallel"


def _env_creator(env_config: dict):
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

    import fftenv

    cfg = dict(env_config)
    return ParallelPettingZooEnv(fftenv.parallel_env(**cfg))


def build_config(scenario="paper", env_kwargs=None, num_env_runners: int = 2, num_envs_per_env_runner: int = 1,
                 train_batch_size: int = 8000, minibatch_size: int = 1000, num_epochs: int = 5, lr: float = 3e-4,
                 gamma: float = 0.99, hidden=(128, 128), seed: int | None = 0, normalize_obs: bool = True):
    """The ``PPOConfig``: one policy ``"shared"`` for every robot of ``fftenv.parallel_env``."""
    from ray.rllib.algorithms.ppo import PPOConfig
    from ray.rllib.core.rl_module.default_model_config import DefaultModelConfig
    from ray.rllib.core.rl_module.multi_rl_module import MultiRLModuleSpec
    from ray.rllib.core.rl_module.rl_module import RLModuleSpec
    from ray.tune.registry import register_env

    register_env(ENV_NAME, _env_creator)
    env_config = {"scenario": scenario, **(env_kwargs or {})}
    connector = None
    if normalize_obs:
        from ray.rllib.connectors.env_to_module.mean_std_filter import MeanStdFilter

        def connector(env, spaces=None, device=None):
            return MeanStdFilter(multi_agent=True)

    config = (
        PPOConfig()
        .environment(ENV_NAME, env_config=env_config)
        .env_runners(num_env_runners=num_env_runners, num_envs_per_env_runner=num_envs_per_env_runner,
                     env_to_module_connector=connector)
        .multi_agent(policies={"shared"}, policy_mapping_fn=lambda agent_id, *args, **kwargs: "shared")
        .training(train_batch_size_per_learner=train_batch_size, minibatch_size=minibatch_size,
                  num_epochs=num_epochs, lr=lr, gamma=gamma, lambda_=0.95, clip_param=0.2, vf_loss_coeff=0.5)
        .rl_module(rl_module_spec=MultiRLModuleSpec(rl_module_specs={
            "shared": RLModuleSpec(model_config=DefaultModelConfig(fcnet_hiddens=list(hidden), fcnet_activation="tanh"))}))
        .debugging(seed=seed)
    )
    return config


def train(scenario="paper", env_kwargs=None, num_env_runners: int = 2, iterations: int = 10, address: str | None = None,
          out: str = "runs/rllib", verbose: bool = True, **kwargs) -> dict:
    """Build the algorithm, run ``iterations`` training iterations, save; returns the progress."""
    import ray

    from ray.rllib.utils.metrics import ENV_RUNNER_RESULTS, EPISODE_RETURN_MEAN, NUM_ENV_STEPS_SAMPLED_LIFETIME

    os.makedirs(out, exist_ok=True)
    started_here = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address)
        else:
            # a local cluster: let every env runner have a (logical) CPU even on a small machine
            ray.init(num_cpus=max(os.cpu_count() or 1, num_env_runners + 1), include_dashboard=False)
        started_here = True
    try:
        config = build_config(scenario, env_kwargs, num_env_runners=num_env_runners, **kwargs)
        algo = config.build_algo() if hasattr(config, "build_algo") else config.build()
        rows, t0 = [], time.perf_counter()
        for it in range(int(iterations)):
            res = algo.train()
            er = res.get(ENV_RUNNER_RESULTS, {})
            row = {"iteration": it + 1,
                   "env_steps": int(res.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, er.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, 0))),
                   "episode_return_mean": er.get(EPISODE_RETURN_MEAN), "wall_s": time.perf_counter() - t0}
            rows.append(row)
            if verbose:
                print(f"[rllib] iter {row['iteration']:>4d}: {row['env_steps']} env steps, episode return "
                      f"(sum over robots) {row['episode_return_mean']}, {row['wall_s']:.0f} s", flush=True)
            with open(os.path.join(out, "progress.json"), "w", encoding="utf-8") as fh:
                json.dump(rows, fh, indent=2, default=str)
        ckpt = algo.save_to_path(os.path.abspath(os.path.join(out, "checkpoint")))
        algo.stop()
        summary = {"iterations": rows, "checkpoint": str(ckpt), "num_env_runners": num_env_runners,
                   "address": address, "scenario": scenario, "env_kwargs": env_kwargs or {}}
        with open(os.path.join(out, "summary.json"), "w", encoding="utf-8") as fh:
            json.dump(summary, fh, indent=2, default=str)
        return summary
    finally:
        if started_here:
            ray.shutdown()


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="python -m baselines.train_rllib", description=__doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="paper")
    p.add_argument("--env-kwargs", default="{}", help='JSON of fftenv.parallel_env arguments, e.g. \'{"max_cycles": 500}\'')
    p.add_argument("--num-env-runners", type=int, default=2)
    p.add_argument("--num-envs-per-env-runner", type=int, default=1)
    p.add_argument("--iterations", type=int, default=10)
    p.add_argument("--train-batch-size", type=int, default=8000, help="env steps per iteration (each holds N robot transitions)")
    p.add_argument("--minibatch-size", type=int, default=1000)
    p.add_argument("--num-epochs", type=int, default=5)
    p.add_argument("--lr", type=float, default=3e-4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--address", default=None, help="join an existing Ray cluster (default: start a local one)")
    p.add_argument("--out", default="runs/rllib")
    a = p.parse_args(argv)
    try:
        import ray  # noqa: F401
    except ImportError:
        print("error: Ray RLlib is not installed: pip install 'fftenv[rllib]' (see docs/rl.md)", file=sys.stderr)
        return 2
    train(scenario=a.scenario, env_kwargs=json.loads(a.env_kwargs), num_env_runners=a.num_env_runners,
          iterations=a.iterations, address=a.address, out=a.out, num_envs_per_env_runner=a.num_envs_per_env_runner,
          train_batch_size=a.train_batch_size, minibatch_size=a.minibatch_size, num_epochs=a.num_epochs, lr=a.lr,
          seed=a.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
