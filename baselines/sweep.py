"""``python -m baselines.sweep``: the entry point of :mod:`baselines.studies.sweep`."""

import sys

from baselines.studies.sweep import main

if __name__ == "__main__":
    sys.exit(main())
