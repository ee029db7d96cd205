"""Coverage of the studies' 95 % percentile-bootstrap interval over independent starts
(``fcn_gnn.metrics.bootstrap_ci`` with one value per start) against the number of starts:
the fraction of ``--trials`` draws of ``n`` normal start means whose interval holds the true
mean.  A flowing test condition has 4 starts, an arrested one 80, a training condition 20.

    python scripts/results/bootstrap_coverage.py [--trials 400] [--out docs/bench/bootstrap_coverage.json]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from fcn_common.fileio import atomic_write_text  # noqa: E402
from fcn_gnn.metrics import bootstrap_ci  # noqa: E402


def coverage(n: int, trials: int, seed: int = 0) -> float:
    """Fraction of ``trials`` samples of ``n`` standard-normal values whose percentile-bootstrap
    interval of the mean holds 0."""
    rng = np.random.default_rng(seed)
    hits = 0
    for t in range(trials):
        lo, hi = bootstrap_ci(rng.normal(0.0, 1.0, n), seed=t)
        hits += lo <= 0.0 <= hi
    return hits / trials


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--trials", type=int, default=400)
    ap.add_argument("--sizes", type=int, nargs="+", default=[4, 20, 80])
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "bootstrap_coverage.json"))
    a = ap.parse_args(argv)
    if a.trials < 1 or min(a.sizes) < 2:
        raise SystemExit(f"--trials={a.trials} must be >= 1 and --sizes={a.sizes} each >= 2")
    res = {"nominal": 0.95, "trials": a.trials,
           "coverage": {str(n): coverage(n, a.trials) for n in a.sizes},
           "command": "python scripts/results/bootstrap_coverage.py " + " ".join(argv or sys.argv[1:])}
    atomic_write_text(Path(a.out), json.dumps(res, indent=1) + "\n")
    print(json.dumps(res["coverage"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
