"""Train one shared PPO policy over the robots with Ray RLlib, on a local or an existing Ray cluster.

Usage::

    python -m baselines.train_rllib --scenario paper --num-env-runners 2 --iterations 50 --out runs/rllib
    python -m baselines.train_rllib --address HEAD_IP:6379 --num-env-runners 64 --iterations 500 --out runs/rllib

The env is ``fftenv.parallel_env(...)`` unchanged, wrapped by RLlib's own PettingZoo adapter
(``ray.rllib.env.wrappers.pettingzoo_env.ParallelPettingZooEnv``); every robot maps to the one
policy ``"shared"`` (parameter sharing; RLlib's new API stack, one ``MultiRLModule`` holding one
module), observations pass through RLlib's ``MeanStdFilter`` (running statistics per robot).
Without ``--address`` a new local Ray cluster is started (on 127.0.0.1, ``--num-cpus`` logical
CPUs) and shut down at the end; with it, the run joins that cluster (``ray.init(address=...)``)
and leaves it running, so the same command scales from a laptop to many machines by raising
``--num-env-runners``. Every node of such a cluster needs ``fftenv`` installed (the env runners
import it).

Needs the ``rllib`` extra (``ray[rllib]`` with the CPU torch). ``ray[rllib]`` 2.61 pins
``gymnasium==1.2.2``; install it into its own venv so the main one keeps its gymnasium:
``make rllib-deps`` makes ``.venv-rllib``, ``make test-rllib`` runs tests/rl/test_rllib.py.
Writes ``OUT/progress.json`` (per iteration: env steps, episode returns per module and per robot,
iteration time, RLlib's (smoothed) sampling and learner timers, env steps per second), ``OUT/summary.json`` (also the
policies, the robot -> module map, cluster CPUs, package versions) and ``OUT/checkpoint/``
(``Algorithm.save_to_path``); with ``--export DIR`` also, after every iteration, the policy as a
weights-only folder for the benchmark's ``rllib:DIR`` spec (:mod:`baselines.rl.rllib_export`).
"""

from __future__ import annotations

import os
import sys
import time

import fftenv

from baselines.cli import CLIError, atomic_write_json, check_writable_dir, duration_text, json_arg, make_parser, run_cli

__all__ = ["build_config", "train", "main", "ENV_NAME"]

ENV_NAME = "fftenv_parallel"
#: env steps per second measured with 2 env runners on 2 shared cores (docs/rl.md: 127-157): the
#: rate behind the expected duration printed at the start
ENV_STEPS_PER_S = 140.0
RLLIB_HINT = ("Ray RLlib is not installed in this Python: run `make rllib-deps` (its own venv .venv-rllib, "
              "since ray pins its gymnasium) and then `.venv-rllib/bin/python -m baselines.train_rllib ...`")


