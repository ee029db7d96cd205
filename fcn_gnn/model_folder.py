"""Model folders: write a trained DeepGCN with its input spec (:func:`save_model`), check and
read one back (:func:`load_model`).

Model folder contract (format version 1)
----------------------------------------
A model folder holds three files:

``model.json``
    ``{"format": "fcn_gnn.model", "format_version": 1, "model_class": "fcn_gnn.model.DeepGCN",
    "model_kwargs": {...}, "graph_kwargs": {...}, "meta": {...},
    "weights": {"file": "weights.pt", "sha256": "<hex>", "bytes": <int>},
    "fcn_version": ..., "torch_version": ..., "created_utc": ...}``.
    ``model_kwargs`` are the :class:`fcn_gnn.model.DeepGCN` constructor arguments (its
    ``hparams``); ``graph_kwargs`` how the graph is built from positions: the
    :class:`fcn_gnn.graphs.InputSpec` with every key of :data:`fcn_gnn.graphs.GRAPH_DEFAULTS`
    (``node_features``, ``edge_features``, ``max_gap``, ``extra_edge_features``,
    ``overlap_scale``), exactly as :func:`fcn_gnn.dataset.frame_to_data` used them in
    training; ``meta`` is free JSON (training condition, metrics, ...).
``weights.pt``
    the model's ``state_dict`` written with ``torch.save`` (atomically: temporary name, then
    rename).  It includes the input-standardisation buffers (``node_mean``, ``node_std``,
    ``edge_mean``, ``edge_std``) fitted on the training graphs.
``checksums.json``
    ``{"format": "fcn_gnn.model.checksums", "format_version": 1, "files": {"model.json":
    {"sha256": ..., "bytes": ...}, "weights.pt": {...}}}``: the SHA-256 of every file the
    loader reads, written last (:func:`write_checksums`), so the configuration is covered as
    well as the weights (an edited ``graph_kwargs.max_gap`` changes predictions).

:func:`load_model` checks the format and version, every checksum of ``checksums.json`` and
the SHA-256 of ``weights.pt`` recorded in ``model.json``, that the weights are finite, and
reads them with ``torch.load(..., weights_only=True)`` (no unpickling of arbitrary objects);
every problem raises :class:`ModelFolderError` naming the file.  A folder without
``checksums.json`` (written before they were recorded) is refused with the command that
records them (``scripts/maintenance/stamp_model_folders.py``: it checks the weights against
``model.json`` and leaves both files unchanged).
"""

from __future__ import annotations

import datetime
import json
import os
from collections.abc import Mapping
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

import torch

from fcn_common.fileio import atomic_write, sha256_file
from fcn_gnn.graphs import InputSpec
from fcn_gnn.model import DeepGCN

__all__ = ["CHECKSUMS", "FORMAT", "FORMAT_VERSION", "MODEL_JSON", "WEIGHTS", "ModelFolderError",
           "check_model_json", "input_spec", "load_model", "non_finite_tensor", "save_model",
           "verify_checksums", "write_checksums"]

FORMAT = "fcn_gnn.model"
FORMAT_VERSION = 1
MODEL_JSON = "model.json"
WEIGHTS = "weights.pt"
#: the folder's checksum file (covers model.json and the weights)
CHECKSUMS = "checksums.json"
CHECKSUMS_FORMAT = "fcn_gnn.model.checksums"
MODEL_CLASS = "fcn_gnn.model.DeepGCN"


class ModelFolderError(ValueError):
    """A model folder (or one of its files) is missing, corrupt or of an unknown format."""


def input_spec(graph_kwargs, where: str) -> InputSpec:
    """``graph_kwargs`` (an :class:`~fcn_gnn.graphs.InputSpec` or a dict of its keys) as an
    InputSpec; :class:`ModelFolderError` prefixed with ``where`` for an invalid one."""
    if isinstance(graph_kwargs, InputSpec):
        return graph_kwargs
    if isinstance(graph_kwargs, Mapping):
        graph_kwargs = dict(graph_kwargs)
    try:
        return InputSpec.from_kwargs(graph_kwargs)
    except (TypeError, ValueError) as e:
        raise ModelFolderError(f"{where}: {e}") from e


