"""What the command-line tools of ``baselines`` share: the parser, one-line errors, output checks,
named side files, result parts that survive a crash, and the run-folder lock of ``train``.

Every CLI (``train``, ``evaluate``, ``compare``, ``sweep``, ``train_rllib``) builds its parser with
:func:`make_parser` (usage ``python -m baselines.X``, every option's default in ``--help``, a
``--debug`` flag) and runs through :func:`run_main`: an expected error (bad argument, unwritable
``--out``, corrupt file, missing module, model that does not fit the env) is printed as ONE line
``python -m baselines.X: error: ...`` and the exit status is 2; ``--debug`` shows the traceback.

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
import socket
import stat
import sys
import traceback

from fftenv.files import read_regular_file

from baselines.safeio import atomic_write_bytes, atomic_write_json, dump_part, load_part, open_nofollow

__all__ = ["CLIError", "CorruptFileError", "RunLockedError", "make_parser", "run_main", "run_cli", "check_writable_dir",
           "read_json", "json_arg", "load_factory", "atomic_write_bytes", "atomic_write_json", "ResultParts",
           "RunLock", "EXPECTED_ERRORS", "duration_text", "add_trust_pickle"]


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


def run_main(prog: str, body, argv) -> int:
    """``body()`` with expected errors as one line on stderr and exit status 2 (``--debug`` in
    ``argv``: the traceback too)."""
    debug = "--debug" in (sys.argv[1:] if argv is None else list(argv))
    try:
        rc = body()
    except EXPECTED_ERRORS as exc:
        if debug:
            traceback.print_exc()
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr, flush=True)
        return 2
    return 0 if rc is None else int(rc)


def run_cli(build_parser, body, argv=None) -> int:
    """A CLI's ``main``: parse ``argv`` with ``build_parser()``, then ``body(args)`` through
    :func:`run_main` (one-line errors, exit status 2)."""
    p = build_parser()
    a = p.parse_args(argv)
    return run_main(p.prog, lambda: body(a), argv)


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
        if self.enabled:
            self._check_dir()  # a concurrent run may have cleaned up meanwhile
            atomic_write_bytes(self._path(name), dump_part(self._digest(key), value))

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


def duration_text(seconds: float) -> str:
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.0f} min"
    return f"{seconds / 3600:.1f} h"
