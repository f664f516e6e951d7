"""Share of wall time spent inside the env during SB3 PPO training (parameter-shared policy,
``baselines.rl.vec_env.SharedFormationVecEnv``: B formations of 4 robots, every robot one slot).

The vec env accumulates the wall time of its ``reset``/``step_wait`` (simulator, features) in
``venv.timers``; the share is that time over the wall time of ``model.learn``.

Run: ``python benchmarks/bench_train.py``. Target: under 20 %.
"""

from __future__ import annotations

import time

from _common import machine, quick


def main(n_formations=32, total_timesteps=None):
    import torch
    from stable_baselines3 import PPO

    from baselines.rl.vec_env import SharedFormationVecEnv

    torch.set_num_threads(1)
    total_timesteps = total_timesteps or (4_096 if quick() else 32_768)
    print(f"# bench_train on {machine()}, torch {torch.__version__} (1 thread)")
    venv = SharedFormationVecEnv(scenario="paper", n_formations=n_formations, seed=0)
    # SB3's default PPO hyperparameters (batch 64, 10 epochs), rollouts of 128 steps per slot
    model = PPO("MlpPolicy", venv, n_steps=128, seed=0, verbose=0, device="cpu")
    t0 = time.perf_counter()
    model.learn(total_timesteps=total_timesteps)
    wall = time.perf_counter() - t0
    env_time = sum(venv.timers.total.values())
    share = env_time / wall
    detail = ", ".join(f"{k} {v:.2f} s" for k, v in venv.timers.total.items())
    ok = share < 0.20
    msg = (f"PPO training, share of wall time in the env ({total_timesteps} robot-steps, B={n_formations} x 4): "
           f"{100 * share:.1f}% (env {env_time:.2f} s: {detail}; total {wall:.2f} s) (target < 20%: {'met' if ok else 'NOT met'})")
    print(msg, flush=True)
    return [msg]

if __name__ == "__main__":
    main()
