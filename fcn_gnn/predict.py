"""Trained FCN models as folders users can apply: :func:`save_model`, :class:`FCNPredictor`
and ``python -m fcn_gnn.predict``.

Model folder contract (format version 1)
----------------------------------------
A model folder holds three files:

``model.json``
    ``{"format": "fcn_gnn.model", "format_version": 1, "model_class": "fcn_gnn.model.DeepGCN",
    "model_kwargs": {...}, "graph_kwargs": {...}, "meta": {...},
    "weights": {"file": "weights.pt", "sha256": "<hex>", "bytes": <int>},
    "fcn_version": ..., "torch_version": ..., "created_utc": ...}``.
    ``model_kwargs`` are the :class:`fcn_gnn.model.DeepGCN` constructor arguments (its
    ``hparams``); ``graph_kwargs`` how the graph is built from positions, with every key of
    :data:`GRAPH_DEFAULTS` (``node_features``, ``edge_features``, ``max_gap``,
    ``extra_edge_features``, ``overlap_scale``), exactly as :func:`fcn_gnn.dataset.frame_to_data`
    used them in training; ``meta`` is free JSON (training condition, metrics, ...).
``weights.pt``
    the model's ``state_dict`` written with ``torch.save`` (atomically: temporary name, then
    rename).  It includes the input-standardisation buffers (``node_mean``, ``node_std``,
    ``edge_mean``, ``edge_std``) fitted on the training graphs.
``checksums.json``
    ``{"format": "fcn_gnn.model.checksums", "format_version": 1, "files": {"model.json":
    {"sha256": ..., "bytes": ...}, "weights.pt": {...}}}``: the SHA-256 of every file the
    loader reads, written last (:func:`write_checksums`), so the configuration is covered as
    well as the weights (an edited ``graph_kwargs.max_gap`` changes predictions).

:meth:`FCNPredictor.load` checks the format and version, every checksum of
``checksums.json`` and the SHA-256 of ``weights.pt`` recorded in ``model.json``, that the
weights are finite, and reads them with ``torch.load(..., weights_only=True)`` (no unpickling
of arbitrary objects); every problem raises :class:`ModelFolderError` naming the file.  A
folder without ``checksums.json`` (written before they were recorded) is refused with the
command that records them (``scripts/maintenance/stamp_model_folders.py``: it checks the weights against
``model.json`` and leaves both files unchanged).  Predictions whose logits are not finite
(damaged or diverged weights) raise instead of returning labels.

Positions file of the command line
----------------------------------
``python -m fcn_gnn.predict MODEL_DIR POSITIONS_FILE [--out FILE] [--symmetrize]`` reads a
``.npz`` or ``.h5``/``.hdf5`` file with arrays ``positions`` (N, 2), ``radii`` (N,), ``box`` (2,) =
(Lx, Ly) and optionally ``shift`` (scalar, the Lees-Edwards offset of the image above the box;
default 0).  Several configurations of the same N may be stacked: ``positions`` (F, N, 2),
``radii`` (N,) or (F, N), ``box`` (2,) or (F, 2), ``shift`` scalar or (F,).  It writes
``labels`` (bool, (N,) or (F, N): particle has at least one frictional contact) and
``probabilities`` (float32, same shape) to ``--out`` (``.npz`` or ``.h5``; default: the input
name with ``.fcn.npz``); an ``--out`` that is one of the input files (after resolving links and
relative paths) is refused.  Positions may lie in any periodic image (box-centred coordinates
included): they are wrapped into the box under Lees-Edwards before the graph is built.  The
file is checked before anything is computed: at least one particle, finite positions, radii
> 0, a finite box at least twice the graph cut-off ``2 a_max (1 + max_gap/2)`` in x and y, a
finite shift; a file that is not what its suffix says (a CSV renamed ``.npz``, a ``.npy``) is
named as what it is.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import sys
from pathlib import Path

import numpy as np

from fcn_env.fileio import atomic_write, sha256_file

__all__ = ["CHECKSUMS", "FORMAT", "FORMAT_VERSION", "GRAPH_DEFAULTS", "FCNPredictor",
           "ModelFolderError", "build_inputs", "check_model_json", "load_positions", "main",
           "save_model", "sha256_file", "verify_checksums", "write_checksums"]

FORMAT = "fcn_gnn.model"
FORMAT_VERSION = 1
MODEL_JSON = "model.json"
WEIGHTS = "weights.pt"
#: the folder's checksum file (covers model.json and the weights)
CHECKSUMS = "checksums.json"
CHECKSUMS_FORMAT = "fcn_gnn.model.checksums"
MODEL_CLASS = "fcn_gnn.model.DeepGCN"
#: graph-building keys of a model folder and their defaults (those of ``frame_to_data``)
GRAPH_DEFAULTS = {"node_features": "radius", "edge_features": "paper", "max_gap": 0.5,
                  "extra_edge_features": [], "overlap_scale": 1e-3}
#: training-time keys of ``fcn_gnn.train.graph_kwargs`` that do not change how the graph of
#: clean positions is built; ``save_model`` drops them
_TRAINING_ONLY_KEYS = ("noise_seed", "progress")


class ModelFolderError(ValueError):
    """A model folder (or one of its files) is missing, corrupt or of an unknown format."""


# ---------------------------------------------------------------------------- graph building
def _graph_kwargs(graph_kwargs: dict, where: str) -> dict:
    from fcn_env.graph import EDGE_FEATURES, NODE_FEATURES
    from fcn_gnn.dataset import EXTRA_EDGE_FEATURES

    if not isinstance(graph_kwargs, dict):
        raise ModelFolderError(f"{where}: graph_kwargs must be a dict, got "
                               f"{type(graph_kwargs).__name__}")
    unknown = sorted(set(graph_kwargs) - set(GRAPH_DEFAULTS) - set(_TRAINING_ONLY_KEYS))
    if unknown:
        raise ModelFolderError(f"{where}: unknown graph_kwargs key(s) {unknown}; allowed: "
                               f"{sorted(GRAPH_DEFAULTS)}")
    g = {**GRAPH_DEFAULTS, **{k: v for k, v in graph_kwargs.items()
                              if k not in _TRAINING_ONLY_KEYS}}
    g["extra_edge_features"] = [str(s) for s in g["extra_edge_features"]]
    g["max_gap"] = float(g["max_gap"])
    g["overlap_scale"] = float(g["overlap_scale"])
    if g["node_features"] not in NODE_FEATURES:
        raise ModelFolderError(f"{where}: graph_kwargs.node_features={g['node_features']!r} is "
                               f"invalid: allowed {sorted(NODE_FEATURES)}")
    if g["edge_features"] not in EDGE_FEATURES:
        raise ModelFolderError(f"{where}: graph_kwargs.edge_features={g['edge_features']!r} is "
                               f"invalid: allowed {sorted(EDGE_FEATURES)}")
    for name in g["extra_edge_features"]:
        if name not in EXTRA_EDGE_FEATURES:
            raise ModelFolderError(f"{where}: graph_kwargs.extra_edge_features entry {name!r} "
                                   f"is invalid: allowed {list(EXTRA_EDGE_FEATURES)}")
    if not (np.isfinite(g["max_gap"]) and g["max_gap"] > 0):
        raise ModelFolderError(f"{where}: graph_kwargs.max_gap={g['max_gap']!r} is invalid: "
                               "must be a finite number > 0")
    if not (np.isfinite(g["overlap_scale"]) and g["overlap_scale"] > 0):
        raise ModelFolderError(f"{where}: graph_kwargs.overlap_scale={g['overlap_scale']!r} "
                               "is invalid: must be a finite number > 0")
    return g


def _feature_dims(g: dict) -> tuple[int, int]:
    from fcn_env.graph import EDGE_FEATURES, NODE_FEATURES

    return (len(NODE_FEATURES[g["node_features"]]),
            len(EDGE_FEATURES[g["edge_features"]]) + len(g["extra_edge_features"]))


def build_inputs(positions, radii, box, shift=0.0, *, node_features="radius",
                 edge_features="paper", max_gap=0.5, extra_edge_features=(),
                 overlap_scale=1e-3):
    """``(x, edge_index, edge_attr)`` tensors of one configuration, built exactly as
    :func:`fcn_gnn.dataset.frame_to_data` builds the training graphs (without noise).

    ``positions`` (N >= 1, 2) may lie in any periodic image: :func:`fcn_env.graph.build_features`
    wraps them into the box under Lees-Edwards.  ValueError names the problem for 0 particles,
    NaN/inf positions or shift, and a box shorter than twice the graph cut-off."""
    import torch

    from fcn_env.graph import EXTRA_EDGE_FEATURES, build_features

    for name in extra_edge_features:
        if name not in EXTRA_EDGE_FEATURES:
            raise ModelFolderError(f"extra_edge_features entry {name!r} is not supported")
    shape = np.shape(positions)
    if len(shape) == 2 and shape[0] == 0:
        raise ValueError(f"positions hold 0 particles (shape {shape}): a configuration needs "
                         "at least one particle")
    g, _ = build_features(np.asarray(positions, dtype=np.float64),
                          np.asarray(radii, dtype=np.float64), np.asarray(box, dtype=np.float64),
                          float(shift), max_gap=float(max_gap), node_features=node_features,
                          edge_features=edge_features, extra_edge_features=extra_edge_features,
                          overlap_scale=overlap_scale)
    return (torch.as_tensor(np.asarray(g.nodes, dtype=np.float32)),
            torch.as_tensor(np.asarray(g.edge_links, dtype=np.int64).T.copy()),
            torch.as_tensor(np.asarray(g.edges, dtype=np.float32)))


# ---------------------------------------------------------------------------- saving
def _atomic_write_bytes(path: Path, write) -> None:
    with atomic_write(path) as tmp, open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())


def save_model(model_dir, model, *, graph_kwargs: dict, meta: dict) -> Path:
    """Write ``model_dir/weights.pt`` and ``model_dir/model.json`` (module docstring).

    ``model`` is a :class:`fcn_gnn.model.DeepGCN`; ``graph_kwargs`` the graph-building keys
    of :data:`GRAPH_DEFAULTS` used in training (``noise_seed``/``progress``, as in
    ``fcn_gnn.train.graph_kwargs``, are accepted and dropped; missing keys take their
    defaults); ``meta`` a JSON-serialisable dict.  Returns the folder.
    """
    import torch

    from fcn_gnn.model import DeepGCN

    model_dir = Path(model_dir)
    if not isinstance(model, DeepGCN):
        raise TypeError(f"save_model: model must be a fcn_gnn.model.DeepGCN, got "
                        f"{type(model).__name__}")
    g = _graph_kwargs(dict(graph_kwargs), "save_model")
    nd, ed = _feature_dims(g)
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
    bad = _non_finite_tensor(state)
    if bad:
        raise ModelFolderError(f"save_model: the model's weights hold NaN/inf ({bad}): did "
                               f"training diverge? nothing written to {model_dir}")
    model_dir.mkdir(parents=True, exist_ok=True)
    wpath = model_dir / WEIGHTS
    _atomic_write_bytes(wpath, lambda f: torch.save(state, f))
    try:
        from importlib.metadata import version
        fcn_version = version("fcn")
    except Exception:  # noqa: BLE001 - not installed as a distribution
        fcn_version = None
    doc = {"format": FORMAT, "format_version": FORMAT_VERSION, "model_class": MODEL_CLASS,
           "model_kwargs": hp, "graph_kwargs": g, "meta": meta_json,
           "weights": {"file": WEIGHTS, "sha256": sha256_file(wpath),
                       "bytes": wpath.stat().st_size},
           "fcn_version": fcn_version, "torch_version": torch.__version__,
           "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(
               timespec="seconds")}
    text = json.dumps(doc, indent=2) + "\n"
    _atomic_write_bytes(model_dir / MODEL_JSON, lambda f: f.write(text.encode()))
    write_checksums(model_dir)
    return model_dir


def _non_finite_tensor(state: dict) -> str:
    """``"<name>: k of n values"`` of the first floating tensor of ``state`` holding NaN/inf,
    or ``""``."""
    import torch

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
    since it was written (``scripts/maintenance/stamp_model_folders.py`` does, for folders written before
    the checksums were recorded, after checking the weights against ``model.json``).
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


def verify_checksums(model_dir, doc: dict | None = None) -> None:
    """Check every file recorded in ``model_dir/checksums.json`` against its SHA-256; the
    record must cover ``model.json`` and the weights file it names.  Raises
    :class:`ModelFolderError` naming the file (missing, edited, corrupt or replaced)."""
    model_dir = Path(model_dir)
    doc = _read_model_json(model_dir) if doc is None else doc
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
    for name, entry in files.items():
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


# ---------------------------------------------------------------------------- loading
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
    not consulted (:func:`verify_checksums`); :meth:`FCNPredictor.load` calls both."""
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


