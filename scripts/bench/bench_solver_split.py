"""Where the resistance solve of one run spends its time, path by path (issue 20).

Continues a saved simulator state (``Simulator.save``; e.g. a warmed state that
``bench_sim.py scaling --state-dir DIR`` kept) over ``--strain`` and times, inside
:class:`fcn_env.solver.ResistanceSolver`, each CG solve that converged (with its iterations),
each CG solve that hit the iteration cap and fell back to a factorisation (a failure), the
factorisations, the direct solves and the building of the matrix: CPU ms per step and per
event, written to ``--out`` (JSON).  ``--periods P ...`` adds, from the same state, the fixed
policies "P CG solves with a factor, then a fresh factorisation" (a cycle of P + 1 steps): the
CG iterations against the factor's age (deterministic) and the ms per step of each.

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench/bench_solver_split.py \\
        "data/scaling_states/phi=0.80,N=1600,warm=1.h5" --strain 0.008 \\
        --periods 2 3 8 --out docs/bench/solver_split_phi0.80_n1600.json
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from fcn_common.fileio import atomic_write_text  # noqa: E402
from fcn_env import Simulator  # noqa: E402
from fcn_env import solver as solver_mod  # noqa: E402


class _Timed:
    """Wraps the factor classes' ``pcg`` and ``solve`` and the solver's ``matrix`` with CPU
    timers (restored by :meth:`close`)."""

    def __init__(self):
        self.t = {"cg_converged": 0.0, "cg_failed": 0.0, "direct_solve": 0.0, "matrix": 0.0}
        self.n = {"cg_converged": 0, "cg_failed": 0, "cg_converged_iterations": 0,
                  "direct_solve": 0}
        self._saved = []
        for cls in (solver_mod._CholmodFactor, solver_mod._QdldlFactor):
            self._wrap(cls, "pcg", self._pcg)
            self._wrap(cls, "solve", self._solve)
        self._wrap(solver_mod.ResistanceSolver, "matrix", self._matrix)

    def _wrap(self, cls, name, make):
        orig = getattr(cls, name)
        self._saved.append((cls, name, orig))
        setattr(cls, name, make(orig))

    def _pcg(self, orig):
        def pcg(obj, *a):
            c = time.process_time()
            it = orig(obj, *a)
            key = "cg_failed" if it < 0 else "cg_converged"
            self.t[key] += time.process_time() - c
            self.n[key] += 1
            if it >= 0:
                self.n["cg_converged_iterations"] += it
            return it
        return pcg

    def _solve(self, orig):
        def solve(obj, B, X):
            c = time.process_time()
            orig(obj, B, X)
            self.t["direct_solve"] += time.process_time() - c
            self.n["direct_solve"] += 1
        return solve

    def _matrix(self, orig):
        def matrix(obj, data):
            c = time.process_time()
            A = orig(obj, data)
            self.t["matrix"] += time.process_time() - c
            return A
        return matrix

    def close(self):
        for cls, name, orig in self._saved:
            setattr(cls, name, orig)


def split(state: Path, strain: float) -> dict:
    sim = Simulator.load(state)
    s = sim.solver
    f0, ft0, st0, cap = s.n_factor, s.factor_time, sim.steps, None
    timed = _Timed()
    try:
        c = time.process_time()
        sim.advance(strain=strain)
        cpu = time.process_time() - c
        cap = s.max_cg_iters
    finally:
        timed.close()
    n = max(sim.steps - st0, 1)
    nf = s.n_factor - f0
    out = {"state": str(state), "strain": strain, "steps": n, "ms_per_step": 1e3 * cpu / n,
           "backend": s.backend_used, "cg_cap": cap, "refactor_iters": s.refactor_iters,
           "factorisations": nf, "factorisation_ms_per_step": 1e3 * (s.factor_time - ft0) / n,
           "ms_per_factorisation": 1e3 * (s.factor_time - ft0) / max(nf, 1),
           "counts": dict(timed.n),
           "ms_per_step_by_path": {k: 1e3 * v / n for k, v in timed.t.items()}}
    it = timed.n["cg_converged_iterations"]
    out["cg_iterations_per_converged_solve"] = it / max(timed.n["cg_converged"], 1)
    out["ms_per_cg_iteration"] = 1e3 * timed.t["cg_converged"] / max(it, 1)
    out["ms_per_failed_cg"] = 1e3 * timed.t["cg_failed"] / max(timed.n["cg_failed"], 1)
    return out


def age_curve(state: Path, strain: float, period: int) -> dict:
    """CG iterations against the age of the factor (steps since it was made): the same state
    continued with exactly ``period`` CG solves after each factorisation (the CG cap raised to
    60, no refactor on slow convergence): mean, median and max iterations per age, and the ms
    per step of that fixed policy."""
    import numpy as np

    sim = Simulator.load(state)
    s = sim.solver
    s.refactor_iters = 10**6
    rec, age = [], [0]
    orig_solve = solver_mod.ResistanceSolver.solve

    def solve(obj, data, B, X0=None):
        if age[0] >= period:
            obj._refactor_next = True
        f0, it0 = obj.n_factor, obj.cg_iters
        x = orig_solve(obj, data, B, X0)
        if obj.n_factor > f0:
            age[0] = 0
        else:
            age[0] += 1
            rec.append((age[0], obj.cg_iters - it0))
        return x

    caps = {cls: cls.break_even_iters
            for cls in (solver_mod._CholmodFactor, solver_mod._QdldlFactor)}
    for cls in caps:
        cls.break_even_iters = 60
    solver_mod.ResistanceSolver.solve = solve
    try:
        st0, c = sim.steps, time.process_time()
        sim.advance(strain=strain)
        cpu = time.process_time() - c
    finally:
        solver_mod.ResistanceSolver.solve = orig_solve
        for cls, cap in caps.items():
            cls.break_even_iters = cap
    rec = np.array(rec).reshape(-1, 2)
    by_age = {}
    for a in range(1, period + 1):
        it = rec[rec[:, 0] == a, 1]
        if len(it):
            by_age[str(a)] = {"solves": int(len(it)), "mean": float(it.mean()),
                              "median": float(np.median(it)), "max": int(it.max())}
    return {"period": period, "ms_per_step": 1e3 * cpu / max(sim.steps - st0, 1),
            "cg_failures": int(s.cg_failures), "iterations_by_age": by_age}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("state", type=Path, help="a saved simulator state (.h5)")
    ap.add_argument("--strain", type=float, default=0.008)
    ap.add_argument("--periods", type=int, nargs="*", default=[],
                    help="also the fixed policies 'P CG solves per factorisation' (iterations by age)")
    ap.add_argument("--out", type=Path, required=True)
    a = ap.parse_args(argv)
    res = split(a.state, a.strain)
    res["fixed_periods"] = [age_curve(a.state, a.strain, p) for p in a.periods]
    res["_meta"] = {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                    "command": "python scripts/bench/bench_solver_split.py "
                               + " ".join(sys.argv[1:] if argv is None else argv),
                    "load_average": os.getloadavg()[0]}
    atomic_write_text(a.out, json.dumps(res, indent=1) + "\n")
    print(json.dumps(res, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
