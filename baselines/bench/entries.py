"""What an entry declares beside its scores: its budget and the information it used.

Derived from the policy spec (and, for a training folder, from its ``config.json`` and
``timing.json``), overridable with ``--budget`` and ``--information`` for anything the runner
cannot see (an external library's checkpoint, a hand-tuned set).
"""

from __future__ import annotations

import json
import os

from baselines.cli import read_json
from baselines.bench.adapters import load_exported
from baselines.bench.gate import read_gate
from baselines.bench.policies import describe_spec

__all__ = ["search_budget", "with_search", "CONTROLLER_BUDGETS", "ADDON_BUDGETS", "run_name", "default_budget", "default_information", "BUDGET_TRACKS"]

#: the budget tracks of docs/benchmark.md: training or tuning transitions (robot transitions)
BUDGET_TRACKS = ("3M", "unlimited")
#: how each gain set was obtained (baselines/configs/*.md, docs/paper-notes.md B20-B23)
CONTROLLER_BUDGETS = {
    "auto": {"tuning_trials": 908, "wall_s": 1819.0, "env_steps": 18_271_000, "budget_track": "unlimited",
             "how": "Optuna TPE over the gains at 20 ms with torque limits (baselines/configs/tuned_20ms.md: 908 trials, "
                    "91 355 simulated s = 18.3M robot transitions, tuning seeds 0-4); 'noisy' under pose noise"},
    "paper": {"tuning_trials": 0, "wall_s": None, "env_steps": 0, "budget_track": "3M",
              "how": "the paper's published gains (Section 4), for 1 ms without torque limits"},
    "rl": {"tuning_trials": 0, "wall_s": None, "env_steps": 0, "budget_track": "3M",
           "how": "hand-designed for 20 ms with torque limits (docs/paper-notes.md)"},
    "tuned_energy_20ms": {"tuning_trials": 60, "wall_s": 305.0, "env_steps": 628_400, "budget_track": "unlimited",
                          "how": "Optuna TPE from 'tuned_20ms' (itself 18.3M robot transitions) on energy-aware-v1's J "
                                 "(baselines/configs/tuned_energy_20ms.md: 60 trials, 3 142 simulated s = 0.63M robot "
                                 "transitions, training seeds 0-2)"},
    "tuned_fault_20ms": {"tuning_trials": 110, "wall_s": 656.0, "env_steps": 1_598_600, "budget_track": "unlimited",
                         "how": "Optuna TPE from 'tuned_20ms' (itself 18.3M robot transitions) under actuator-fault-v1's "
                                "fault, two studies, the better on the validation seeds kept "
                                "(baselines/configs/tuned_fault_20ms.md: 110 trials, 7 993 simulated s = 1.60M robot "
                                "transitions, training seeds 0-4)"},
    "tuned_starved_20ms": {"tuning_trials": 50, "wall_s": 185.0, "env_steps": 870_000, "budget_track": "unlimited",
                           "how": "Optuna TPE from 'tuned_fault_20ms' (itself from 'tuned_20ms') under torque-starved-v1's "
                                  "actuators, gains and command saturation (the governor) together "
                                  "(baselines/configs/tuned_starved_20ms.md: 50 trials, 4 350 simulated s = 0.87M robot "
                                  "transitions, training seeds 0-4)"},
}
#: what an add-on's design cost beyond its gain set's tuning (baselines.bench.policies.ADDONS)
ADDON_BUDGETS = {
    "predictor": {"tuning_trials": 0, "env_steps": 0, "how": "no parameters (dead reckoning over the packets' age)"},
    "governor": {"tuning_trials": 16, "env_steps": 2_048_000, "wall_s": 220.0,
                 "how": "a 4 x 4 grid of (v_margin, t_omega) on torque-starved-v1's training seeds 0-31 (512 episodes, "
                        "10 240 simulated s = 2.05M robot transitions; baselines.control.governor.GOVERNOR)"},
    "cbf": {"tuning_trials": 109, "env_steps": 31_744_000, "wall_s": 361.0,
            "how": "a grid of 104 (lookahead, lam, margin) sets on obstacle-corridor-v1's training seeds 0-63, the best 5 "
                   "on training seeds 64-319 (7 936 episodes, at most 158 720 simulated s = 31.7M robot transitions; "
                   "baselines.control.cbf.CBF_PARAMS)"},
}
_CONTROLLER_INFO = {"observation": "fftenv observation (measured own pose, path feed-forward, neighbours' received poses)",
                    "messages": "in-neighbours' v_hat_j, theta_hat_j through the env's links (LinkMailbox)"}


def _run_cfg(run_dir):
    return read_json(os.path.join(run_dir, "config.json"), "run config")


def _exported_training(d: dict) -> dict:
    """``training`` of an exported folder's ``policy.json`` (``{}`` when it has none)."""
    t = load_exported(d["folder"], d["kind"])[0].get("training")
    return t if isinstance(t, dict) else {}


_EXPORT_INFO = {"benchmarl": "the fftenv observation as the env returns it (no normalisation)",
                "rllib": "the fftenv observation through RLlib's MeanStdFilter (running statistics per robot, "
                         "frozen at export)"}


