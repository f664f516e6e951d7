"""The algorithm registry of the RL pipeline: names to SB3 classes, imported on first use, so that
importing it (and :mod:`baselines.rl.policies`) loads neither SB3 nor torch."""

from __future__ import annotations

__all__ = ["ALGOS", "ALGO_NAMES", "set_torch_threads"]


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


def set_torch_threads(n: int = 1) -> None:
    """torch's intra-op threads for inference. One: a batch of a few hundred observations through a
    128 x 128 MLP is a fraction of a millisecond on one core, and on a loaded 2-core machine two
    threads spun against each other at 25 ms a layer; one thread also fixes the reduction order."""
    import torch

    torch.set_num_threads(max(1, int(n)))
