"""The paper's distributed controller as a policy for ``fftenv``'s parallel env (``torque`` mode).

:class:`PaperController` is a thin layer: observation dict -> ``(B, N, D)`` array -> observers
(7), (15) -> messages along the graph's edges -> guidance (24)-(26) -> dynamic laws (30), (33),
(35) -> action dict. :meth:`PaperController.act_batch` is the batched entry point for B
formations at once (e.g. :class:`fftenv.simulator.FormationSim` with ``batch_size = B``).

Information flow. Robot i uses only

* its own measurement ``(x_i, y_i, theta_i)`` and the observed formation error ``e_i^p`` (22)
  (relative positions over the graph, computed by the env from what robot i senses);
* if it hears the leader (``a_i0 > 0``): the leader's feed-forward ``(dp_r/dphi) v_s``
  (observation ``leader_ff``);
* the messages of its in-neighbours j (``a_ij > 0``): ``(v-hat_j, theta-hat_j)``, which (24)
  needs, routed by a :class:`Mailbox`.

Its model knowledge is the nominal Table 1 parameters (``a1 = r/(2m)``, ``a2 = r/(2 I R)``),
not the env's true (possibly perturbed) ones; pass ``robot=RobotParams(...)`` to override.

Discretization. At each call (time ``t_k``, measurement ``y_k``) the estimates and controls are
computed from the current observer and differentiator states and ``y_k``; the torques are
output (clipped to ``tau_max`` if the env has limits, and normalized to ``[-1, 1]``); then the
observers and the tracking differentiators advance one forward-Euler step of ``control_dt``
with the torque actually applied. The observation's ``theta`` is wrapped to ``[-pi, pi)``; the
controller unwraps it against its previous value.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field, fields, replace

import numpy as np

from fftenv.dynamics import RobotParams
from fftenv.graph import Graph, make_graph
from fftenv.messages import LinkMailbox, Mailbox
from fftenv.numerics import compile_notice
from fftenv.observations import layout

from baselines.control.differentiator import TDParams, TrackingDifferentiator
from baselines.control.laws import ControlGains
from baselines.control.observers import INJECTION_NAMES, ExtendedStateObserver, ObserverGains, canonical_observer
from baselines.control import step as _step_module
from baselines.control.step import (CONTROLLER_ROBOT_DTYPE, RECORD_DTYPE, ControllerConsts, as_record, controller_step,
                                    readable)

__all__ = ["BaselineGains", "GAIN_SETS", "make_gains", "auto_gains", "policy_name", "leader_speed", "PAPER_DT_MAX", "V_MAX_FACTOR",
           "OMEGA_MAX", "Mailbox", "PaperController"]


@dataclass(frozen=True)
class BaselineGains:
    """One complete gain set: observers (7), (15); control laws (24), (30), (33), (35); the
    tracking differentiator (Remark 2); the heading guard ``v_eps`` [m/s] of (25); the guidance
    speed limit ``v_max`` [m/s] and the turn-rate command limit ``omega_max`` [rad/s] on (33)
    (``None``: off, as in the paper; docs/paper-notes.md B20); ``q_anchor``: the q channel (15) in
    a frame anchored at the robot's last measured position (B21; ``False``: the paper's global
    frame)."""

    name: str = "custom"
    observer: ObserverGains = field(default_factory=ObserverGains)
    control: ControlGains = field(default_factory=ControlGains)
    td: TDParams = field(default_factory=TDParams)
    v_eps: float = 1e-3
    v_max: float | None = None
    omega_max: float | None = None
    q_anchor: bool = False
    note: str = ""

    def __post_init__(self):
        if not (np.isfinite(self.v_eps) and self.v_eps > 0):
            raise ValueError(f"gains: v_eps > 0 violated (v_eps = {self.v_eps!r})")
        if self.v_max is not None and not (np.isfinite(self.v_max) and self.v_max > self.v_eps):
            raise ValueError(f"gains: v_max > v_eps violated (v_max = {self.v_max!r}, v_eps = {self.v_eps!r})")
        if self.omega_max is not None and not (np.isfinite(self.omega_max) and self.omega_max > 0):
            raise ValueError(f"gains: omega_max > 0 violated (omega_max = {self.omega_max!r})")

    def to_dict(self) -> dict:
        out = {"name": self.name, "v_eps": self.v_eps, "v_max": self.v_max, "omega_max": self.omega_max,
               "q_anchor": self.q_anchor}
        for part in ("observer", "control", "td"):
            obj = getattr(self, part)
            out[part] = {f.name: getattr(obj, f.name) for f in fields(obj)}
        return out


#: Named gain sets.
#:
#: ``"paper"``: Section 4 (b = gamma = (90, 2700, 27000), alpha = 0.95, k_p = k_v = 15, k_theta = 5,
#: k_omega = 10, all betas 0.95) with the differentiator at R = 100 (design notes section 7). Needs a
#: control period of a few ms (see docs/paper-notes.md, "control_dt stability").
#:
#: ``"noisy"``: for pose noise (``paper_noisy``: 1 cm, 0.005 rad): ``"rl"`` with the observers' bandwidths
#: scaled (each triple ``(3 w, 3 w^2, w^3)``-like scaled by ``(c, c^2, c^3)``): ``c = 0.3`` for the theta
#: channel (7), ``c = 0.6`` for the q channel (15), ``k_p = 1``, and the anchored q channel (B21). B22 has
#: the measurements.
#:
#: ``"rl"``: for the env's default RL rate (control_dt = 0.02 s) with its torque limits (200, 100) N m.
#: At 50 Hz the paper's observer (w0 = 30 rad/s) and differentiator (R = 100) are unstable under
#: forward Euler (R dt = 2), and a uniformly lower bandwidth leaves a large lag bias
#: (v~ ~ (gamma1/gamma3) sigma_v-dot, design notes section 8) that the followers accumulate along
#: the chain. The FFTESO's injections are about 2.3 (g1) and 5 (g2, g3) times the linear term for
#: |e| in [0.01, 1], so the set divides the w0 = 30 triple (90, 2700, 27000) by (2.3, 5, 5) and
#: rounds: b = gamma = (40, 540, 5400), alpha = 0.95 (the linearized FFTESO then has about the
#: LESO's w0 = 30 bandwidth, about the most forward Euler tolerates at 50 Hz in this loop). The
#: tracking differentiator runs at R = 15 (R dt = 0.3), the guidance at k_p = 2 and the inner loops
#: at k_v = 10, k_theta = 3, k_omega = 6. docs/paper-notes.md (B15) has the measurements.
GAIN_SETS: dict[str, BaselineGains] = {
    "paper": BaselineGains(name="paper", note="Section 4 gains, tracking differentiator R = 100"),
    "rl": BaselineGains(
        name="rl",
        observer=ObserverGains(b1=40.0, b2=540.0, b3=5400.0, gamma1=40.0, gamma2=540.0, gamma3=5400.0, alpha=0.95),
        control=ControlGains(k_p=2.0, k_v=10.0, k_theta=3.0, k_omega=6.0),
        td=TDParams(R=15.0),
        note="RL-rate set: control_dt = 0.02 s, tau_max = (200, 100) N m; b = gamma = (40, 540, 5400), TD R = 15",
    ),
    "noisy": BaselineGains(
        name="noisy",
        observer=ObserverGains(b1=12.0, b2=48.6, b3=145.8, gamma1=24.0, gamma2=194.4, gamma3=1166.4, alpha=0.95),
        control=ControlGains(k_p=1.0, k_v=10.0, k_theta=3.0, k_omega=6.0),
        td=TDParams(R=15.0),
        q_anchor=True,
        note="pose noise about 1 cm / 0.005 rad (paper_noisy), control_dt 5-20 ms: the \"rl\" set with the theta "
             "channel's bandwidth x 0.3 and the q channel's x 0.6, k_p = 1, anchored q channel (B21, B22)",
    ),
}

_PARTS = {"observer": ObserverGains, "control": ControlGains, "td": TDParams}


def _gain(name, value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        raise TypeError(f"gains: {name} must be a number, got {value!r}") from None


def make_gains(spec="paper") -> BaselineGains:
    """A :class:`BaselineGains` from a name in :data:`GAIN_SETS`, an instance, or a flat dict of
    overrides such as ``{"base": "paper", "b1": 60, "k_p": 5, "td_R": 50}`` (differentiator
    fields take a ``td_`` prefix). Unknown names and keys raise ``ValueError``."""
    if isinstance(spec, BaselineGains):
        return spec
    if isinstance(spec, str):
        if spec == "auto":  # resolved from an env's config, which this function does not see
            raise ValueError("gains: 'auto' picks a set for an env: PaperController(gains='auto', env=env) or "
                             "auto_gains(env.config, observer)")
        if spec not in GAIN_SETS:
            raise ValueError(f"gains: unknown gain set {spec!r}; known: ['auto' (the default: chosen for the env), "
                             f"{', '.join(repr(k) for k in sorted(GAIN_SETS))}]")
        return GAIN_SETS[spec]
    if isinstance(spec, dict):
        spec = dict(spec)
        base = make_gains(spec.pop("base", "paper"))
        upd = {part: {} for part in _PARTS}
        top = {}
        for k, v in spec.items():
            if k in ("v_eps", "v_max", "omega_max", "q_anchor", "name", "note"):
                top[k] = v if k in ("name", "note") or v is None else bool(v) if k == "q_anchor" else _gain(k, v)
            elif k.startswith("td_") and k[3:] in {f.name for f in fields(TDParams)}:
                upd["td"][k[3:]] = _gain(k, v)
            else:
                part = next((p for p, cls in _PARTS.items() if p != "td" and k in {f.name for f in fields(cls)}), None)
                if part is None:
                    raise ValueError(f"gains: unknown gain {k!r}")
                upd[part][k] = _gain(k, v)
        parts = {p: replace(getattr(base, p), **u) if u else getattr(base, p) for p, u in upd.items()}
        return replace(base, **parts, name=top.get("name", f"{base.name}+custom"),
                       **{k: v for k, v in top.items() if k != "name"})
    raise TypeError(f"gains: expected a name, a dict or BaselineGains, got {type(spec).__name__}")


#: the coarsest control period [s] at which the ``"paper"`` set holds the formation, per observer
#: (docs/paper-notes.md, "control_dt stability")
PAPER_DT_MAX = {"fftESO": 0.005, "ftESO": 0.003, "lESO": 0.003}
#: ``gains="auto"`` under torque limits: the guidance speed limit ``v_max`` (B20) is this factor
#: times the leader's nominal speed
V_MAX_FACTOR = 1.6
#: ``gains="auto"`` under torque limits: the turn-rate command limit ``omega_max`` [rad/s] (B20)
OMEGA_MAX = 6.0
#: ``gains="auto"`` above ``PAPER_DT_MAX``: the set for coarse control periods
COARSE_SET = "rl"


def leader_speed(config) -> float:
    """The leader's nominal speed ``v_s ||dp_r/dphi||`` [m/s], maximised over the path segment
    one episode travels at ``v_s`` (from ``init_phi``, 200 samples)."""
    lp = config.leader
    phi = config.init_phi + np.linspace(0.0, 1.0, 200) * abs(lp.v_s) * config.horizon
    return float(abs(lp.v_s) * np.linalg.norm(np.asarray(config.path.tangent(phi), dtype=float), axis=-1).max())


_CONFIGS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "configs")


def _study_gains(name: str) -> BaselineGains:
    """A gain set shipped as the result of a tuning study: ``baselines/configs/<name>.json``
    (written by :mod:`baselines.eval.tune`; the study summary is ``<name>.md`` beside it)."""
    with open(os.path.join(_CONFIGS, f"{name}.json"), encoding="utf-8") as fh:
        study = json.load(fh)
    b = study["budget"]
    return make_gains({"base": "paper", **study["best_gains_flat"], "name": name,
                       "note": f"Optuna, {b['trials']} trials on {study['scenario']!r} at control_dt = "
                               f"{study['control_dt']:g} s (baselines/configs/{name}.md)"})


#: ``"tuned_20ms"``: Optuna's best set for the RL rate (20 ms, the env's torque limits, FFTESO; B23),
#: with its own command saturation (v_max, omega_max) and the anchored q channel
GAIN_SETS["tuned_20ms"] = _study_gains("tuned_20ms")
#: ``"tuned_noisy_20ms"``: the same search on ``paper_noisy`` (1 cm / 0.005 rad pose noise), started from ``"noisy"``
GAIN_SETS["tuned_noisy_20ms"] = _study_gains("tuned_noisy_20ms")
#: ``"tuned_energy_20ms"``: the same search for the energy-aware J (IAE + 0.25 normalized effort; Track B)
GAIN_SETS["tuned_energy_20ms"] = _study_gains("tuned_energy_20ms")
#: ``"tuned_fault_20ms"``: the same search under an actuator fault (one robot's torques x 0.3 from 5-15 s; Track B)
GAIN_SETS["tuned_fault_20ms"] = _study_gains("tuned_fault_20ms")
#: ``"tuned_starved_20ms"``: the same search with torque limits (60, 30) N m, a rate limit and a lag (Track B)
GAIN_SETS["tuned_starved_20ms"] = _study_gains("tuned_starved_20ms")


def policy_name(observer: str = "fftESO", gains="auto") -> str:
    """The name the studies and figures give the controller: ``"baseline_<observer>"`` with the
    default ``gains="auto"`` (what "the baseline" means throughout), ``"controller_<observer>_<gains>"``
    with any other named set (``baselines.eval.styles.display_name`` typesets both)."""
    obs = canonical_observer(observer)
    if isinstance(gains, str) and gains == "auto":
        return f"baseline_{obs}"
    return f"controller_{obs}_{gains if isinstance(gains, str) else make_gains(gains).name}"


def auto_gains(config, observer="fftESO") -> BaselineGains:
    """``gains="auto"``: the gain set for the env's ``control_dt`` and ``tau_max`` (and the observer).

    * with pose noise (``config.sensing.noise``, the sensor's data sheet): ``"noisy"`` (B22), or
      ``"tuned_noisy_20ms"`` (B23) for the FFTESO above 5 ms with torque limits;
      else ``control_dt <= PAPER_DT_MAX[observer]`` (5 ms FFTESO, 3 ms FTESO/LESO): ``"paper"``;
      otherwise ``"tuned_20ms"`` for the FFTESO with torque limits (B23; the FTESO and LESO
      diverge with it), else :data:`COARSE_SET`.
    * with torque limits, the command saturation of B20 (unless the set has its own):
      ``v_max = V_MAX_FACTOR * leader_speed`` (4 m/s on the paper's path) and
      ``omega_max = OMEGA_MAX``; with torque limits or pose noise the anchored q channel (B21,
      ``q_anchor=True``). Without limits and noise: exactly the named set (so the paper's
      reproduction, 1 ms and ``tau_max=None``, runs ``"paper"`` itself).
    """
    obs = canonical_observer(observer)
    sensing = getattr(config, "sensing", None)
    noisy = sensing is not None and any(float(v) > 0 for v in sensing.noise)
    limited = config.tau_max is not None
    if noisy:
        coarse = limited and obs == "fftESO" and config.control_dt > PAPER_DT_MAX[obs] + 1e-12
        base = GAIN_SETS["tuned_noisy_20ms" if coarse else "noisy"]
    elif config.control_dt <= PAPER_DT_MAX[obs] + 1e-12:
        base = GAIN_SETS["paper"]
    else:
        base = GAIN_SETS["tuned_20ms" if limited and obs == "fftESO" else COARSE_SET]
    if not limited and not noisy:
        return base
    sat = {}
    if limited and base.v_max is None:
        sat = {"v_max": round(max(V_MAX_FACTOR * leader_speed(config), 1.0), 3), "omega_max": OMEGA_MAX}
    what = "; ".join(x for x in (f"command saturation v_max = {sat['v_max']:g} m/s, omega_max = {OMEGA_MAX:g} rad/s"
                                 if sat else "", "anchored q channel") if x)
    return replace(base, name=f"auto:{base.name}", q_anchor=True, **sat,
                   note=f"{base.name} for control_dt = {config.control_dt:g} s, tau_max = "
                        f"{None if not limited else tuple(config.tau_max)}, pose noise {noisy}; {what}")


def _config_of(env=None, config=None):
    if config is not None:
        return config
    if env is None:
        raise TypeError("PaperController needs env=<fftenv parallel env> or config=<EnvConfig>")
    base = getattr(env, "unwrapped", env)
    for obj in (env, base, getattr(base, "env", None)):
        cfg = getattr(obj, "config", None)
        if cfg is not None:
            return cfg
    raise TypeError(f"PaperController: cannot find an fftenv EnvConfig on {type(env).__name__}")


class PaperController:
    """Fan et al.'s FFTESO-based distributed formation controller as a policy.

    Parameters
    ----------
    observer : {"fftESO", "ftESO", "lESO"}
        The ESO of both channels: the paper's FFTESO (7), (15), the FTESO of ref. [26] or the
        LESO of ref. [29] (see :mod:`baselines.control.observers`).
    gains : str, dict or BaselineGains
        ``"auto"`` (default): chosen from the env's ``control_dt``, ``tau_max`` and the leader's
        speed (:func:`auto_gains`; ``"paper"`` itself for the paper's 1 ms, unlimited run);
        ``"paper"`` (Section 4), ``"rl"`` (for control_dt = 0.02 s with torque limits), another
        name in :data:`GAIN_SETS`, or overrides (see :func:`make_gains`). A list or tuple of such
        sets gives per-formation gains: formation b of :meth:`act_batch` runs set b (so B must be
        the list's length; the sets must agree on ``q_anchor``); ``gains`` is then the first set and
        ``formation_gains`` the tuple (``None`` with one set for all formations).
    env, config
        The fftenv env (or its ``EnvConfig``): the graph, the observation layout, ``control_dt``
        and ``tau_max`` are read from it. The env must be in ``action_mode="torque"``.
    graph : Graph or dict, optional
        The communication graph the controller believes in (default: the env's).
    robot : RobotParams, optional
        Model knowledge for ``a1, a2`` (default: nominal Table 1, whatever the env simulates).
    control_dt : float, optional
        Integration step of observers and differentiators (default: the env's ``control_dt``).
    observer_init : {"measurement", "zero"}
        Initial estimates (see :class:`~baselines.control.observers.ExtendedStateObserver`).
    mailbox : callable, optional
        ``mailbox(adjacency) -> Mailbox``, to model imperfect links. Default: ideal links, or,
        when the env has a ``comm`` model (delay, dropout, switching) and ``env`` is given,
        :class:`fftenv.messages.LinkMailbox`, which replays the env's link realization.

    The control step is one call of :func:`baselines.control.step.controller_step` (compiled by numba;
    interpreted, slowly, without it), which composes the functions of
    :mod:`baselines.control.observers`, :mod:`baselines.control.laws` and
    :mod:`baselines.control.differentiator`. Its state stays in ``eso`` and ``td``, so code outside
    may read and correct it (``eso.correct``). The ideal :class:`Mailbox` is routed inside the
    step; any other (e.g. ``LinkMailbox`` with delays and dropouts) has its ``deliver`` called
    once per step and the inbox passed in; a mailbox with ``correct_observation(obs, layout)``
    (:class:`~baselines.control.predictor.PredictorMailbox`) also rewrites the step's observation
    after its ``deliver``.

    Examples
    --------
    >>> import fftenv
    >>> from baselines import PaperController
    >>> env = fftenv.parallel_env(scenario="paper", control_dt=1e-3, physics_dt=1e-3, tau_max=None)
    >>> ctrl = PaperController("fftESO", gains="paper", env=env)
    >>> obs, infos = env.reset(seed=0); ctrl.reset(seed=0)
    >>> obs, rew, term, trunc, infos = env.step(ctrl.act(obs, infos))
    """

    def __init__(self, observer: str = "fftESO", gains="auto", *, env=None, config=None, graph=None,
                 robot: RobotParams | None = None, control_dt: float | None = None,
                 observer_init: str = "measurement", mailbox=None):
        cfg = _config_of(env, config)
        if cfg.action_mode != "torque":
            raise ValueError(f"PaperController drives the env's 'torque' action mode, got action_mode={cfg.action_mode!r}")
        self.config = cfg
        compile_notice("the paper's controller", "5-20", _step_module)
        self.observer_name = canonical_observer(observer)
        resolve = lambda g: auto_gains(cfg, self.observer_name) if isinstance(g, str) and g == "auto" \
            else make_gains(g)  # noqa: E731
        self.formation_gains = None
        if isinstance(gains, (list, tuple)):
            if not gains:
                raise ValueError("gains: a per-formation list needs at least one gain set, got []")
            self.formation_gains = tuple(resolve(g) for g in gains)
            if len({g.q_anchor for g in self.formation_gains}) > 1:  # the anchor rewrites the step's inputs
                raise ValueError("gains: per-formation gain sets must agree on q_anchor, got "
                                 f"{sorted({g.q_anchor for g in self.formation_gains})}")
            self.gains = self.formation_gains[0]
        else:
            self.gains = resolve(gains)
        for g in self.formation_gains or (self.gains,):
            g.observer.check(self.observer_name)
        self.N = cfg.n_robots
        self.agents = [f"robot_{i + 1}" for i in range(self.N)]
        if env is not None and getattr(env, "possible_agents", None):
            self.agents = list(env.possible_agents)
        g = cfg.graph if graph is None else make_graph(graph, self.N)
        self.graph: Graph = g
        self.a_i0 = np.asarray(g.pinning, dtype=float)  # (N,)
        self.s = np.asarray(g.s, dtype=float)  # (N,) s_i = sum_j a_ij + a_i0
        if mailbox is None and graph is None and getattr(cfg, "comm", None) is not None:
            # the env's imperfect links (delay, dropout, switching): route messages like its observations
            sim = getattr(getattr(env, "unwrapped", env), "sim", None)
            if sim is not None and hasattr(sim, "links"):
                mailbox = lambda adjacency: LinkMailbox(sim)  # noqa: E731
        self.mailbox = (mailbox or Mailbox)(g.adjacency)
        self.L = layout(cfg.neighbour_slots, cfg.obs_mode)
        self.dt = float(cfg.control_dt if control_dt is None else control_dt)
        if not (np.isfinite(self.dt) and self.dt > 0):
            raise ValueError(f"control_dt must be > 0, got {control_dt!r}")
        self.tau_max = None if cfg.tau_max is None else np.asarray(cfg.tau_max, dtype=float)
        p = (robot if robot is not None else RobotParams()).arrays(self.N)
        self.a1, self.a2 = p["a1"], p["a2"]  # (N,) nominal model knowledge of (5)-(6)
        self.observer_init = observer_init
        self._consts_cache = None  # the step's constants (see _consts)
        # the env's simulator, to see a new episode start when act() gets no infos
        self._sim = getattr(getattr(env, "unwrapped", env), "sim", None) if env is not None else None
        self.reset()

    # ---------------------------------------------------------------- state
    def reset(self, seed=None, index=None) -> None:
        """Forget the state; it is initialised from the next measurement. ``index`` (boolean
        ``(B,)`` or ints) re-initialises only those formations of a batch at the next call.
        ``seed`` is accepted for the policy interface (the controller is deterministic)."""
        if index is not None and getattr(self, "eso", None) is not None and self.eso.initialized:
            mask = np.zeros(self._B, dtype=bool)
            mask[index] = True
            self._pending = mask if self._pending is None else (self._pending | mask)
            return
        g = self.gains
        self.eso = ExtendedStateObserver(self.observer_name, g.observer, self.a1, self.a2, init=self.observer_init)
        self.td = TrackingDifferentiator(g.td)  # v_id, theta_id, omega_id stacked: (3, B, N)
        self.mailbox.reset()
        self._B = None
        self._pending = None
        self._theta_prev = None  # unwrapped measured heading at the last call
        self._theta_id_prev = None
        self._last: dict[str, np.ndarray] | None = {}
        self._rec = None  # the record of the last call: (ESO state at t_k, RECORD_DTYPE array)
        self._thp = None  # (_theta_prev, _theta_id_prev) stacked (2, B, N), and the two views
        self._no_fresh = None
        self._t_act = None  # the env time of the last act() call

    # ---------------------------------------------------------------- the control step
    def _field(self, obs, name):
        sl = self.L[name]
        return obs[..., sl][..., 0] if sl.stop - sl.start == 1 else obs[..., sl]

    def act_batch(self, obs: np.ndarray) -> np.ndarray:
        """Actions ``(B, N, 2)`` for observations ``(B, N, D)`` of B formations (the env's layout).

        Returns normalized actions ``tau / tau_max`` in ``[-1, 1]`` when the env has torque
        limits, raw torques [N m] otherwise.
        """
        obs = np.asarray(obs, dtype=float)
        if obs.ndim != 3 or obs.shape[1] != self.N:
            raise ValueError(f"act_batch: observations must be (B, {self.N}, D), got {obs.shape}")
        if self.gains.q_anchor:
            obs = self._anchor_q(obs)
        return self._step(obs)

    def _anchor_q(self, obs: np.ndarray) -> np.ndarray:
        """B21: the q channel (15) in a frame anchored at the last measured position ``a_i``.

        ``q_i = (p_i - a_i) . [cos theta_i, sin theta_i]``. Each step the anchor moves to the new
        measurement ``p_i(t_k)`` and ``q-hat`` is shifted by ``-(p_i(t_k) - a_i) . [cos, sin](theta-hat_i)``
        (the filtered heading), so the observers see ``x = y = 0``: the measured ``q`` is 0 and
        the lever ``-x sin(theta) + y cos(theta)`` of (15) vanishes. The heading noise then enters
        ``q`` scaled by one step's travel instead of by the distance to the origin (about 10 m on
        the paper's path), and forward Euler no longer integrates the lever term
        ``omega-hat (-x sin + y cos)``. It only rewrites the step's inputs."""
        ix, iy = self.L["x"].start, self.L["y"].start
        p = obs[..., [ix, iy]]
        if getattr(self, "_anchor", None) is not None and self._B == obs.shape[0] and self.eso.initialized:
            d = p - self._anchor
            th = self.eso.theta_hat
            # (15) q-hat in the new frame; re-initialised formations (reset(index=...)) start at q-hat = 0 anyway
            self.eso.correct(q_hat=-(d[..., 0] * np.cos(th) + d[..., 1] * np.sin(th)))
        self._anchor = p
        obs = obs.copy()
        obs[..., ix] = 0.0
        obs[..., iy] = 0.0
        return obs

    def _consts(self):
        """``(ControllerConsts, robot records, ControllerConsts with route = True, and two placeholders for the
        unused array arguments)``; rebuilt when one of the attributes they come from was reassigned."""
        cached = self._consts_cache
        if cached is not None:
            s = cached[0]
            if (s[0] is self.gains and s[1] is self.dt and s[2] is self.tau_max and s[3] is self.a1 and s[4] is self.a2
                    and s[5] is self.a_i0 and s[6] is self.s and s[7] is self.observer_name and s[8] is self.L
                    and s[9] is self.formation_gains):
                return cached[1]
        src = (self.gains, self.dt, self.tau_max, self.a1, self.a2, self.a_i0, self.s, self.observer_name, self.L,
               self.formation_gains)
        lim = self.tau_max is not None
        tm = self.tau_max if lim else np.full(2, np.inf)
        L = self.L

        def step_consts(g):
            return ControllerConsts(eso=g.observer.consts(self.observer_name), ctl=g.control.consts(), td=g.td.consts(),
                              v_eps=float(g.v_eps), v_max=np.inf if g.v_max is None else float(g.v_max),
                              omega_max=np.inf if g.omega_max is None else float(g.omega_max), dt=float(self.dt),
                              limited=bool(lim), tau_max_v=float(tm[0]), tau_max_omega=float(tm[1]), route=False,
                              i_x=L["x"].start, i_y=L["y"].start, i_theta=L["theta"].start, i_e_p=L["e_p"].start,
                              i_leader_ff=L["leader_ff"].start)

        rob = np.empty(self.N, CONTROLLER_ROBOT_DTYPE)
        for name, v in (("a_i0", self.a_i0), ("s_i", self.s), ("a1", self.a1), ("a2", self.a2)):
            rob[name] = np.broadcast_to(np.asarray(v, dtype=float), (self.N,))
        rob = readable(rob)
        if self.formation_gains is None:
            sc = step_consts(self.gains)
            plain, routed = as_record(sc), as_record(sc._replace(route=True))
        else:  # (B,) records: formation b reads record b
            scs = [step_consts(g) for g in self.formation_gains]
            plain = readable(np.concatenate([as_record(sc) for sc in scs]))
            routed = readable(np.concatenate([as_record(sc._replace(route=True)) for sc in scs]))
        consts = (plain, rob, routed, np.zeros((1, 1, 1)), np.zeros((1, 1), dtype=np.int64))
        self._consts_cache = (src, consts)
        return consts

    def _step(self, obs: np.ndarray) -> np.ndarray:
        """The control step: (re-)initialise the observers of new formations, then one call of
        :func:`~baselines.control.step.controller_step`; the state stays in ``eso``, ``td``,
        ``_theta_prev`` and ``_theta_id_prev``."""
        args = self.step_inputs(obs)
        controller_step(*args)
        self.step_commit(*args[3:7], *args[13:])
        return args[-1]

    def step_inputs(self, obs: np.ndarray) -> tuple:
        """The arguments of :func:`~baselines.control.step.controller_step` for observations ``(B, N, D)``
        (new formations' observers initialised from them), its outputs freshly allocated:
        ``(consts, rob, obs, z, tz1, tz2, thp, fresh, slots, mask, wts, in_v, in_th, zn, tdn, stn, rec, inj,
        act)``. With an ideal :class:`Mailbox` ``consts`` routes the messages itself (``route``)."""
        sc, rob, sc_route, dummy3, dummy_slots = self._consts()
        obs = np.ascontiguousarray(obs)
        B, N = obs.shape[0], self.N
        if self.formation_gains is not None and B != len(self.formation_gains):
            raise ValueError(f"act_batch: {len(self.formation_gains)} per-formation gain sets need B = "
                             f"{len(self.formation_gains)} formations, got B = {B}")
        L = self.L
        fresh = None
        if self._B is None or B != self._B:
            self.reset()
            self._B = B
            th_w = np.array(obs[..., L["theta"].start])
            self.eso.initialize(obs[..., L["x"].start], obs[..., L["y"].start], th_w)
            self.td.load_state(np.zeros((3, B, N)), np.zeros((3, B, N)))
            self._theta_prev, self._theta_id_prev = th_w, th_w.copy()  # not read: every formation is fresh
            fresh = np.ones(B, dtype=np.uint8)
        elif self._pending is not None and self._pending.any():
            idx = self._pending
            self.eso.initialize(obs[..., L["x"].start], obs[..., L["y"].start], np.array(obs[..., L["theta"].start]),
                                index=idx)
            fresh = idx.astype(np.uint8)
        self._pending = None
        if fresh is None:
            fresh = self._no_fresh
            if fresh is None or fresh.shape[0] != B:
                fresh = self._no_fresh = np.zeros(B, dtype=np.uint8)
        eso, td, mb = self.eso, self.td, self.mailbox
        c = np.ascontiguousarray
        z = c(eso.z, dtype=float)
        thp = self._thp  # (stn, stn[0], stn[1]) of the last call
        if thp is not None and self._theta_prev is thp[1] and self._theta_id_prev is thp[2]:
            thp = thp[0]
        else:  # initialised above, or set from outside
            thp = np.stack((np.broadcast_to(self._theta_prev, (B, N)), np.broadcast_to(self._theta_id_prev, (B, N)))).astype(float)
        if type(mb) is Mailbox:  # ideal links: routed in the kernel
            slots, mask, wts, in_v, in_th, c_ = mb.slots, mb.mask, mb.weights[None], dummy3, dummy3, sc_route
        else:  # any other mailbox (delays, dropouts, ...): its deliver, once per step
            inbox = mb.deliver({"v_hat": z[1, 1], "theta_hat": z[0, 0]})
            correct = getattr(mb, "correct_observation", None)  # a mailbox that compensates the links' delays
            if correct is not None:
                obs = np.ascontiguousarray(correct(obs, L))
            in_v, in_th = c(inbox["v_hat"], dtype=float), c(inbox["theta_hat"], dtype=float)
            wts = c(np.broadcast_to(np.asarray(mb.weights, dtype=float), in_v.shape), dtype=float)
            slots, mask, c_ = dummy_slots, dummy3[0], sc
        zn = np.empty((3, 2, B, N))
        tdn = np.empty((2, 3, B, N))
        stn = np.empty((2, B, N))
        rec = readable(np.empty((B, N), RECORD_DTYPE))
        inj = np.empty((8, B, N))
        act = np.empty((B, N, 2))
        return (c_, rob, obs, z, c(td.z1, dtype=float), c(td.z2, dtype=float), thp, fresh, slots, mask, wts, in_v,
                in_th, zn, tdn, stn, rec, inj, act)

    def step_commit(self, z, tz1, tz2, thp, zn, tdn, stn, rec, inj, act=None) -> None:
        """Take the new state of a :func:`~baselines.control.step.controller_step` call (``z .. thp``: its
        inputs, ``zn .. inj``: its outputs; arrays the controller keeps)."""
        self.eso.load_state(zn, injections=lambda: dict(zip(INJECTION_NAMES, inj)))  # built when read
        self.td.load_state(tdn[0], tdn[1])
        self._theta_prev, self._theta_id_prev = stn[0], stn[1]
        self._thp = (stn, self._theta_prev, self._theta_id_prev)
        self._last, self._rec = None, (z, rec)

    def _record(self) -> dict:
        """The last call's record (``commands()``), built on demand."""
        if self._last is None:
            z, rec = self._rec
            pair = lambda a, b: np.stack((rec[a], rec[b]), axis=-1)  # noqa: E731
            self._last = {**self._z_estimates(z), "vartheta_id": pair("vartheta_x", "vartheta_y"),
                          "nbr_sum": pair("nbr_x", "nbr_y"),
                          **{k: rec[k].copy() for k in ("v_id", "theta_id", "omega_id", "v_id_dot", "theta_id_dot",
                                                        "omega_id_dot", "e_v", "e_theta", "e_omega")},
                          "tau_raw": pair("tau_raw_v", "tau_raw_omega"), "tau": pair("tau_v", "tau_omega")}
        return self._last

    @staticmethod
    def _z_estimates(z) -> dict:
        return {"theta_hat": z[0, 0], "omega_hat": z[1, 0], "sigma_omega_hat": z[2, 0],
                "q_hat": z[0, 1], "v_hat": z[1, 1], "sigma_v_hat": z[2, 1]}

    def act(self, observations: dict, infos: dict | None = None) -> dict:
        """``{agent: obs (D,)} -> {agent: action (2,)}`` for a single env. Of ``infos`` only the
        time ``t`` is read (the controller never sees the true state): when it does not advance
        past the last call's (the env was reset), the controller resets itself, so one controller
        can drive episode after episode. Without infos, the time of the env given at construction
        is read."""
        t = self._episode_time(infos)
        if t is not None and self._t_act is not None and t <= self._t_act:
            self.reset()  # a new episode: the state of the last one must not carry over
        obs = np.stack([np.asarray(observations[a], dtype=float) for a in self.agents])[None]
        act = self.act_batch(obs)[0]
        self._t_act = t
        return {a: act[i] for i, a in enumerate(self.agents)}

    def _episode_time(self, infos) -> float | None:
        if infos:
            first = infos.get(self.agents[0])
            if isinstance(first, dict) and "t" in first:
                return float(first["t"])
        sim = self._sim
        if sim is not None and getattr(sim, "t", None) is not None and np.size(sim.t) == 1:
            return float(np.reshape(sim.t, -1)[0])
        return None

    __call__ = act

    # ---------------------------------------------------------------- introspection
    def estimates(self, which: str = "last") -> dict[str, np.ndarray]:
        """Velocity and disturbance estimates, each ``(B, N)``: ``v_hat, omega_hat, sigma_v_hat,
        sigma_omega_hat, theta_hat, q_hat``. ``which="last"``: those used at the last call (time
        ``t_k``); ``"current"``: the observer state after the last advance, i.e. the estimates
        at ``t_k + control_dt`` that the next call will use."""
        keys = ("v_hat", "omega_hat", "sigma_v_hat", "sigma_omega_hat", "theta_hat", "q_hat")
        if which == "current":
            return {k: getattr(self.eso, k).copy() for k in keys} if self.eso.initialized else {}
        if which != "last":
            raise ValueError(f"estimates: which must be 'last' or 'current', got {which!r}")
        if self._last is None:  # the ESO state at t_k
            return self._z_estimates(self._rec[0])
        return {k: self._last[k] for k in keys} if self._last else {}

    def commands(self) -> dict[str, np.ndarray]:
        """The virtual commands and tracking errors of the last call: ``vartheta_id (B, N, 2)``,
        ``nbr_sum (B, N, 2)`` (the neighbour term of (24)), ``v_id, theta_id, omega_id``, their
        derivative estimates, ``e_v, e_theta, e_omega``, ``tau_raw`` and ``tau`` ``(B, N, 2)``."""
        return dict(self._record())

    def __repr__(self):
        names = self.gains.name if self.formation_gains is None else [g.name for g in self.formation_gains]
        return (f"PaperController(observer={self.observer_name!r}, gains={names!r}, N={self.N}, "
                f"control_dt={self.dt}, tau_max={None if self.tau_max is None else self.tau_max.tolist()})")

