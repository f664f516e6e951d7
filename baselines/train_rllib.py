"""``python -m baselines.train_rllib``: the entry point of :mod:`baselines.rl.train_rllib`."""

import sys

from baselines.rl.train_rllib import main

if __name__ == "__main__":
    sys.exit(main())
