"""``python -m baselines.compare``: the entry point of :mod:`baselines.studies.compare`."""

import sys

from baselines.studies.compare import main

if __name__ == "__main__":
    sys.exit(main())
