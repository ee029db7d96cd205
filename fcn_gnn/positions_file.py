"""Positions files of ``python -m fcn_gnn.predict``: read configurations
(:func:`load_positions`), write their labels (:func:`write_labels`).

A positions file is a ``.npz`` or ``.h5``/``.hdf5`` file with arrays ``positions`` (N, 2),
``radii`` (N,), ``box`` (2,) = (Lx, Ly) and optionally ``shift`` (scalar, the Lees-Edwards offset
of the image above the box; default 0).  Several configurations of the same N may be stacked:
``positions`` (F, N, 2), ``radii`` (N,) or (F, N), ``box`` (2,) or (F, 2), ``shift`` scalar or
(F,).  The labels file holds ``labels`` (bool, (N,) or (F, N): particle has at least one
frictional contact) and ``probabilities`` (float32, same shape).  The file is checked before
anything is computed: at least one particle, finite positions, radii > 0, a finite box, a
finite shift; a file that is not what its suffix says (a CSV renamed ``.npz``, a ``.npy``) is
named as what it is.
"""

from __future__ import annotations

import os
from pathlib import Path

import h5py
import numpy as np

from fcn_common.fileio import atomic_write

__all__ = ["load_positions", "refuse_overwriting_inputs", "write_labels"]

_ARRAYS = ("positions", "radii", "box", "shift")
_ACCEPTED = ("accepted: .npz (numpy.savez) or .h5/.hdf5 (HDF5) holding arrays positions (N, 2) "
             "or (F, N, 2), radii (N,), box (2,) = (Lx, Ly) and optional shift (e.g. from a CSV: "
             "numpy.loadtxt, then numpy.savez)")


def _what_file_is(path: Path) -> str:
    """A short description of a file's format from its first bytes (for error messages)."""
    with open(path, "rb") as f:
        head = f.read(64)
    if head.startswith((b"PK\x03\x04", b"PK\x05\x06")):
        return "a zip archive (.npz)"
    if head.startswith(b"\x93NUMPY"):
        return "a single NumPy array (.npy, numpy.save)"
    if head.startswith(b"\x89HDF\r\n\x1a\n"):
        return "an HDF5 file"
    if head[:1] == b"\x80":
        return "a Python pickle (never read: it could run code)"
    if not head:
        return "empty"
    try:
        text = head.decode("utf-8")
    except UnicodeDecodeError:
        return f"binary data of an unknown format (starts with {head[:8]!r})"
    if all(c.isprintable() or c in "\r\n\t" for c in text):
        return f"text (CSV?) starting with {text.splitlines()[0][:40]!r}"
    return f"data of an unknown format (starts with {head[:8]!r})"


def _read_arrays(path: Path) -> dict:
    """The arrays of ``_ARRAYS`` present in a positions file, as read (no conversion)."""
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".h5", ".hdf5"):
        raise ValueError(f"{path}: unsupported suffix {suffix!r} (the file is "
                         f"{_what_file_is(path)}); {_ACCEPTED}")
    what = _what_file_is(path)
    if not (what.startswith("a zip archive") if suffix == ".npz" else h5py.is_hdf5(path)):
        raise ValueError(f"{path}: not a {suffix} file: it is {what}; {_ACCEPTED}")
    try:
        if suffix == ".npz":
            with np.load(path, allow_pickle=False) as z:
                return {k: _npz_array(z, k, path) for k in _ARRAYS if k in z.files}
        with h5py.File(path, "r") as f:
            out = {}
            for k in _ARRAYS:
                if k in f:
                    if not isinstance(f[k], h5py.Dataset):
                        raise ValueError(f"{path}: {k!r} is an HDF5 {type(f[k]).__name__} "
                                         f"(group), not a dataset; {_ACCEPTED}")
                    out[k] = np.asarray(f[k][()])
            return out
    except OSError as e:
        raise ValueError(f"{path}: cannot read it as {suffix} ({e})") from e


def _npz_array(z, key: str, path: Path) -> np.ndarray:
    try:
        return np.asarray(z[key])
    except ValueError as e:  # object arrays: refused with allow_pickle=False
        raise ValueError(f"{path}: array {key!r} holds Python objects, which are never "
                         f"unpickled; save numeric arrays ({_ACCEPTED})") from e


def _numeric(path: Path, name: str, arr) -> np.ndarray:
    arr = np.asarray(arr)
    if arr.dtype.kind not in "biuf":
        raise ValueError(f"{path}: {name} must be numeric, got dtype {arr.dtype}")
    return arr.astype(np.float64)


