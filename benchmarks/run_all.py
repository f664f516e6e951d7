"""Run every benchmark (``make bench``); each prints one line per figure with its ratio to the
reference measured in the same process. ``FFTENV_BENCH_QUICK=1`` for a short smoke run."""

from __future__ import annotations

import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
SCRIPTS = ("bench_reproduce.py", "bench_env.py", "bench_batched.py", "bench_train.py", "bench_scaling.py", "bench_suite.py")


def main():
    failed = []
    for name in SCRIPTS:
        print(f"\n== {name}", flush=True)
        r = subprocess.run([sys.executable, os.path.join(HERE, name)], cwd=HERE)
        if r.returncode:
            failed.append(name)
    if failed:
        print(f"\nfailed: {failed}")
        sys.exit(1)


if __name__ == "__main__":
    main()
