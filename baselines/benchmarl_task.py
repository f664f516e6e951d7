"""``python -m baselines.benchmarl_task``: the entry point of :mod:`baselines.rl.benchmarl_task`."""

import sys

try:
    from baselines.rl.benchmarl_task import main
except ImportError as exc:  # BenchMARL and TorchRL live in their own venv (docs/clients.md)
    print(f"python -m baselines.benchmarl_task: error: needs BenchMARL and TorchRL ({exc}); they live in their own "
          "venv: make clients-deps, then .venv-clients/bin/python -m baselines.benchmarl_task ...",
          file=sys.stderr)
    sys.exit(2)

if __name__ == "__main__":
    sys.exit(main())
