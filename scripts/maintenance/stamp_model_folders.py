"""Record ``checksums.json`` in model folders written before fcn_gnn recorded it.

Until 2026-12-18 a model folder's only checksum was that of ``weights.pt``, kept in
``model.json``; ``model.json`` itself (the graph settings, e.g. ``max_gap``) was not covered, so an
edit changed predictions silently.  :func:`fcn_gnn.predict.save_model` now writes
``checksums.json`` (SHA-256 of ``model.json`` and of the weights) and
:meth:`fcn_gnn.predict.FCNPredictor.load` refuses a folder without it.  This script stamps such
legacy folders: for each one it first checks what could be checked before (format, the weights'
SHA-256 recorded in ``model.json``, the folder loads), then records the checksums of the files
as they are.  ``model.json`` and ``weights.pt`` are not changed.  Stamp only folders known to be
unchanged since they were written (e.g. committed ones: ``git status`` clean).  Folders that
already have ``checksums.json`` are verified, not re-stamped.

    python scripts/maintenance/stamp_model_folders.py results            # every model folder below
    python scripts/maintenance/stamp_model_folders.py DIR [DIR ...] [--dry-run]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path


def model_folders(roots) -> list[Path]:
    """Every folder holding a ``model.json`` at or below each of ``roots``, sorted."""
    out = set()
    for root in map(Path, roots):
        if (root / "model.json").is_file():
            out.add(root)
        out.update(p.parent for p in root.rglob("model.json"))
    return sorted(out)


def stamp(model_dir: Path, dry_run: bool = False) -> str:
    """``"verified"`` (had checksums that match) or ``"stamped"``; raises ModelFolderError for
    a folder that fails the checks available without checksums (it is not stamped)."""
    from fcn_gnn.predict import (
        CHECKSUMS,
        FCNPredictor,
        check_model_json,
        verify_checksums,
        write_checksums,
    )

    if (model_dir / CHECKSUMS).is_file():
        verify_checksums(model_dir)
        FCNPredictor.load(model_dir)
        return "verified"
    check_model_json(model_dir)  # what FCNPredictor.load checked before checksums.json existed
    if dry_run:
        return "would stamp"
    write_checksums(model_dir)
    FCNPredictor.load(model_dir)  # the whole load, checksums included
    return "stamped"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("roots", nargs="+", help="model folders or folders to search below")
    ap.add_argument("--dry-run", action="store_true")
    a = ap.parse_args(argv)
    from fcn_gnn.predict import ModelFolderError

    counts, failed = {}, 0
    for d in model_folders(a.roots):
        try:
            what = stamp(d, a.dry_run)
        except ModelFolderError as e:
            print(f"error: {e}", file=sys.stderr)
            failed += 1
            continue
        counts[what] = counts.get(what, 0) + 1
    print(", ".join(f"{k} {v}" for k, v in sorted(counts.items())) or "no model folders",
          f"failed {failed}" if failed else "")
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
