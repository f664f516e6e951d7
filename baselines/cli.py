"""What the command-line tools of ``baselines`` share: the parser, one-line errors, output checks,
named side files, result parts that survive a crash, and the run-folder lock of ``train``.

Every CLI (``train``, ``evaluate``, ``compare``, ``sweep``, ``train_rllib``) builds its parser with
:func:`make_parser` (usage ``python -m baselines.X``, every option's default in ``--help``, a
``--debug`` flag) and runs through :func:`run_main`: an expected error (bad argument, unwritable
``--out``, corrupt file, missing module, model that does not fit the env) is printed as ONE line
``python -m baselines.X: error: ...`` and the exit status is 2; ``--debug`` shows the traceback.
Ctrl-C ends a CLI with one line saying what was kept and the command that continues (exit status
130, the shell's for SIGINT): the CLI states it with :func:`interrupt_note`. Comma-separated
values (``--observers fftESO,lESO``, ``--levels 0,0.2``) are read by :func:`parse_list`; long runs
show :class:`ClockAfterFirstUpdate` and announce their duration at :data:`STEPS_PER_S`.

This module imports nothing heavy (no torch, no stable-baselines3): it is used before them.
"""

from __future__ import annotations

import argparse
import errno
import fcntl
import hashlib
import importlib
import json
import os
import shlex
import socket
import stat
import sys
import traceback

from fftenv.files import read_regular_file

from baselines.safeio import atomic_write_bytes, atomic_write_json, dump_part, load_part, open_nofollow

__all__ = ["CLIError", "CorruptFileError", "RunLockedError", "make_parser", "run_main", "run_cli", "check_writable_dir",
           "read_json", "json_arg", "load_factory", "atomic_write_bytes", "atomic_write_json", "ResultParts",
           "RunLock", "EXPECTED_ERRORS", "duration_text", "add_trust_pickle", "interrupt_note", "command_line",
           "parts_kept", "parse_list", "ClockAfterFirstUpdate", "STEPS_PER_S"]


class CLIError(ValueError):
    """A bad command-line value: the message names the argument and the value."""


class CorruptFileError(ValueError):
    """A side file (``config.json``, ``evaluations.json``, ``timing.json``, ...) cannot be read."""


class RunLockedError(RuntimeError):
    """Another live process holds the run folder's lock."""


#: exceptions a CLI reports as one line (exit 2) rather than a traceback; RuntimeError covers
#: CheckpointError, RunLockedError and the policies' unreadable-statistics error
EXPECTED_ERRORS = (ValueError, TypeError, OSError, ImportError, RuntimeError)


class _HelpFormatter(argparse.RawDescriptionHelpFormatter, argparse.ArgumentDefaultsHelpFormatter):
    """Keeps the module docstring's layout and appends ``(default: X)`` unless the help says it."""

    def _get_help_string(self, action):
        h = action.help or ""
        if "default" in h.lower() or action.required:
            return h
        return super()._get_help_string(action)


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line (argparse prints the usage block first)
        self.exit(2, f"{self.prog}: error: {' '.join(str(message).split())} (--help lists the options)\n")


def make_parser(module: str, description: str) -> argparse.ArgumentParser:
    """The parser of ``python -m baselines.<module>``, with ``--debug``."""
    p = _Parser(prog=f"python -m baselines.{module}", description=description, formatter_class=_HelpFormatter)
    p.add_argument("--debug", action="store_true", help="show the full traceback of an error")
    return p


def one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split()) or type(exc).__name__
    if isinstance(exc, ImportError) and getattr(exc, "name", None) and exc.name not in msg:
        msg = f"{msg} (module {exc.name})"
    if isinstance(exc, OSError) and getattr(exc, "filename", None) and str(exc.filename) not in msg:
        msg = f"{msg}: {exc.filename}"
    return msg


#: the help of ``--trust-pickle`` (compare, sweep, seeds): what the default load reads, and what the flag trusts
TRUST_PICKLE_HELP = ("load the model folders' pickles (model.zip's cloudpickle entries, vecnormalize.pkl): they run "
                     "code when loaded, so only for folders you trust (your own runs). Default: weights as tensors "
                     "(policy.pth) and statistics as numbers (vecnormalize.json), nothing executed")


def add_trust_pickle(p: argparse.ArgumentParser) -> None:
    p.add_argument("--trust-pickle", action="store_true", help=TRUST_PICKLE_HELP)


