"""Named scenarios: dictionaries of env keyword arguments, loadable by name or from a file.

A scenario fixes the defaults; keyword arguments given to the env override them.
Seed semantics: everything random in a scenario (disturbance draws, start-pose noise) is drawn
from the env's RNG at ``reset(seed)``; the graph of ``random_tree`` is drawn once from
``seed_graph`` when the env is built.

Scenario files (``.yaml``/``.yml``, ``.json``, ``.toml``) hold a mapping of env keyword arguments,
optionally ``base: NAME_OR_FILE`` (a relative file is resolved against the folder of the file
that names it; a cycle of bases is an error naming the cycle) and ``name:``. A derived scenario
that changes ``n_robots`` without giving ``formation``, ``graph`` or ``init_pose`` gets the
generated ones for the new size (a grid, a chain, start poses behind the path), exactly as
``parallel_env(scenario=base, n_robots=...)``. An empty file (nothing but white space or
comments) is an error in every format; a file over :data:`MAX_SCENARIO_BYTES` is refused before
it is parsed.
"""

from __future__ import annotations

import json
import os

import yaml

from .files import load_yaml, read_regular_file
from .keywords import ENV_KWARGS

__all__ = ["SCENARIOS", "load_scenario", "register_scenario", "save_scenario", "MAX_SCENARIO_BYTES"]

#: scenario files larger than this are refused before parsing (a scenario is a few kB; even a
#: 1024-robot team with explicit graph and poses is well under 1 MB)
MAX_SCENARIO_BYTES = 1 << 20
#: the keys whose defaults depend on the team size (regenerated when a derived scenario
#: changes ``n_robots``)
SIZE_DEPENDENT = ("formation", "graph", "init_pose")

#: Section 4 of the paper: 4 robots, chain graph with robot 1 pinned, the circle path,
#: the square formation, the four disturbance functions, adaptive leader with v_s = 0.5.
PAPER = {
    "n_robots": 4,
    "path": "paper",
    "formation": "square",
    "graph": "chain",
    "disturbance": "paper",
    "leader": "adaptive",
    "init_pose": [[-1.3, 10.5, 0.2], [-1.4, 10.5, 0.2], [-1.0, 9.0, 0.2], [-0.1, 5.0, 0.2]],
}

#: The research scenarios beyond the paper (docs/scenarios.md): each changes one condition of
#: ``paper`` (plus start-pose noise, so seeds differ), except the large teams.
_START = {"init_pose_noise": [0.2, 0.05]}
SCENARIOS: dict[str, dict] = {
    "paper": PAPER,
    # sensing: the pose measurement every observation (and the baseline's observers) is built from
    "paper_noisy": {"base": "paper", **_START, "sensing": {"noise": [0.01, 0.005]}},
    "sensor_bias": {"base": "paper", **_START, "sensing": {"noise": [0.005, 0.002], "bias": [0.05, 0.02]}},
    "quantized": {"base": "paper", **_START, "sensing": {"quantization": [0.01, 0.005]}},
    "sensor_delay": {"base": "paper", **_START, "sensing": {"delay": 2}},
    # model mismatch and actuation
    "paper_mismatch": {"base": "paper", **_START, "randomize_robot": {"m": [0.8, 1.2], "I": [0.8, 1.2],
                                                                      "r": [0.9, 1.1], "R": [0.9, 1.1]},
                       "disturbance": {"type": "paper", "scale": 1.5}},
    "actuator_lag": {"base": "paper", **_START, "actuation": {"lag": 0.05, "rate_limit": [4000.0, 2000.0]}},
    # communication
    "comm_delay": {"base": "paper", **_START, "comm": {"delay": 2}},
    "dropout": {"base": "paper", **_START, "comm": {"dropout": 0.2}},
    "switching": {"base": "paper", **_START, "graph": "tree",
                  "comm": {"topologies": ["tree", "chain"], "switch_period": 2.0}},
    "partial_leader": {"base": "paper", **_START, "pinned": [1, 3]},
    # scale: generated formations, random spanning trees, other paths
    "large_team": {"n_robots": 16, "path": "circle", "formation": "circle", "graph": "random_tree",
                   "disturbance": "random", "init_pose_noise": [0.3, 0.1]},
    "team_64": {"n_robots": 64, "path": "line", "formation": "grid", "graph": "random_tree",
                "disturbance": "random", "init_pose_noise": [0.3, 0.1], "arena_radius": 200.0},
    "figure_eight": {"base": "paper", **_START, "path": "figure_eight", "init_pose": None},
}


def register_scenario(name: str, spec: dict) -> None:
    """Add a named scenario (a dict of env keyword arguments, optionally ``{"base": name}``)."""
    if not isinstance(spec, dict):
        raise TypeError(f"scenario {name!r}: expected a dict of env keyword arguments")
    SCENARIOS[name] = dict(spec)


