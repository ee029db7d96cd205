"""Files: the project's one atomic-write helper and the checksum of saved arrays.

``atomic_write(path)`` yields a temporary name in the target's directory; when the block
finishes without an exception the file is renamed over ``path`` (:func:`os.replace`, atomic on
POSIX and Windows within one file system), otherwise it is removed.  A reader therefore sees the
old file or the complete new one, never half of one.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import secrets
from pathlib import Path

import numpy as np

__all__ = ["atomic_write", "atomic_write_text", "array_checksum", "sha256_file"]


@contextlib.contextmanager
def atomic_write(path, suffix: str = ".tmp"):
    """Context manager: yields a temporary :class:`Path` beside ``path`` to write to.

    The parent directory is created if needed.  On success the temporary file replaces
    ``path``; on any exception it is deleted and the exception propagates.  ``suffix`` ends the
    temporary name (for writers that choose the format by it, e.g. ``".tmp.npz"``).
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    # a name unique to this process and call; the writer creates the file, so it gets the
    # usual permissions (umask) rather than mkstemp's 0600
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}{suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        raise


def atomic_write_text(path, text: str) -> Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    with atomic_write(path) as tmp:
        tmp.write_text(text)
    return Path(path)


def array_checksum(items) -> str:
    """SHA-256 (hex) of named values: ``items`` is an iterable of ``(name, value)``.

    Arrays enter with their dtype, shape and bytes (C order), scalars and strings with their
    ``repr``; the order of ``items`` is sorted by name first, so a mapping's order is irrelevant.
    """
    h = hashlib.sha256()
    for name, value in sorted(items, key=lambda kv: kv[0]):
        h.update(name.encode())
        if isinstance(value, np.ndarray):
            a = np.ascontiguousarray(value)
            h.update(f"{a.dtype.str}{a.shape}".encode())
            h.update(a.tobytes())
        else:
            h.update(repr(value).encode())
    return h.hexdigest()


def sha256_file(path) -> str:
    """Hex SHA-256 of a file's bytes (checksums of model weights and training checkpoints)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
