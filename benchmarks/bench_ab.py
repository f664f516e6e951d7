"""CPU time per step of two checkouts of fftenv, A/B on one machine: the VectorEnv (``bench_batched``'s
stepper) at B = 1, 32, 1024, 4096 and the ParallelEnv (``bench_env``'s) at N = 4 and 16.

Each checkout runs in its own process (``PYTHONPATH`` = the checkout), the processes alternate
(A B A B ...), and each figure is the best over all rounds of ``time.process_time`` per step, which a
shared machine's load inflates less than wall time. Prints ``B / A`` per figure (below 1: B is faster).
Run: ``python benchmarks/bench_ab.py OLD_CHECKOUT NEW_CHECKOUT [--runs 3]`` (a ``git worktree`` of the
old commit serves as ``OLD_CHECKOUT``).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

CASES = [("vec", B) for B in (1, 32, 1024, 4096)] + [("par", N) for N in (4, 16)]


def _measure(rounds=7):
    """In the child: the best CPU time per step of every case, as JSON on stdout."""
    import fftenv
    from bench_batched import fftenv_stepper
    from bench_env import _stepper

    steppers = {c: fftenv_stepper(c[1]) if c[0] == "vec" else _stepper(fftenv.parallel_env(n_robots=c[1]))
                for c in CASES}
    for f in steppers.values():
        f()  # compiles
    best = dict.fromkeys(steppers, float("inf"))
    for _ in range(rounds):
        for c, f in steppers.items():
            n, t0 = 0, time.process_time()
            while time.process_time() - t0 < (0.4 if c == ("vec", 4096) or c == ("vec", 1024) else 0.15):
                f()
                n += 1
            best[c] = min(best[c], (time.process_time() - t0) / n)
    print(json.dumps({f"{k}{n}": v for (k, n), v in best.items()}))


def main(a, b, runs=3):
    here = os.path.dirname(os.path.abspath(__file__))
    best = {}
    for _ in range(runs):
        for name, root in (("A", a), ("B", b)):
            env = {**os.environ, "PYTHONPATH": os.path.abspath(root) + os.pathsep + here}
            out = subprocess.run([sys.executable, os.path.join(here, "bench_ab.py"), "--child"], env=env,
                                 cwd=os.path.abspath(root), check=True, capture_output=True, text=True).stdout
            for k, v in json.loads(out.splitlines()[-1]).items():
                best[name, k] = min(best.get((name, k), float("inf")), v)
    for k in (f"{c}{n}" for c, n in CASES):
        what = f"VectorEnv B={k[3:]}" if k.startswith("vec") else f"ParallelEnv N={k[3:]}"
        print(f"{what}: A {best['A', k] * 1e3:.3f} ms, B {best['B', k] * 1e3:.3f} ms per step, B / A {best['B', k] / best['A', k]:.3f}")


if __name__ == "__main__":
    if "--child" in sys.argv:
        _measure()
    else:
        import argparse

        ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
        ap.add_argument("a")
        ap.add_argument("b")
        ap.add_argument("--runs", type=int, default=3)
        args = ap.parse_args()
        main(args.a, args.b, args.runs)