def _read_file(path: str) -> dict:
    if not path.endswith((".yaml", ".yml", ".json", ".toml")):
        raise ValueError(f"scenario: {path}: unknown file type (use .yaml, .json or .toml)")
    raw = read_regular_file(path, MAX_SCENARIO_BYTES, "scenario:")
    try:
        text = raw.decode("utf-8")
        if not _has_content(text, path):
            raise ValueError(f"scenario: {path}: the file is empty (write the env keyword arguments, or "
                             "'{}' in YAML/JSON for the defaults)")
        if path.endswith((".yaml", ".yml")):
            data = load_yaml(text, f"scenario: {path}")
        elif path.endswith(".json"):
            data = json.loads(text, object_pairs_hook=_unique_keys)
        else:
            import tomllib  # Python >= 3.11 (the package supports 3.10 without TOML files)

            data = tomllib.loads(text)
    except ValueError as exc:
        if str(exc).startswith(f"scenario: {path}:"):
            raise
        raise ValueError(f"scenario: {path}: cannot be read: {type(exc).__name__}: {exc}") from exc
    except Exception as exc:  # a parse error of any of the three libraries, or an unreadable file
        raise ValueError(f"scenario: {path}: cannot be read: {type(exc).__name__}: {exc}") from exc
    if not isinstance(data, dict):
        raise ValueError(f"scenario: {path}: the file must hold a mapping of env keyword arguments")
    return data


def _unique_keys(pairs) -> dict:
    keys = [k for k, _ in pairs]
    dup = next((k for i, k in enumerate(keys) if k in keys[:i]), None)
    if dup is not None:
        raise ValueError(f"duplicate key {dup!r}")
    return dict(pairs)


def _has_content(text: str, path: str) -> bool:
    """Anything but white space and comments (``#`` in YAML and TOML)."""
    if path.endswith(".json"):
        return bool(text.strip())
    return any(line.strip() and not line.strip().startswith("#") for line in text.splitlines())


def _is_file_spec(spec) -> bool:
    return isinstance(spec, (str, os.PathLike)) and bool(os.path.splitext(str(spec))[1]) and \
        not (isinstance(spec, str) and spec in SCENARIOS)


def load_scenario(spec, _chain=(), _dir=None) -> tuple[str, dict]:
    """Return ``(name, kwargs)`` for a scenario name, a dict, or a YAML/JSON/TOML file path.
    (``_chain`` and ``_dir``: the bases being resolved and the folder of the including file.)"""
    if _is_file_spec(spec) and _dir is not None and not os.path.isabs(os.fspath(spec)):
        spec = os.path.join(_dir, os.fspath(spec))  # a relative base: next to the file naming it
    ident = os.path.realpath(os.fspath(spec)) if _is_file_spec(spec) else (spec if isinstance(spec, str) else None)
    if ident is not None and ident in [c for c, _ in _chain]:
        names = [label for _, label in _chain] + [str(spec)]
        raise ValueError(f"scenario: base cycle {' -> '.join(names)}")
    if isinstance(spec, dict):
        name, data = spec.get("name", "custom"), dict(spec)
    elif isinstance(spec, str) and spec in SCENARIOS:
        name, data = spec, dict(SCENARIOS[spec])
    elif _is_file_spec(spec):
        if not os.path.exists(spec):
            where = f" (named as base: in {_chain[-1][1]})" if _chain else ""
            raise ValueError(f"scenario: file {spec} does not exist{where}")
        name, data = os.path.splitext(os.path.basename(str(spec)))[0], _read_file(str(spec))
        data.setdefault("name", name)
    else:
        raise ValueError(f"scenario: unknown scenario {spec!r}; known: {sorted(SCENARIOS, key=lambda k: (k != 'paper', k))} (or a .yaml/.json/.toml file)")
    data.pop("name", None)
    base = data.pop("base", None)
    if base is not None:
        if not isinstance(base, (str, os.PathLike, dict)):
            raise TypeError(f"scenario: {spec if not isinstance(spec, dict) else name}: base must be a scenario "
                            f"name or file, got {base!r}")
        here = os.path.dirname(os.path.abspath(os.fspath(spec))) if _is_file_spec(spec) else _dir
        chain = _chain + (((ident, str(spec)),) if ident is not None else ())
        _, base_data = load_scenario(base, chain, here)
        if "n_robots" in data and "n_robots" in base_data and data["n_robots"] != base_data["n_robots"]:
            # the base's layout was for its own team size: regenerate it, as make_config does for
            # an n_robots keyword (an explicit entry of the derived scenario still wins)
            base_data = {k: v for k, v in base_data.items() if k not in SIZE_DEPENDENT}
            base_data.setdefault("formation", "grid")
            base_data.setdefault("graph", "chain")
        data = {**base_data, **data}
    unknown = set(data) - set(ENV_KWARGS)
    if unknown:
        where = f"file {spec}" if not isinstance(spec, dict) and spec not in SCENARIOS else f"scenario {name!r}"
        raise ValueError(f"scenario: {where}: unknown key(s) {sorted(unknown)}; accepted: {list(ENV_KWARGS)}")
    return name, data


def save_scenario(cfg, path) -> None:
    """Write a config (an :class:`~fftenv.config.EnvConfig` or a dict of env keyword arguments)
    to a ``.yaml`` or ``.json`` file that :func:`load_scenario` reads back into the same config.

    The file is written by the durability rule of :mod:`baselines.safeio` (a temporary file in the
    same directory, fsynced, then renamed over ``path``; the env imports nothing of the baselines),
    so an interrupted save or a crash never leaves a half-written scenario behind.
    """
    import tempfile

    data = cfg.to_kwargs() if hasattr(cfg, "to_kwargs") else dict(cfg)
    path = os.fspath(path)
    if path.endswith((".yaml", ".yml")):
        text = yaml.safe_dump(data, sort_keys=False)
    elif path.endswith(".json"):
        text = json.dumps(data, indent=2)
    else:
        raise ValueError(f"scenario: {path}: can only save .yaml or .json files")
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)), suffix=".tmp")
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())  # the data on disk before the rename makes it the file
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise
