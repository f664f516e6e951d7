"""Share of wall time spent inside the env during SB3 PPO training, measured on the real run.

It runs ``make train-ppo``'s own command (``python -m baselines.train --algo ppo``, the config
``baselines/configs/ppo.yaml``: 32 formations x 4 robots, batch 4096, the body-frame features,
VecNormalize, evaluations) for a short budget, and reads the share the run itself records in its
``timing.json`` (the vec env's ``reset``/``step_wait`` wall time over ``model.learn``'s, evaluations
excluded, as ``make train-ppo`` prints it). An earlier version timed SB3's default PPO (batch 64)
instead, whose many more gradient steps per sample made the env's share look 4x smaller (5.8 %)
than the real run's (21.5 %).

Run: ``python benchmarks/bench_train.py`` (4 rollouts, about 2 min on 2 cores). Target: under 20 %.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile

from _common import machine, quick

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
ROLLOUT = 128 * 32 * 4  # n_steps x 32 formations x 4 robots: one PPO rollout of the config


def main(rollouts=None):
    rollouts = rollouts or (1 if quick() else 4)
    steps = rollouts * ROLLOUT
    print(f"# bench_train on {machine()}: `python -m baselines.train --algo ppo` for {steps} timesteps", flush=True)
    with tempfile.TemporaryDirectory() as out:
        cmd = [sys.executable, "-m", "baselines.train", "--algo", "ppo", "--timesteps", str(steps), "--out", out,
               "--eval-freq", "0", "--checkpoint-freq", "0", "--no-progress"]
        subprocess.run(cmd, cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
        with open(os.path.join(out, "timing.json")) as fh:
            timing = json.load(fh)
    share = timing["env_share_excluding_eval"]
    ok = share < 0.20
    msg = (f"PPO training (the make train-ppo config), share of wall time in the env ({steps} robot-steps): "
           f"{100 * share:.1f}% (env {timing['env_s']:.1f} s of learn {timing['wall_learn_s']:.1f} s) "
           f"(target < 20%: {'met' if ok else 'NOT met'})")
    print(msg, flush=True)
    return [msg]


if __name__ == "__main__":
    main()
