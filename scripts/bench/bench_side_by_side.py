"""The reference scene timed side by side in two checkouts (before/after a change).

Each checkout's ``fcn_env`` (put first on ``PYTHONPATH``) loads the committed reference state
``docs/bench/reference_state.h5``, warms up (numba compilation, a discarded 0.01 of strain on a
second copy), then shears 0.5 in 5 ``advance`` calls.  Runs alternate between the two trees
(``--repeats`` each); the report gives CPU-s per unit strain of each run and the medians, and
the steps and the first particle's final x of each, which must be equal (same trajectory).

    git worktree add /tmp/base <commit>
    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench/bench_side_by_side.py \\
        /tmp/base . --repeats 3

Measure on a quiet machine (pause other jobs); compare only within one run.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

ONE_RUN = """
import json, sys, time
import fcn_env
from fcn_env import Simulator
state = sys.argv[1]
Simulator.load(state).advance(strain=0.01)  # compile and warm caches, discarded
sim = Simulator.load(state)
t = time.process_time()
s0 = sim.steps
for _ in range(5):
    sim.advance(strain=0.1)
cpu = time.process_time() - t
print(json.dumps({"fcn_env": fcn_env.__file__, "cpu_s_per_strain": cpu / 0.5,
                  "steps": sim.steps - s0, "x0": float(sim.state.positions[0, 0])}))
"""


def run_once(tree: Path, state: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree.resolve())}
    r = subprocess.run([sys.executable, "-c", ONE_RUN, str(state)], env=env, cwd=tree,
                       capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("before", type=Path, help="checkout before the change")
    ap.add_argument("after", type=Path, help="checkout after the change")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--state", type=Path, default=ROOT / "docs/bench/reference_state.h5")
    a = ap.parse_args(argv)
    runs = {"before": [], "after": []}
    for _ in range(a.repeats):
        runs["before"].append(run_once(a.before, a.state))
        runs["after"].append(run_once(a.after, a.state))
    med = {k: float(np.median([r["cpu_s_per_strain"] for r in v])) for k, v in runs.items()}
    same = len({(r["steps"], r["x0"]) for v in runs.values() for r in v}) == 1
    print(json.dumps({"runs": runs, "median_cpu_s_per_strain": med,
                      "ratio_after_over_before": med["after"] / med["before"],
                      "same_trajectory": same, "load": os.getloadavg()}, indent=1))


if __name__ == "__main__":
    main()
