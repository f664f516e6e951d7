"""The policies' and observers' names and line styles in every figure and table of the project
(the env's renderer knows none of them): ``display_name("baseline_lESO") == "baseline, LESO"``."""

from __future__ import annotations

import re

__all__ = ["display_name", "observer_style", "OTHER_COLORS"]

#: trained policies and other non-observer curves (dark, apart from the observers' and robots' hues)
OTHER_COLORS = ("#000000", "#7F3C8D", "#11A579", "#3969AC", "#E68310", "#80BA5A")
_OBSERVERS = {  # code name -> (typeset name, colour, line style); distinct from the robot colours
    "fftESO": ("FFTESO", "#C1272D", "-"),
    "ftESO": ("FTESO", "#1F3A93", (0, (6, 2))),
    "lESO": ("LESO", "#6B8E23", (0, (1.5, 1.5))),
}


def display_name(name: str) -> str:
    """The typeset name of a policy or observer: ``"fftESO"`` -> ``"FFTESO"``,
    ``"baseline_lESO"`` -> ``"baseline, LESO"`` (the controller with its default gains),
    ``"controller_fftESO_rl"`` -> ``'controller, FFTESO, "rl" gains'`` (any other gain set),
    a training folder's name ``"ppo_shared_s2"`` -> ``"PPO, shared, seed 2"``, others unchanged."""
    if name.startswith("baseline_"):
        return "baseline, " + display_name(name[len("baseline_"):])
    obs, gains = _controller_parts(name)
    if obs is not None:
        return f'controller, {display_name(obs)}, "{gains}" gains'
    m = _RUN_NAME.match(name)
    if m:
        algo, mode, residual, seed = m.groups()
        return f"{algo.upper()}, {mode}{', residual' if residual else ''}{f', seed {seed}' if seed else ''}"
    return _OBSERVERS[name][0] if name in _OBSERVERS else name


#: the training folders' names of the Makefile and docs/rl.md (``runs/ppo_shared_s2``, ``ppo_residual``)
_RUN_NAME = re.compile(r"^(ppo|sac|td3)_(shared|central|residual)(_residual)?(?:_s(\d+))?$")


def _controller_parts(name: str):
    """``"controller_<observer>_<gains>"`` -> ``(observer, gains)``, else ``(None, None)``."""
    if name.startswith("controller_"):
        obs, _, gains = name[len("controller_"):].partition("_")
        if obs in _OBSERVERS and gains:
            return obs, gains
    return None, None


def observer_style(name: str, k: int = 0) -> dict:
    """Line style of observer ``name`` or ``"baseline_<observer>"`` (label, colour, dashes);
    another policy name gets colour ``k`` of :data:`OTHER_COLORS` and a solid line."""
    key = name[len("baseline_"):] if name.startswith("baseline_") else name
    if key in _OBSERVERS:
        _, c, ls = _OBSERVERS[key]
        return {"label": display_name(name), "color": c, "ls": ls}
    if _controller_parts(name)[0] is not None:  # another gain set: grey, dotted, beside the baseline
        return {"label": display_name(name), "color": "0.45", "ls": ":"}
    return {"label": display_name(name), "color": OTHER_COLORS[k % len(OTHER_COLORS)], "ls": "-"}
