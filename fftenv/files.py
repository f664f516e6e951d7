"""Reading files a user may have received from others: only regular files, a size limit checked
on the open file, and YAML through a safe loader that refuses duplicate keys and alias bombs.

A FIFO, a device (a symlink to ``/dev/zero``) or a folder is refused before anything is read, so
a misnamed path cannot block or exhaust memory; the size is taken from the open descriptor, so a
file swapped after the check cannot grow past the limit either (at most ``limit + 1`` bytes are
read).
"""

from __future__ import annotations

import os
import stat

import yaml

__all__ = ["read_regular_file", "load_yaml", "MAX_YAML_NODES"]

#: a YAML document may expand (aliases counted at every use) to at most this many nodes: a
#: 1024-robot scenario with explicit poses and graph is ~1e6 nodes; an alias bomb is 1e9 and more
MAX_YAML_NODES = 2_000_000


def read_regular_file(path, limit: int, what: str = "file") -> bytes:
    """The bytes of ``path`` if it is a regular file of at most ``limit`` bytes; otherwise a
    ``ValueError`` naming ``what``, the path and the rule. The open does not block on a FIFO."""
    p = os.fspath(path)
    try:
        fd = os.open(p, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise ValueError(f"{what} {p}: cannot be read: {type(exc).__name__}: {exc.strerror or exc}") from exc
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a folder" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "not a regular file")
            raise ValueError(f"{what} {p}: is {kind}; only regular files are read")
        if st.st_size > limit:
            raise ValueError(f"{what} {p}: {st.st_size} bytes is over the limit of {limit} bytes")
        chunks, n = [], 0
        while n <= limit:
            b = os.read(fd, min(1 << 16, limit + 1 - n))
            if not b:
                break
            chunks.append(b)
            n += len(b)
        if n > limit:
            raise ValueError(f"{what} {p}: over the limit of {limit} bytes")
        return b"".join(chunks)
    finally:
        os.close(fd)


class _StrictLoader(yaml.SafeLoader):
    """PyYAML's safe loader (plain data only) that refuses a key given twice in one mapping."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    dup = key in seen
                except TypeError:  # an unhashable key: the base class names it
                    break
                if dup:
                    raise yaml.constructor.ConstructorError(
                        "while constructing a mapping", node.start_mark, f"found duplicate key {key!r}",
                        key_node.start_mark)
                seen.add(key)
        return super().construct_mapping(node, deep=deep)


def _expanded_size(root, limit: int) -> int:
    """Nodes of the document with every alias expanded (memoized per node, so the count costs the
    size of the file, not of the expansion); stops as soon as it passes ``limit``."""
    memo: dict[int, int] = {}
    active: set[int] = set()

    def size(node) -> int:
        k = id(node)
        if k in memo:
            return memo[k]
        if k in active:  # a recursive alias: infinite expansion
            return limit + 1
        active.add(k)
        n = 1
        if isinstance(node, yaml.SequenceNode):
            for child in node.value:
                n += size(child)
                if n > limit:
                    break
        elif isinstance(node, yaml.MappingNode):
            for kn, vn in node.value:
                n += size(kn) + size(vn)
                if n > limit:
                    break
        active.discard(k)
        memo[k] = n
        return n

    return size(root)


def load_yaml(text: str, what: str = "YAML", max_nodes: int = MAX_YAML_NODES):
    """Plain data from YAML ``text`` (the safe loader: no Python objects). A duplicate key, or
    aliases that expand past ``max_nodes`` nodes, raise ``ValueError`` naming ``what``."""
    loader = _StrictLoader(text)
    try:
        node = loader.get_single_node()
        if node is None:
            return None
        n = _expanded_size(node, max_nodes)
        if n > max_nodes:
            raise ValueError(f"{what}: its aliases expand to more than {max_nodes} nodes "
                             "(fftenv.files.MAX_YAML_NODES); write the values out")
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        raise ValueError(f"{what}: cannot be read: {type(exc).__name__}: {' '.join(str(exc).split())}") from exc
    except RecursionError as exc:
        raise ValueError(f"{what}: nested too deeply") from exc
    finally:
        loader.dispose()