#: what a Ctrl-C now would leave behind and how to continue (see :func:`interrupt_note`)
_INTERRUPT_NOTE: list = [None]


def interrupt_note(note) -> None:
    """Say what a Ctrl-C from now on keeps and which command continues: a string, or a callable
    returning one (read when the interrupt comes, so it can name the latest checkpoint)."""
    _INTERRUPT_NOTE[0] = note


def command_line(prog: str, argv=None, drop=(), add=()) -> str:
    """The shell command that ran ``prog`` with ``argv`` (default ``sys.argv[1:]``), without the
    flags in ``drop`` and with the flags in ``add`` (once)."""
    args = [x for x in (sys.argv[1:] if argv is None else list(argv)) if x not in drop]
    args += [x for x in add if x not in args]
    return shlex.join([*prog.split(), *args])


def run_main(prog: str, body, argv, kept=None) -> int:
    """``body()`` with expected errors as one line on stderr and exit status 2 (``--debug`` in
    ``argv``: the traceback too). Ctrl-C (``KeyboardInterrupt``) prints one line, ``kept`` or
    what the body stated with :func:`interrupt_note`, and returns 130."""
    debug = "--debug" in (sys.argv[1:] if argv is None else list(argv))
    _INTERRUPT_NOTE[0] = kept
    try:
        rc = body()
    except KeyboardInterrupt:
        if debug:
            traceback.print_exc()
        note = _INTERRUPT_NOTE[0]
        try:
            note = note() if callable(note) else note
        except Exception:  # noqa: BLE001 - the note must not hide the interrupt
            note = None
        note = note or f"nothing was kept; rerun: {command_line(prog, argv)}"
        print(f"{prog}: interrupted: {' '.join(str(note).split())}", file=sys.stderr, flush=True)
        return 130
    except EXPECTED_ERRORS as exc:
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr, flush=True)
        return 2
    finally:
        _INTERRUPT_NOTE[0] = None
    return 0 if rc is None else int(rc)


def parts_kept(prog: str, argv, out: str, written: bool = True) -> str:
    """The interrupt note of a command that keeps its finished parts in ``OUT/parts/``
    (``written=False``: it was told not to write them)."""
    if not written:
        return f"nothing was kept (--fresh writes no parts); rerun: {command_line(prog, argv)}"
    return (f"the finished parts are kept in {os.path.join(out, 'parts')}; continue (they are skipped): "
            f"{command_line(prog, argv, drop=('--fresh',))}")


def run_cli(build_parser, body, argv=None, kept=None) -> int:
    """A CLI's ``main``: parse ``argv`` with ``build_parser()``, then ``body(args)`` through
    :func:`run_main` (one-line errors, exit status 2; Ctrl-C: one line, exit status 130).
    ``kept(args)``: the Ctrl-C note (what is kept, the command that continues)."""
    p = build_parser()
    a = p.parse_args(argv)
    return run_main(p.prog, lambda: body(a), argv, kept=None if kept is None else (lambda: kept(a)))


def check_writable_dir(path: str, arg: str = "--out") -> str:
    """Create ``path`` (and parents) and prove a file can be written there, before any work.
    Raises :class:`CLIError` naming the argument, the path and the reason."""
    if not path:
        raise CLIError(f"{arg} must be a folder path, got {path!r}")
    try:
        if os.path.exists(path) and not os.path.isdir(path):
            raise CLIError(f"{arg} {path}: exists and is not a folder")
        os.makedirs(path, exist_ok=True)
        probe = os.path.join(path, f".write_test.{os.getpid()}")
        if os.path.lexists(probe):  # left by a dead process with our pid, or planted: unlinking never follows a link
            os.remove(probe)
        with os.fdopen(open_nofollow(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL), "wb") as fh:
            fh.write(b"ok")
            fh.flush()
            os.fsync(fh.fileno())
        os.remove(probe)
    except CLIError:
        raise
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        raise CLIError(f"{arg} {path}: cannot write there ({reason})") from exc
    return path


#: a side file (config, learning curve, timing, manifest) larger than this is refused
MAX_JSON_BYTES = 64 << 20


