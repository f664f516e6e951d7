"""``python -m baselines.train``: the entry point of :mod:`baselines.rl.train`."""

import sys

from baselines.rl.train import main

if __name__ == "__main__":
    sys.exit(main())
