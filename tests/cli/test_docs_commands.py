"""Every ``python -m baselines.X ...`` command in the README and ``docs/`` works when copied as
written, after the README's set-up (the venv activated).

Default suite: each command's arguments parse with its CLI's own parser (so every documented
option and value exists), and the documented modules answer ``--help`` as a real process run the
way a user runs it (``python -m`` from the repository root, no ``PYTHONPATH``). ``-m slow``: the
``--help`` of the CLIs that import torch at start, and the commands that score or train run for
real, shortened (one episode, a fraction of a second of simulated time, a few hundred timesteps).
"""

from __future__ import annotations

import importlib
import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
#: where a command names a module and its parser (``python -m baselines.X`` -> the CLI's module)
CLI_MODULES = {"evaluate": "baselines.eval.evaluate", "tune": "baselines.eval.tune", "train": "baselines.rl.train",
               "train_rllib": "baselines.rl.train_rllib", "compare": "baselines.studies.compare",
               "sweep": "baselines.studies.sweep", "seeds": "baselines.studies.seeds",
               "benchmarl_task": "baselines.rl.benchmarl_task", "bench": "baselines.bench.cli"}
#: the docs' placeholders, as a user would fill them in
PLACEHOLDERS = {"DIR": "results/x", "K": "2", "S": "0", "G": "rl", "HOST:PORT": "127.0.0.1:6379"}


def _commands(text: str) -> list[str]:
    """The ``python -m baselines.X ...`` commands of a Markdown text: each line of a fenced code
    block, each inline code span (which may wrap over lines) with arguments. A bare
    ``python -m baselines.X`` in prose names the command (its ``--help`` is checked)."""
    found, prose, fenced = [], [], False
    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            fenced = not fenced
            continue
        (found if fenced else prose).append(line)
    found = [ln for ln in found if "python -m baselines." in ln]
    found += [span for span in re.findall(r"`([^`]+)`", "\n".join(prose)) if "python -m baselines." in span]
    out = []
    for c in found:
        c = " ".join(c.split("#", 1)[0].split())  # comments and wrapped lines
        if "python -m baselines." not in c:  # named in a comment only
            continue
        c = c[c.index("python -m baselines."):]
        if re.match(r"python -m baselines\.(X\b|<command>)", c) or c.endswith(": error: ..."):
            continue  # the docs' way of naming any command
        out.append(c)
    return out


def _documented():
    cmds = {}
    for doc in DOCS:
        for c in _commands(doc.read_text(encoding="utf-8")):
            cmds.setdefault(c, doc.name)
    return sorted(cmds.items())


DOCUMENTED = _documented()


def _argv(cmd: str) -> tuple[str, list[str]]:
    """(CLI name, its argv) of a documented command, optional ``[...]`` parts and ``...`` dropped,
    placeholders filled in."""
    cmd = re.sub(r"\[[^\]]*\]", " ", cmd)
    words = shlex.split(cmd)
    name = words[2].split(".", 1)[1]
    argv = [PLACEHOLDERS.get(w, w) for w in words[3:] if w != "..."]
    return name, argv


def _glob(arg: str) -> list[str]:
    """The shell's expansion of one word run from the repository root (no match: the word)."""
    hits = sorted(str(p.relative_to(ROOT)) for p in ROOT.glob(arg)) if "*" in arg else []
    return hits or [arg]


def test_the_readme_says_how_to_run_the_commands_in_the_venv():
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    setup = readme.index("source .venv/bin/activate")
    first = readme.index("python -m baselines.")
    assert setup < first, "the README must set up the venv before its first command"
    assert len(DOCUMENTED) >= 30  # the extraction finds the commands