class FCNPredictor:
    """A trained DeepGCN with the graph settings it was trained with.

    ``FCNPredictor.load(model_dir)`` reads a model folder (module docstring);
    :meth:`predict` / :meth:`predict_proba` label one configuration (positions, radii, box,
    Lees-Edwards shift) per particle: ``True`` = the particle has at least one frictional
    contact.  The model predicts node labels only (no per-edge probabilities).
    """

    def __init__(self, model, graph_kwargs: dict, meta: dict | None = None,
                 model_dir=None, device="cpu"):
        self.graph_kwargs = _graph_kwargs(dict(graph_kwargs), "FCNPredictor")
        self.meta = dict(meta or {})
        self.model_dir = None if model_dir is None else Path(model_dir)
        self.device = _torch_device(device)
        try:
            self.model = model.to(self.device).eval()
        except (RuntimeError, AssertionError) as e:  # torch raises both for a missing backend
            raise ValueError(f"device={device!r}: the model cannot be moved there ({e}); use "
                             "device='cpu'") from e

    # -------------------------------------------------------------------- loading
    @classmethod
    def load(cls, model_dir, device="cpu") -> FCNPredictor:
        """Load a model folder written by :func:`save_model` (checksum verified)."""
        import torch

        from fcn_gnn.model import DeepGCN

        model_dir = Path(model_dir)
        device = _torch_device(device)
        doc = check_model_json(model_dir)
        verify_checksums(model_dir, doc)
        jpath = model_dir / MODEL_JSON
        wpath = model_dir / doc["weights"]["file"]
        g = _graph_kwargs(doc["graph_kwargs"], str(jpath))
        try:
            model = DeepGCN(**doc["model_kwargs"])
        except (TypeError, ValueError) as e:
            raise ModelFolderError(f"{jpath}: model_kwargs do not build a DeepGCN ({e})") from e
        nd, ed = _feature_dims(g)
        if (model.node_dim, model.edge_dim) != (nd, ed):
            raise ModelFolderError(
                f"{jpath}: model_kwargs take {model.node_dim} node / {model.edge_dim} edge "
                f"features but graph_kwargs build {nd} / {ed}")
        try:
            state = torch.load(wpath, map_location="cpu", weights_only=True)
        except Exception as e:  # noqa: BLE001 - any unreadable file is the same error
            raise ModelFolderError(f"{wpath}: not a readable weights file ({e})") from e
        if not isinstance(state, dict):
            raise ModelFolderError(f"{wpath}: holds a {type(state).__name__}, not a state_dict")
        bad = _non_finite_tensor(state)
        if bad:
            raise ModelFolderError(f"{wpath}: the weights hold NaN/inf ({bad}); the model "
                                   "would give no usable probabilities")
        try:
            model.load_state_dict(state, strict=True)
        except RuntimeError as e:
            raise ModelFolderError(f"{wpath}: does not fit the model of {jpath} ({e})") from e
        return cls(model, g, meta=doc["meta"], model_dir=model_dir, device=device)

    # -------------------------------------------------------------------- inference
    def inputs(self, positions, radii, box, shift=0.0):
        """``(x, edge_index, edge_attr)`` of a configuration, as in training."""
        return build_inputs(positions, radii, box, shift, **self.graph_kwargs)

    def logits(self, positions, radii, box, shift=0.0, symmetrize: bool = False) -> np.ndarray:
        """(N,) float logits of one configuration.

        ``symmetrize=True`` averages them with the logits of the half-turned configuration
        (:func:`fcn_env.geometry.half_turn`, particle by particle): simple shear is invariant
        under the half-turn, so the true labels are too, but the model is not (its edge
        features carry the signed separation).  Costs two evaluations; on the noise study's
        test graphs it adds 0.000-0.012 MCC (results/noise/half_turn.md)."""
        lg = self._logits(positions, radii, box, shift)
        if symmetrize:
            from fcn_env.geometry import half_turn

            lg = 0.5 * (lg + self._logits(half_turn(positions, box, shift), radii, box, shift))
        return lg

    def _logits(self, positions, radii, box, shift) -> np.ndarray:
        import torch

        x, ei, ea = self.inputs(positions, radii, box, shift)
        with torch.inference_mode():
            out = self.model(x.to(self.device), ei.to(self.device), ea.to(self.device))
        return self._finite(out.double().cpu().numpy(), "this configuration")

    def _finite(self, logits: np.ndarray, what: str) -> np.ndarray:
        """``logits`` if all are finite; else ModelFolderError (no labels from NaN)."""
        bad = int(np.sum(~np.isfinite(logits)))
        if bad:
            where = self.model_dir if self.model_dir is not None else "the model"
            raise ModelFolderError(
                f"{where}: the weights give {bad} non-finite logit(s) (NaN/inf) of {logits.size} "
                f"for {what}: the weights are damaged or their training diverged; no labels "
                "or probabilities are returned")
        return logits

    def predict_proba(self, positions, radii, box, shift=0.0,
                      symmetrize: bool = False) -> np.ndarray:
        """(N,) float64 probability that each particle has a frictional contact."""
        return 1.0 / (1.0 + np.exp(-self.logits(positions, radii, box, shift, symmetrize)))

    def predict(self, positions, radii, box, shift=0.0, symmetrize: bool = False) -> np.ndarray:
        """(N,) bool node labels (probability > 0.5)."""
        return self.logits(positions, radii, box, shift, symmetrize) > 0.0

    def logits_graphs(self, graphs, batch_size: int = 8,
                      symmetrize: bool = False) -> list[np.ndarray]:
        """Logits of many graphs (``Data`` with ``x``, ``edge_index``, ``edge_attr``), one
        (N_g,) array each (:func:`concat_logits`).  ``symmetrize`` as in :meth:`logits`: the
        graphs must then carry ``pos``, ``radius``, ``box`` and ``shift`` (the dataset's do),
        from which the half-turned graphs are built with this model's graph settings."""
        graphs = list(graphs)
        out = [self._finite(lg, f"graph {k}") for k, lg in
               enumerate(concat_logits(self.model, graphs, self.device, batch_size))]
        if not symmetrize:
            return out
        from types import SimpleNamespace

        from fcn_gnn.dataset import half_turned_configuration

        turned = []
        for k, g in enumerate(graphs):
            x, ei, ea = self.inputs(*half_turned_configuration(
                g, f"logits_graphs(symmetrize=True): graph {k}"))
            turned.append(SimpleNamespace(x=x, edge_index=ei, edge_attr=ea))
        back = concat_logits(self.model, turned, self.device, batch_size)
        return [0.5 * (a + self._finite(b, f"half-turned graph {k}"))
                for k, (a, b) in enumerate(zip(out, back, strict=True))]

    def predict_graphs(self, graphs, batch_size: int = 8,
                       symmetrize: bool = False) -> list[np.ndarray]:
        """(N_g,) bool labels of many prebuilt graphs (see :meth:`logits_graphs`)."""
        return [lg > 0.0 for lg in self.logits_graphs(graphs, batch_size, symmetrize)]


