"""The PettingZoo ParallelEnv: a thin orchestrator around :class:`~fftenv.simulator.FormationSim`."""

from __future__ import annotations

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import ParallelEnv

from .config import ENV_KWARGS, make_config
from .infos import INFO_FIELDS, STATE_GLOBAL_FIELDS, STATE_ROBOT_FIELDS, info_arrays, global_state, state_bounds, \
    state_layout, termination_reason
from .keywords import arguments_table, param
from .observations import MESSAGE_FIELDS, OWN_FIELDS, SLOT_FIELDS, layout
from .rendering import Renderer
from .simulator import FormationSim
from .spaces import action_space, observation_space
from .obstacles import OBJECT_FIELDS
from .termination import termination_table
from .validation import ResetNeeded, as_real_array, check_kwargs, check_options, check_seed

__all__ = ["PathFormationEnv", "check_actions"]


def check_actions(actions, agents, out: np.ndarray) -> np.ndarray:
    """Validate an action dict against the live ``agents`` and write it into ``out (N, 2)``."""
    if not isinstance(actions, dict):
        raise TypeError(f"actions must be a dict {{agent: array of shape (2,)}}, got {type(actions).__name__}")
    missing = [a for a in agents if a not in actions]
    extra = [a for a in actions if a not in agents]
    if missing or extra:
        raise ValueError(f"actions: missing agents {missing}, unknown or finished agents {extra}; live agents: {agents}")
    checked = [as_real_array(actions[a], (2,), f"actions[{a!r}]") for a in agents]  # all, before any write
    out[:len(agents)] = checked
    return out


