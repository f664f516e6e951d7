"""The env's keyword arguments, defined once: name, type, default and meaning of each.

:data:`ENV_PARAMETERS` is the single source of what the envs (and
:func:`fftenv.config.make_config`) accept: :data:`ENV_KWARGS` (the accepted names) and
:func:`arguments_table` (the Arguments table of the env's docstring and of docs/api.md) are
derived from it, so the documentation cannot miss a keyword.
"""

from __future__ import annotations

__all__ = ["ENV_PARAMETERS", "ENV_KWARGS", "ENV_ONLY_PARAMETERS", "arguments_table"]

#: (name, type, default, description) of every keyword accepted by ``make_config`` and the envs
ENV_PARAMETERS = (
    ("n_robots", "int", "4", "1 <= N <= 1024 (`fftenv.config.MAX_ROBOTS`); another N than the scenario's generates "
                             "a grid formation, a chain graph and start poses behind the path's start"),
    ("robot", "dict", "Table 1", "m, I, r, R (scalars or per robot), c_v, c_omega (viscous f_v, f_omega)"),
    ("graph", "str or dict", '"chain"', '"chain", "tree", "complete", "random_tree" or `{"adjacency": (N, N), '
                                        '"pinning": (N,)}`, `adjacency[i, j] = 1`: robot i+1 receives from robot j+1'),
    ("path", "str, dict or Path", '"paper"', '"paper", "line", "circle", "figure_eight", "sine" '
                                             '(`{"type": ..., **params}`)'),
    ("formation", "str or (N, 2)", '"square"', '"square" (paper), "grid", "line", "wedge", "circle"'),
    ("disturbance", "str, dict or Disturbance", '"paper"', '"paper", "none", "constant", "sinusoid", "random" '
                                                           '(`{"type": ..., **params}`)'),
    ("leader", "str or dict", '"adaptive"', '"fixed" (phi\' = v_s) or "adaptive" (law (27)); dict: mode, v_s, '
                                            "rho1, rho2, beta_s"),
    ("v_s", "float", "0.5", "commanded path speed"),
    ("init_pose", "(N, 3) or None", "scenario", "start poses [x, y, theta]; None: 1 m behind each slot along the "
                                                "path, heading along it"),
    ("init_pose_noise", "(float, float)", "(0, 0)", "std of the Gaussian noise drawn at reset: position [m], "
                                                    "heading [rad]"),
    ("init_phi", "float", "0", "phi(0), the leader's start on the path"),
    ("control_dt", "float", "0.02", "agent step [s], a multiple of physics_dt (zero-order hold)"),
    ("physics_dt", "float", "1e-3", "RK4 step [s]"),
    ("max_cycles", "int", "20 s / control_dt", "truncation"),
    ("action_mode", "str", '"torque"', '"torque" or "velocity" (inner loop on commanded v, omega)'),
    ("tau_max", "(float, float) or None", "(200, 100)", "torque limits [N m]; None: unsaturated raw torques "
                                                        "(the paper)"),
    ("velocity_limits", "(float, float)", "(3, 3)", "velocity mode: v_max [m/s], omega_max [rad/s]"),
    ("inner_loop_gain", "float", "20", "velocity mode: inner loop bandwidth [1/s]"),
    ("obs_mode", "str", '"output"', '"output" (pose only, as in the paper) or "full" (adds true v, omega)'),
    ("neighbour_slots", "int", "max in-degree", "K, padded neighbour slots; at most 1024 (`MAX_NEIGHBOUR_SLOTS`)"),
    ("reward_weights", "dict", "see Rewards", "weights of the reward terms"),
    ("arena_radius", "float", "50", "m; a robot farther from its slot ends the episode"),
    ("max_speed", "float", "1000", "a speed (v or omega, in magnitude) above it ends the episode"),
    ("render_trail", "int", "200", "frames of trail the renderer draws"),
    ("seed_graph", "int", "0", "seed of the `random_tree` graph (drawn once, at construction)"),
    ("pinned", "list of int", "[1]", "robots (1..N) that hear the leader; the graph must keep Assumption 1"),
    ("sensing", "dict", "None", 'pose measurement: `{"noise": [m, rad] std per step, "bias": [m, rad] std per '
                                'episode, "quantization": [m, rad], "delay": steps}`'),
    ("comm", "dict", "None", 'neighbour data and messages: `{"delay": steps or (N, N), "dropout": p, '
                             '"topologies": [graphs], "switch_period": s, "gilbert_elliott": {"p_gb": p, "p_bg": p, '
                             '"loss_good": p, "loss_bad": p}}` (bursty losses per edge, instead of dropout)'),
    ("actuation", "dict", "None", 'torque mode: `{"rate_limit": [N m/s, N m/s], "lag": s, "fault": {"fraction": f, '
                                  '"window": [s, s]}}` (one robot\'s torques x f from a time drawn in the window)'),
    ("randomize_robot", "dict", "None", 'per-robot factors drawn at reset: `{"m": [lo, hi], "I": ..., "r": ..., '
                                        '"R": ...}`'),
)

#: keyword arguments accepted by the envs (and by :func:`fftenv.config.make_config`)
ENV_KWARGS = tuple(name for name, *_ in ENV_PARAMETERS)

#: the arguments of the env constructors that are not config keywords
ENV_ONLY_PARAMETERS = (
    ("scenario", "str, dict or file", '"paper"', "named scenario (`fftenv.scenarios.SCENARIOS`, docs/scenarios.md) "
                                                 "or YAML/JSON/TOML file of these arguments"),
    ("render_mode", "str", "None", '"human" or "rgb_array"'),
)


def arguments_table(indent: str = "") -> str:
    """The Markdown table ``| Parameter | Type | Default | Description |`` of every env argument:
    ``scenario``, each of :data:`ENV_PARAMETERS`, ``render_mode``; lines prefixed by ``indent``."""
    rows = (ENV_ONLY_PARAMETERS[0], *ENV_PARAMETERS, *ENV_ONLY_PARAMETERS[1:])
    lines = ["| Parameter | Type | Default | Description |", "|-----------|------|---------|-------------|"]
    lines += [f"| {name} | {typ} | {default} | {text} |" for name, typ, default, text in rows]
    return "\n".join(indent + line for line in lines)
