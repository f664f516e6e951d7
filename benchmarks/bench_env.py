"""Env steps per second of fftenv's PettingZoo ParallelEnv (N = 4 and 16, random actions, the
default 20 RK4 physics substeps per step included) vs MPE2's ``simple_spread`` parallel env with
the same number of agents, measured in the same process.

Run: ``python benchmarks/bench_env.py``. Target: at least 2x MPE2's steps per second at N = 4.
"""

from __future__ import annotations

import numpy as np

from _common import line, machine, timeit_interleaved


def _stepper(env, seed=0):
    env.reset(seed=seed)
    rng = np.random.default_rng(seed)
    spaces = {a: env.action_space(a) for a in env.possible_agents}
    lo = {a: spaces[a].low for a in spaces}
    hi = {a: spaces[a].high for a in spaces}
    acts = [{a: rng.uniform(np.maximum(lo[a], -1), np.minimum(hi[a], 1)).astype(np.float32) for a in spaces}
            for _ in range(64)]
    k = [0]

    def step():
        if not env.agents:
            env.reset()
        env.step(acts[k[0] % 64])
        k[0] += 1

    return step


def newest_simple_spread():
    """The newest ``mpe2.simple_spread_v*`` module present (mpe2 1.0/1.1 ship v3, 1.2 ships v4 only),
    and its name."""
    import importlib
    import pkgutil
    import re

    import mpe2

    found = [(int(m.group(1)), mod.name) for mod in pkgutil.iter_modules(mpe2.__path__)
             if (m := re.fullmatch(r"simple_spread_v(\d+)", mod.name))]
    if not found:
        raise ImportError(f"mpe2 {getattr(mpe2, '__version__', '?')} has no simple_spread_v* module")
    name = max(found)[1]
    return importlib.import_module(f"mpe2.{name}"), name


def main():
    import fftenv

    simple_spread, spread_name = newest_simple_spread()
    print(f"# bench_env on {machine()} (peer: mpe2.{spread_name})")
    out = []
    for n in (4, 16):
        ours = fftenv.parallel_env(n_robots=n)
        peer = simple_spread.parallel_env(N=n, max_cycles=10**9, continuous_actions=True)
        t_ours, t_peer = timeit_interleaved([_stepper(ours), _stepper(peer)], min_time=0.75)
        ratio = t_peer / t_ours
        target = ("2x", ratio >= 2.0) if n == 4 else (None, None)
        out.append(line(f"env steps/s N={n} (ParallelEnv, {ours.config.n_substeps} RK4 substeps/step)",
                        f"fftenv {1 / t_ours:,.0f} steps/s ({n / t_ours:,.0f} robot-steps/s)",
                        f"MPE2 simple_spread {1 / t_peer:,.0f} steps/s", ratio, *target))
    return out


if __name__ == "__main__":
    main()
