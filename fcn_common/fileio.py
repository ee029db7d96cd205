"""Files: the project's one atomic-write helper and the checksum of saved arrays.

``atomic_write(path)`` yields a temporary name in the target's directory; when the block
finishes without an exception the file is renamed over ``path`` (:func:`os.replace`, atomic on
POSIX and Windows within one file system), otherwise it is removed.  A reader therefore sees the
old file or the complete new one, never half of one.

A writer killed inside the block (SIGKILL, power loss of the process) leaves its temporary file
behind: :func:`remove_stale_tmps` removes such files (the name carries the writer's PID; only a
file whose writer is no longer running is removed).  :func:`folder_lock` takes an exclusive
lock on a lock file (``fcntl.flock``), refusing at once with :class:`FolderLockedError` (naming
the folder and the holder's PID) when another process holds it.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import re
import secrets
import socket
from pathlib import Path

import numpy as np

__all__ = ["atomic_write", "atomic_write_text", "array_checksum", "sha256_file",
           "FolderLockedError", "folder_lock", "remove_stale_tmps", "tmp_writer_pid"]

#: the temporary names :func:`atomic_write` makes: ``.<target name>.<pid>.<8 hex><suffix>``
#: with a suffix starting ``.tmp`` (``.tmp``, ``.tmp.npz``, ``.tmp.png``, ...)
_TMP_NAME = re.compile(r"^\.(?P<target>.+)\.(?P<pid>[0-9]+)\.[0-9a-f]{8}\.tmp(\.[A-Za-z0-9]+)*$")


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


# ---------------------------------------------------------------------------- left-overs, locks
def tmp_writer_pid(path) -> int | None:
    """PID of the :func:`atomic_write` writer that made temporary file ``path``, or None when the
    name is not one of :func:`atomic_write`'s temporary names."""
    m = _TMP_NAME.match(Path(path).name)
    return int(m.group("pid")) if m else None


def _pid_running(pid: int) -> bool:
    """True if a process ``pid`` exists on this machine (a zombie counts as running)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def remove_stale_tmps(folder, recursive: bool = False, prune=None) -> list[Path]:
    """Delete the temporary files of :func:`atomic_write` writers that were killed.

    Only names of :func:`atomic_write`'s pattern (``.<name>.<pid>.<hex>.tmp*``) whose writer PID
    is not a running process are removed (never this process's own, never a live writer's;
    call it under a lock that keeps other writers out, e.g. :func:`folder_lock`, as PIDs are
    only known on this machine).  ``recursive``: also in sub-folders, except those for which
    ``prune(folder)`` is true.  Returns the removed paths.
    """
    folder = Path(folder)
    if not folder.is_dir():
        return []
    removed = []
    for entry in sorted(folder.iterdir()):
        if entry.is_dir() and not entry.is_symlink():
            if recursive and not (prune is not None and prune(entry)):
                removed += remove_stale_tmps(entry, True, prune)
            continue
        pid = tmp_writer_pid(entry)
        if pid is None or pid == os.getpid() or _pid_running(pid):
            continue
        with contextlib.suppress(FileNotFoundError):
            entry.unlink()
            removed.append(entry)
    return removed


class FolderLockedError(RuntimeError):
    """Another process holds the lock of a folder (:func:`folder_lock`)."""


@contextlib.contextmanager
def folder_lock(lock_file, what=None):
    """Context manager: hold an exclusive ``fcntl.flock`` on ``lock_file`` (created if needed).

    Does not wait: when another process holds it, raises :class:`FolderLockedError` naming
    ``what`` (default: the lock file's folder), the lock file and the holder's PID and host
    (written into the lock file by the holder).  The lock goes with the process (a killed
    holder releases it); the file stays, holding the last holder's PID.
    """
    import fcntl

    lock_file = Path(lock_file)
    lock_file.parent.mkdir(parents=True, exist_ok=True)
    what = lock_file.parent if what is None else what
    with open(lock_file, "a+") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            fh.seek(0)
            holder = fh.read().strip() or "unknown (it has just taken the lock)"
            raise FolderLockedError(
                f"{what} is in use by another process: pid {holder} holds the lock "
                f"{lock_file}; wait for it to finish (or stop it) and run again") from None
        try:
            fh.seek(0)
            fh.truncate()
            fh.write(f"{os.getpid()} on host {socket.gethostname()}\n")
            fh.flush()
            yield lock_file
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)