@pytest.mark.parametrize("cmd,doc", DOCUMENTED, ids=[f"{d}:{c[17:60]}" for c, d in DOCUMENTED])
def test_documented_command_parses(cmd, doc, monkeypatch):
    name, argv = _argv(cmd)
    assert name in CLI_MODULES, f"{doc}: unknown command {cmd!r}"
    if name == "benchmarl_task":
        pytest.importorskip("benchmarl")  # own venv (docs/clients.md); its --help is checked below
    mod = importlib.import_module(CLI_MODULES[name])
    monkeypatch.chdir(ROOT)  # globs such as baselines/pretrained/ppo_shared_s* are the shell's
    argv = [x for a in argv for x in _glob(a)]
    if not argv:
        return  # the command's name in prose: its --help is run below
    try:
        mod.build_parser().parse_args(argv) if hasattr(mod, "build_parser") else None
    except SystemExit as exc:
        if exc.code != 0:  # --help exits 0
            pytest.fail(f"{doc}: `{cmd}` does not parse (exit {exc.code})")


#: the CLIs that import torch and SB3 at start (several seconds each): their --help runs with -m slow
LEARNING_CLIS = ("train", "compare", "seeds", "train_rllib")


@pytest.mark.parametrize("which", ["light", pytest.param("learning", marks=pytest.mark.slow)])
def test_every_documented_module_answers_help_as_a_user_runs_it(which):
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    names = sorted(n for n in {_argv(c)[0] for c, _ in DOCUMENTED} if (n in LEARNING_CLIS) == (which == "learning"))
    assert names
    procs = {name: subprocess.Popen([sys.executable, "-m", f"baselines.{name}", "--help"], cwd=ROOT, env=env,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True) for name in names}
    for name, p in procs.items():
        out, err = p.communicate(timeout=180)
        if name == "benchmarl_task" and p.returncode == 2:  # BenchMARL lives in its own venv: one line says so
            assert err.count("\n") == 1 and "make clients-deps" in err, err
            continue
        assert p.returncode == 0 and out.startswith(f"usage: python -m baselines.{name}"), (name, err)


# ------------------------------------------------------------------ the commands run, shortened
TINY_TRAIN = ["--timesteps", "256", "--n-formations", "1", "--eval-freq", "0", "--eval-episodes", "1",
              "--no-progress", "--set", "algo_kwargs.n_steps=32", "--set", "algo_kwargs.batch_size=64",
              "--set", "env_kwargs.max_cycles=20"]
SHORTEN = {
    "evaluate": ["--horizon", "0.2", "--no-figures", "--no-progress"],
    "compare": ["--episodes", "1", "--horizon", "0.2", "--settings", "rl_rate", "--no-plots", "--no-progress"],
    "sweep": ["--seeds", "1", "--horizon", "0.2", "--no-plot"],
    "seeds": ["--episodes", "1"],
    "tune": ["--trials", "1", "--seeds", "0", "--heldout-seeds", "100", "--horizon", "0.2"],
    "train": TINY_TRAIN,
}


@pytest.mark.slow
@pytest.mark.parametrize("cmd,doc", [(c, d) for c, d in DOCUMENTED if _argv(c)[0] in SHORTEN],
                         ids=[f"{d}:{c[17:60]}" for c, d in DOCUMENTED if _argv(c)[0] in SHORTEN])
def test_documented_command_runs_shortened(cmd, doc, tmp_path):
    pytest.importorskip("stable_baselines3")
    name, argv = _argv(cmd)
    if name == "tune":
        pytest.importorskip("optuna")
    # the folders a command reads are the ones earlier commands write: the shipped models stand in
    model = str(ROOT / "baselines" / "pretrained" / "ppo_shared_s2")
    argv = [model if re.match(r"(runs/|results/x$)", a) and name != "train" else a for a in argv]
    argv = [x for a in argv for x in _glob(a)]
    if name == "train" and "--resume" in argv:
        pytest.skip("resumes a run an earlier command trained (covered by tests/rl/test_train.py)")
    if "--out" in argv:
        argv[argv.index("--out") + 1] = str(tmp_path / "out")
    else:
        argv += ["--out", str(tmp_path / "out")]
    if name == "seeds" and "--runs" in argv and not any(os.path.isdir(a) for a in argv):
        argv += ["--runs", model]
    p = subprocess.run([sys.executable, "-m", f"baselines.{name}", *argv, *SHORTEN[name]], cwd=ROOT,
                       capture_output=True, text=True, timeout=900)
    assert p.returncode == 0, f"{doc}: {cmd}\n{p.stderr[-2000:]}"