def run_name(spec: str, index: int) -> str:
    """``seed_K``: a training folder's seed (or an exported policy's training seed), else the
    spec's position on the command line."""
    d = describe_spec(spec)
    if d["kind"] == "sb3":
        return f"seed_{int(_run_cfg(d['run_dir'])['seed'])}"
    if d["kind"] in ("benchmarl", "rllib"):
        seed = _exported_training(d).get("seed")
        if isinstance(seed, int) and not isinstance(seed, bool):
            return f"seed_{seed}"
    return f"seed_{index}"


def default_budget(spec: str, hw: str) -> dict:
    d = describe_spec(spec)
    if d["kind"] in ("zero", "random"):
        return {"env_steps": 0, "wall_s": 0.0, "hardware": None, "tuning_trials": 0, "budget_track": "3M"}
    if d["kind"] == "reference":
        return {"env_steps": None, "wall_s": None, "hardware": None, "tuning_trials": None, "budget_track": "unlimited",
                "how": "per task: the reference.policy and reference.tuning_budget of each task file"}
    if d["kind"] == "controller":
        b = dict(CONTROLLER_BUDGETS.get(d["gains"], {"tuning_trials": None, "wall_s": None, "env_steps": None,
                                                      "budget_track": "unlimited", "how": "not declared"}))
        b["hardware"] = "2 shared cores (Intel Xeon, AVX-512)" if d["gains"] == "auto" else None
        if d["gains"].startswith("tuned_") and d["gains"] != "tuned_20ms":
            b["hardware"] = "AMD EPYC, 2 cores shared with other jobs"
        for a in d.get("add_ons", {}):
            extra = ADDON_BUDGETS[a]
            b["how"] = f"{b.get('how')}; + {a}: {extra['how']}"
            for k in ("tuning_trials", "env_steps", "wall_s"):
                if k in extra and b.get(k) is not None:
                    b[k] = b[k] + extra[k]
        return b
    if d["kind"] == "sb3":
        cfg = _run_cfg(d["run_dir"])
        timing_path = os.path.join(d["run_dir"], "timing.json")
        timing = read_json(timing_path, "timing") if os.path.exists(timing_path) else {}
        steps, wall = int(cfg.get("timesteps", 0)), timing.get("wall_total_s")
        task = cfg.get("task") or "the nominal task"
        cmd = str(cfg.get("command") or "").split()  # the config file the run was started with
        src = os.path.basename(cmd[cmd.index("--config") + 1]) if "--config" in cmd[:-1] else f"{cfg.get('algo')}.yaml"
        how = (f"{cfg.get('algo')} {cfg.get('mode')}{' residual' if cfg.get('residual') else ''}, hyper-parameters "
               f"set by hand (baselines/configs/{src}), trained on {task}'s training settings")
        mix = [m.get("task") or m.get("scenario") for m in cfg.get("mixture") or [] if isinstance(m, dict)]
        if mix:  # the multi-task protocol: other tasks' formations in the same rollouts
            how += f" beside {', '.join(map(str, mix))}'s (a mixture, {len(mix) + 1} tasks in every rollout)"
        warm_path = os.path.join(d["run_dir"], "warm_start.json")  # the run's own record, in its folder
        if os.path.exists(warm_path):
            warm = read_json(warm_path, "warm start")
            how += (f", {steps} robot transitions warm-started from {warm.get('from')} (itself "
                    f"{warm.get('timesteps')} robot transitions)")
            steps += int(warm.get("timesteps") or 0)
            wall = None if wall is None or warm.get("wall_s") is None else wall + float(warm["wall_s"])
        trials, gate = 0, d.get("gate")
        if gate == "file":  # the gate's selection episodes are tuning (baselines.bench.gate)
            g = read_gate(d["run_dir"])
            trials, steps = int(g.budget.get("tuning_trials", 0)), steps + int(g.budget.get("env_steps", 0))
            wall = None if wall is None or g.budget.get("wall_s") is None else wall + float(g.budget["wall_s"])
            how += (f"; gated per task (baselines.bench.gate: shares {g.doc.get('alphas')} on {g.doc.get('seeds')}, "
                    f"{g.budget.get('env_steps')} robot transitions; {g.doc.get('rule')})")
        elif gate is not None:
            how += f"; gate {gate:g} on every task (set by hand)"
        return {"env_steps": steps, "wall_s": wall,
                "hardware": timing.get("hardware") or f"{timing.get('cpu_count', '?')} cores (recorded by train)",
                "tuning_trials": trials, "budget_track": "3M" if steps <= 3_100_000 else "unlimited", "how": how}
    if d["kind"] in ("benchmarl", "rllib"):
        t = _exported_training(d)
        steps = t.get("robot_transitions")
        if not isinstance(steps, int):
            return {"env_steps": None, "wall_s": None, "hardware": hw, "tuning_trials": None,
                    "budget_track": "unlimited", "how": "not declared in policy.json's training (pass --budget)"}
        return {"env_steps": steps, "wall_s": t.get("wall_s"), "hardware": t.get("hardware") or hw, "tuning_trials": 0,
                "budget_track": "3M" if steps <= 3_100_000 else "unlimited",
                "how": f"{d['kind']} {t.get('algorithm')}, {t.get('frames')} env frames ({steps} robot transitions), "
                       f"hyper-parameters set by hand ({json.dumps(t.get('config', {}), sort_keys=True)}), trained on "
                       f"the nominal task's training settings"}
    return {"env_steps": None, "wall_s": None, "hardware": hw, "tuning_trials": None, "budget_track": "unlimited",
            "how": "not declared (pass --budget)"}


