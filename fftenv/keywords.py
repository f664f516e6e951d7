"""The env's keyword arguments, declared once: name, type, default, meaning and check of each.

:data:`PARAMS` (one :class:`Param` per keyword, holding its real default) is the single source of
what the envs (and :func:`fftenv.config.make_config`) accept: :data:`DEFAULTS` (what ``make_config``
uses for a keyword neither the scenario nor the caller sets), :data:`ENV_KWARGS` (the accepted names),
:data:`ENV_PARAMETERS` and :func:`arguments_table` (the Arguments table of the env's docstring and of
docs/api.md) are derived from it. A default that depends on the scenario (``init_pose``,
``max_cycles``, ``neighbour_slots``, ...) is ``None`` with the rule in ``shown``.
"""

from __future__ import annotations

from dataclasses import dataclass
from types import MappingProxyType
from typing import Any, Callable

from .leader import LeaderParams
from .validation import check_choice, check_flag, check_number, check_pair, check_positive

__all__ = ["Param", "PARAMS", "DEFAULTS", "ENV_PARAMETERS", "ENV_KWARGS", "ENV_ONLY_PARAMETERS", "ACTION_MODES",
           "OBS_MODES", "DEFAULT_EPISODE_S", "param", "default", "checked", "arguments_table"]

ACTION_MODES = ("torque", "velocity")
PRECISIONS = ("float64", "float32")
OBS_MODES = ("output", "full")
#: s, the episode length when ``max_cycles`` is not given (the paper's 20 s): max_cycles = this / control_dt
DEFAULT_EPISODE_S = 20.0


@dataclass(frozen=True)
class Param:
    """One keyword: ``default`` is the value ``make_config`` uses (``None``: derived as ``shown`` says);
    ``check(name, value)`` validates a value and returns it normalized (``None``: checked by the config's
    builder of that part, e.g. the graph or the path)."""

    name: str
    type: str  # as documented
    default: Any
    doc: str
    check: Callable[[str, Any], Any] | None = None
    shown: str | None = None  # the table's Default column, when the default is not printed as it is

    @property
    def default_text(self) -> str:
        return self.shown if self.shown is not None else _show(self.default)


def _show(v) -> str:
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, float):
        return f"{v:g}"
    if isinstance(v, (tuple, list)):
        parts = ", ".join(_show(x) for x in v)
        return f"({parts})" if isinstance(v, tuple) else f"[{parts}]"
    return str(v)


_pos = check_positive
_count = lambda name, v: check_positive(name, v, integer=True)  # noqa: E731
_tau = lambda name, v: check_pair(name, v, allow_none=True)  # noqa: E731

