"""Re-stamp finished study records made before the cache path left the config hash.

Until 2026-12-17 a job's config hash (:func:`fcn_gnn.jobs.config_hash`) covered
``data.cache_dir`` (``$FCN_CACHE``), so a finished job counted as unfinished as soon as the cache
lay elsewhere.  The hash now leaves locations out, and the runners still accept the legacy hash
of the current cache path.  This script rewrites, under ``--results``, every record (rows file,
model folder meta) whose hash is the legacy hash of its job under ``$FCN_CACHE`` (set it to the
cache path of the sitting that made them) with the location-free hash, and the model checksums
that change with a model.json.  Nothing else in a record changes; records that match neither
hash are listed and left alone.

    FCN_CACHE=/work/main/data/cache python scripts/maintenance/rehash_records.py [--results results]
        [--dry-run]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from omegaconf import OmegaConf

from fcn_common.fileio import sha256_file
from fcn_gnn.beyond import study_jobs
from fcn_gnn.beyond_specs import STUDY_NAMES
from fcn_gnn.jobs import DEFAULT_MODELS, INPUT_SETS, atomic_json, compose_train_cfg, config_hashes
from fcn_gnn.model_folder import write_checksums
from fcn_gnn.report import atomic_text
from fcn_gnn.studies import STUDIES


def _paper_hashes(results: Path) -> dict:
    """``{rows path: (new, legacy, None)}`` of the paper studies' jobs (default trainer
    configs; their model metas hold no hash)."""
    out = {}
    for i in INPUT_SETS:
        cfg = compose_train_cfg(i, ["trainer.tensorboard=false", "trainer.progress=false"],
                                DEFAULT_MODELS[i])
        h = config_hashes(OmegaConf.to_container(cfg, resolve=True))
        for name in STUDIES:
            for p in (results / name / "rows").glob(f"*__{i}.json"):
                out[p] = (*h, None)
    return out


def _beyond_hashes(results: Path, scale: str = "full") -> dict:
    """``{rows path: (new, legacy, trainer config)}`` of the beyond studies' jobs, variants
    included (their overrides are in their records)."""
    out = {}
    roots = [(results, ())]
    for rec_path in sorted(results.glob("noise/variants/*/noise/rows/*.json")):
        over = tuple(json.loads(rec_path.read_text()).get("overrides", []))
        roots.append((rec_path.parents[2], over))
    for root, over in dict.fromkeys(roots):
        for study in STUDY_NAMES:
            if not (root / study / "rows").is_dir():
                continue
            for j in study_jobs(study, scale, root / study, Path("data/cache"), over):
                out[Path(j["rows_path"])] = (j["hash"], j["legacy_hash"], j["cfg"])
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--results", default="results")
    ap.add_argument("--scale", default="full", help="the beyond studies' scale (smoke: tests)")
    ap.add_argument("--dry-run", action="store_true")
    a = ap.parse_args(argv)
    results = Path(a.results)
    hashes = {**_paper_hashes(results), **_beyond_hashes(results, a.scale)}
    restamped, current, unmatched = [], [], []
    for rows, (new, legacy, _) in sorted(hashes.items()):
        if not rows.is_file():
            continue
        rec = json.loads(rows.read_text())
        if rec.get("config_hash") == new:
            current.append(rows)
        elif rec.get("config_hash") == legacy:
            rec["config_hash"] = new
            restamped.append(rows)
            if not a.dry_run:
                atomic_json(rows, rec)
        else:
            unmatched.append(rows)
    # model metas: beyond's own-model jobs record the hash of the trainer config alone
    sha_map = {}
    for rows, (_, _, cfg) in sorted(hashes.items()):
        mdir = rows.parents[1] / "models" / rows.stem
        if cfg is None or not (mdir / "model.json").is_file():
            continue  # a paper-study model (no hash in its meta) or another study's model
        doc = json.loads((mdir / "model.json").read_text())
        meta = doc.get("meta", {})
        if "config_hash" not in meta:
            continue
        new, legacy = config_hashes(cfg)
        if meta["config_hash"] != legacy or new == legacy:
            continue
        before = sha256_file(mdir / "model.json")
        meta["config_hash"] = new
        restamped.append(mdir / "model.json")
        if not a.dry_run:
            atomic_text(mdir / "model.json", json.dumps(doc, indent=2) + "\n")
            write_checksums(mdir)  # the folder's checksums.json covers model.json
            sha_map[before] = sha256_file(mdir / "model.json")
    # every record that names a changed model.json by checksum
    if sha_map:
        for rows in sorted(results.rglob("rows/*.json")):
            rec = json.loads(rows.read_text())
            if rec.get("model_json_sha256") in sha_map:
                rec["model_json_sha256"] = sha_map[rec["model_json_sha256"]]
                atomic_json(rows, rec)
    print(f"re-stamped {len(restamped)}, already current {len(current)}, "
          f"unmatched {len(unmatched)}")
    for p in unmatched:
        print(f"  unmatched (left alone): {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
