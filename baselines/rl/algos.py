"""The algorithm registry of the RL pipeline: names to SB3 classes, imported on first use, so that
importing it (and :mod:`baselines.rl.policies`) loads neither SB3 nor torch."""

from __future__ import annotations

__all__ = ["ALGOS", "ALGO_NAMES", "check_algo_kwargs", "MAX_BUFFER_SIZE", "set_torch_threads"]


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


#: a replay buffer over this many transitions is refused (SB3 allocates it at once: 1e7
#: transitions of 33 float32 features are ~2.6 GB)
MAX_BUFFER_SIZE = 10_000_000
#: PPO's rollout length per slot and the minibatch size are capped likewise
MAX_ROLLOUT = 1_000_000

# name: (kind, low, high, low_open); kind "int" or "float"; None bounds are unbounded
_RULES = {
    "learning_rate": ("float", 0.0, 1.0, True),
    "gamma": ("float", 0.0, 1.0, True),
    "gae_lambda": ("float", 0.0, 1.0, False),
    "clip_range": ("float", 0.0, None, True),
    "clip_range_vf": ("float", 0.0, None, True),
    "vf_coef": ("float", 0.0, None, False),
    "max_grad_norm": ("float", 0.0, None, True),
    "target_kl": ("float", 0.0, None, True),
    "tau": ("float", 0.0, 1.0, True),
    "target_policy_noise": ("float", 0.0, None, False),
    "target_noise_clip": ("float", 0.0, None, False),
    "n_steps": ("int", 1, MAX_ROLLOUT, False),
    "batch_size": ("int", 2, MAX_ROLLOUT, False),
    "n_epochs": ("int", 1, 10_000, False),
    "buffer_size": ("int", 1, MAX_BUFFER_SIZE, False),
    "learning_starts": ("int", 0, None, False),
    "train_freq": ("int", 1, MAX_ROLLOUT, False),
    "gradient_steps": ("int", -1, 10_000, False),
    "policy_delay": ("int", 1, 10_000, False),
    "target_update_interval": ("int", 1, None, False),
    "sde_sample_freq": ("int", -1, None, False),
}


def check_algo_kwargs(algo: str, kwargs: dict) -> None:
    """Raise ``ValueError``/``TypeError`` naming ``algo_kwargs.<name>`` for a value SB3 would reject
    with an assertion deep inside its constructor, or accept and then fail or exhaust memory."""
    if not isinstance(kwargs, dict):
        raise TypeError(f"algo_kwargs must be a mapping, got {type(kwargs).__name__}")
    for name, v in kwargs.items():
        if v is None and name in ("clip_range_vf", "target_kl"):
            continue
        if name == "ent_coef":
            ok = (isinstance(v, str) and (v == "auto" or v.startswith("auto_"))) or (
                isinstance(v, (int, float)) and not isinstance(v, bool) and 0.0 <= v < float("inf"))
            if not ok:
                raise ValueError(f"algo_kwargs.ent_coef must be a number >= 0 or 'auto', got {v!r}")
            continue
        if name == "policy_kwargs" and not isinstance(v, dict):
            raise TypeError(f"algo_kwargs.policy_kwargs must be a mapping, got {v!r}")
        if name not in _RULES:
            continue
        kind, lo, hi, open_lo = _RULES[name]
        if isinstance(v, bool) or not isinstance(v, (int, float)) or (kind == "int" and not float(v).is_integer()):
            raise TypeError(f"algo_kwargs.{name} must be {'an integer' if kind == 'int' else 'a number'}, got {v!r}")
        x = float(v)
        if x != x or x in (float("inf"), float("-inf")) or (x <= lo if open_lo else x < lo) or (hi is not None and x > hi):
            rng = f"{'(' if open_lo else '['}{lo}, {hi if hi is not None else 'inf'}]"
            raise ValueError(f"algo_kwargs.{name} must be in {rng}, got {v!r}")


def set_torch_threads(n: int = 1) -> None:
    """torch's intra-op threads for inference. One: a batch of a few hundred observations through a
    128 x 128 MLP is a fraction of a millisecond on one core, and on a loaded 2-core machine two
    threads spun against each other at 25 ms a layer; one thread also fixes the reduction order."""
    import torch

    torch.set_num_threads(max(1, int(n)))
