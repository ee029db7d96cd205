"""Apply a trained model folder: ``python -m fcn_gnn.predict``, and the predictor's public API
in one import (:func:`save_model`, :class:`FCNPredictor`, ...).

The roles live in their own modules: :mod:`fcn_gnn.model_folder` (the folder contract,
writing and verified loading), :mod:`fcn_gnn.predictor` (:class:`FCNPredictor`),
:mod:`fcn_gnn.inference` (batched inference), :mod:`fcn_gnn.graphs` (the input spec and
graphs), :mod:`fcn_gnn.positions_file` (the files of this command).

Command line
------------
``python -m fcn_gnn.predict MODEL_DIR POSITIONS_FILE [--out FILE] [--symmetrize]`` reads a
positions file (:mod:`fcn_gnn.positions_file`: ``.npz`` or ``.h5``/``.hdf5`` with
``positions`` (N, 2) or (F, N, 2), ``radii``, ``box`` = (Lx, Ly), optional ``shift``) and
writes ``labels`` (bool, (N,) or (F, N): particle has at least one frictional contact) and
``probabilities`` (float32, same shape) to ``--out`` (``.npz`` or ``.h5``; default: the input
name with ``.fcn.npz``); an ``--out`` that is one of the input files (after resolving links and
relative paths) is refused.  Positions may lie in any periodic image (box-centred coordinates
included): they are wrapped into the box under Lees-Edwards before the graph is built.  The
file is checked before anything is computed: at least one particle, finite positions, radii
> 0, a finite box at least twice the graph cut-off ``2 a_max (1 + max_gap/2)`` in x and y, a
finite shift; a file that is not what its suffix says (a CSV renamed ``.npz``, a ``.npy``) is
named as what it is.  Exit status 2 with ``error: ...`` on stderr for any such problem.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

from fcn_common.fileio import sha256_file
from fcn_gnn.graphs import GRAPH_DEFAULTS, build_inputs
from fcn_gnn.model_folder import (
    CHECKSUMS,
    FORMAT,
    FORMAT_VERSION,
    MODEL_JSON,
    WEIGHTS,
    ModelFolderError,
    check_model_json,
    save_model,
    verify_checksums,
    write_checksums,
)
from fcn_gnn.positions_file import load_positions, refuse_overwriting_inputs, write_labels
from fcn_gnn.predictor import FCNPredictor

#: the predictor's public API (as before the split), importable from here as from its modules
__all__ = ["CHECKSUMS", "FORMAT", "FORMAT_VERSION", "GRAPH_DEFAULTS", "FCNPredictor",
           "ModelFolderError", "build_inputs", "check_model_json", "load_positions", "main",
           "save_model", "sha256_file", "verify_checksums", "write_checksums"]


def _parser() -> argparse.ArgumentParser:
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
    return ap


def _label(pred: FCNPredictor, data: dict, inp: Path, symmetrize: bool):
    """``(probabilities, labels)`` of every configuration of a positions file, stacked as in
    the file ((N,) or (F, N)); ValueError naming the file (and the configuration)."""
    probs, labels = [], []
    for k in range(len(data["positions"])):
        try:
            lg = pred.logits(data["positions"][k], data["radii"][k], data["box"][k],
                             float(data["shift"][k]), symmetrize=symmetrize)
        except ValueError as e:
            where = f", configuration {k}" if data["stacked"] else ""
            raise ValueError(f"{inp}{where}: {e}") from e
        probs.append((1.0 / (1.0 + np.exp(-lg))).astype(np.float32))
        labels.append(lg > 0.0)
    probs_a, labels_a = np.stack(probs), np.stack(labels)
    if not data["stacked"]:
        probs_a, labels_a = probs_a[0], labels_a[0]
    return probs_a, labels_a


def main(argv=None) -> int:
    """``python -m fcn_gnn.predict MODEL_DIR POSITIONS_FILE [--out FILE]``."""
    args = _parser().parse_args(argv)
    inp = Path(args.positions_file)
    out = Path(args.out) if args.out else inp.with_name(inp.stem + ".fcn.npz")
    mdir = Path(args.model_dir)
    try:
        refuse_overwriting_inputs(out, [inp, mdir / MODEL_JSON, mdir / WEIGHTS,
                                        mdir / CHECKSUMS])
        pred = FCNPredictor.load(mdir, device=args.device)
        data = load_positions(inp)
        probs_a, labels_a = _label(pred, data, inp, args.symmetrize)
        write_labels(out, labels_a, probs_a, args.model_dir)
    except (ModelFolderError, ValueError, FileNotFoundError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{out}: {labels_a.size} particles in {len(data['positions'])} configuration(s), "
          f"{int(labels_a.sum())} in the FCN ({labels_a.mean():.3f})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
