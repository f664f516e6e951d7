"""``python -m baselines.seeds``: the entry point of :mod:`baselines.studies.seeds`."""

import sys

from baselines.studies.seeds import main

if __name__ == "__main__":
    sys.exit(main())
