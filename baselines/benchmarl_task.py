"""``python -m baselines.benchmarl_task``: the entry point of :mod:`baselines.rl.benchmarl_task`."""

from baselines.rl.benchmarl_task import main

if __name__ == "__main__":
    main()