class PathFormationEnv(ParallelEnv):
    """
    | Import             | `from fftenv import path_formation_v1` |
    |--------------------|----------------------------------------|
    | Actions            | Continuous |
    | Parallel API       | Yes |
    | Manual Control     | No |
    | Agents             | `agents = ['robot_1', ..., 'robot_N']` (N = n_robots, 4 in "paper") |
    | Agents             | N |
    | Action Shape       | (2,) |
    | Action Values      | [-1, 1] (`tau_max=None`: (-inf, inf), torques in N m) |
    | Observation Shape  | (15 + 7 K,), K = neighbour_slots (+2 with `obs_mode="full"`, +5 per object slot, +K with `obs_messages`) |
    | Observation Values | (-inf, inf); theta in [-pi, pi], cos/sin in [-1, 1], masks in [0, 1] |
    | State Shape        | (10 N + 3,) |
    | State Values       | (-inf, inf); cos/sin in [-1, 1], time_fraction in [0, 1] |

    ## Description

    N unicycle robots with torque-level dynamics and external disturbances follow a virtual
    leader that moves along a parameterized path ``p_r(phi)``, keeping the formation offsets
    ``p_id``, over a directed communication graph (Fan et al., *Path-Guided Finite-Time
    Formation Control of Nonholonomic Mobile Robots Based on an Extended State Observer*,
    Appl. Sci. 2022). Robot i follows (1)-(2):
    ``x' = v cos(theta), y' = v sin(theta), theta' = omega,
    m v' = f_v + (r/2) tau_v + d_v, I omega' = f_omega + r/(2R) tau_omega + d_omega``.
    The default scenario ``"paper"`` is Section 4: 4 robots, the circle
    ``p_r = [10 sin(phi/2), 10 cos(phi/2)]``, the square formation, a chain graph in which only
    robot 1 hears the leader, the four disturbance functions, and the adaptive leader of (27).

    ## Action Space

    Per agent a ``Box(-1, 1, (2,), float32)``.
    ``action_mode="torque"`` (default): ``(tau_v, tau_omega) = a * tau_max`` with
    ``tau_max = {tau_max}`` N m; with ``tau_max=None`` the action is the raw torque in N m,
    ``Box(-inf, inf)``, unsaturated (the paper's reproduction). ``action_mode="velocity"``:
    ``(v_cmd, omega_cmd) = a * velocity_limits`` (default ``{velocity_limits}``: m/s, rad/s), tracked by an
    inner loop ``tau = k (cmd - vel) / a_{1,2}`` (``k = inner_loop_gain``, on the true
    velocities, saturated at ``tau_max``) evaluated at every physics step.
    Out-of-range finite actions are clipped to ``[-1, 1]`` and counted in
    ``infos[agent]["n_clipped"]``; non-finite actions, wrong shapes and wrong or missing agent
    names raise ``ValueError``.

    ## Observation Space

    Per agent a ``Box(..., (D,), float32)`` with ``D = 15 + 7 K (+ 2 in "full" mode) (+ 5 object_slots)
    (+ K with obs_messages)``, where ``K = neighbour_slots`` (default: the graph's largest in-degree, at
    least 1). Robot i sees only what the graph lets it know: its own measurement, the leader's data if
    ``a_i0 = 1`` and its in-neighbours' relative poses (with ``obs_messages`` also their sent speeds, what
    the paper's controller gets in its messages). ``env.obs_layout`` maps every name to its slice.

    | Num | Name | Observation |
    |-----|------|-------------|
    {own_rows}
    | 15 + 7k + ... | nbr{k}_... | neighbour slot k = 0..K-1 (in-neighbours in increasing index, then padding): |
    {slot_rows}
    | 15 + 7K + 0-1 | v, omega | true ``v_i, omega_i`` (only with ``obs_mode="full"``) |
    | D0 + 5k + ... | obj{k}_... | nearest-object slot k = 0..object_slots-1 (after the rest, ``D0 = 15 + 7 K (+ 2)``; nearest first): |
    {object_rows}
    | D1 + k | nbr{k}_v | with ``obs_messages=True``: {message_v} (``D1 = D0 + 5 object_slots``; last, so every other field keeps its offset) |

    In ``obs_mode="output"`` (default) the velocities are not observed, as in the paper: the
    observer's job is left to the policy. With ``obstacles`` or ``contact`` each robot also sees its
    ``object_slots`` (default 4) nearest objects, the obstacles' discs and (with ``contact.robots``)
    the other robots' footprints, from its measured position; ``env.sim.obstacles`` holds the
    episode's discs ``(1, M, 3)`` (docs/scenarios.md).

    ## Rewards

    Per robot, ``r_i = -control_dt * sum_k w_k c_k - w_failure * [fault]`` with the cost terms
    (each also in ``infos[agent]["reward_<term>"]``, e.g. ``"reward_formation"``):
    ``formation = ||e_i^p||`` (22); ``slot = ||p_i - p_r - p_id||``;
    ``path_speed = |phi' - v_s| = |omega_s|`` (the leader's); ``along_speed = |t . p_i' - |dp_r/dphi| phi'|``
    (t the unit tangent: the robot's own along-path speed error); ``effort = ||tau / tau_ref||^2``;
    ``failure = 1`` on a fault termination. With ``contact`` in mode ``"penalty"`` the reward also
    gets ``-control_dt * penalty`` per step in contact (outside the terms: ``env.sim.contacts``). Default weights ``w = (1.0, 0.5, 1.0, 0.2, 0.01, 10.0)``
    (``reward_weights`` overrides any of them). Multiplying by ``control_dt`` makes a return a
    time integral, comparable between control rates.

    ## Starting State

    Scenario ``"paper"``: the poses of Section 4, ``v = omega = 0``, ``phi = 0``, ``omega_s = 0``.
    Other N (or scenarios without poses): each robot 1 m behind its slot along the path's
    tangent at ``phi(0)``, heading along it. ``init_pose_noise`` adds seeded Gaussian noise.

    ## Episode End

    * Termination: a robot's state stops being finite or exceeds ``1e12`` in magnitude
      (``"non_finite_state"``; the last finite state is returned, and that step's torques are
      discarded), a speed exceeds ``max_speed`` (``"speed_limit"``), or a robot is
      farther than ``arena_radius`` from its slot (``"left_arena"``), or, with ``contact`` in mode
      ``"fail"`` (the default with obstacles), a robot's footprint overlaps an obstacle or another
      robot's (``"collision"``, tested on the true positions after the step); the reason is
      ``infos[agent]["termination_code"]``, a :class:`fftenv.TerminationCode`:

      {termination_table}

      ``fftenv.termination_reason(code)`` and ``env.termination_reason`` give the name
      (``None`` for 0). All robots end together.
    * Truncation: after ``max_cycles`` steps (default: 20 s of simulated time, as in the paper).

    ## Info

    Every value of ``infos[agent]`` is a number or a fixed-shape numeric array, the same keys at
    ``reset`` and ``step`` (``fftenv.infos.INFO_FIELDS``; scalars are Python numbers, whose
    ``np.asarray`` has the dtype below):

    | key | shape | content |
    |-----|-------|---------|
    {info_rows}

    The Gymnasium env stacks each key over the robots (``(N, ...)``), the vector env over
    formations and robots (``(num_envs, N, ...)``). They are for evaluation, baselines and
    critics, and never enter the observation in ``"output"`` mode. With a ``comm`` model the link state of the last
    step (per-slot delivery mask, delays, active-graph weights) is ``env.sim.links()``;
    ``fftenv.messages.LinkMailbox(env.sim)`` routes a controller's messages over the same links.

    ## State

    ``env.state()`` is the global state for a centralised critic (MAPPO and the like):
    ``env.state_space = Box((10 N + 3,), float32)``, from the true state, robot 1 first, then
    the leader (``env.state_layout`` maps ``robot{i}_{name}`` and the leader's names to slices):

    | Num | Name | State |
    |-----|------|-------|
    {state_rows}

    ## Arguments

    ```python
    import fftenv
    env = fftenv.parallel_env(scenario="paper", control_dt=0.02, render_mode="rgb_array")
    ```

    {arguments_table}

    Unknown arguments raise Python's ``TypeError`` (``PathFormationEnv.__init__() got an
    unexpected keyword argument 'x'``); bad values raise ``ValueError`` or ``TypeError`` naming
    the parameter. ``reset(seed)`` takes ``None`` or an integer >= 0; ``step()`` before
    ``reset()`` or after the episode ended, and ``render()`` (with a render mode) or ``state()``
    before ``reset()``, raise :class:`fftenv.ResetNeeded` (a ``RuntimeError``; the same type in
    every view). The env defines no reset options: ``reset(options=...)`` takes ``None`` or a dict
    (another type is a ``TypeError``); the Gymnasium views refuse any key (``ValueError``), the
    PettingZoo views accept and ignore a dict, as PettingZoo's API test requires.
    The imperfections (``sensing``, ``comm``, ``actuation``, ``randomize_robot``; see
    :mod:`fftenv.imperfections` and docs/scenarios.md) change what the robots observe and how
    they actuate; ``infos`` and the rewards keep the true state and the true ``e_p``. Named
    research scenarios: ``fftenv.scenarios.SCENARIOS``.

    ## Version History

    * v1: the integrator carries the heading, the path angle and the disturbance phases as unit
      vectors (the same equations; trajectories differ from v0's within RK4's error, 2e-12 m over
      the paper's 20 s at 20 ms); infos are numbers only (``reward_<term>``, ``termination_code``;
      the name is ``env.termination_reason``); ``state()`` and ``state_space``. Spaces, rewards and
      episode ends are v0's. New keywords only add options (their defaults change nothing).
    * v0: initial version; retired (``path_formation_v0`` and ``fftenv/PathFormation-v0`` raise,
      saying what changed).
    """

    metadata = {"name": "path_formation_v1", "render_modes": ["human", "rgb_array"], "render_fps": 25,
                "is_parallelizable": True}

    def __init__(self, scenario="paper", render_mode=None, **kwargs):
        check_kwargs(f"{type(self).__name__}.__init__", kwargs, ENV_KWARGS)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']} or None, got {render_mode!r}")
        self.config = make_config(scenario, **kwargs)
        self.render_mode = render_mode
        self.sim = FormationSim(self.config, batch_size=1)
        n = self.config.n_robots
        self.possible_agents = [f"robot_{i + 1}" for i in range(n)]
        self.agents = []
        self.obs_layout = layout(self.config.neighbour_slots, self.config.obs_mode, self.config.object_slots,
                                 self.config.obs_messages)
        self._obs_space = observation_space(self.config)
        self._act_space = action_space(self.config)
        self._obs_spaces = {a: self._obs_space for a in self.possible_agents}
        self._act_spaces = {a: self._act_space for a in self.possible_agents}
        self._action_buf = np.zeros((1, n, 2))
        self.np_random, self._np_random_seed = seeding.np_random(None)
        self._renderer = None
        self._needs_reset = True
        self._info_arrays = {}
        self.state_layout = state_layout(n)
        self.state_space = spaces.Box(*state_bounds(n), dtype=np.float32)

    def state(self) -> np.ndarray:
        """The global state ``(10 N + 3,)`` float32 (layout: ``env.state_layout``)."""
        if self._needs_reset:
            raise ResetNeeded("state() called before reset(); call reset() first")
        return global_state(self.sim, self.config.max_cycles)[0]

    @property
    def termination_reason(self) -> str | None:
        """Why the last episode terminated (``None`` if running or truncated); not in infos."""
        return termination_reason(self.sim.code[0])

    @property
    def running(self) -> bool:
        """Whether ``step()`` may be called: reset, and the episode not ended."""
        return not self._needs_reset and bool(self.agents)

    def stacked_infos(self) -> dict[str, np.ndarray]:
        """The last ``reset``/``step``'s infos stacked over the robots, ``{key: (N, ...)}`` (fresh copies:
        what the Gymnasium view returns)."""
        return {k: v.copy() for k, v in self._info_arrays.items()}

    # PettingZoo returns the same space object every call
    def observation_space(self, agent):
        return self._obs_spaces[agent]

    def action_space(self, agent):
        return self._act_spaces[agent]

    @property
    def state_array(self) -> np.ndarray:
        """The true state ``(N, 5)`` (a copy)."""
        return self.sim.s[0].copy()

    def reset(self, seed=None, options=None):
        seed = check_seed(seed)
        check_options(options, strict=False)  # PettingZoo's API: any dict
        if seed is not None:
            self.np_random, self._np_random_seed = seeding.np_random(seed)
        self.sim.reset(self.np_random)
        self.agents = list(self.possible_agents)
        self._needs_reset = False
        if self._renderer is not None:
            self._renderer.clear()
        obs, infos = self._split(self.sim.result(obs_dtype=np.float32))
        if self.render_mode == "human":
            self.render()
        return obs, infos

    def _split(self, res):
        """The simulator's :class:`~fftenv.simulator.StepResult` (of the batch of one) as per-agent dicts."""
        arrs = {k: v[0] for k, v in info_arrays(self.sim, res.e_p, res.terms).items()}  # (N, ...) fresh arrays
        self._info_arrays = arrs  # the Gymnasium view copies these (stacked_infos)
        # per robot: Python numbers for the scalar keys (tolist is the cheapest split), row views for the others
        keys, rows = list(arrs), zip(*[v.tolist() if v.ndim == 1 else list(v) for v in arrs.values()])
        obs = dict(zip(self.agents, res.obs[0]))
        infos = {a: dict(zip(keys, row)) for a, row in zip(self.agents, rows)}
        return obs, infos

    def step(self, actions):
        if not self.running:
            raise ResetNeeded("step() called on an env that is not running; call reset() first")
        check_actions(actions, self.agents, self._action_buf[0])
        res = self.sim.step(self._action_buf, obs_dtype=np.float32)
        obs, infos = self._split(res)
        terminated, truncated = bool(res.terminated[0]), bool(res.truncated[0])
        rewards = dict(zip(self.agents, res.rewards[0].tolist()))
        terminations = dict.fromkeys(self.agents, terminated)
        truncations = dict.fromkeys(self.agents, truncated)
        if self.render_mode == "human":
            self.render()
        if terminated or truncated:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn("You are calling render() without a render_mode; pass render_mode='rgb_array' or 'human'.")
            return None
        if self._needs_reset:
            raise ResetNeeded("render() called before reset(); call reset() first")
        if self._renderer is None:
            self._renderer = Renderer(self.config, mode=self.render_mode)
        return self._renderer.render(self.sim, index=0)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None


