"""Give back to committed records the training cost that a reload overwrote.

Until 2026-12-18 a study job that found its model folder complete (trained in an earlier
sitting) and scored it again wrote its rows file with ``fit = {"reloaded": True}`` and the
reload's fraction of a second as its training cost, so ``cost.json`` lost the training
seconds of every model that was scored again (fixed in fcn_gnn.study_job / beyond_jobs, which
now carry them on: fcn_gnn.jobs.earlier_training).  This script walks the git history of each
such rows file back to the version written by the sitting that trained the model now in its
folder (the same ``model_json_sha256``, a fit without ``reloaded``), puts that version's fit
(marked ``reloaded``) and training seconds into the record, and rewrites the study's
``cost.json`` from its records (one sitting entry named after this script).

    python scripts/maintenance/recover_training_cost.py [--results results] [--cache-dir data/cache]

Records whose history holds no such version are listed and left as they are.
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

from fcn_gnn import beyond, study
from fcn_gnn.jobs import atomic_json

ROOT = Path(__file__).resolve().parents[2]
#: the training seconds of a record's cost: paper studies nest them, beyond studies do not
PAPER_KEYS, BEYOND_KEYS = ("training",), ("training_cpu_s", "training_wall_s")


def _versions(path: Path):
    """The committed versions of ``path``, newest first (JSON; unreadable ones skipped)."""
    rel = path.resolve().relative_to(ROOT)
    log = subprocess.run(["git", "log", "--format=%H", "--", str(rel)], cwd=ROOT, check=True,
                         capture_output=True, text=True).stdout.split()
    for commit in log:
        shown = subprocess.run(["git", "show", f"{commit}:{rel}"], cwd=ROOT,
                               capture_output=True, text=True)
        try:
            yield commit, json.loads(shown.stdout)
        except ValueError:
            continue


def recover(rows_path: Path, keys) -> str | None:
    """Recover one record in place; the commit it was recovered from, None if nothing to do
    or nothing found."""
    rec = json.loads(rows_path.read_text())
    if not (rec.get("fit") or {}).get("reloaded") or not rec.get("model_json_sha256"):
        return None
    for commit, old in _versions(rows_path):
        fit = old.get("fit") or {}
        if old.get("model_json_sha256") != rec["model_json_sha256"] or fit.get("reloaded"):
            continue
        if not all(k in (old.get("cost") or {}) for k in keys):
            continue
        rec["fit"] = {**fit, "reloaded": True}
        rec["cost"] = {**rec["cost"], **{k: old["cost"][k] for k in keys}}
        atomic_json(rows_path, rec)
        return commit
    return None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", default="results")
    ap.add_argument("--cache-dir", default="data/cache")
    a = ap.parse_args(argv)
    results = Path(a.results)
    sitting = {"finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
               "maintenance": "scripts/maintenance/recover_training_cost.py", "jobs_run": []}
    for folder in sorted(p for p in results.iterdir() if (p / "rows").is_dir()):
        name = folder.name
        paper = name in study.STUDIES
        if not paper and name not in beyond.STUDY_NAMES:
            continue
        keys = PAPER_KEYS if paper else BEYOND_KEYS
        found, missing = 0, []
        for rows in sorted((folder / "rows").glob("*.json")):
            commit = recover(rows, keys)
            if commit:
                found += 1
                print(f"{rows}: training cost of {commit[:10]}")
            elif json.loads(rows.read_text()).get("fit") == {"reloaded": True}:
                missing.append(rows.name)
        if missing:
            print(f"{name}: no version of the training sitting in git for {missing}",
                  file=sys.stderr)
        if found:
            if paper:
                study._write_cost(name, folder, sitting, Path(a.cache_dir),
                                  study._records(name, folder))
            else:
                scale = json.loads((folder / "cost.json").read_text()).get("scale", "full")
                beyond._write_cost(name, folder, sitting, Path(a.cache_dir), scale)
            print(f"{name}: {found} records recovered, cost.json rewritten")
    return 0


if __name__ == "__main__":
    sys.exit(main())
