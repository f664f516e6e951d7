"""The algorithm registry of the RL pipeline: names to SB3 classes, imported on first use, so that
importing it (and :mod:`baselines.rl.policies`) loads neither SB3 nor torch."""

from __future__ import annotations

__all__ = ["ALGOS", "ALGO_NAMES"]


class _Algos(dict):
    """``{"ppo": PPO, "sac": SAC, "td3": TD3}``, imported on first use (torch stays out of
    ``import baselines``)."""

    def __missing__(self, key):
        import stable_baselines3 as sb3

        table = {"ppo": sb3.PPO, "sac": sb3.SAC, "td3": sb3.TD3}
        if key not in table:
            raise KeyError(f"unknown algorithm {key!r}; choose one of {sorted(table)}")
        self.update(table)
        return table[key]


ALGOS = _Algos()
ALGO_NAMES = ("ppo", "sac", "td3")
