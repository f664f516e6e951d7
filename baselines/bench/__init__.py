"""The fftenv benchmark: frozen versioned tasks, one cost J per episode normalised against frozen
references (zero torque = 0, the tuned controller = 1), a batched runner, per-episode results in
marl-eval's layout, statistics over training runs and a leaderboard. ``python -m baselines.bench``
(:mod:`baselines.bench.cli`); the rules: docs/benchmark.md."""
