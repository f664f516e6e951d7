"""``python -m baselines.tune``: the entry point of :mod:`baselines.eval.tune`."""

from baselines.eval.tune import main

if __name__ == "__main__":
    raise SystemExit(main())
