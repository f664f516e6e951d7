"""``python -m baselines.evaluate``: the entry point of :mod:`baselines.eval.evaluate`."""

import sys

from baselines.eval.evaluate import main

if __name__ == "__main__":
    sys.exit(main())