def _env_creator(env_config: dict):
    from ray.rllib.env.wrappers.pettingzoo_env import ParallelPettingZooEnv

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
          out: str = "runs/rllib", verbose: bool = True, num_cpus: int | None = None, export: str | None = None,
          **kwargs) -> dict:
    """Build the algorithm, run ``iterations`` training iterations, save; returns the summary.

    Without ``address`` (and no Ray already up in this process) a local Ray cluster is started
    with ``num_cpus`` logical CPUs (default: enough for every env runner, at least the machine's
    cores) and shut down at the end; with ``address`` the run joins that cluster and leaves it up.
    ``export``: also write the policy as a weights-only folder for the benchmark's ``rllib:DIR``
    spec (:mod:`baselines.rl.rllib_export`).
    """
    if not address:
        _local_on_loopback()
    import ray

    from ray.rllib.utils.metrics import (ENV_RUNNER_RESULTS, EPISODE_RETURN_MEAN, LEARNER_RESULTS,
                                         NUM_ENV_STEPS_SAMPLED_LIFETIME)

    os.makedirs(out, exist_ok=True)
    started_here = False
    if not ray.is_initialized():
        if address:
            ray.init(address=address)
        else:
            if num_cpus is None:
                # logical CPUs: every env runner gets one even on a small machine (the learner runs in this process)
                num_cpus = max(os.cpu_count() or 1, num_env_runners)
            # address="local": always a new cluster, never one found through RAY_ADDRESS or a
            # (possibly stale) /tmp/ray/ray_current_cluster; joining one is --address auto
            ray.init(address="local", num_cpus=int(num_cpus), include_dashboard=False)
        started_here = True
    try:
        t_setup = time.perf_counter()
        config = build_config(scenario, env_kwargs, num_env_runners=num_env_runners, **kwargs)
        algo = config.build_algo() if hasattr(config, "build_algo") else config.build()
        setup_s = time.perf_counter() - t_setup
        agents = fftenv_agents(scenario, env_kwargs)
        agent_to_module = {aid: config.policy_mapping_fn(aid, None) for aid in agents}
        rows, trained_modules, t0, prev_steps = [], set(), time.perf_counter(), 0
        for it in range(int(iterations)):
            t_it = time.perf_counter()
            res = algo.train()
            iter_s = time.perf_counter() - t_it
            er = res.get(ENV_RUNNER_RESULTS, {})
            steps = int(float(res.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, er.get(NUM_ENV_STEPS_SAMPLED_LIFETIME, 0))))
            trained_modules |= {k for k in res.get(LEARNER_RESULTS, {}) if not k.startswith("__")}
            ret = er.get(EPISODE_RETURN_MEAN)
            row = {"iteration": it + 1, "env_steps": steps,
                   "episode_return_mean": None if ret is None else float(ret),
                   "module_episode_returns_mean": {k: float(v) for k, v in er.get("module_episode_returns_mean", {}).items()},
                   "agent_episode_returns_mean": {k: float(v) for k, v in er.get("agent_episode_returns_mean", {}).items()},
                   "episode_len_mean": None if er.get("episode_len_mean") is None else float(er["episode_len_mean"]),
                   "iter_s": iter_s, "env_steps_per_s": (steps - prev_steps) / iter_s if iter_s > 0 else None,
                   "sample_s": _float(res.get("timers", {}).get("env_runner_sampling_timer")),
                   "learn_s": _float(res.get("timers", {}).get("learner_update_timer")),
                   "wall_s": time.perf_counter() - t0}
            prev_steps = steps
            rows.append(row)
            if verbose:
                print(f"[rllib] iter {row['iteration']:>4d}: {steps} env steps ({row['env_steps_per_s']:.0f}/s), "
                      f"episode return (sum over robots) {row['episode_return_mean']}, {iter_s:.1f} s "
                      f"(sampling {row['sample_s'] or 0:.1f} s, learner {row['learn_s'] or 0:.1f} s; "
                      f"total {row['wall_s']:.0f} s)", flush=True)
            atomic_write_json(os.path.join(out, "progress.json"), rows, default=str)
            if export:  # every iteration (a few KB): an interrupted run keeps its last policy
                _export(algo, export, agents, rows, scenario, env_kwargs, num_env_runners, kwargs, t_setup)
        ckpt = algo.save_to_path(os.path.abspath(os.path.join(out, "checkpoint")))
        if export and verbose:
            print(f"[rllib] exported the policy to {export}", flush=True)
        algo.stop()
        summary = {"iterations": rows, "checkpoint": str(ckpt), "num_env_runners": num_env_runners,
                   "address": address, "scenario": scenario, "env_kwargs": env_kwargs or {},
                   "policies": sorted(config.policies), "trained_modules": sorted(trained_modules),
                   "agent_to_module": agent_to_module, "setup_s": setup_s,
                   "cluster_resources": {k: v for k, v in ray.cluster_resources().items() if k in ("CPU", "GPU")},
                   "versions": _versions()}
        atomic_write_json(os.path.join(out, "summary.json"), summary, default=str)
        if verbose:
            print(f"[rllib] wrote {os.path.join(out, 'progress.json')}, summary.json and the checkpoint {ckpt}", flush=True)
        return summary
    finally:
        if started_here:
            ray.shutdown()


def _export(algo, export, agents, rows, scenario, env_kwargs, num_env_runners, kwargs, t_setup) -> None:
    from baselines.rl.rllib_export import export_algorithm

    steps = rows[-1]["env_steps"] if rows else 0
    export_algorithm(algo, export, agents, meta={"training": {
        "library": "rllib", "algorithm": "ppo", "seed": kwargs.get("seed", 0), "frames": steps,
        "robot_transitions": steps * len(agents), "iterations": len(rows),
        "wall_s": round(time.perf_counter() - t_setup, 1), "env_kwargs": {"scenario": scenario, **(env_kwargs or {})},
        "config": {k: v for k, v in kwargs.items() if k != "seed"} | {"num_env_runners": num_env_runners},
        "versions": _versions()}})


def _local_on_loopback() -> None:
    """Keep a local Ray cluster on 127.0.0.1 (Ray otherwise binds its processes to the machine's
    network address); must run before ``ray`` is first imported, a no-op after that."""
    if "ray" not in sys.modules:
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")