def default_information(spec: str) -> dict:
    d = describe_spec(spec)
    if d["kind"] in ("zero", "random"):
        return {"observation": "none", "messages": None}
    if d["kind"] == "reference":
        return dict(_CONTROLLER_INFO)
    if d["kind"] == "controller":
        info = dict(_CONTROLLER_INFO)
        if "predictor" in d.get("add_ons", {}):
            info["messages"] += ", and each packet's age (the link's delay and the steps since its last delivery)"
        if "cbf" in d.get("add_ons", {}):
            info["observation"] += ", and the nearest-object slots (obstacles and the other robots' footprints)"
        return info
    if d["kind"] == "sb3":
        cfg = _run_cfg(d["run_dir"])
        msg = bool((cfg.get("env_kwargs") or {}).get("obs_messages", False))  # the training env's (default off)
        info = {"observation": f"features {cfg.get('features', 'body')!r} (baselines.rl.features) of the fftenv observation"
                               + (", with the message fields (obs_messages: each in-neighbour's sent speed v_j, through "
                                  "the env's links)" if msg else ", without the message fields (obs_messages off)"),
                "messages": None}
        k = int(cfg.get("frame_stack", 1))
        if k > 1:  # memory: the model sees its last k feature vectors (SB3's VecFrameStack)
            info["observation"] += f", its last {k} feature vectors stacked (frame_stack {k})"
        if cfg.get("residual"):
            info["messages"] = "its base controller's: " + _CONTROLLER_INFO["messages"]
        return info
    if d["kind"] in ("benchmarl", "rllib"):
        return {"observation": _EXPORT_INFO[d["kind"]], "messages": None}
    return {"observation": "not declared (pass --information)", "messages": "not declared"}


def training_curve(spec: str, failure_cap: float) -> dict:
    """``{"step_K": {"step_count", "wall_s", "J": [J], "source"}}`` from a training folder's
    ``evaluations.json`` (the shared evaluator during training: 2 episodes on the training
    scenario at the evaluation arena, seeds 10000-10001, not the test seeds). J of a point is
    ``failure * failure_cap + (1 - failure) * formation_iae`` of the logged means: exact when both
    episodes failed or neither did (the log keeps no per-episode IAE). The log's wall clock is the
    run's; logs written before it was restarted it at each curriculum stage, and such a stage's first
    point continues from the previous stage's last (a monotone log is read as it is). Empty for
    other specs."""
    d = describe_spec(spec)
    path = os.path.join(d.get("run_dir") or "", "evaluations.json")
    if d["kind"] != "sb3" or not os.path.exists(path):
        return {}
    out, offset, last = {}, 0.0, 0.0
    for k, row in enumerate(read_json(path, "learning curve")):
        f, w = float(row["failure"]), float(row["wall_s"])
        if w + offset < last:  # an older log: the curriculum stage's clock started again at 0
            offset = last
        last = w + offset
        out[f"step_{k}"] = {"step_count": int(row["timesteps"]), "wall_s": last,
                            "J": [f * failure_cap + (1.0 - f) * float(row["formation_iae"])],
                            "source": "training evaluator, 2 episodes"}
    return out


def search_budget(path: str) -> dict:
    """The budget of a hyper-parameter search (``search.json`` of :mod:`baselines.bench.search`)."""
    d = read_json(path, "search")
    try:
        b = d["budget"]
        return {"tuning_trials": int(b["tuning_trials"]), "env_steps": int(b["env_steps"]), "wall_s": float(b["wall_s"]),
                "how": f"{int(b['tuning_trials'])} Optuna trials of {d['space']} on {d['task']}, selected by the "
                       f"{d['selection']} ({os.path.basename(path)})", "best": d["best_sets"]}
    except (KeyError, TypeError, ValueError) as exc:
        raise ValueError(f"search {path} is corrupt ({type(exc).__name__}: {exc})") from exc


def with_search(budget: dict, search: dict) -> dict:
    """``budget`` with a search's trials, robot transitions and wall time added, and its ``how``."""
    b = dict(budget)
    b["tuning_trials"] = (b.get("tuning_trials") or 0) + search["tuning_trials"]
    for k in ("env_steps", "wall_s"):
        b[k] = None if b.get(k) is None else b[k] + search[k]
    b["budget_track"] = "3M" if b["env_steps"] is not None and b["env_steps"] <= 3_100_000 else "unlimited"
    b["how"] = f"{b.get('how')}; hyper-parameters {' '.join(search['best'])} from {search['how']}"
    return b