def load_positions(path) -> dict:
    """Read a positions file (module docstring): dict of float64 arrays ``positions``
    (F, N, 2), ``radii`` (F, N), ``box`` (F, 2), ``shift`` (F,) and ``stacked`` (whether the
    file held several configurations).  Positions are returned as stored (any periodic image;
    the graph builder wraps them).  ValueError names the file and the problem: not the format
    its suffix says, a group instead of an array, a missing array, a wrong shape, no particle,
    NaN/inf, radii or box <= 0."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such positions file")
    arrays = _read_arrays(path)
    for k in ("positions", "radii", "box"):
        if k not in arrays:
            raise ValueError(f"{path}: missing array {k!r} (needs positions (N, 2), radii (N,), "
                             "box (2,), optional shift)")
    pos = _numeric(path, "positions", arrays["positions"])
    stacked = pos.ndim == 3
    if pos.ndim == 2:
        pos = pos[None]
    if pos.ndim != 3 or pos.shape[2] != 2:
        raise ValueError(f"{path}: positions must have shape (N, 2) or (F, N, 2), got "
                         f"{arrays['positions'].shape}")
    nf, n = pos.shape[:2]
    if nf == 0 or n == 0:
        raise ValueError(f"{path}: positions of shape {arrays['positions'].shape} hold no "
                         "particle: a configuration needs at least one")

    def per_frame(name, arr, shape):
        arr = _numeric(path, name, arr)
        if arr.shape == shape:
            return np.broadcast_to(arr, (nf, *shape)).copy()
        if arr.shape == (nf, *shape):
            return arr
        raise ValueError(f"{path}: {name} must have shape {shape} or {(nf, *shape)}, got "
                         f"{arr.shape}")

    out = {"positions": pos, "radii": per_frame("radii", arrays["radii"], (n,)),
           "box": per_frame("box", arrays["box"], (2,)),
           "shift": per_frame("shift", arrays.get("shift", 0.0), ()), "stacked": stacked}
    _check_values(path, out)
    return out


def _check_values(path: Path, d: dict) -> None:
    for name, allowed, ok in (
            ("positions", "finite", np.isfinite(d["positions"])),
            ("radii", "finite and > 0", np.isfinite(d["radii"]) & (d["radii"] > 0)),
            ("box", "finite and > 0", np.isfinite(d["box"]) & (d["box"] > 0)),
            ("shift", "finite", np.isfinite(d["shift"]))):
        if not np.all(ok):
            first = np.argwhere(~ok)[0]
            raise ValueError(f"{path}: {name} must be {allowed}: {int(np.sum(~ok))} bad "
                             f"value(s), first {float(d[name][tuple(first)])!r} at index "
                             f"{tuple(int(i) for i in first)}")


def refuse_overwriting_inputs(out: Path, inputs) -> None:
    """ValueError if ``out`` is (after resolving links and relative paths, or as the same
    file on disk) one of ``inputs``."""
    target = out.resolve()
    for p in inputs:
        p = Path(p)
        same = target == p.resolve()
        if not same and out.exists() and p.exists():
            same = os.path.samefile(out, p)
        if same:
            raise ValueError(f"--out {out}: is the input file {p}; writing the labels there "
                             "would overwrite it: choose another output name")


def write_labels(path: Path, labels, probs, model_dir) -> None:
    """Write ``labels`` and ``probabilities`` (and the model folder's name) to ``path``
    (``.npz`` or ``.h5``/``.hdf5``, atomically); ValueError for another suffix."""
    suffix = path.suffix.lower()
    if suffix not in (".npz", ".h5", ".hdf5"):
        raise ValueError(f"--out {path}: unsupported suffix {suffix!r}; allowed: .npz, .h5, "
                         ".hdf5")
    with atomic_write(path, suffix=".tmp" + suffix) as tmp:
        _write_arrays(tmp, suffix, labels, probs, model_dir)


def _write_arrays(tmp, suffix, labels, probs, model_dir):
    if suffix == ".npz":
        np.savez(tmp, labels=labels, probabilities=probs, model_dir=np.str_(str(model_dir)))
    elif suffix in (".h5", ".hdf5"):
        with h5py.File(tmp, "w") as f:
            f["labels"] = labels
            f["probabilities"] = probs
            f.attrs["model_dir"] = str(model_dir)