def _torch_device(device):
    """``torch.device(device)`` if this machine has it; ValueError naming ``device`` and what
    is available otherwise (``cuda`` without CUDA, an unknown name, a GPU index too large)."""
    import torch

    try:
        dev = torch.device(device)
    except (RuntimeError, TypeError) as e:
        raise ValueError(f"device={device!r} is not a torch device ({e}); allowed: 'cpu', "
                         "'cuda', 'cuda:<index>', ...") from e
    if dev.type == "cuda":
        if not torch.cuda.is_available():
            raise ValueError(f"device={device!r}: CUDA is not available on this machine "
                             f"(torch {torch.__version__}, torch.cuda.is_available() is "
                             "False); use device 'cpu'")
        if dev.index is not None and dev.index >= torch.cuda.device_count():
            raise ValueError(f"device={device!r}: this machine has "
                             f"{torch.cuda.device_count()} CUDA device(s) (indices from 0)")
    return dev


def concat_graphs(graphs) -> tuple:
    """``(x, edge_index, edge_attr)`` of several graphs as one: the three tensors the model
    reads, concatenated, with each graph's ``edge_index`` offset by the nodes before it (no
    PyG collation of the other attributes).  The trainer's loop and :func:`concat_logits`
    batch with it."""
    import torch

    x = torch.cat([g.x for g in graphs])
    offsets = np.concatenate([[0], np.cumsum([int(g.x.shape[0]) for g in graphs])[:-1]])
    ei = torch.cat([g.edge_index + int(o) for g, o in zip(graphs, offsets, strict=True)], 1)
    ea = torch.cat([g.edge_attr for g in graphs])
    return x, ei, ea