def _table_rows(fields, start=0, prefix=""):
    rows, i = [], start
    for name, w, meaning in fields:
        num = str(i) if w == 1 else f"{i}-{i + w - 1}"
        rows.append(f"| {prefix}{num} | {name} | {meaning} |")
        i += w
    return "\n    ".join(rows)


def _info_rows():
    return "\n    ".join(f"| {k} | {shape or '()'} {dt.name} | {meaning} |" for k, shape, dt, meaning in INFO_FIELDS)


PathFormationEnv.__doc__ = (
    PathFormationEnv.__doc__.replace("{own_rows}", _table_rows(OWN_FIELDS))
    .replace("{slot_rows}", _table_rows(SLOT_FIELDS, prefix="15 + 7k + "))
    .replace("{object_rows}", _table_rows(OBJECT_FIELDS, prefix="D0 + 5k + "))
    .replace("{message_v}", MESSAGE_FIELDS[0][2])
    .replace("{info_rows}", _info_rows())
    .replace("{arguments_table}", arguments_table(indent="    ").lstrip())
    .replace("{tau_max}", param("tau_max").default_text)
    .replace("{velocity_limits}", param("velocity_limits").default_text)
    .replace("{termination_table}", termination_table(indent="      ").lstrip())
    .replace("{state_rows}", _table_rows(STATE_ROBOT_FIELDS, prefix="10 (i-1) + ") + "\n    "
             + _table_rows(STATE_GLOBAL_FIELDS, prefix="10 N + ")))