def _atomic_write_bytes(path: Path, write) -> None:
    with atomic_write(path) as tmp, open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())


def _fcn_version():
    try:
        return version("fcn")
    except PackageNotFoundError:  # not installed as a distribution
        return None


def save_model(model_dir, model, *, graph_kwargs, meta: dict) -> Path:
    """Write ``model_dir/weights.pt``, ``model.json`` and ``checksums.json`` (module docstring).

    ``model`` is a :class:`fcn_gnn.model.DeepGCN`; ``graph_kwargs`` the
    :class:`~fcn_gnn.graphs.InputSpec` used in training, or a dict of its keys
    (``noise_seed``/``progress``, as in ``fcn_gnn.train.graph_kwargs``, are accepted and
    dropped; missing keys take their defaults); ``meta`` a JSON-serialisable dict.  Returns
    the folder.
    """
    model_dir = Path(model_dir)
    if not isinstance(model, DeepGCN):
        raise TypeError(f"save_model: model must be a fcn_gnn.model.DeepGCN, got "
                        f"{type(model).__name__}")
    spec = input_spec(graph_kwargs, "save_model")
    g = spec.kwargs()
    nd, ed = spec.dims()
    hp = dict(model.hparams)
    if (hp["node_dim"], hp["edge_dim"]) != (nd, ed):
        raise ModelFolderError(
            f"save_model: the model takes {hp['node_dim']} node / {hp['edge_dim']} edge "
            f"features but graph_kwargs {g} build {nd} / {ed}")
    if not isinstance(meta, dict):
        raise TypeError(f"save_model: meta must be a dict, got {type(meta).__name__}")
    try:
        meta_json = json.loads(json.dumps(meta))
        json.dumps(hp)
    except (TypeError, ValueError) as e:
        raise TypeError(f"save_model: meta and the model's hparams must be JSON-serialisable "
                        f"({e})") from e
    state = {k: v.detach().cpu().clone() for k, v in model.state_dict().items()}
    bad = non_finite_tensor(state)
    if bad:
        raise ModelFolderError(f"save_model: the model's weights hold NaN/inf ({bad}): did "
                               f"training diverge? nothing written to {model_dir}")
    model_dir.mkdir(parents=True, exist_ok=True)
    wpath = model_dir / WEIGHTS
    _atomic_write_bytes(wpath, lambda f: torch.save(state, f))
    doc = {"format": FORMAT, "format_version": FORMAT_VERSION, "model_class": MODEL_CLASS,
           "model_kwargs": hp, "graph_kwargs": g, "meta": meta_json,
           "weights": {"file": WEIGHTS, "sha256": sha256_file(wpath),
                       "bytes": wpath.stat().st_size},
           "fcn_version": _fcn_version(), "torch_version": torch.__version__,
           "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(
               timespec="seconds")}
    text = json.dumps(doc, indent=2) + "\n"
    _atomic_write_bytes(model_dir / MODEL_JSON, lambda f: f.write(text.encode()))
    write_checksums(model_dir)
    return model_dir


def non_finite_tensor(state: dict) -> str:
    """``"<name>: k of n values"`` of the first floating tensor of ``state`` holding NaN/inf,
    or ``""``."""
    for name, t in state.items():
        if torch.is_tensor(t) and t.is_floating_point():
            bad = int((~torch.isfinite(t)).sum())
            if bad:
                return f"tensor {name!r}: {bad} of {t.numel()} values"
    return ""


