"""The file rules every CLI of ``baselines`` follows: one atomic write, no symlink followed where a
file is created or locked, paths from run files kept inside their folder, content hashes for
keys, and result parts in a format that runs no code when read.

* :func:`atomic_write` (and ``_bytes``/``_json``, :func:`save_figure`): the one durability rule,
  **fsync the file, then rename**. The data goes to a temp file beside the target (created
  exclusively, never through a symlink), is fsynced, renamed over the target, and the folder is
  fsynced: a reader or a concurrent writer sees the old file or the new one, and a crash or a full
  disk leaves the old one. Every result file of ``baselines`` is written here;
  :func:`fftenv.scenarios.save_scenario` follows the same rule (the env imports nothing of ``baselines``).
* :func:`open_nofollow`: ``os.open`` with ``O_NOFOLLOW`` and without ``O_TRUNC``, so a planted
  symlink (``OUT/.lock -> victim``) is refused rather than written through.
* :func:`confined`: a relative path read from a run file, resolved inside its folder; absolute
  paths, ``..`` and symlinks that leave the folder are refused.
* :func:`dump_part` / :func:`load_part`: a ``.npz`` archive (``allow_pickle=False``) of a JSON tree
  and its NumPy arrays; the stored key is compared before anything else is decoded.

This module imports nothing heavy (NumPy and the env's config only).
"""

from __future__ import annotations

import errno
import hashlib
import io
import json
import os
import stat

import numpy as np

from fftenv.config import EnvConfig, make_config

__all__ = ["atomic_write", "atomic_write_bytes", "atomic_write_json", "atomic_write_npz", "open_nofollow", "read_nofollow",
           "confined", "file_sha256", "content_key", "dump_part", "load_part", "save_figure", "MAX_PART_BYTES"]

#: a result part (metrics plus a policy's trajectories over its seeds) larger than this is refused
MAX_PART_BYTES = 1 << 30

_CLOEXEC = getattr(os, "O_CLOEXEC", 0)


def _fsync_dir(path: str) -> None:
    try:
        fd = os.open(os.path.dirname(os.path.abspath(path)) or ".", os.O_RDONLY | _CLOEXEC)
    except OSError:  # pragma: no cover - platforms without directory descriptors
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover - file systems without directory fsync
        pass
    finally:
        os.close(fd)


def atomic_write(path: str, writer) -> None:
    """Write ``path`` through ``writer(binary file object)``: temp file ``path.tmp<pid>`` (created
    with ``O_EXCL | O_NOFOLLOW``), fsync, rename over ``path``, fsync of the folder. On any error the
    temp file is removed and ``path`` is unchanged."""
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        os.remove(tmp)  # left by a dead process with our pid (or planted): unlinking never follows a link
    except FileNotFoundError:
        pass
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | _CLOEXEC, 0o644)
    try:
        with os.fdopen(fd, "wb") as fh:
            writer(fh)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
        _fsync_dir(path)
    finally:
        try:
            os.remove(tmp)
        except FileNotFoundError:
            pass


def atomic_write_bytes(path: str, data: bytes) -> None:
    atomic_write(path, lambda fh: fh.write(data))


def _json_default(o):
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


def atomic_write_json(path: str, data, indent=2, default=_json_default, **kw) -> None:
    atomic_write_bytes(path, json.dumps(data, indent=indent, default=default, **kw).encode())


def open_nofollow(path: str, flags: int, mode: int = 0o644) -> int:
    """``os.open(path, flags | O_NOFOLLOW)``; ``O_TRUNC`` is not allowed (truncate after locking).
    A symlink raises ``OSError`` naming the path."""
    if flags & os.O_TRUNC:
        raise ValueError("open_nofollow: O_TRUNC is not allowed (truncate the locked descriptor instead)")
    try:
        return os.open(path, flags | os.O_NOFOLLOW | _CLOEXEC, mode)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OSError(errno.ELOOP, f"{path} is a symlink; refusing to follow it (remove it)", path) from None
        raise


def read_nofollow(path: str, limit: int, what: str = "file") -> bytes:
    """The bytes of the regular file ``path`` (not a symlink, at most ``limit`` bytes)."""
    fd = open_nofollow(path, os.O_RDONLY | os.O_NONBLOCK)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise ValueError(f"{what} {path}: not a regular file")
        if st.st_size > limit:
            raise ValueError(f"{what} {path}: {st.st_size} bytes is over the limit of {limit} bytes")
        with os.fdopen(os.dup(fd), "rb") as fh:
            return fh.read(limit + 1)
    finally:
        os.close(fd)


def confined(root: str, rel, what: str) -> str:
    """``root/rel`` for a relative ``rel`` read from a file in ``root``; raises ``ValueError``
    naming ``what`` if ``rel`` is not a plain string, is absolute, contains ``..`` or resolves
    (through symlinks) outside ``root``."""
    if not isinstance(rel, str) or not rel or "\x00" in rel:
        raise ValueError(f"{what}: expected a file name inside {root}, got {rel!r}")
    if os.path.isabs(rel) or ".." in rel.replace("\\", "/").split("/"):
        raise ValueError(f"{what}: {rel!r} is not inside {root} (absolute paths and '..' are refused)")
    path = os.path.join(root, rel)
    real_root = os.path.realpath(root)
    if os.path.commonpath([real_root, os.path.realpath(path)]) != real_root:
        raise ValueError(f"{what}: {rel!r} resolves outside {root} (a symlink out of the folder is refused)")
    return path


