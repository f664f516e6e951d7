"""The benchmark runner's batched evaluation against the shared sequential evaluator.

Scores the 100 test episodes of ``nominal-v1`` with ``python -m baselines.bench``'s runner
(``baselines.bench.runner.run_task``: the 100 episodes as formations of one simulator call, one
policy call per step for all of them) and the same policy on the first test episodes with
``baselines.eval.metrics.evaluate_policy`` (one parallel env, one episode after the other), in
the same process. Printed: seconds per 100 episodes each way and the ratio, for the controller
(gains auto) and, with the train extra, a shipped PPO model. Target: 100 episodes in at most 15 s
on 2 cores for either policy.
"""

from __future__ import annotations

import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from _common import line, machine, quick  # noqa: E402

from baselines import PaperController, evaluate_policy  # noqa: E402
from baselines.bench.runner import run_task  # noqa: E402
from baselines.bench.tasks import load_task  # noqa: E402

PPO = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "baselines", "pretrained", "ppo_shared_s2")


def _sequential(task, factory, n):
    t0 = time.perf_counter()
    evaluate_policy(task.env_kwargs(), factory, seeds=task.seeds("test")[:n])
    return (time.perf_counter() - t0) * 100.0 / n


def _batched(task, spec):
    t0 = time.perf_counter()
    run_task(task, spec)
    return time.perf_counter() - t0


def main():
    print(machine())
    task = load_task("nominal-v1")
    n = 2 if quick() else 10
    cases = [("controller (gains auto)", "controller:auto", lambda env: PaperController("fftESO", gains="auto", env=env))]
    try:
        from baselines.rl.algos import set_torch_threads
        from baselines.rl.policies import SB3Policy

        set_torch_threads(1)
        cases.append(("PPO shared (shipped seed 2)", PPO, lambda env: SB3Policy(PPO, env=env)))
    except ImportError:
        print("PPO case skipped: the train extra (stable-baselines3, torch) is not installed")
    for name, spec, factory in cases:
        run_task(task, spec, seeds=task.seeds("test")[:2])  # compile and load once
        b = _batched(task, spec)
        s = _sequential(task, factory, n)
        line(f"{name}: 100 nominal-v1 test episodes", f"batched {b:.2f} s", f"sequential {s:.1f} s "
             f"(from {n} episodes)", s / b, "<= 15 s batched", b <= 15.0)


if __name__ == "__main__":
    main()