def fftenv_agents(scenario="paper", env_kwargs=None) -> list:
    """The robot ids of ``fftenv.parallel_env(scenario, **env_kwargs)`` (``possible_agents``)."""
    env = fftenv.parallel_env(scenario=scenario, **(env_kwargs or {}))
    try:
        return list(env.possible_agents)
    finally:
        env.close()


def _float(x):
    return None if x is None else float(x)


def _versions() -> dict:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for name in ("ray", "gymnasium", "pettingzoo", "torch", "numpy"):
        try:
            out[name] = version(name)
        except PackageNotFoundError:
            out[name] = None
    return out


def build_parser():
    p = make_parser("train_rllib", __doc__.split("\n\n")[0])
    p.add_argument("--scenario", default="paper", help="fftenv scenario name or file")
    p.add_argument("--env-kwargs", default="{}", help='JSON of fftenv.parallel_env arguments, e.g. \'{"max_cycles": 500}\'')
    p.add_argument("--num-env-runners", type=int, default=2, help="RLlib env runners (one CPU each)")
    p.add_argument("--num-envs-per-env-runner", type=int, default=1, help="envs stepped by each env runner")
    p.add_argument("--iterations", type=int, default=10, help="training iterations")
    p.add_argument("--train-batch-size", type=int, default=8000, help="env steps per iteration (each holds N robot transitions)")
    p.add_argument("--minibatch-size", type=int, default=1000, help="SGD minibatch (env steps)")
    p.add_argument("--num-epochs", type=int, default=5, help="SGD epochs per iteration")
    p.add_argument("--lr", type=float, default=3e-4, help="learning rate")
    p.add_argument("--seed", type=int, default=0, help="RLlib seed")
    p.add_argument("--address", default=None,
                   help="join an existing Ray cluster: HOST:PORT (its GCS port, 6379 by default) or 'auto' "
                        "(RAY_ADDRESS, or the cluster `ray start` left on this machine); default: a new local one")
    p.add_argument("--num-cpus", type=int, default=None,
                   help="logical CPUs of the local Ray cluster (default: max(cores, env runners)); ignored with --address")
    p.add_argument("--hidden", default="128,128", help="MLP widths of the policy and value nets (default: 128,128)")
    p.add_argument("--out", default="runs/rllib", help="output folder")
    p.add_argument("--export", default=None, metavar="DIR",
                   help="also write the trained policy as a weights-only folder for the benchmark's --policy rllib:DIR")
    return p


def main(argv=None) -> int:
    return run_cli(build_parser, _main, argv)


def _main(a) -> int:
    env_kwargs = json_arg(a.env_kwargs, "--env-kwargs")
    for name in ("num_env_runners", "num_envs_per_env_runner", "iterations", "train_batch_size", "minibatch_size",
                 "num_epochs"):
        lo = 0 if name == "num_env_runners" else 1
        if getattr(a, name) < lo:
            raise CLIError(f"--{name.replace('_', '-')} must be >= {lo}, got {getattr(a, name)}")
    if not (a.lr > 0):
        raise CLIError(f"--lr must be > 0, got {a.lr}")
    try:
        hidden = tuple(int(x) for x in a.hidden.split(","))
    except ValueError:
        hidden = ()
    if not hidden or min(hidden) < 1:
        raise CLIError(f"--hidden must be comma-separated widths >= 1, e.g. 64,64, got {a.hidden!r}")
    fftenv.make_config(a.scenario, **env_kwargs)  # a bad scenario or --env-kwargs fails before Ray starts
    check_writable_dir(a.out, "--out")
    if not a.address:
        _local_on_loopback()
    try:
        import ray  # noqa: F401
    except ImportError:
        raise ImportError(RLLIB_HINT) from None
    steps = a.iterations * a.train_batch_size
    print(f"[rllib] {a.iterations} iterations x {a.train_batch_size} env steps: expected about "
          f"{duration_text(steps / ENV_STEPS_PER_S * 2 / max(1, a.num_env_runners))} (~{ENV_STEPS_PER_S:.0f} env "
          f"steps/s with 2 env runners on 2 cores, plus the cluster's start) -> {os.path.abspath(a.out)}", flush=True)
    train(scenario=a.scenario, env_kwargs=env_kwargs, num_env_runners=a.num_env_runners,
          iterations=a.iterations, address=a.address, out=a.out, num_envs_per_env_runner=a.num_envs_per_env_runner,
          train_batch_size=a.train_batch_size, minibatch_size=a.minibatch_size, num_epochs=a.num_epochs, lr=a.lr,
          seed=a.seed, num_cpus=a.num_cpus, hidden=hidden, export=a.export)
    return 0


if __name__ == "__main__":
    sys.exit(main())
