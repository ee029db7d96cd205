"""Give the committed rows scored before 2026-12-17 the row keys added since, with the values
they had, so that tools reading ``results/*/summary.json`` see one schema (run once):

* ``ci_over = "graphs"``: their intervals were bootstrapped over graphs (fcn_gnn.metrics);
* ``n_starts = None``: the number of independent starts behind a row was not recorded then
  (it is known only after the row is scored again from the data);
* ``state = "flowing"`` on the paper studies' rows with numbers: under the rule of then a row
  had numbers only when it was scored on frames of flowing starts (fcn_gnn.study).

Only missing keys are added; rows that already carry them, the rows files' config hashes and
rule versions, and every number are left as they are.  ``python scripts/maintenance/stamp_legacy_rows.py``
"""

from __future__ import annotations

import json
from pathlib import Path

from fcn_common.fileio import atomic_write_text

ROOT = Path(__file__).resolve().parents[2]
#: studies whose rows carry ``state`` (fcn_gnn.study); the beyond studies have no arrested rows
PAPER_STUDIES = ("phi_sigma", "mu_s", "mu_r", "strain")


def stamp(rows: list, paper: bool) -> int:
    """Add the missing keys to ``rows`` in place; returns how many rows changed."""
    changed = 0
    for r in rows:
        if r.get("accuracy") is None:
            continue
        new = {"ci_over": "graphs", "n_starts": None}
        if paper:
            new["state"] = "flowing"
        add = {k: v for k, v in new.items() if k not in r}
        r.update(add)
        changed += bool(add)
    return changed


def main():
    for summ in sorted(ROOT.glob("results/**/summary.json")):
        study = summ.parent.name
        paper = study in PAPER_STUDIES
        files = [(summ, None)] + [(p, "rows") for p in sorted((summ.parent / "rows").glob("*.json"))]
        for path, key in files:
            doc = json.loads(path.read_text())
            rows = doc if key is None else doc.get(key, [])
            n = stamp(rows, paper)
            if n:
                atomic_write_text(path, json.dumps(doc, indent=1) + "\n")
                print(f"{path.relative_to(ROOT)}: {n} rows")


if __name__ == "__main__":
    main()