def file_sha256(path: str) -> str:
    """The SHA-256 of a file's bytes (what a result part's key records of a model or scenario file)."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


# ------------------------------------------------------------------ result parts
def _encode(v, arrays: list):
    """A JSON tree of ``v``: arrays and NumPy scalars go to ``arrays`` (referenced by index)."""
    if v is None or isinstance(v, (bool, str)) or type(v) in (int, float):
        return v
    if isinstance(v, (np.ndarray, np.generic)):
        a = np.asarray(v)
        if a.dtype.hasobject or a.dtype.kind not in "biufcUS":
            raise TypeError(f"result part: cannot store an array of dtype {a.dtype}")
        arrays.append(a)
        return {"__array__": len(arrays) - 1, "scalar": isinstance(v, np.generic)}
    if isinstance(v, EnvConfig):
        return {"__config__": _encode(v.to_kwargs(), arrays)}
    if isinstance(v, (list, tuple)):
        items = [_encode(x, arrays) for x in v]
        return items if isinstance(v, list) else {"__tuple__": items}
    if isinstance(v, dict):
        if all(isinstance(k, str) and not k.startswith("__") for k in v):
            return {k: _encode(x, arrays) for k, x in v.items()}
        return {"__items__": [[_encode(k, arrays), _encode(x, arrays)] for k, x in v.items()]}
    if isinstance(v, (int, float)):  # bool and exact types handled above: int/float subclasses
        return _encode(float(v) if isinstance(v, float) else int(v), arrays)
    raise TypeError(f"result part: cannot store a {type(v).__name__}")


def _decode(v, arrays):
    if isinstance(v, list):
        return [_decode(x, arrays) for x in v]
    if not isinstance(v, dict):
        return v
    if "__array__" in v:
        a = arrays[f"a{int(v['__array__'])}"]
        return a[()] if v.get("scalar") else a
    if "__tuple__" in v:
        return tuple(_decode(x, arrays) for x in v["__tuple__"])
    if "__items__" in v:
        return {_hashable(_decode(k, arrays)): _decode(x, arrays) for k, x in v["__items__"]}
    if "__config__" in v:
        return make_config(_decode(v["__config__"], arrays))
    return {k: _decode(x, arrays) for k, x in v.items()}


def _hashable(k):
    return tuple(_hashable(x) for x in k) if isinstance(k, list) else k


def atomic_write_npz(path: str, arrays: dict) -> None:
    """Numeric ``arrays`` as an ``.npz`` at ``path`` (:func:`atomic_write`); object arrays are refused,
    so the file never needs a pickle to read."""
    buf = io.BytesIO()
    np.savez(buf, allow_pickle=False, **arrays)
    atomic_write_bytes(path, buf.getvalue())


def dump_part(key: str, value) -> bytes:
    """``value`` (plain data, NumPy arrays, an ``EnvConfig``) as ``.npz`` bytes holding ``key``."""
    arrays: list = []
    tree = json.dumps(_encode(value, arrays))
    buf = io.BytesIO()
    np.savez(buf, key=np.array(key), tree=np.array(tree), **{f"a{i}": a for i, a in enumerate(arrays)})
    return buf.getvalue()


def load_part(path: str, key: str):
    """The value stored in ``path`` if its key is ``key``, else ``None`` (also for a torn, foreign
    or symlinked file). Nothing is decoded before the key matched; no pickle is ever read."""
    try:
        data = read_nofollow(path, MAX_PART_BYTES, "result part")
        with np.load(io.BytesIO(data), allow_pickle=False) as z:
            if str(z["key"][()]) != key:
                return None
            arrays = {n: z[n] for n in z.files if n.startswith("a")}
            return _decode(json.loads(str(z["tree"][()])), arrays)
    except Exception:  # noqa: BLE001 - a torn, foreign or symlinked file: recompute the part
        return None


#: the files of a training run a loaded model depends on
MODEL_FILES = ("config.json", "model.zip", "vecnormalize.json", "vecnormalize.pkl")


def content_key(env_kwargs: dict | None = None, models=()) -> dict:
    """What a result part depends on beyond its arguments, by content: the scenario file's
    SHA-256 and the config it resolves to (its ``base:`` files included), and the SHA-256 of each
    model folder's files. An edited scenario or a retrained model makes a stored part stale."""
    key = {}
    if env_kwargs is not None:
        kw = dict(env_kwargs)
        scen = kw.get("scenario")
        if isinstance(scen, (str, os.PathLike)) and os.path.splitext(os.fspath(scen))[1] and os.path.isfile(scen):
            key["scenario_sha256"] = file_sha256(os.fspath(scen))
        try:
            key["config"] = make_config(**kw).to_kwargs()
        except TypeError:  # a custom Path or Disturbance subclass has no plain form: its arguments stand
            key["config"] = None
    if models:
        key["models"] = {os.path.abspath(d): {f: file_sha256(os.path.join(d, f)) for f in MODEL_FILES
                                              if os.path.isfile(os.path.join(d, f))} for d in models}
    return key


def save_figure(fig, path: str, **kwargs) -> str:
    """``fig.savefig`` through :func:`atomic_write` (a planted symlink at ``path`` is replaced, not
    written through); the format from the file's extension. Returns ``path``."""
    fmt = os.path.splitext(path)[1].lstrip(".").lower() or "png"
    atomic_write(path, lambda fh: fig.savefig(fh, format=fmt, **kwargs))
    return path