#: most edges :func:`concat_logits` gives the model at once (about 8 graphs of N = 400 at the
#: paper's max_gap 0.5): larger batches are cut into pieces of this size, whose (E, hidden)
#: tensors stay in cache and are reused by the allocator instead of fresh memory from the OS
CHUNK_EDGES = 16384


def batch_chunks(sizes, batch_size: int, max_edges: int = CHUNK_EDGES) -> list[tuple[int, int]]:
    """``[(start, stop), ...]``: consecutive slices of graphs with ``sizes[k]`` edges each, at
    most ``batch_size`` graphs and (unless one graph alone exceeds it) ``max_edges`` edges
    per slice, covering every graph once in order.  ValueError on a ``batch_size`` < 1."""
    if isinstance(batch_size, bool) or int(batch_size) != batch_size or batch_size < 1:
        raise ValueError(f"batch_size={batch_size!r} is invalid: must be an integer >= 1")
    out, start, edges = [], 0, 0
    for k, n_e in enumerate(sizes):
        if k > start and (k - start >= batch_size or edges + int(n_e) > max_edges):
            out.append((start, k))
            start, edges = k, 0
        edges += int(n_e)
    if start < len(sizes):
        out.append((start, len(sizes)))
    return out


def concat_logits(model, graphs, device, batch_size: int = 8) -> list[np.ndarray]:
    """Logits of ``model`` (in eval mode) on many graphs, batched by concatenating only
    ``x``, ``edge_index`` (offset) and ``edge_attr`` (no PyG collation of other attributes),
    under ``torch.inference_mode``: one (N_g,) float64 array per graph, in order.

    A batch is evaluated in pieces of at most :data:`CHUNK_EDGES` edges
    (:func:`batch_chunks`; the result does not depend on the batching), with the model's
    :meth:`~fcn_gnn.model.DeepGCN.infer` where it has one (its ``forward`` otherwise): large
    batches used to be slower per graph on a CPU (docs/benchmarks.md, "Inference").  The
    trainer's evaluation and :class:`FCNPredictor` use it."""
    import torch

    out = []
    graphs = list(graphs)
    run = getattr(model, "infer", model)
    with torch.inference_mode():
        for s, e in batch_chunks([int(g.edge_index.shape[1]) for g in graphs], batch_size):
            chunk = graphs[s:e]
            sizes = [int(g.x.shape[0]) for g in chunk]
            x, ei, ea = concat_graphs(chunk)
            lg = run(x.to(device), ei.to(device), ea.to(device))
            out.extend(np.split(lg.double().cpu().numpy(), np.cumsum(sizes)[:-1]))
    return out


