"""The one-time compilation notice: numba's cache is read correctly (cold, stale, warm), the
notice appears only on a cold cache, every numba function is cached, and the progress bar's
clock starts after the compiling first steps."""

import importlib
import pathlib
import pickle
import re
import sys
import time

import pytest

from baselines.eval import evaluate
from fftenv import numerics

numba = pytest.importorskip("numba")
REPO = pathlib.Path(__file__).resolve().parents[2]
SRC = "from numba import njit\n\n@njit(cache=True)\ndef f(x):\n    return 2 * x + {k}\n"


def _module(tmp_path, name, k=1):
    (tmp_path / f"{name}.py").write_text(SRC.format(k=k))
    sys.path.insert(0, str(tmp_path))
    try:
        sys.modules.pop(name, None)
        return importlib.import_module(name)
    finally:
        sys.path.remove(str(tmp_path))


def test_cache_state_follows_numba_cold_warm_stale(tmp_path, monkeypatch):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    mod = _module(tmp_path, "nc_cold_warm")
    assert not numerics.numba_cache_is_warm(mod.__file__)  # nothing compiled yet
    assert mod.f(1) == 3  # numba compiles and writes its cache beside the file
    assert list((tmp_path / "__pycache__").glob("nc_cold_warm.f-*.nbi"))
    assert numerics.numba_cache_is_warm(mod.__file__)
    assert not numerics.numba_cache_is_warm(mod.__file__, numba_version="0.0.0")  # another numba
    time.sleep(0.01)
    (tmp_path / "nc_cold_warm.py").write_text(SRC.format(k=2))  # edited source: the cache is stale
    assert not numerics.numba_cache_is_warm(mod.__file__)


def test_cache_dirs_follow_numba_cache_dir(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "c"))
    (d,) = numerics.numba_cache_dirs(str(tmp_path / "m.py"))
    assert d.startswith(str(tmp_path / "c")) and pathlib.Path(d).name.startswith(tmp_path.name + "_")
    monkeypatch.delenv("NUMBA_CACHE_DIR")
    assert numerics.numba_cache_dirs(str(tmp_path / "m.py"))[0] == str(tmp_path / "__pycache__")


def test_an_index_without_signatures_is_cold(tmp_path):
    src = tmp_path / "m.py"
    src.write_text("x = 1\n")
    stamp = numerics._source_stamps(str(src))[0]
    idx = tmp_path / "m.f-1.py311.nbi"
    for overloads, warm in (({}, False), ({"sig": "m.f-1.py311.1.nbc"}, True)):
        with open(idx, "wb") as fh:
            pickle.dump(numba.__version__, fh)
            fh.write(pickle.dumps((stamp, overloads)))
        assert numerics.numba_cache_is_warm(str(src), cache_dirs=[str(tmp_path)]) is warm


def test_notice_only_on_a_cold_cache(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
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


def test_stale_cache_is_dropped_when_any_compiled_source_changes(tmp_path, monkeypatch):
    """numba keys a cached function on its own file only; an edited inlined callee elsewhere must
    drop the cache (fftenv.numerics.drop_stale_cache)."""
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "cache"))
    root = tmp_path / "repo"
    (root / "fftenv").mkdir(parents=True)
    (root / "fftenv" / "a.py").write_text("x = 1\n")
    monkeypatch.setattr(numerics, "_ROOT", str(root))
    monkeypatch.setattr(numerics, "_COMPILED_PACKAGES", ("fftenv",))
    (d,) = numerics.numba_cache_dirs(str(root / "fftenv" / "__init__.py"))
    pathlib.Path(d).mkdir(parents=True)
    (pathlib.Path(d) / "a.f-1.py311.nbi").write_text("old")
    numerics.drop_stale_cache.cache_clear()
    assert numerics.drop_stale_cache()  # no stamp yet: dropped, stamp written
    (pathlib.Path(d) / "a.f-1.py311.nbi").write_text("new")
    numerics.drop_stale_cache.cache_clear()
    assert not numerics.drop_stale_cache()  # same sources: kept
    (root / "fftenv" / "a.py").write_text("x = 2\n")
    numerics.drop_stale_cache.cache_clear()
    assert numerics.drop_stale_cache() and not list(pathlib.Path(d).glob("*.nbi"))


def test_progress_clock_starts_after_the_first_update(capsys):
    bar = evaluate.ClockAfterFirstUpdate(total=1000, unit="step", desc="x")
    bar.set_description("first")
    time.sleep(0.3)  # stands for the compiling first steps
    assert bar.bar is None
    bar.update(100)
    assert bar.bar.n == 100 and bar.bar.desc.startswith("first")
    bar.update(100)
    assert bar.bar.format_dict["elapsed"] < 0.3  # the wait before the first update is not in the rate
    bar.close()
