"""``python -m baselines.bench``: see :mod:`baselines.bench.cli`."""

import sys

from baselines.bench.cli import main

if __name__ == "__main__":
    sys.exit(main())
