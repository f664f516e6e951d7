"""How one control step grows with the team size N (4 to 256 robots) and the graph's density.

For each N: chain (N edges incl. the leader's), binary tree (N), and complete graph
(N (N - 1) + 1 edges) for N <= 64. Printed per line: the ParallelEnv step time (physics,
observations, rewards, infos) and the simulator step alone, each per robot and per edge.
Requirement: step time grows no worse than linearly in the number of edges. The simulator
step is O(N) whatever the graph (the leader couples through one weighted sum,
see ``fftenv.kernels``); observations are O(N K) with K the largest in-degree (O(edges)).

Run: ``python benchmarks/bench_scaling.py``.
"""

from __future__ import annotations

import numpy as np

from _common import machine, quick, timeit

SIZES = (4, 16, 64, 256)


def _env_step(n, graph):
    import fftenv

    env = fftenv.parallel_env(n_robots=n, graph=graph, formation="grid", arena_radius=1e6)
    env.reset(seed=0)
    acts = {a: np.zeros(2, np.float32) for a in env.possible_agents}

    def step():
        if not env.agents:
            env.reset()
        env.step(acts)

    return step, env


def main(sizes=SIZES):
    print(f"# bench_scaling on {machine()}")
    rows = []
    for n in sizes if not quick() else sizes[:3]:
        for graph in ("chain", "tree", "complete"):
            if graph == "complete" and n > 64:
                continue
            step, env = _env_step(n, graph)
            edges = env.config.graph.n_edges
            t_env = timeit(step, min_time=0.5)
            sim = env.sim
            a = np.zeros((1, n, 2))
            t_sim = timeit(lambda: sim.step(a), min_time=0.5)
            rows.append((n, graph, edges, t_env, t_sim))
            print(f"scaling N={n} graph={graph} edges={edges}: env step {t_env * 1e3:.3f} ms "
                  f"({t_env / n * 1e6:.2f} us/robot, {t_env / edges * 1e6:.2f} us/edge); "
                  f"sim step {t_sim * 1e3:.3f} ms ({t_sim / n * 1e6:.2f} us/robot)", flush=True)
    # linear in edges: the log-log slope of env step time against edges must be <= 1
    E = np.log([r[2] for r in rows])
    T = np.log([r[3] for r in rows])
    slope = float(np.polyfit(E, T, 1)[0]) if len(rows) > 1 else 0.0
    big = max(rows, key=lambda r: r[2])
    small = min(rows, key=lambda r: r[2])
    print(f"scaling summary: env step time ~ edges^{slope:.2f} over {small[2]}..{big[2]} edges "
          f"(time x{big[3] / small[3]:.1f} for edges x{big[2] / small[2]:.0f}; target exponent <= 1: "
          f"{'met' if slope <= 1.0 else 'NOT met'})")
    return rows


if __name__ == "__main__":
    main()