#: every keyword accepted by ``make_config`` and the envs, in the order of the Arguments table
PARAMS = (
    Param("n_robots", "int", 4, "1 <= N <= 1024 (`fftenv.config.MAX_ROBOTS`); another N than the scenario's "
          "generates a grid formation, a chain graph and start poses behind the path's start", _count),
    Param("robot", "dict", None, "m, I, r, R (scalars or per robot), c_v, c_omega (viscous f_v, f_omega)",
          shown="Table 1"),
    Param("graph", "str or dict", "chain", '"chain", "tree", "complete", "random_tree" or `{"adjacency": (N, N), '
          '"pinning": (N,)}`, `adjacency[i, j] = 1`: robot i+1 receives from robot j+1'),
    Param("path", "str, dict or Path", "paper", '"paper", "line", "circle", "figure_eight", "sine" '
          '(`{"type": ..., **params}`)'),
    Param("formation", "str or (N, 2)", "square", '"square" (paper), "grid", "line", "wedge", "circle"'),
    Param("disturbance", "str, dict or Disturbance", "paper", '"paper", "none", "constant", "sinusoid", "random" '
          '(`{"type": ..., **params}`)'),
    Param("leader", "str or dict", LeaderParams.mode, '"fixed" (phi\' = v_s) or "adaptive" (law (27)); dict: mode, v_s, '
          "rho1, rho2, beta_s"),
    Param("v_s", "float", LeaderParams.v_s, "commanded path speed", check_number),  # the leader model's
    Param("init_pose", "(N, 3) or None", None, "start poses [x, y, theta]; None: 1 m behind each slot along the "
          "path, heading along it", shown="scenario"),
    Param("init_pose_noise", "(float, float)", (0.0, 0.0), "std of the Gaussian noise drawn at reset: position [m], "
          "heading [rad]"),
    Param("init_phi", "float", 0.0, "phi(0), the leader's start on the path", check_number),
    Param("control_dt", "float", 0.02, "agent step [s], a multiple of physics_dt (zero-order hold)", _pos),
    Param("physics_dt", "float", 1e-3, "RK4 step [s]", _pos),
    Param("precision", "str", "float64", '"float64" or "float32": the arithmetic of the robots\' RK4 substeps; '
          '"float32" (VMAS\'s precision) is for training: a step about 10 % faster at num_envs >= 1024, the states '
          "within 1e-4 m of float64's over the paper's 20 s (benchmarks/README.md); states are kept in float64",
          lambda name, v: check_choice(name, v, PRECISIONS)),
    Param("max_cycles", "int", None, "truncation", shown=f"{DEFAULT_EPISODE_S:g} s / control_dt"),
    Param("action_mode", "str", "torque", '"torque" or "velocity" (inner loop on commanded v, omega)',
          lambda name, v: check_choice(name, v, ACTION_MODES)),
    Param("tau_max", "(float, float) or None", (200.0, 100.0), "torque limits [N m]; None: unsaturated raw torques "
          "(the paper)", _tau),
    Param("velocity_limits", "(float, float)", (3.0, 3.0), "velocity mode: v_max [m/s], omega_max [rad/s]",
          check_pair),
    Param("inner_loop_gain", "float", 20.0, "velocity mode: inner loop bandwidth [1/s]", _pos),
    Param("obs_mode", "str", "output", '"output" (pose only, as in the paper) or "full" (adds true v, omega)',
          lambda name, v: check_choice(name, v, OBS_MODES)),
    Param("obs_messages", "bool", False, "true: each neighbour slot also holds the in-neighbour's measured forward "
          "speed v_j, sent over the links like its pose: what the controller's messages carry (`nbr{k}_v`, at the "
          "end of the observation)", check_flag),
    Param("neighbour_slots", "int", None, "K, padded neighbour slots; at most 1024 (`MAX_NEIGHBOUR_SLOTS`)",
          shown="max in-degree"),
    Param("reward_weights", "dict", None, "weights of the reward terms", shown="see Rewards"),
    Param("arena_radius", "float", 50.0, "m; a robot farther from its slot ends the episode", _pos),
    Param("max_speed", "float", 1e3, "a speed (v or omega, in magnitude) above it ends the episode", _pos),
    Param("render_trail", "int", 200, "frames of trail the renderer draws", _count),
    Param("seed_graph", "int", 0, "seed of the `random_tree` graph (drawn once, at construction)"),
    Param("pinned", "list of int", None, "robots (1..N) that hear the leader; the graph must keep Assumption 1",
          shown="[1]"),
    Param("sensing", "dict", None, 'pose measurement: `{"noise": [m, rad] std per step, "bias": [m, rad] std per '
          'episode, "quantization": [m, rad], "delay": steps}`'),
    Param("comm", "dict", None, 'neighbour data and messages: `{"delay": steps or (N, N), "dropout": p, '
          '"topologies": [graphs], "switch_period": s, "gilbert_elliott": {"p_gb": p, "p_bg": p, '
          '"loss_good": p, "loss_bad": p}}` (bursty losses per edge, instead of dropout)'),
    Param("actuation", "dict", None, 'torque mode: `{"rate_limit": [N m/s, N m/s], "lag": s, "fault": {"fraction": f, '
          '"window": [s, s]}}` (one robot\'s torques x f from a time drawn in the window)'),
    Param("randomize_robot", "dict", None, 'per-robot factors drawn at reset: `{"m": [lo, hi], "I": ..., "r": ..., '
          '"R": ...}`'),
    Param("obstacles", "list or dict", None, 'static discs: `[[x, y, r], ...]`, or drawn per episode along the path: '
          '`{"type": "corridor", "gates": G, "gap": [lo, hi], "radius": r, "phi": [phi0, phi1]}`, `{"type": "field", '
          '"count": M, "radius": [lo, hi], "band": d, "phi": [phi0, phi1]}` (docs/scenarios.md)'),
    Param("contact", "dict", None, 'footprint contact test: `{"radius": R_b (scalar or per robot), "robots": bool, '
          '"mode": "fail" or "penalty", "penalty": c}`; on by default with obstacles (R of Table 1, robots collide, '
          '"fail": termination `collision`)', shown="None (on with obstacles)"),
    Param("object_slots", "int", None, "K nearest objects (obstacles, other robots with contact.robots) at the end of "
          "each robot's observation; at most 64", shown="4 with obstacles or contact, else 0"),
)
_BY_NAME = {p.name: p for p in PARAMS}

#: keyword arguments accepted by the envs (and by :func:`fftenv.config.make_config`)
ENV_KWARGS = tuple(_BY_NAME)
#: ``{name: default}`` of every keyword (read-only)
DEFAULTS = MappingProxyType({p.name: p.default for p in PARAMS})
#: (name, type, default as documented, description) of every keyword: the rows of the Arguments table
ENV_PARAMETERS = tuple((p.name, p.type, p.default_text, p.doc) for p in PARAMS)


def param(name: str) -> Param:
    return _BY_NAME[name]


def default(name: str):
    """The default of keyword ``name`` (what ``make_config`` uses when neither scenario nor caller set it)."""
    return _BY_NAME[name].default


def checked(spec: dict, name: str):
    """``spec[name]`` (or the keyword's default), validated and normalized by the keyword's check."""
    p = _BY_NAME[name]
    value = spec.get(name, p.default)
    return value if p.check is None else p.check(name, value)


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
