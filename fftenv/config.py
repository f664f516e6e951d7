"""The resolved, validated configuration of an env: one frozen dataclass, built once.

``make_config(scenario="paper", **kwargs)`` starts from a named scenario (see
:mod:`fftenv.scenarios`), applies the keyword overrides, validates every entry once and
returns an :class:`EnvConfig`. Unknown keywords raise ``TypeError``; bad values raise
``ValueError`` naming the parameter and the rule.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass

import numpy as np

from .disturbances import Disturbance, make_disturbance
from .dynamics import RobotParams
from .formation import formation_offsets
from .graph import Graph, make_graph
from .disturbances import DISTURBANCE_TYPES
from .imperfections import MAX_DELAY_STEPS, ActuatorModel, CommModel, RobotRandomization, SensorModel
from .keywords import ACTION_MODES, DEFAULT_EPISODE_S, ENV_KWARGS, OBS_MODES, checked, default
from .leader import LeaderParams
from .obstacles import ContactSpec, ObstacleLayout, parse_contact, parse_obstacles
from .limits import MAX_CYCLES, MAX_SUBSTEPS, MIN_DT, check_count
from .paths import PATH_TYPES, Path, make_path
from .rewards import RewardWeights
from .scenarios import load_scenario
from .validation import as_float_array as _array, check_kwargs, check_number as _num, check_positive as _pos, short as _short

__all__ = ["EnvConfig", "make_config", "ENV_KWARGS", "MAX_ROBOTS", "MAX_NEIGHBOUR_SLOTS", "MAX_OBJECT_SLOTS", "MAX_DELAY_STEPS",
           "MAX_COORDINATE", "MAX_GRAPH_WEIGHT"]

#: Documented size limits, checked before anything is allocated (a team of MAX_ROBOTS with
#: MAX_NEIGHBOUR_SLOTS slots has observations of ~20 MB per formation; larger is a typo, not a study).
MAX_ROBOTS = 1024
MAX_NEIGHBOUR_SLOTS = 1024
#: Magnitude limits of positions [m] / headings [rad] (init_pose, formation offsets, init_phi,
#: init_pose_noise) and of graph weights: observations are float32 and hold sums of weights times
#: position differences; these bounds keep them finite (far beyond any physical arena).
MAX_COORDINATE = 1e6
MAX_GRAPH_WEIGHT = 1e6
#: the most nearest-object slots in an observation (``object_slots``)
MAX_OBJECT_SLOTS = 64


@dataclass(frozen=True, eq=False)
class EnvConfig:
    """Everything that defines an env instance. Arrays are read-only."""

    scenario: str
    n_robots: int
    robot: RobotParams
    graph: Graph
    path: Path
    formation: np.ndarray  # (N, 2) offsets p_id [m], global frame
    disturbance: Disturbance
    leader: LeaderParams
    init_pose: np.ndarray  # (N, 3) [x, y, theta] at t = 0
    init_pose_noise: tuple[float, float]  # std of Gaussian noise added at reset: position [m], heading [rad]
    init_phi: float  # phi(0); omega_s(0) = 0
    control_dt: float  # s, agent step (zero-order hold on actions)
    physics_dt: float  # s, RK4 step; control_dt is a multiple of it
    max_cycles: int  # truncation after this many agent steps
    action_mode: str  # "torque" | "velocity"
    tau_max: tuple[float, float] | None  # N m, torque limits (tau_v, tau_omega); None: unsaturated
    tau_ref: tuple[float, float]  # N m, normalization of the effort term (= tau_max when set)
    velocity_limits: tuple[float, float]  # (v_max [m/s], omega_max [rad/s]) in velocity mode
    inner_loop_gain: float  # 1/s, the velocity mode's inner loop bandwidth
    obs_mode: str  # "output" | "full"
    neighbour_slots: int  # K, padded neighbour slots in every observation
    reward_weights: RewardWeights
    arena_radius: float  # m, a robot farther than this from its slot ends the episode
    max_speed: float  # |v| or |omega| above this is a divergence
    render_trail: int = default("render_trail")  # frames of trail drawn by the renderer
    # imperfections (fftenv.imperfections); None: ideal, as in the paper
    sensing: SensorModel | None = None
    comm: CommModel | None = None
    actuation: ActuatorModel | None = None
    randomize_robot: RobotRandomization | None = None
    # static obstacles and the footprint contact test (fftenv.obstacles); None: none, as in the paper
    obstacles: ObstacleLayout | None = None
    contact: ContactSpec | None = None
    object_slots: int = 0  # K nearest objects at the end of each robot's observation
    obs_messages: bool = False  # each neighbour slot's v_j, after everything else in the observation
    precision: str = default("precision")  # "float64" | "float32": the arithmetic of the robots' RK4 substeps

    @property
    def comm_adjacency(self) -> np.ndarray:
        """The union of the links of every graph the robots may use (the graph's, or all of a
        switching schedule's): the neighbour slots of the observation are laid out on it."""
        if self.comm is None or not self.comm.topologies:
            return self.graph.adjacency
        return np.maximum.reduce([self.graph.adjacency, *(g.adjacency for g in self.comm.topologies)])

    @property
    def n_substeps(self) -> int:
        return int(round(self.control_dt / self.physics_dt))

    @property
    def horizon(self) -> float:
        """Simulated seconds before truncation."""
        return self.max_cycles * self.control_dt

    def to_dict(self) -> dict:
        """A plain, JSON-friendly description (for logs and ``metrics.json``)."""
        out = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                v = v.tolist()
            elif isinstance(v, Graph):
                v = v.to_dict()
            elif isinstance(v, (RobotParams, LeaderParams, RewardWeights)):
                v = {k: getattr(v, k) for k in (x.name for x in dataclasses.fields(v)) if not k.startswith("_")}
            elif isinstance(v, (Path, Disturbance)):
                v = repr(v)
            elif hasattr(v, "to_spec"):
                v = v.to_spec()
            out[f.name] = v
        return out

    def to_kwargs(self) -> dict:
        """Env keyword arguments (plain lists, numbers and strings: YAML/JSON-ready) that
        rebuild this config: ``make_config(cfg.to_kwargs())`` gives an equal config and the
        same episodes. Raises ``TypeError`` for a custom Path or Disturbance subclass."""
        plain = lambda v: v.tolist() if isinstance(v, np.ndarray) else (list(v) if isinstance(v, tuple) else v)  # noqa: E731
        robot = {k: list(getattr(self.robot, k)) for k in ("m", "I", "r", "R", "c_v", "c_omega")}
        return {
            "name": self.scenario, "n_robots": self.n_robots, "robot": robot, "graph": self.graph.to_dict(),
            "path": _spec_of(self.path, "path"), "formation": self.formation.tolist(),
            "disturbance": _spec_of(self.disturbance, "disturbance"),
            "leader": {f.name: getattr(self.leader, f.name) for f in dataclasses.fields(self.leader)},
            "init_pose": self.init_pose.tolist(), "init_pose_noise": list(self.init_pose_noise),
            "init_phi": self.init_phi, "control_dt": self.control_dt, "physics_dt": self.physics_dt,
            "max_cycles": self.max_cycles, "action_mode": self.action_mode, "tau_max": plain(self.tau_max),
            "velocity_limits": list(self.velocity_limits), "inner_loop_gain": self.inner_loop_gain,
            "obs_mode": self.obs_mode, "neighbour_slots": self.neighbour_slots,
            "reward_weights": dataclasses.asdict(self.reward_weights), "arena_radius": self.arena_radius,
            "max_speed": self.max_speed, "render_trail": self.render_trail,
            **{k: getattr(self, k).to_spec() for k in ("sensing", "comm", "actuation", "randomize_robot", "obstacles",
                                                       "contact") if getattr(self, k) is not None},
            **({"object_slots": self.object_slots} if self.object_slots else {}),
            **({"obs_messages": True} if self.obs_messages else {}),
            **({"precision": self.precision} if self.precision != default("precision") else {}),
        }


def _spec_of(obj, kind: str) -> dict:
    """``{"type": name, **constructor arguments}`` of a built-in Path or Disturbance."""
    registry = PATH_TYPES if kind == "path" else DISTURBANCE_TYPES
    if registry.get(getattr(obj, "name", None)) is not type(obj):
        raise TypeError(f"{kind}: a custom {type(obj).__name__} cannot be written to a scenario file")
    args = {k: (v.tolist() if isinstance(v, np.ndarray) else list(v) if isinstance(v, tuple) else v)
            for k, v in vars(obj).items() if not k.startswith("_") and k != "random"}
    return {"type": obj.name, **args}


def _bounded(name, value) -> None:
    m = float(np.max(np.abs(value), initial=0.0))
    if m > MAX_COORDINATE:
        raise ValueError(f"{name} must be within +-{MAX_COORDINATE:g} (float32 observations), got a magnitude of {m:g}")


def default_start_poses(path: Path, offsets: np.ndarray, phi0: float, behind: float = 1.0) -> np.ndarray:
    """Start poses ``behind`` metres behind each robot's slot along the path, heading along it."""
    p0, t0 = path.point(phi0), path.tangent(phi0)
    u = t0 / max(np.linalg.norm(t0), 1e-12)
    xy = p0 + offsets - behind * u
    return np.column_stack((xy, np.full(len(offsets), np.arctan2(u[1], u[0]))))


def make_config(scenario="paper", **kwargs) -> EnvConfig:
    """Resolve a scenario (name, dict or file path) and keyword overrides into an :class:`EnvConfig`.
    An error in a value read from a scenario file names the file."""
    try:
        return _make_config(scenario, **kwargs)
    except (TypeError, ValueError) as exc:
        where = os.fspath(scenario) if isinstance(scenario, (str, os.PathLike)) and os.path.splitext(str(scenario))[1] else None
        if where is None or where in str(exc):
            raise
        extra = f" with keyword overrides {sorted(kwargs)}" if kwargs else ""
        cls = TypeError if isinstance(exc, TypeError) else ValueError
        raise cls(f"{exc} (scenario file {where}{extra})") from exc


def _make_config(scenario="paper", **kwargs) -> EnvConfig:
    check_kwargs("make_config", kwargs, ENV_KWARGS)
    name, spec, n = _resolve_spec(scenario, kwargs)
    robot = _robot(spec, n)
    graph = _graph(spec, n)
    comm = CommModel.from_spec(spec.get("comm", default("comm")), n, graph)
    sensing = SensorModel.from_spec(spec.get("sensing", default("sensing")))
    randomize_robot = RobotRandomization.from_spec(spec.get("randomize_robot", default("randomize_robot")))
    path = make_path(spec.get("path", default("path")))
    offsets = formation_offsets(spec.get("formation", default("formation")), n)
    _bounded("formation", offsets)
    offsets.setflags(write=False)
    disturbance = make_disturbance(spec.get("disturbance", default("disturbance")))
    disturbance.sample(np.random.default_rng(0), n)  # a dry draw: per-robot shapes fail here, not at reset
    leader = _leader(spec)
    init_phi, init_pose, noise = _start(spec, path, offsets, n)
    control_dt, physics_dt, max_cycles = _timing(spec)
    action_mode, tau_max, obs_mode = _modes(spec)
    k_slots = _neighbour_slots(spec, graph, comm)
    obstacles, contact, object_slots = _objects(spec, robot, n)
    return EnvConfig(
        scenario=name, n_robots=n, robot=robot, graph=graph, path=path, formation=offsets,
        disturbance=disturbance, leader=leader, init_pose=init_pose,
        init_pose_noise=(float(noise[0]), float(noise[1])), init_phi=init_phi,
        control_dt=control_dt, physics_dt=physics_dt, max_cycles=max_cycles, action_mode=action_mode,
        tau_max=tau_max, tau_ref=tau_max if tau_max is not None else default("tau_max"),
        velocity_limits=checked(spec, "velocity_limits"), inner_loop_gain=checked(spec, "inner_loop_gain"),
        obs_mode=obs_mode, neighbour_slots=k_slots,
        reward_weights=RewardWeights.from_any(spec.get("reward_weights", default("reward_weights"))),
        arena_radius=checked(spec, "arena_radius"), max_speed=checked(spec, "max_speed"),
        render_trail=checked(spec, "render_trail"),
        sensing=sensing, comm=comm, actuation=ActuatorModel.from_spec(spec.get("actuation", default("actuation")), action_mode),
        randomize_robot=randomize_robot, obstacles=obstacles, contact=contact, object_slots=object_slots,
        obs_messages=checked(spec, "obs_messages"), precision=checked(spec, "precision"),
    )


def _objects(spec, robot, n):
    """``(obstacles, contact, object_slots)``: the layout, the contact test (on by default with
    obstacles: Table 1's ``R`` as footprint) and the observation's nearest-object slots."""
    obstacles = parse_obstacles(spec.get("obstacles", default("obstacles")))
    contact = parse_contact(spec.get("contact", default("contact")), robot.arrays(n)["R"], obstacles is not None)
    k = spec.get("object_slots", default("object_slots"))
    if k is None:
        k = 4 if obstacles is not None or contact is not None else 0
    if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k <= MAX_OBJECT_SLOTS:
        raise ValueError(f"object_slots must be an integer in [0, {MAX_OBJECT_SLOTS}], got {_short(k)}")
    if k and obstacles is None and contact is None:
        raise ValueError(f"object_slots={k} needs obstacles or contact (there are no objects to observe)")
    return obstacles, contact, int(k)


def _resolve_spec(scenario, kwargs) -> tuple[str, dict, int]:
    """``(name, merged keyword spec, n_robots)``. For another N than the scenario's, the scenario
    keeps its path and disturbance family but generates a grid formation, a chain graph and start
    poses behind the path's start (documented in the env)."""
    name, base = load_scenario(scenario)
    spec = {**base, **kwargs}
    n_default = checked(base, "n_robots")
    n = checked({"n_robots": n_default, **spec}, "n_robots")
    if n > MAX_ROBOTS:
        raise ValueError(f"n_robots must be at most {MAX_ROBOTS} (the documented limit), got {n}")
    if n != n_default:
        for k in ("formation", "graph", "init_pose"):
            if k in base and k not in kwargs:
                spec.pop(k)
        spec.setdefault("formation", "grid")
        spec.setdefault("graph", "chain")
    return name, spec, n


def _robot(spec, n) -> RobotParams:
    robot = spec.get("robot", default("robot"))
    robot = RobotParams() if robot is None else robot  # Table 1
    if isinstance(robot, dict):
        unknown_r = set(robot) - {"m", "I", "r", "R", "c_v", "c_omega"}
        if unknown_r:
            raise ValueError(f"robot: unknown parameters {sorted(unknown_r)}; known: m, I, r, R, c_v, c_omega")
        robot = RobotParams(**robot)
    if not isinstance(robot, RobotParams):
        raise TypeError(f"robot: expected a dict or RobotParams, got {type(robot).__name__}")
    robot.arrays(n)  # validates per-robot lengths
    return robot


def _graph(spec, n) -> Graph:
    """The graph (``graph``, ``seed_graph``, ``pinned``), its weights bounded."""
    seed_graph = spec.get("seed_graph", default("seed_graph"))
    if isinstance(seed_graph, bool) or not isinstance(seed_graph, (int, np.integer)) or seed_graph < 0:
        raise ValueError(f"seed_graph must be an integer >= 0, got {_short(seed_graph)}")
    graph = make_graph(spec.get("graph", default("graph")), n, rng=np.random.default_rng(seed_graph))
    pinned = spec.get("pinned", default("pinned"))
    if pinned is not None:  # the robots (numbered 1..N) that hear the leader
        idx = np.atleast_1d(np.asarray(pinned))
        if idx.size == 0 or idx.dtype.kind not in "iu" or np.any(idx < 1) or np.any(idx > n) or len(set(idx.tolist())) != idx.size:
            raise ValueError(f"pinned must be distinct robot numbers in 1..{n}, got {_short(pinned)}")
        pin = np.zeros(n)
        pin[idx - 1] = 1.0
        graph = Graph(graph.adjacency, pin, name=graph.name)  # raises unless Assumption 1 still holds
    w = max(float(np.abs(graph.adjacency).max(initial=0.0)), float(np.abs(graph.pinning).max(initial=0.0)))
    if w > MAX_GRAPH_WEIGHT:
        raise ValueError(f"graph: weights must be at most {MAX_GRAPH_WEIGHT:g} (float32 observations), got {w:g}")
    return graph


def _leader(spec) -> LeaderParams:
    leader = spec.get("leader", default("leader"))
    if isinstance(leader, str):
        leader = LeaderParams(mode=leader)
    elif isinstance(leader, dict):
        unknown_l = set(leader) - {f.name for f in dataclasses.fields(LeaderParams)}
        if unknown_l:
            raise ValueError(f"leader: unknown parameters {sorted(unknown_l)}; known: mode, v_s, rho1, rho2, beta_s")
        leader = LeaderParams(**{k: (v if k == "mode" else _num(f"leader: {k}", v)) for k, v in leader.items()})
    if not isinstance(leader, LeaderParams):
        raise TypeError(f"leader: expected 'fixed', 'adaptive', a dict or LeaderParams, got {type(leader).__name__}")
    if "v_s" in spec:
        leader = dataclasses.replace(leader, v_s=checked(spec, "v_s"))
    return leader


def _start(spec, path, offsets, n):
    """``(init_phi, init_pose (N, 3) read-only, init_pose_noise (2,))``."""
    init_phi = checked(spec, "init_phi")
    if not np.isfinite(init_phi):
        raise ValueError(f"init_phi must be finite, got {init_phi!r}")
    _bounded("init_phi", init_phi)
    init_pose = spec.get("init_pose", default("init_pose"))
    if init_pose is None:
        init_pose = default_start_poses(path, offsets, init_phi)
    init_pose = _array("init_pose", init_pose)
    if init_pose.shape != (n, 3) or not np.all(np.isfinite(init_pose)):
        raise ValueError(f"init_pose must be a finite ({n}, 3) array of [x, y, theta], got shape {init_pose.shape}")
    _bounded("init_pose", init_pose)
    init_pose.setflags(write=False)
    noise = _array("init_pose_noise", spec.get("init_pose_noise", default("init_pose_noise"))).reshape(-1)
    if noise.shape != (2,) or np.any(noise < 0) or not np.all(np.isfinite(noise)):
        raise ValueError(f"init_pose_noise must be two values >= 0 (position m, heading rad), got {noise.tolist()}")
    _bounded("init_pose_noise", noise)
    return init_phi, init_pose, noise


def _timing(spec):
    """``(control_dt, physics_dt, max_cycles)``; control_dt a whole multiple of physics_dt."""
    physics_dt, control_dt = checked(spec, "physics_dt"), checked(spec, "control_dt")
    for name, dt in (("physics_dt", physics_dt), ("control_dt", control_dt)):
        if dt < MIN_DT:
            raise ValueError(f"{name} must be at least {MIN_DT:g} s (fftenv.limits.MIN_DT), got {dt!r}")
    ratio = control_dt / physics_dt
    if ratio > MAX_SUBSTEPS * (1 + 1e-9):  # checked before rounding: 1e308 / 1e-3 is inf
        raise ValueError(f"control_dt / physics_dt must be at most {MAX_SUBSTEPS} substeps per step "
                         f"(fftenv.limits.MAX_SUBSTEPS), got {control_dt} / {physics_dt} = {ratio:.6g}")
    if ratio < 1 - 1e-9 or abs(ratio - round(ratio)) > 1e-6 * max(1.0, ratio):
        raise ValueError(f"control_dt must be a whole multiple of physics_dt, got {control_dt} / {physics_dt} = {ratio:.6g}")
    max_cycles = spec.get("max_cycles", default("max_cycles"))
    if max_cycles is None:  # derived: DEFAULT_EPISODE_S of episode, under the same rule as an explicit value
        steps = DEFAULT_EPISODE_S / control_dt
        if steps < 0.5:
            raise ValueError(f"control_dt={control_dt} is longer than the default episode of {DEFAULT_EPISODE_S:g} s "
                             "(max_cycles would be 0); pass max_cycles, or a shorter control_dt")
        max_cycles = int(round(steps)) if steps <= MAX_CYCLES else steps
    else:
        max_cycles = _pos("max_cycles", max_cycles, integer=True)
    max_cycles = check_count("max_cycles", max_cycles, MAX_CYCLES)
    return control_dt, physics_dt, max_cycles


def _modes(spec):
    """``(action_mode, tau_max, obs_mode)``."""
    action_mode = checked(spec, "action_mode")
    tau_max = checked(spec, "tau_max")
    if tau_max is None and action_mode == "velocity":
        raise ValueError("tau_max: the velocity action mode needs torque limits (tau_max=None is for torque mode)")
    obs_mode = checked(spec, "obs_mode")
    return action_mode, tau_max, obs_mode


def min_neighbour_slots(graph, comm) -> int:
    """The largest in-degree over the graph and its switching schedule (the union of its graphs):
    the fewest neighbour slots that hold every in-neighbour a robot can hear."""
    max_in = max([graph.max_in_degree] + ([] if comm is None else [g.max_in_degree for g in comm.topologies]))
    if comm is not None and comm.topologies:
        union = np.maximum.reduce([graph.adjacency, *(g.adjacency for g in comm.topologies)])
        max_in = int((union > 0).sum(axis=1).max(initial=0))
    return max_in


def _neighbour_slots(spec, graph, comm) -> int:
    """K: ``neighbour_slots``, at least the largest in-degree over the graph and its schedule."""
    k_slots = spec.get("neighbour_slots", default("neighbour_slots"))
    max_in = min_neighbour_slots(graph, comm)
    k_slots = max(1, max_in) if k_slots is None else _pos("neighbour_slots", k_slots, integer=True)
    if k_slots > MAX_NEIGHBOUR_SLOTS:
        raise ValueError(f"neighbour_slots must be at most {MAX_NEIGHBOUR_SLOTS} (the documented limit), got {k_slots}")
    if k_slots < max_in:
        where = " (over its switching schedule)" if comm is not None and comm.topologies else ""
        raise ValueError(f"neighbour_slots={k_slots} is less than the graph's largest in-degree {max_in}{where}")
    return k_slots
