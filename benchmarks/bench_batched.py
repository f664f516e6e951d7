"""Robot-steps per second of fftenv's batched Gymnasium ``VectorEnv`` (B formations of 4 robots,
random actions, observations/rewards/autoreset included) vs VMAS on the CPU (torch,
``simple_spread`` with 4 agents, the same B), measured in the same process.

Three fftenv lines per B: the default physics (20 RK4 substeps of 1 ms per 20 ms step), the same in
``precision="float32"`` (VMAS's own precision) and one RK4 step per env step (``physics_dt =
control_dt``; VMAS's own default is one Euler substep).
Both sides run on one thread by default (``torch.set_num_threads(1)``, numba's serial kernel):
on a shared machine, oversubscribed thread pools make multi-threaded figures meaningless.
``--threads 2`` lets torch use 2 threads and fftenv its threaded kernels (``numba.set_num_threads(2)``,
``FormationSim.PARALLEL_MIN_BATCH = 256``).

The three steppers' timing rounds alternate (best of 5 rounds each), so load changes on a shared
machine hit every side alike. Run: ``python benchmarks/bench_batched.py``. Target: at least VMAS's throughput at every B,
1.5x at B = 4096.
"""

from __future__ import annotations

import numpy as np

from _common import line, machine, quick, timeit_interleaved

BATCHES = (1, 32, 1024, 4096)


#: the infos a learner reads (those of the SB3 adapter, baselines.vec_env): reward terms and the
#: termination code. All of them (the vector env's default) add about 0.9 ms a step at B = 4096.
LEARNER_INFO_KEYS = ("reward_formation", "reward_slot", "reward_path_speed", "reward_along_speed", "reward_effort",
                     "reward_failure", "termination_code")


def fftenv_stepper(B, **kw):
    from fftenv.gym_env import PathFormationVectorEnv

    kw.setdefault("info_keys", LEARNER_INFO_KEYS)
    env = PathFormationVectorEnv(num_envs=B, **kw)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    acts = [rng.uniform(-1, 1, env.action_space.shape).astype(np.float32) for _ in range(8)]
    k = [0]

    def step():
        env.step(acts[k[0] % 8])
        k[0] += 1

    return step


def vmas_stepper(B, n_agents=4):
    import torch
    import vmas

    env = vmas.make_env("simple_spread", num_envs=B, device="cpu", continuous_actions=True, n_agents=n_agents,
                        seed=0, max_steps=None)
    env.reset()
    gen = torch.Generator().manual_seed(0)
    acts = [[torch.rand(B, 2, generator=gen) * 2 - 1 for _ in range(n_agents)] for _ in range(8)]
    k = [0]

    def step():
        env.step(acts[k[0] % 8])
        k[0] += 1

    return step


def main(batches=BATCHES, threads=1):
    import torch

    from fftenv.simulator import FormationSim

    torch.set_num_threads(threads)
    try:  # the same thread budget on both sides
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
        nb = numba.get_num_threads()
    except ImportError:
        nb = 1
    FormationSim.PARALLEL_MIN_BATCH = 256 if threads > 1 else 10**12
    print(f"# bench_batched on {machine()}, torch {torch.__version__} ({torch.get_num_threads()} threads), "
          f"fftenv's numba kernels on {nb} thread(s)")
    out = []
    for B in batches:
        if quick() and B > 1024:
            continue
        mt = 0.5 if B < 1024 else 1.0
        t_vmas, t_ours, t_f32, t_one = timeit_interleaved(
            [vmas_stepper(B), fftenv_stepper(B), fftenv_stepper(B, precision="float32"),
             fftenv_stepper(B, physics_dt=0.02)], min_time=mt)
        rs = lambda t: 4 * B / t  # noqa: E731
        ratio = t_vmas / t_ours
        goal = 1.5 if B >= 4096 else 1.0
        out.append(line(f"robot-steps/s B={B} x 4 robots (VectorEnv, 20 RK4 substeps/step)",
                        f"fftenv {rs(t_ours):,.0f}", f"VMAS-CPU simple_spread {rs(t_vmas):,.0f}", ratio, f"{goal:g}x",
                        ratio >= goal))
        out.append(line(f"robot-steps/s B={B} x 4 robots (VectorEnv, 20 RK4 substeps/step, precision=float32)",
                        f"fftenv {rs(t_f32):,.0f}", f"VMAS-CPU simple_spread {rs(t_vmas):,.0f}", t_vmas / t_f32,
                        f"{goal:g}x", t_vmas / t_f32 >= goal))
        out.append(line(f"robot-steps/s B={B} x 4 robots (VectorEnv, 1 RK4 step/step)",
                        f"fftenv {rs(t_one):,.0f}", f"VMAS-CPU simple_spread {rs(t_vmas):,.0f}", t_vmas / t_one))
    return out


if __name__ == "__main__":
    import argparse

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--threads", type=int, default=1)
    main(threads=ap.parse_args().threads)