def read_json(path: str, what: str | None = None):
    """``json.load`` of ``path``; a missing or corrupt file raises an error naming it."""
    label = f"{what} {path}" if what else path
    if not os.path.exists(path):
        raise FileNotFoundError(errno.ENOENT, f"{label} not found", path)
    raw = read_regular_file(path, MAX_JSON_BYTES, what or "file")  # no FIFO, device or folder
    try:
        return json.loads(raw.decode("utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise CorruptFileError(f"{label} is corrupt ({type(exc).__name__}: {exc}); "
                               "restore it or start afresh") from exc


def json_arg(text: str | None, arg: str, default=None, kind=dict):
    """A JSON command-line value (``--env-kwargs``): an error names the argument and the value."""
    if text is None:
        return {} if default is None and kind is dict else default
    try:
        v = json.loads(text)
    except ValueError as exc:
        raise CLIError(f"{arg} {text!r} is not valid JSON ({exc})") from exc
    if kind is not None and not isinstance(v, kind):
        raise CLIError(f"{arg} must be a JSON {kind.__name__}, got {text!r}")
    return v


_KIND_NAMES = {float: ("number", "numbers"), int: ("integer", "integers"), str: ("name", "names")}


def parse_list(text: str, arg: str, kind=str, choices=None, allow_empty: bool = False) -> list:
    """A comma-separated command-line value as a list: items stripped, blanks dropped, each one
    converted by ``kind`` (``str``, ``float`` or ``int``) and, with ``choices``, one of them.
    An empty list is refused unless ``allow_empty`` (``--baseline-gains ''``: none). Every error
    is a :class:`CLIError` naming the argument and the value."""
    one, many = _KIND_NAMES.get(kind, ("value", "values"))
    items = [x.strip() for x in (text or "").split(",") if x.strip()]
    try:
        vals = [kind(x) for x in items]
    except ValueError:
        raise CLIError(f"{arg} must be comma-separated {many}, got {text!r}") from None
    if not vals and not allow_empty:
        raise CLIError(f"{arg} must list at least one {one}, got {text!r}")
    if choices is not None:
        for v in vals:
            if v not in choices:
                raise CLIError(f"{arg}: unknown {v!r}; choose from {list(choices)}")
    return vals


def load_factory(spec: str, arg: str = "--policy"):
    """``"pkg.module:factory"`` -> the callable; errors name the argument and the module."""
    mod, _, attr = (spec or "").partition(":")
    if not mod or not attr:
        raise CLIError(f"{arg} must be 'package.module:factory', got {spec!r}")
    try:
        m = importlib.import_module(mod)
    except ImportError as exc:
        raise CLIError(f"{arg} {spec}: cannot import module {mod!r} ({exc})") from exc
    if not callable(getattr(m, attr, None)):
        raise CLIError(f"{arg} {spec}: module {mod!r} has no callable {attr!r}")
    return getattr(m, attr)


class ResultParts:
    """Finished parts of a long command, one file each under ``OUT/parts/``, so a crash keeps
    them and a rerun with the same settings skips them.

    ``key`` is any JSON-able description of what the part depends on (env arguments, seeds,
    policy); a part whose stored key differs, or whose file is unreadable, is recomputed.
    Parts are ``.npz`` archives of plain data and arrays (:func:`baselines.safeio.dump_part`):
    reading one runs no code, and its key is compared before its content is decoded. A symlinked
    ``OUT/parts`` is refused (the parts would be written outside ``OUT``).
    """

    def __init__(self, out: str, enabled: bool = True):
        self.dir = os.path.join(out, "parts")
        self.enabled = enabled
        if enabled:
            self._check_dir()

    def _check_dir(self) -> None:
        if os.path.islink(self.dir):
            raise CLIError(f"--out {os.path.dirname(self.dir)}: parts/ is a symlink ({os.readlink(self.dir)}); "
                           "results are written only inside --out (remove the link, or use --fresh)")
        os.makedirs(self.dir, exist_ok=True)
        if os.path.islink(self.dir) or not os.path.isdir(self.dir):
            raise CLIError(f"--out {os.path.dirname(self.dir)}: parts/ is not a folder inside --out")

    @staticmethod
    def _digest(key) -> str:
        return hashlib.sha256(json.dumps(key, sort_keys=True, default=str).encode()).hexdigest()

    def _path(self, name: str) -> str:
        safe = "".join(c if c.isalnum() or c in "-_.=" else "_" for c in name)
        return os.path.join(self.dir, f"{safe}.npz")

    def get(self, name: str, key):
        if not self.enabled or not os.path.lexists(self._path(name)):
            return None
        return load_part(self._path(name), self._digest(key))

    def put(self, name: str, key, value) -> None:
        if not self.enabled:
            return
        data = dump_part(self._digest(key), value)
        for attempt in range(5):
            # a concurrent run's discard removes the folder whenever it is empty, also between this
            # check and the temp file's creation; once the temp file is in it, it stays
            self._check_dir()
            try:
                atomic_write_bytes(self._path(name), data)
                return
            except FileNotFoundError:
                if attempt == 4:
                    raise

    def discard(self, names) -> None:
        """Remove these parts (once the complete result is written) and the folder if empty."""
        for name in names:
            try:
                os.remove(self._path(name))
            except FileNotFoundError:
                pass
        try:
            os.rmdir(self.dir)
        except OSError:  # not empty (another run's parts) or gone
            pass


class RunLock:
    """``OUT/.lock``: held (``flock``) by the process that trains in ``OUT``, with its pid and host.

    A second process is refused while the first lives. The kernel drops the lock when its holder
    dies (even by ``kill -9``), so a lock file left by a dead process is taken over; ``stale``
    then holds the dead pid (the caller says so).
    """

    def __init__(self, out: str):
        self.path = os.path.join(out, ".lock")
        self.fh = None
        self.stale = None

    def acquire(self) -> "RunLock":
        # no O_TRUNC and no symlink followed: a planted ``.lock -> victim`` is refused, not emptied
        fh = os.fdopen(open_nofollow(self.path, os.O_RDWR | os.O_CREAT), "r+", encoding="utf-8")
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:  # held by a live process (other failures propagate, naming the file)
            fh.seek(0)
            holder = fh.read(256).strip() or "another process"
            fh.close()
            raise RunLockedError(f"--out {os.path.dirname(self.path)}: a run is in progress there "
                                 f"(lock {self.path} held by {holder}); wait for it or use another folder") from None
        if not stat.S_ISREG(os.fstat(fh.fileno()).st_mode):
            fh.close()
            raise RunLockedError(f"lock {self.path} is not a regular file; remove it")
        fh.seek(0)
        prev = fh.read(256).strip()
        if prev:  # a clean release empties the file: its holder died while holding it
            self.stale = prev.split()[0].partition("=")[2] or prev
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid={os.getpid()} host={socket.gethostname()}\n")
        fh.flush()
        self.fh = fh
        return self

    def release(self) -> None:
        if self.fh is not None:
            try:
                self.fh.seek(0)
                self.fh.truncate()
                self.fh.flush()
                fcntl.flock(self.fh.fileno(), fcntl.LOCK_UN)
            finally:
                self.fh.close()
                self.fh = None

    def __enter__(self):
        return self.acquire()

    def __exit__(self, *exc):
        self.release()


#: env steps per second and policy on the shared 2-core machine: the rate behind the expected
#: duration a long command prints at its start (README: the 1 kHz reproduction, 3 x 20 000 steps,
#: in 30-50 s; the RL rate runs about as fast per step, so one rate serves every CLI)
STEPS_PER_S = 1500.0


class ClockAfterFirstUpdate:
    """The progress bar of every long command: a tqdm bar (on stderr) that appears at its first
    ``update``, so its rate and ETA start after the first steps: those carry the one-time numba
    compilation (tens of seconds for 100 steps), after which tqdm's ETA read hours.
    :func:`fftenv.numerics.compile_notice` prints a notice during that compilation instead."""

    def __init__(self, **kw):
        self.kw = {"mininterval": 0.5, "file": sys.stderr, **kw}
        self.bar = None

    def set_description(self, desc):
        self.kw["desc"] = desc
        if self.bar is not None:
            self.bar.set_description(desc)

    def update(self, n=1):
        if self.bar is None:
            from tqdm.auto import tqdm

            self.bar = tqdm(initial=n, **self.kw)  # tqdm's rate counts from `initial`
        else:
            self.bar.update(n)

    def write(self, text: str) -> None:
        """A line on stderr that does not break the bar."""
        if self.bar is None:
            print(text, file=sys.stderr, flush=True)
        else:
            self.bar.write(text, file=sys.stderr)

    def close(self):
        if self.bar is not None:
            self.bar.close()


def duration_text(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