def write_checksums(model_dir) -> Path:
    """Record the SHA-256 and size of ``model.json`` and of the weights file it names in
    ``model_dir/checksums.json`` (atomically); returns that path.

    :func:`save_model` calls it last.  Call it by hand only for a folder known to be unchanged
    since it was written (``scripts/maintenance/stamp_model_folders.py`` does, for folders
    written before the checksums were recorded, after checking the weights against
    ``model.json``).
    """
    model_dir = Path(model_dir)
    doc = _read_model_json(model_dir)
    files = {}
    for name in (MODEL_JSON, doc["weights"]["file"]):
        path = model_dir / name
        if not path.is_file():
            raise ModelFolderError(f"{path}: missing (named by {model_dir / MODEL_JSON})")
        files[name] = {"sha256": sha256_file(path), "bytes": path.stat().st_size}
    text = json.dumps({"format": CHECKSUMS_FORMAT, "format_version": 1, "files": files},
                      indent=2) + "\n"
    out = model_dir / CHECKSUMS
    _atomic_write_bytes(out, lambda f: f.write(text.encode()))
    return out


def _read_checksum_record(model_dir: Path, doc: dict) -> dict:
    """The ``files`` dict of ``checksums.json``, checked to be a record covering
    ``model.json`` and the weights file ``doc`` names."""
    cpath = model_dir / CHECKSUMS
    if not cpath.is_file():
        raise ModelFolderError(
            f"{cpath}: missing, so {MODEL_JSON} and {doc['weights']['file']} are not covered by "
            f"checksums (a folder written before fcn_gnn recorded them, or copied without it); "
            f"if the folder is unchanged since it was written, record them with: python "
            f"scripts/maintenance/stamp_model_folders.py {model_dir}")
    try:
        rec = json.loads(cpath.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelFolderError(f"{cpath}: not valid JSON ({e})") from e
    files = rec.get("files") if isinstance(rec, dict) else None
    if not isinstance(rec, dict) or rec.get("format") != CHECKSUMS_FORMAT \
            or rec.get("format_version") != 1 or not isinstance(files, dict):
        raise ModelFolderError(f"{cpath}: not a checksum record (expected format "
                               f"{CHECKSUMS_FORMAT!r}, format_version 1, a 'files' dict)")
    for name in (MODEL_JSON, doc["weights"]["file"]):
        if name not in files:
            raise ModelFolderError(f"{cpath}: does not cover {name} (it lists {sorted(files)})")
    return files


def verify_checksums(model_dir, doc: dict | None = None) -> None:
    """Check every file recorded in ``model_dir/checksums.json`` against its SHA-256; the
    record must cover ``model.json`` and the weights file it names.  Raises
    :class:`ModelFolderError` naming the file (missing, edited, corrupt or replaced)."""
    model_dir = Path(model_dir)
    doc = _read_model_json(model_dir) if doc is None else doc
    cpath = model_dir / CHECKSUMS
    for name, entry in _read_checksum_record(model_dir, doc).items():
        if not isinstance(name, str) or Path(name).name != name or not isinstance(entry, dict) \
                or not isinstance(entry.get("sha256"), str):
            raise ModelFolderError(f"{cpath}: entry {name!r} must be a file name in the model "
                                   "folder with a 'sha256' string")
        path = model_dir / name
        if not path.is_file():
            raise ModelFolderError(f"{path}: missing (recorded in {cpath})")
        digest = sha256_file(path)
        if digest != entry["sha256"]:
            raise ModelFolderError(
                f"{path}: corrupt or replaced (edited since it was saved?): its SHA-256 "
                f"{digest[:16]}... differs from the {entry['sha256'][:16]}... recorded in "
                f"{cpath}")


def _read_model_json(model_dir: Path) -> dict:
    if not model_dir.is_dir():
        raise ModelFolderError(f"{model_dir}: no such model folder")
    path = model_dir / MODEL_JSON
    if not path.is_file():
        raise ModelFolderError(f"{path}: missing (a model folder holds {MODEL_JSON} and "
                               f"{WEIGHTS}, written by fcn_gnn.predict.save_model)")
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ModelFolderError(f"{path}: not valid JSON ({e})") from e
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ModelFolderError(f"{path}: format={got!r}, expected {FORMAT!r}")
    if doc.get("format_version") != FORMAT_VERSION:
        raise ModelFolderError(f"{path}: format_version={doc.get('format_version')!r} is not "
                               f"supported; this fcn_gnn reads format_version {FORMAT_VERSION}")
    if doc.get("model_class") != MODEL_CLASS:
        raise ModelFolderError(f"{path}: model_class={doc.get('model_class')!r} is not "
                               f"supported; allowed: [{MODEL_CLASS!r}]")
    for key, typ in (("model_kwargs", dict), ("graph_kwargs", dict), ("meta", dict),
                     ("weights", dict)):
        if not isinstance(doc.get(key), typ):
            raise ModelFolderError(f"{path}: key {key!r} is missing or not a {typ.__name__}")
    w = doc["weights"]
    if not isinstance(w.get("file"), str) or not isinstance(w.get("sha256"), str):
        raise ModelFolderError(f"{path}: 'weights' must hold 'file' and 'sha256' strings")
    if Path(w["file"]).name != w["file"]:
        raise ModelFolderError(f"{path}: weights.file={w['file']!r} must be a file name in "
                               "the model folder")
    return doc


def check_model_json(model_dir) -> dict:
    """``model.json`` of a model folder, read and checked (format, version, keys), after
    checking the weights file it names against the SHA-256 it records.  ``checksums.json`` is
    not consulted (:func:`verify_checksums`); :func:`load_model` calls both."""
    model_dir = Path(model_dir)
    doc = _read_model_json(model_dir)
    jpath = model_dir / MODEL_JSON
    wpath = model_dir / doc["weights"]["file"]
    if not wpath.is_file():
        raise ModelFolderError(f"{wpath}: missing (named by {jpath})")
    digest = sha256_file(wpath)
    if digest != doc["weights"]["sha256"]:
        raise ModelFolderError(
            f"{wpath}: corrupt or replaced: its SHA-256 {digest[:16]}... differs from the "
            f"{doc['weights']['sha256'][:16]}... recorded in {jpath}")
    return doc


def _read_weights(wpath: Path, jpath: Path, model: DeepGCN) -> None:
    """Load ``wpath`` into ``model`` (``weights_only``, finite, strict keys)."""
    try:
        state = torch.load(wpath, map_location="cpu", weights_only=True)
    except Exception as e:  # noqa: BLE001 - any unreadable file is the same error
        raise ModelFolderError(f"{wpath}: not a readable weights file ({e})") from e
    if not isinstance(state, dict):
        raise ModelFolderError(f"{wpath}: holds a {type(state).__name__}, not a state_dict")
    bad = non_finite_tensor(state)
    if bad:
        raise ModelFolderError(f"{wpath}: the weights hold NaN/inf ({bad}); the model "
                               "would give no usable probabilities")
    try:
        model.load_state_dict(state, strict=True)
    except RuntimeError as e:
        raise ModelFolderError(f"{wpath}: does not fit the model of {jpath} ({e})") from e


def load_model(model_dir) -> tuple[DeepGCN, InputSpec, dict]:
    """``(model, input spec, meta)`` of a model folder written by :func:`save_model`, every
    check of the module docstring passed (the model on the CPU, in training mode as built)."""
    model_dir = Path(model_dir)
    doc = check_model_json(model_dir)
    verify_checksums(model_dir, doc)
    jpath = model_dir / MODEL_JSON
    spec = input_spec(doc["graph_kwargs"], str(jpath))
    try:
        model = DeepGCN(**doc["model_kwargs"])
    except (TypeError, ValueError) as e:
        raise ModelFolderError(f"{jpath}: model_kwargs do not build a DeepGCN ({e})") from e
    nd, ed = spec.dims()
    if (model.node_dim, model.edge_dim) != (nd, ed):
        raise ModelFolderError(
            f"{jpath}: model_kwargs take {model.node_dim} node / {model.edge_dim} edge "
            f"features but graph_kwargs build {nd} / {ed}")
    _read_weights(model_dir / doc["weights"]["file"], jpath, model)
    return model, spec, doc["meta"]
