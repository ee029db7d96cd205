"""Simulator checkpoints: the HDF5 format, its checksum and validation, and the physics check.

A checkpoint (format :data:`CHECKPOINT_FORMAT`) is a
:meth:`fcn_env.simulator.Simulator.state_dict`: one HDF5 group per piece (``simulator``,
``pairlist``, ``solver``), arrays as datasets and scalars as attributes, with the file
attributes ``format``, ``version``, ``checksum`` (SHA-256 over every stored name and value,
:func:`fcn_common.fileio.array_checksum`, so the order of the names does not matter) and
``complete`` (written last; the file is written atomically).  Names added to a piece after
its format was fixed (:data:`OPTIONAL_NAMES`) are read when present; an older file lacks
them, its checksum covers the rest, and the simulator supplies their defaults.

:func:`physics_differences` says in which :class:`~fcn_env.config.SimConfig` fields a
checkpoint's config differs from another in physics (everything but
:data:`CHECKPOINT_FREE_FIELDS`): the env refuses to resume such a file unless told to adopt its
config.
"""

from __future__ import annotations

import dataclasses
import json
import os

import h5py
import numpy as np

from fcn_common.fileio import array_checksum, atomic_write
from fcn_env.config import SimConfig
from fcn_env.state import SimulationError
from fcn_env.version import __version__

__all__ = ["CHECKPOINT_FORMAT", "CHECKPOINT_FREE_FIELDS", "OPTIONAL_NAMES", "REQUIRED_NAMES",
           "check_array", "load", "physics_differences", "save", "state_checksum",
           "stored_state"]

#: 2: windowed jamming state; 3: contact_law in config; 4: one group per stateful piece
#: (simulator, pairlist, solver: their state_dict()) and a SHA-256 checksum of the whole state
CHECKPOINT_FORMAT = 4

#: what each checkpoint piece must hold (datasets and attributes alike)
REQUIRED_NAMES = {
    "simulator": ("config", "positions", "angles", "radii", "box", "strain", "time",
                  "target_stress", "shear_rate", "steps", "jammed", "jam_t0", "jam_g0",
                  "last_eta_r", "external_force", "warm_start"),
    "pairlist": ("pairs", "xi", "psi", "displacement", "strain_at_build"),
    "solver": ("factor_data", "refactor_next"),
}
#: names added to a piece after its format was fixed: read when present (an older checkpoint
#: lacks them and its checksum covers the rest; load_state_dict supplies the default)
OPTIONAL_NAMES = {"simulator": ("spring_h", "arrest_state", "arrest_strain", "arrest_time",
                                "arrest_windows", "arrest_episodes"),
                  "solver": ("backoff", "direct_left")}

#: SimConfig fields in which a checkpoint may differ from the config it is resumed under: the
#: packing seed (a checkpoint carries its own state) and knobs of cost only: the pair-list skin
#: and the linear solver (its results agree to solver_rtol).  Every other field is physics (or
#: the step rule, or the jamming criterion) and must match.
CHECKPOINT_FREE_FIELDS = ("seed", "skin", "solver", "refactor_iters", "solver_rtol",
                          "solver_backend")
_SIM_FIELDS = tuple(f.name for f in dataclasses.fields(SimConfig))


def physics_differences(mine: SimConfig, theirs: SimConfig) -> list[str]:
    """``"field=theirs in the checkpoint vs mine in the env"`` for every SimConfig field outside
    :data:`CHECKPOINT_FREE_FIELDS` in which ``theirs`` (a checkpoint's config) differs."""
    a, b = mine.to_dict(), theirs.to_dict()
    return [f"{k}={b[k]!r} in the checkpoint vs {a[k]!r} in the env"
            for k in _SIM_FIELDS if k not in CHECKPOINT_FREE_FIELDS and a[k] != b[k]]


