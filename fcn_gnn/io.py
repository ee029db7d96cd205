"""HDF5 run files: one file per (condition, seed) run, written by :mod:`fcn_gnn.sample`.

File layout (``FORMAT_VERSION = 2``)
------------------------------------
Root attributes:
  ``format`` = ``"fcn-run"``, ``format_version``, ``fcn_env_version`` (``fcn_env.__version__``
  of the writer), ``complete`` (bool; only a finished run is ``True``), ``n_frames``,
  ``config_json`` (the full :class:`fcn_env.SimConfig` as JSON, the authoritative copy) and
  ``meta_json`` (the sampler's metadata as JSON).
Group ``config``: one attribute per ``SimConfig`` field, for h5dump/HDFView readers; a ``None``
  value (e.g. ``kn=None``, automatic) is stored as the string ``"None"``.
Group ``meta``: the scalar/string entries of ``meta`` as attributes (JSON holds all of it).
Group ``frames`` (F frames of N particles; every array float64 unless said otherwise):
  ``positions`` (F, N, 2), ``radii`` (F, N), ``angles`` (F, N), ``box`` (F, 2), ``shift``,
  ``strain``, ``shear_rate``, ``time``, ``eta_r`` (F,), ``stress`` (F, 2, 2),
  ``node_labels`` (F, N) int8, ``packing_seed`` (F,) int64,
  contacts of all frames concatenated: ``contact_offsets`` (F+1,) int64 (frame f owns rows
  ``offsets[f]:offsets[f+1]``), ``contact_pairs`` (C, 2) int32, ``contact_states`` (C,) int8,
  ``normal_forces`` (C,), ``tangential_forces`` (C, 2).
Group ``rheology``: 1D arrays of equal length (``strain``, ``shear_rate``, ``eta_r``, ``Z``,
  ``Z_mu``, and whatever else the sampler records), sampled finer than the frames.

Datasets are gzip-compressed with the shuffle filter and carry Fletcher-32 checksums, so a
damaged chunk is reported on read instead of returning wrong numbers.

Whole-file check (files written since 2026-12; no change of ``FORMAT_VERSION``, so cache keys
are unchanged): root attribute ``dataset_sha256`` is a JSON object with the SHA-256 of every
dataset (``"frames/positions"``, ``"rheology/strain"``, ...: name, dtype, shape and values,
:func:`fcn_common.fileio.array_checksum`) and ``header_sha256`` the SHA-256 of the root
attributes ``format``, ``format_version``, ``n_frames``, ``complete``, ``config_json``,
``meta_json`` and ``dataset_sha256`` (not ``fcn_env_version``, which the version check reads).
Every read (:func:`read_header` too) checks ``header_sha256`` and that the file holds exactly
the datasets listed; :func:`read_run` checks the digest of every dataset it reads (the frames
unless ``frames=False``, the rheology always).  So a dataset rewritten by hand (its
Fletcher-32 recomputed by HDF5) or an edited config is refused.  A file written before the
record existed (no ``dataset_sha256``) is read with the per-chunk Fletcher-32 checks only and
a warning that says so (once per file and process); regenerate it for the whole-file check.

This module defines the format only: it converts, writes and reads, and never runs or
observes a simulation (:func:`make_frame` turns a state and an observation someone else made
into a :class:`Frame`; :func:`fcn_gnn.sample.frame_from_sim` observes a simulator).

Writes are atomic: the file is written under a temporary name in the same directory and
renamed over the target (:func:`fcn_common.fileio.atomic_write`), so a reader never sees half a
file.
:func:`read_run` refuses incomplete, version-mismatched and corrupt files with a
:class:`DatasetError` naming the file and the problem.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

import fcn_env
from fcn_common.fileio import array_checksum, atomic_write
from fcn_env.config import ConfigError, SimConfig

__all__ = ["FORMAT_VERSION", "FRAME_OBSERVATION_KEYS", "DatasetError", "IncompleteRunError",
           "StaleRunError",
           "Frame", "RunData", "make_frame", "read_run", "read_header", "write_run"]

FORMAT_VERSION = 2  # 2: contact_law in the config (LF-DEM's abar-scaled springs by default)
_FORMAT = "fcn-run"
#: root attributes covered by ``header_sha256`` (module docstring), with their types
_HEADER_FIELDS = {"format": str, "format_version": int, "n_frames": int, "complete": bool,
                  "config_json": str, "meta_json": str, "dataset_sha256": str}

log = logging.getLogger(__name__)
_warned_legacy: set = set()


class DatasetError(RuntimeError):
    """A run file cannot be used: missing, incomplete, corrupt or from another version."""


class IncompleteRunError(DatasetError):
    """The file is a readable run file whose run did not finish (``complete=False``)."""


class StaleRunError(DatasetError):
    """The file is sound but was sampled under a rule that would give other data for this run
    (a start that shear-jammed under another arrest confirmation): sample it again."""


@dataclass
class Frame:
    """One configuration with its contacts and labels (see the module docstring for units)."""

    positions: np.ndarray  #: (N, 2) float64
    radii: np.ndarray  #: (N,)
    angles: np.ndarray  #: (N,)
    box: np.ndarray  #: (2,) = (Lx, Ly)
    shift: float  #: Lees-Edwards offset of the image above the box
    strain: float
    shear_rate: float
    stress: np.ndarray  #: (2, 2), sigma/sigma0
    contact_pairs: np.ndarray  #: (M, 2) int64, i < j
    contact_states: np.ndarray  #: (M,) int8: 1 frictionless, 2 sticking, 3 sliding
    normal_forces: np.ndarray  #: (M,)
    tangential_forces: np.ndarray  #: (M, 2)
    node_labels: np.ndarray  #: (N,) int8
    time: float = float("nan")
    eta_r: float = float("nan")
    packing_seed: int = -1  #: seed of the packing this frame was sheared from


@dataclass
class RunData:
    """A run: its config, root attributes (``attrs["meta"]`` = the sampler's metadata),
    frames and rheology series."""

    config: SimConfig
    attrs: dict
    frames: list[Frame]
    rheology: dict = field(default_factory=dict)


#: the observation entries a frame holds (an ``fcn_env.Observation``'s attributes, or the keys
#: of the env's ``info`` dict, which carry the same values)
FRAME_OBSERVATION_KEYS = ("shear_rate", "stress", "contact_pairs", "contact_states",
                          "normal_forces", "tangential_forces", "node_labels", "eta_r")


def make_frame(state, observation, packing_seed: int = -1) -> Frame:
    """A :class:`Frame` from a configuration and what was observed on it (no simulation here:
    the callers observe; this only converts and copies).

    Args:
        state: an object with ``positions`` (N, 2), ``radii`` (N,), ``angles`` (N,), ``box``
            (Lx, Ly), ``shift``, ``strain`` and ``time`` (e.g. ``fcn_env.SimState``).
        observation: an ``fcn_env.Observation`` or a mapping such as the env's ``info`` with
            the entries :data:`FRAME_OBSERVATION_KEYS` (stress in sigma0 units, forces in F0).
        packing_seed: seed of the packing the frame was sheared from (-1: unknown).
    """
    is_map = isinstance(observation, dict)
    missing = [k for k in FRAME_OBSERVATION_KEYS
               if (k not in observation if is_map else not hasattr(observation, k))]
    if missing:
        raise ValueError(f"make_frame: the observation lacks {missing} (needs "
                         f"{list(FRAME_OBSERVATION_KEYS)})")

    def o(name):
        return observation[name] if is_map else getattr(observation, name)

    st = state
    return Frame(
        positions=np.array(st.positions, dtype=np.float64),
        radii=np.array(st.radii, dtype=np.float64),
        angles=np.array(st.angles, dtype=np.float64),
        box=np.array(st.box, dtype=np.float64),
        shift=float(st.shift),
        strain=float(st.strain),
        shear_rate=float(o("shear_rate")),
        stress=np.array(o("stress"), dtype=np.float64).reshape(2, 2),
        contact_pairs=np.array(o("contact_pairs"), dtype=np.int64).reshape(-1, 2),
        contact_states=np.array(o("contact_states"), dtype=np.int8).reshape(-1),
        normal_forces=np.array(o("normal_forces"), dtype=np.float64).reshape(-1),
        tangential_forces=np.array(o("tangential_forces"), dtype=np.float64).reshape(-1, 2),
        node_labels=np.array(o("node_labels"), dtype=np.int8).reshape(-1),
        time=float(st.time),
        eta_r=float(o("eta_r")),
        packing_seed=int(packing_seed),
    )


# ---------------------------------------------------------------------------- writing
def _json_default(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"meta value {o!r} of type {type(o).__name__} is not JSON-serialisable")


def _ds(g, name, data, dtype=None):
    data = np.asarray(data, dtype=dtype)
    kw = {}
    if data.size > 0 and data.ndim > 0:
        kw = dict(compression="gzip", compression_opts=4, shuffle=True, fletcher32=True,
                  chunks=True)
    g.create_dataset(name, data=data, **kw)


def write_run(path, config: SimConfig, frames: list[Frame], rheology: dict | None = None,
              meta: dict | None = None, complete: bool = True) -> Path:
    """Write a run file atomically (:func:`fcn_common.fileio.atomic_write`).

    ``complete=False`` marks a checkpoint of an unfinished run (the sampler's ``.partial``
    files); :func:`read_run` refuses such a file unless ``allow_incomplete=True``.
    """
    path = Path(path)
    if not isinstance(config, SimConfig):
        raise TypeError(f"config must be a SimConfig, got {type(config).__name__}")
    frames = list(frames)
    rheology = dict(rheology or {})
    meta = dict(meta or {})
    meta_json = json.dumps(meta, default=_json_default, sort_keys=True)
    n_part = {len(f.radii) for f in frames}
    if len(n_part) > 1:
        raise ValueError(f"all frames of a run must have the same number of particles, got {n_part}")
    lengths = {k: len(np.asarray(v).reshape(-1)) for k, v in rheology.items()}
    if len(set(lengths.values())) > 1:
        raise ValueError(f"rheology series must have equal lengths, got {lengths}")

    with atomic_write(path) as tmp:
        with h5py.File(tmp, "w") as f:
            f.attrs["format"] = _FORMAT
            f.attrs["format_version"] = FORMAT_VERSION
            f.attrs["fcn_env_version"] = fcn_env.__version__
            f.attrs["complete"] = False
            f.attrs["n_frames"] = len(frames)
            f.attrs["config_json"] = json.dumps(config.to_dict(), sort_keys=True)
            f.attrs["meta_json"] = meta_json
            gc = f.create_group("config")
            for k, v in config.to_dict().items():
                gc.attrs[k] = "None" if v is None else v
            gm = f.create_group("meta")
            for k, v in meta.items():
                if isinstance(v, (bool, int, float, str, np.generic)):
                    gm.attrs[k] = v
                elif v is None:
                    gm.attrs[k] = "None"
            _write_frames(f.create_group("frames"), frames)
            gr = f.create_group("rheology")
            for k, v in rheology.items():
                _ds(gr, k, np.asarray(v).reshape(-1))
            f.attrs["dataset_sha256"] = json.dumps(
                {k: _digest(k, ds[()]) for k, ds in _datasets(f).items()}, sort_keys=True)
            f.attrs["complete"] = bool(complete)
            f.attrs["header_sha256"] = _header_digest(f.attrs)
    return path


# ---------------------------------------------------------------------------- content hashes
def _datasets(f) -> dict:
    """``{"group/name": dataset}`` of every dataset in open file ``f``."""
    out = {}

    def visit(name, obj):  # returns None: visititems stops at the first other value
        if isinstance(obj, h5py.Dataset):
            out[name] = obj

    f.visititems(visit)
    return out


def _digest(key: str, value) -> str:
    """SHA-256 of one dataset's values under its name (dtype and shape included)."""
    a = np.asarray(value)
    if a.dtype.kind == "O":  # variable-length strings: their values, not pointers
        return array_checksum([(key, repr(a.tolist()))])
    return array_checksum([(key, a)])


def _header_digest(attrs) -> str:
    """SHA-256 of the root attributes :data:`_HEADER_FIELDS` (absent ones as null)."""
    vals = {}
    for k, typ in _HEADER_FIELDS.items():
        v = attrs.get(k)
        vals[k] = None if v is None else typ(_str(v) if typ is str else v)
    return hashlib.sha256(json.dumps(vals, sort_keys=True).encode()).hexdigest()


def _check_header(f, attrs: dict, path) -> dict | None:
    """Verify ``header_sha256`` and that the file holds exactly the datasets listed in
    ``dataset_sha256``; return that manifest (None for a file written before it existed)."""
    if "dataset_sha256" not in attrs:
        if str(path) not in _warned_legacy:
            _warned_legacy.add(str(path))
            log.warning("%s: written before run files carried content hashes: checked per "
                        "chunk (Fletcher-32) only; regenerate it (delete it and run the "
                        "sampler again) for the whole-file check", path)
        return None
    if attrs.get("header_sha256") != _header_digest(attrs):
        raise DatasetError(f"{path}: root attributes (config_json, meta_json, n_frames, "
                           "dataset_sha256, ...) do not match header_sha256: the file was "
                           "modified or damaged; regenerate it (delete it and run the sampler "
                           "again)")
    try:
        manifest = json.loads(attrs["dataset_sha256"])
    except json.JSONDecodeError as e:
        raise DatasetError(f"{path}: corrupt dataset_sha256 attribute ({e})") from e
    have = set(_datasets(f))
    if have != set(manifest):
        raise DatasetError(f"{path}: datasets {sorted(have ^ set(manifest))} are not those "
                           "recorded in dataset_sha256 (added or removed after writing); "
                           "regenerate the file")
    return manifest


def _verify(manifest, prefix: str, arrays: dict, path) -> None:
    """Each ``arrays[name]`` must have the digest ``manifest[prefix + name]``."""
    if manifest is None:
        return
    for k, v in arrays.items():
        key = f"{prefix}{k}"
        if _digest(key, v) != manifest.get(key):
            raise DatasetError(f"{path}: dataset {key} does not match its SHA-256 recorded in "
                               "dataset_sha256 (changed after writing, or damaged): refusing "
                               "it; regenerate the file (delete it and run the sampler again)")


def _write_frames(g, frames):
    nf = len(frames)
    n = len(frames[0].radii) if nf else 0
    if nf == 0:
        g.attrs["n_particles"] = 0
        return
    g.attrs["n_particles"] = n

    def stack(name, dtype, shape):
        out = np.empty((nf, *shape), dtype=dtype)
        for k, fr in enumerate(frames):
            v = np.asarray(getattr(fr, name), dtype=dtype)
            if v.shape != shape:
                raise ValueError(f"frame {k}: {name} has shape {v.shape}, expected {shape}")
            out[k] = v
        return out

    _ds(g, "positions", stack("positions", np.float64, (n, 2)))
    _ds(g, "radii", stack("radii", np.float64, (n,)))
    _ds(g, "angles", stack("angles", np.float64, (n,)))
    _ds(g, "box", stack("box", np.float64, (2,)))
    _ds(g, "stress", stack("stress", np.float64, (2, 2)))
    _ds(g, "node_labels", stack("node_labels", np.int8, (n,)))
    for name in ("shift", "strain", "shear_rate", "time", "eta_r"):
        _ds(g, name, np.array([float(getattr(fr, name)) for fr in frames], dtype=np.float64))
    _ds(g, "packing_seed", np.array([int(fr.packing_seed) for fr in frames], dtype=np.int64))
    counts = []
    for k, fr in enumerate(frames):
        m = np.asarray(fr.contact_pairs).reshape(-1, 2).shape[0]
        for name, tail in (("contact_states", ()), ("normal_forces", ()),
                           ("tangential_forces", (2,))):
            v = np.asarray(getattr(fr, name))
            if v.reshape(-1, *tail).shape[0] != m or v.size != m * int(np.prod(tail or (1,))):
                raise ValueError(f"frame {k}: {name} has shape {v.shape} for {m} contact pairs")
        counts.append(m)
    offsets = np.concatenate([[0], np.cumsum(counts)]).astype(np.int64)
    _ds(g, "contact_offsets", offsets)

    def cat(name, dtype, tail):
        parts = [np.asarray(getattr(fr, name), dtype=dtype).reshape(-1, *tail) for fr in frames]
        return np.concatenate(parts, axis=0) if parts else np.zeros((0, *tail), dtype)

    pairs = cat("contact_pairs", np.int64, (2,))
    if pairs.size and (pairs.min() < 0 or pairs.max() >= n):
        raise ValueError(f"contact_pairs index outside [0, {n})")
    _ds(g, "contact_pairs", pairs.astype(np.int32))
    _ds(g, "contact_states", cat("contact_states", np.int8, ()))
    _ds(g, "normal_forces", cat("normal_forces", np.float64, ()))
    _ds(g, "tangential_forces", cat("tangential_forces", np.float64, (2,)))


# ---------------------------------------------------------------------------- reading
def _str(v):
    return v.decode() if isinstance(v, bytes) else str(v)


@contextlib.contextmanager
def _opened(path: Path, broken: str):
    """``path`` opened for reading; a missing file, and any error but a DatasetError while it
    is read, raise DatasetError (``broken``: what the message calls an unreadable file)."""
    if not path.exists():
        raise DatasetError(f"{path}: no such run file")
    try:
        with h5py.File(path, "r") as f:
            yield f
    except DatasetError:
        raise
    except Exception as e:  # h5py raises OSError for truncated/garbled files
        raise DatasetError(f"{path}: {broken} ({type(e).__name__}: {e})") from e


def read_header(path) -> dict:
    """Root attributes of a run file (cheap: no dataset read; ``header_sha256`` and the list
    of datasets are checked); ``DatasetError`` if unreadable or modified."""
    path = Path(path)
    with _opened(path, "corrupt or not an HDF5 run file") as f:
        attrs = _header(f, path)
        attrs.pop("_manifest")
        return attrs


def _header(f, path) -> dict:
    attrs = {k: (_str(v) if isinstance(v, (bytes, str)) else
                 (v.item() if isinstance(v, np.generic) else v)) for k, v in f.attrs.items()}
    if attrs.get("format") != _FORMAT:
        raise DatasetError(f"{path}: not an fcn run file (format={attrs.get('format')!r}, "
                           f"expected {_FORMAT!r})")
    attrs["_manifest"] = _check_header(f, attrs, path)
    try:
        attrs["meta"] = json.loads(attrs.get("meta_json", "{}"))
    except json.JSONDecodeError as e:
        raise DatasetError(f"{path}: corrupt meta_json attribute ({e})") from e
    return attrs


def _check_readable(attrs: dict, path, allow_incomplete: bool, check_version: bool) -> None:
    """DatasetError unless this reader reads a file of these root attributes."""
    if attrs.get("format_version") != FORMAT_VERSION:
        raise DatasetError(
            f"{path}: format_version={attrs.get('format_version')!r}, this reader "
            f"reads {FORMAT_VERSION}; regenerate the dataset")
    if check_version and attrs.get("fcn_env_version") != fcn_env.__version__:
        raise DatasetError(
            f"{path}: written by fcn_env {attrs.get('fcn_env_version')!r}, this is "
            f"fcn_env {fcn_env.__version__!r}; regenerate the dataset (or read with "
            "check_version=False)")
    if not bool(attrs.get("complete", False)) and not allow_incomplete:
        raise IncompleteRunError(
            f"{path}: incomplete run (complete=False: the run was interrupted or is "
            "still being written); rerun the sampler to resume/regenerate it")


def read_run(path, allow_incomplete: bool = False, check_version: bool = True,
             frames: bool = True) -> RunData:
    """Read a run file written by :func:`write_run`.

    Raises :class:`DatasetError` (naming the file and the problem) when the file is missing,
    not an HDF5 run file, corrupt (including checksum failures), incomplete (unless
    ``allow_incomplete``), written by another format version, or written by another
    ``fcn_env`` version (unless ``check_version=False``), or changed since it was written
    (``header_sha256``, and the ``dataset_sha256`` digest of every dataset read: module
    docstring).  ``frames=False`` skips the frames (header, config and rheology only).
    """
    path = Path(path)
    with _opened(path, "corrupt or unreadable run file") as f:
        attrs = _header(f, path)
        manifest = attrs.pop("_manifest")
        _check_readable(attrs, path, allow_incomplete, check_version)
        try:
            config = SimConfig.from_stored(json.loads(attrs["config_json"]))
        except (KeyError, json.JSONDecodeError, ConfigError, TypeError) as e:
            raise DatasetError(f"{path}: bad or missing config_json ({e})") from e
        out_frames = _read_frames(f["frames"], path, manifest) if frames else []
        if frames and len(out_frames) != int(attrs.get("n_frames", -1)):
            raise DatasetError(f"{path}: n_frames={attrs.get('n_frames')} but "
                               f"{len(out_frames)} frames stored")
        rheology = {k: f["rheology"][k][()] for k in f["rheology"]}
        _verify(manifest, "rheology/", rheology, path)
        lengths = {len(v) for v in rheology.values()}
        if len(lengths) > 1:
            raise DatasetError(f"{path}: rheology series have unequal lengths {lengths}")
    return RunData(config=config, attrs=attrs, frames=out_frames, rheology=rheology)


def _read_frames(g, path, manifest=None) -> list[Frame]:
    d = {k: g[k][()] for k in g}
    _verify(manifest, "frames/", d, path)
    if "positions" not in g:
        return []
    nf = d["positions"].shape[0]
    off = d["contact_offsets"]
    if off.shape != (nf + 1,) or off[0] != 0 or np.any(np.diff(off) < 0) \
            or off[-1] != len(d["contact_pairs"]):
        raise DatasetError(f"{path}: inconsistent contact_offsets")
    for k in ("radii", "angles", "box", "stress", "node_labels", "shift", "strain",
              "shear_rate", "time", "eta_r", "packing_seed"):
        if d[k].shape[0] != nf:
            raise DatasetError(f"{path}: frames/{k} has {d[k].shape[0]} rows for {nf} frames")
    out = []
    for k in range(nf):
        a, b = int(off[k]), int(off[k + 1])
        out.append(Frame(
            positions=d["positions"][k], radii=d["radii"][k], angles=d["angles"][k],
            box=d["box"][k], shift=float(d["shift"][k]), strain=float(d["strain"][k]),
            shear_rate=float(d["shear_rate"][k]), stress=d["stress"][k],
            contact_pairs=d["contact_pairs"][a:b].astype(np.int64),
            contact_states=d["contact_states"][a:b], normal_forces=d["normal_forces"][a:b],
            tangential_forces=d["tangential_forces"][a:b], node_labels=d["node_labels"][k],
            time=float(d["time"][k]), eta_r=float(d["eta_r"][k]),
            packing_seed=int(d["packing_seed"][k])))
    return out