# ---------------------------------------------------------------------------- files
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
    import h5py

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


def _refuse_overwriting_inputs(out: Path, inputs) -> None:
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


def _write_output(path: Path, labels, probs, model_dir) -> None:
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
        import h5py

        with h5py.File(tmp, "w") as f:
            f["labels"] = labels
            f["probabilities"] = probs
            f.attrs["model_dir"] = str(model_dir)


def main(argv=None) -> int:
    """``python -m fcn_gnn.predict MODEL_DIR POSITIONS_FILE [--out FILE]``."""
    ap = argparse.ArgumentParser(
        prog="python -m fcn_gnn.predict",
        description="Label the frictional contact network of configurations with a trained "
                    "model folder (labels: particle has >= 1 frictional contact).")
    ap.add_argument("model_dir", help="model folder (model.json + weights.pt)")
    ap.add_argument("positions_file", help=".npz or .h5 with positions (N,2) or (F,N,2), "
                                           "radii, box (Lx, Ly), optional shift")
    ap.add_argument("--out", default=None,
                    help="output .npz or .h5 (default: <positions_file stem>.fcn.npz)")
    ap.add_argument("--device", default="cpu")
    ap.add_argument("--symmetrize", action="store_true",
                    help="average each configuration's logits with those of its half-turn "
                         "(a symmetry of simple shear; twice the cost, up to +0.012 MCC on "
                         "noisy positions)")
    args = ap.parse_args(argv)
    inp = Path(args.positions_file)
    out = Path(args.out) if args.out else inp.with_name(inp.stem + ".fcn.npz")
    mdir = Path(args.model_dir)
    try:
        _refuse_overwriting_inputs(out, [inp, mdir / MODEL_JSON, mdir / WEIGHTS,
                                         mdir / CHECKSUMS])
        pred = FCNPredictor.load(mdir, device=args.device)
        data = load_positions(inp)
        probs, labels = [], []
        for k in range(len(data["positions"])):
            try:
                lg = pred.logits(data["positions"][k], data["radii"][k], data["box"][k],
                                 float(data["shift"][k]), symmetrize=args.symmetrize)
            except ValueError as e:
                where = f", configuration {k}" if data["stacked"] else ""
                raise ValueError(f"{inp}{where}: {e}") from e
            probs.append((1.0 / (1.0 + np.exp(-lg))).astype(np.float32))
            labels.append(lg > 0.0)
        probs_a, labels_a = np.stack(probs), np.stack(labels)
        if not data["stacked"]:
            probs_a, labels_a = probs_a[0], labels_a[0]
        _write_output(out, labels_a, probs_a, args.model_dir)
    except (ModelFolderError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{out}: {labels_a.size} particles in {len(data['positions'])} configuration(s), "
          f"{int(labels_a.sum())} in the FCN ({labels_a.mean():.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
