"""The cache of the compiled code and the one-time compilation notice: the cache lives in a folder
named for the compiled sources' digest (cold, warm, stale read correctly; nothing deleted, also not by
``import fftenv``), the notice appears only on a cold cache, every numba function is cached, and the
progress bar's clock starts after the compiling first steps."""

import hashlib
import importlib
import os
import pathlib
import re
import sys
import time

import pytest

from baselines.cli import ClockAfterFirstUpdate
from fftenv import numerics

numba = pytest.importorskip("numba")
REPO = pathlib.Path(__file__).resolve().parents[2]
SRC = "from fftenv.numerics import jit\n\n@jit\ndef f(x):\n    return 2 * x + {k}\n"


@pytest.fixture
def own_cache(tmp_path, monkeypatch):
    """numba's cache under ``tmp_path/c`` and the compiled sources' digest over ``tmp_path/repo/fftenv``
    (``repo/fftenv/a.py``, returned); the real cache folder is restored afterwards."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "c"))
    src = tmp_path / "repo" / "fftenv" / "a.py"
    src.parent.mkdir(parents=True)
    src.write_text("x = 1\n")
    monkeypatch.setattr(numerics, "_ROOT", str(tmp_path / "repo"))
    monkeypatch.setattr(numerics, "_COMPILED_PACKAGES", ("fftenv",))
    numerics.cache_root.cache_clear()
    yield src
    numerics.cache_root.cache_clear()


def _module(tmp_path, name, k=1):
    (tmp_path / f"{name}.py").write_text(SRC.format(k=k))
    sys.path.insert(0, str(tmp_path))
    try:
        sys.modules.pop(name, None)
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(tmp_path))


def test_the_cache_folder_is_keyed_by_the_sources_and_nothing_is_deleted(tmp_path, own_cache):
    first = pathlib.Path(numerics.cache_root())
    assert first.is_dir() and first.parent == tmp_path / "c" and numba.__version__ in first.name
    (first / "kept.nbi").write_text("old")
    numerics.cache_root.cache_clear()
    assert pathlib.Path(numerics.cache_root()) == first  # the same sources: the same folder
    own_cache.write_text("x = 2\n")  # an edited compiled source: a new folder, the old one untouched
    numerics.cache_root.cache_clear()
    assert pathlib.Path(numerics.cache_root()) != first and (first / "kept.nbi").read_text() == "old"


def test_jit_caches_in_the_sources_folder_cold_warm_stale(tmp_path, own_cache):
    mod = _module(tmp_path, "nc_cold_warm")
    assert not numerics.numba_cache_is_warm(mod.__file__)  # nothing compiled yet
    assert mod.f(1) == 3  # numba compiles and writes its cache into cache_root()
    (d,) = numerics.numba_cache_dirs(mod.__file__)
    assert pathlib.Path(d).parent == pathlib.Path(numerics.cache_root()) and list(pathlib.Path(d).glob("nc_cold_warm.f-*.nbi"))
    assert not list(tmp_path.glob("__pycache__/*.nbi"))  # not numba's default folder beside the file
    assert numerics.numba_cache_is_warm(mod.__file__)
    own_cache.write_text("x = 2\n")  # an edited compiled source: the cache of every module is cold
    numerics.cache_root.cache_clear()
    assert not numerics.numba_cache_is_warm(mod.__file__)
    assert list(pathlib.Path(d).glob("nc_cold_warm.f-*.nbi"))  # and the old one is still there


def test_importing_fftenv_deletes_no_cache_file(tmp_path):
    """A cache file where the compiled modules' caches could be (stale or not) survives ``import fftenv``."""
    import subprocess

    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path)}
    planted = []
    for pkg in ("fftenv", "baselines/control"):
        d = REPO / pkg
        sub = tmp_path / (d.name + "_" + hashlib.sha1(str(d).encode()).hexdigest())
        sub.mkdir(parents=True)
        planted += [sub / "kernels.control_step-1.py311.nbi", sub / "kernels.control_step-1.py311.1.nbc"]
    for f in planted:
        f.write_text("old")
    subprocess.run([sys.executable, "-c", "import fftenv, fftenv.simulator, baselines.control.sampled"], env=env,
                   cwd=REPO, check=True, timeout=600)
    assert all(f.read_text() == "old" for f in planted)


def test_notice_only_on_a_cold_cache(tmp_path, own_cache, monkeypatch, capsys):
    monkeypatch.setattr(numerics, "_NOTICED", set())
    mod = _module(tmp_path, "nc_notice", k=3)
    numerics.compile_notice("the test module", "1-2", mod)
    assert "fftenv: compiling the test module with numba (one time, about 1-2 s; cached afterwards)" in capsys.readouterr().err
    numerics.compile_notice("the test module", "1-2", mod)
    assert capsys.readouterr().err == ""  # once per process
    mod.f(1)  # compiled and cached: a new process would not be told
    monkeypatch.setattr(numerics, "_NOTICED", set())
    numerics.compile_notice("the test module", "1-2", mod)
    assert capsys.readouterr().err == ""


def test_the_simulator_and_the_controller_announce_their_compilation():
    import inspect

    from baselines.control import continuous, controller
    from fftenv import simulator

    for mod in (simulator, controller, continuous):
        assert "compile_notice(" in inspect.getsource(mod), mod.__name__


def test_every_numba_function_is_cached():
    """numba's own decorators name cache=True; fftenv.numerics.jit/elementwise pass it themselves."""
    decorators = 0
    for path in list((REPO / "fftenv").glob("*.py")) + list((REPO / "baselines").rglob("*.py")):
        text = path.read_text()
        for m in re.finditer(r"@(?:numba\.)(njit|jit|vectorize|guvectorize|stencil)\b(\([^)]*\))?|@(njit|vectorize)\b(\([^)]*\))?", text):
            args = m.group(2) or m.group(4)
            assert args and "cache=True" in args, f"{path.name}: {m.group(0)} without cache=True"
        decorators += len(re.findall(r"^@jit\b", text, re.M))
    assert decorators > 20
    f = numerics.jit(lambda x: x + 1)
    assert type(f._cache).__name__ != "NullCache"  # numba's dispatcher caches


def test_progress_clock_starts_after_the_first_update(capsys):
    bar = ClockAfterFirstUpdate(total=1000, unit="step", desc="x")
    bar.set_description("first")
    time.sleep(0.3)  # stands for the compiling first steps
    assert bar.bar is None
    bar.update(100)
    assert bar.bar.n == 100 and bar.bar.desc.startswith("first")
    bar.update(100)
    assert bar.bar.format_dict["elapsed"] < 0.3  # the wait before the first update is not in the rate
    bar.close()
