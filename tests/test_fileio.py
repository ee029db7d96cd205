"""fcn_common.fileio: the project's atomic write and the checkpoint checksum."""

import os

import numpy as np
import pytest

from fcn_common.fileio import array_checksum, atomic_write, atomic_write_text


def test_atomic_write_replaces_on_success_and_keeps_the_old_file_on_failure(tmp_path):
    p = tmp_path / "sub" / "f.txt"
    atomic_write_text(p, "one")
    assert p.read_text() == "one"
    with pytest.raises(RuntimeError), atomic_write(p) as tmp:
        tmp.write_text("half")
        raise RuntimeError("interrupted")
    assert p.read_text() == "one"
    assert os.listdir(p.parent) == ["f.txt"]  # no temporary left behind
    with atomic_write(p, suffix=".tmp.npz") as tmp:
        assert tmp.name.endswith(".tmp.npz") and tmp.parent == p.parent
        np.savez(tmp, a=np.arange(3))
    assert np.load(p)["a"].tolist() == [0, 1, 2]


def test_array_checksum_sees_values_dtypes_and_names_not_order():
    a = {"x": np.arange(4.0), "n": 3}
    ref = array_checksum(a.items())
    assert array_checksum(reversed(list(a.items()))) == ref
    assert array_checksum({"x": np.arange(4.0) + 1e-12, "n": 3}.items()) != ref
    assert array_checksum({"x": np.arange(4), "n": 3}.items()) != ref  # int dtype
    assert array_checksum({"y": np.arange(4.0), "n": 3}.items()) != ref


def _dead_pid() -> int:
    """The PID of a process that has exited (and been reaped)."""
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    return p.pid


def test_remove_stale_tmps_removes_only_the_temporaries_of_killed_writers(tmp_path):
    """Only atomic_write's own temporary names whose writer PID is gone are removed: not this
    process's, not a live process's, not other files; sub-folders only when recursive and
    not pruned."""
    import subprocess
    import sys

    from fcn_common.fileio import remove_stale_tmps, tmp_writer_pid

    dead = _dead_pid()
    live = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"])
    try:
        with atomic_write(tmp_path / "x.json") as tmp:  # the names atomic_write makes
            assert tmp_writer_pid(tmp) == os.getpid()
            tmp.write_text("{}")
        names = {f".a.json.{dead}.0123abcd.tmp": False, f".b.png.{dead}.89abcdef.tmp.png": False,
                 f".c.json.{os.getpid()}.0123abcd.tmp": True,
                 f".d.json.{live.pid}.0123abcd.tmp": True,
                 "notes.tmp": True, f".e.json.{dead}.tmp": True, f"f.json.{dead}.0123abcd.tmp": True}
        for sub in ("", "sub", "pruned"):
            (tmp_path / sub).mkdir(exist_ok=True)
            for n in names:
                (tmp_path / sub / n).write_text("half")
        gone = remove_stale_tmps(tmp_path)
        assert sorted(p.name for p in gone) == sorted(n for n, keep in names.items() if not keep)
        for n, keep in names.items():
            assert (tmp_path / n).exists() == keep, n
            assert (tmp_path / "sub" / n).exists(), n  # not recursive
        gone = remove_stale_tmps(tmp_path, recursive=True, prune=lambda d: d.name == "pruned")
        assert sorted(p.relative_to(tmp_path).as_posix() for p in gone) == sorted(
            f"sub/{n}" for n, keep in names.items() if not keep)
        assert all((tmp_path / "pruned" / n).exists() for n in names)
        assert (tmp_path / "x.json").read_text() == "{}"
    finally:
        live.kill()
        live.wait()


def test_folder_lock_refuses_a_second_holder_naming_the_folder_and_pid(tmp_path):
    """A second holder (another open of the lock file: flock locks conflict even within one
    process) is refused at once with the folder, the lock file and the holder's PID; the lock
    is free again after the first holder leaves."""
    from fcn_common.fileio import FolderLockedError, folder_lock

    lock = tmp_path / "out" / "runs" / ".study.lock"
    with folder_lock(lock, what="results folder out"):
        with pytest.raises(FolderLockedError) as e, folder_lock(lock, what="results folder out"):
            pass
        msg = str(e.value)
        assert msg.startswith("results folder out is in use by another process")
        assert f"pid {os.getpid()} on host" in msg and str(lock) in msg
    with folder_lock(lock):
        assert lock.read_text().startswith(f"{os.getpid()} on host")