def save(path, state: dict) -> None:
    """Write ``state`` (a Simulator.state_dict()) to ``path`` atomically (see the module
    docstring)."""
    with atomic_write(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["format"] = CHECKPOINT_FORMAT
        f.attrs["version"] = __version__
        for piece, items in state.items():
            g = f.create_group(piece)
            for name, v in items.items():
                if isinstance(v, np.ndarray):
                    g.create_dataset(name, data=v)
                else:
                    g.attrs[name] = v
        f.attrs["checksum"] = state_checksum(state)
        f.attrs["complete"] = True


def load(path, build):
    """``build(config, state)`` of the checkpoint at ``path``, after checking the file
    (complete, this format, every name present, the checksum) and the shapes of the arrays the
    simulator is built from.  Any problem, in reading or in ``build``, raises
    :class:`SimulationError` naming the file."""
    path = os.fspath(path)
    try:
        f = h5py.File(path, "r")
    except OSError as e:
        raise SimulationError(f"cannot open checkpoint {path!r}: {e}") from e
    try:
        with f:
            state = _read(f, path)
        st = state["simulator"]
        cfg = SimConfig.from_dict(json.loads(st["config"]))
        n = cfg.n_particles
        for name, shape in (("radii", (n,)), ("box", (2,)), ("positions", (n, 2)),
                            ("angles", (n,))):
            check_array(f"simulator.{name}", st[name], shape)
        return build(cfg, state)
    except SimulationError as e:
        if path in str(e):
            raise
        raise SimulationError(f"checkpoint {path!r}: {e}") from e
    except Exception as e:
        raise SimulationError(f"checkpoint {path!r} is corrupt or unreadable "
                              f"({type(e).__name__}: {e})") from e


def stored_state(f) -> tuple[dict, list]:
    """The state_dict held by an open checkpoint file ``f`` and the names it lacks."""
    state = {}
    missing = []
    for piece, names in REQUIRED_NAMES.items():
        g = f.get(piece)
        optional = OPTIONAL_NAMES.get(piece, ())
        items = {}
        for name in (*names, *optional):
            if g is not None and name in g:
                items[name] = g[name][...]
            elif g is not None and name in g.attrs:
                items[name] = _plain(g.attrs[name])
            elif name not in optional:
                missing.append(f"{piece}/{name}")
        state[piece] = items
    return state, missing


def check_array(name, arr, shape, kind="f"):
    """Raise SimulationError unless ``arr`` is a finite numeric array of ``shape`` (None = any)."""
    a = np.asarray(arr)
    if a.ndim != len(shape) or any(s is not None and s != t
                                   for s, t in zip(shape, a.shape, strict=True)):
        raise SimulationError(f"{name} has shape {a.shape}, expected "
                              f"{tuple('m' if s is None else s for s in shape)}")
    if kind == "i" and a.dtype.kind not in "iu":
        raise SimulationError(f"{name} has dtype {a.dtype}, expected integers")
    if kind == "f" and (a.dtype.kind not in "fiu" or not np.all(np.isfinite(a))):
        raise SimulationError(f"{name} must hold finite numbers")


def _plain(v):
    """HDF5 attribute values as the Python scalars state_dict() holds."""
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.bool_):
        return bool(v)
    if isinstance(v, np.integer):
        return int(v)
    if isinstance(v, np.floating):
        return float(v)
    return v


def state_checksum(state) -> str:
    """SHA-256 (hex) of a state_dict: every ``piece/name`` and its value, in sorted order."""
    return array_checksum((f"{piece}/{k}", v) for piece, items in state.items()
                          for k, v in items.items())


def _read(f, path):
    if not f.attrs.get("complete", False) or "format" not in f.attrs:
        raise SimulationError(f"{path!r} is not a complete fcn_env checkpoint")
    if int(f.attrs["format"]) != CHECKPOINT_FORMAT:
        raise SimulationError(f"{path!r}: checkpoint format {f.attrs['format']} "
                              f"(this version reads {CHECKPOINT_FORMAT})")
    state, missing = stored_state(f)
    if missing:
        raise SimulationError(f"checkpoint {path!r} lacks {missing}")
    if _plain(f.attrs.get("checksum", "")) != state_checksum(state):
        raise SimulationError(f"checkpoint {path!r}: checksum mismatch (the file is damaged)")
    return state
