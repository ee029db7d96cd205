"""Levers for the resistance solve that the simulator does not use, measured (issue 20).

On the simulator's own resistance matrices (σ/σ0 = 10, seed 7, warmed from the random packing
over ``--warm`` strain; φ and N from ``--phis`` / ``--sizes``):

* **the GIL**: whether a factorisation lets a second Python thread work at the same time.  Each
  factoriser is timed on ``--reps`` factorisations in one thread and on the same total split
  over two threads (separate factor objects): speed-up ≈ 2 means it releases the GIL, ≈ 1 that
  it holds it (then no thread split of a single run can overlap it with other work);
* **algebraic multigrid** (``pyamg``'s smoothed aggregation, the near-null space of three rigid
  modes per particle, as a CG preconditioner): setup, CG iterations and solve time to the
  simulator's relative tolerance ``solver_rtol`` for one right-hand side, against CHOLMOD's
  numeric factorisation and its two-column solve.  pyamg is not a dependency
  (``pip install pyamg``); without it that part is left out and says so.

CPU times (``time.process_time``; the GIL test wall time), medians over ``--reps``; run with
other jobs stopped: the two-thread test needs both cores.

    OPENBLAS_NUM_THREADS=1 python scripts/bench/bench_solver_alternatives.py \\
        --sizes 1600 6400 --out docs/bench/solver_alternatives.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import threading
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from fcn_common.fileio import atomic_write_text  # noqa: E402
from fcn_env import SimConfig, Simulator  # noqa: E402
from fcn_env.solver import _CholmodFactor, _QdldlFactor  # noqa: E402


def warmed_matrix(n: int, phi: float, warm: float):
    """The resistance matrix (scipy CSC, full symmetric pattern) of a warmed simulator, and the
    simulator's solver tolerance."""
    cfg = SimConfig(n_particles=n, phi=phi, stress=10.0, seed=7,
                    disp_max=5e-4 if phi >= 0.78 else 2e-3)
    sim = Simulator(cfg)
    sim.advance(strain=warm)
    pl = sim.pairlist
    s = sim.solver
    s.set_pattern(pl.indptr, pl.indices)
    A = s.matrix(pl.buf.data.copy())
    A.sort_indices()
    return A, float(cfg.solver_rtol)


def _median(fn, reps: int, clock=time.process_time) -> float:
    ts = []
    for _ in range(reps):
        t = clock()
        fn()
        ts.append(clock() - t)
    return 1e3 * float(np.median(ts))


def gil_speedup(make, reps: int) -> dict:
    """Wall seconds of ``2 reps`` calls of ``make()``'s factorise in one thread and of
    ``reps`` calls in each of two threads (one object each)."""
    objs = [make() for _ in range(3)]
    for o in objs:
        o()  # first call: symbolic analysis
    t = time.perf_counter()
    for _ in range(2 * reps):
        objs[0]()
    one = time.perf_counter() - t
    th = [threading.Thread(target=lambda o=o: [o() for _ in range(reps)]) for o in objs[1:]]
    t = time.perf_counter()
    for x in th:
        x.start()
    for x in th:
        x.join()
    two = time.perf_counter() - t
    return {"one_thread_s": one, "two_threads_s": two, "speedup": one / two}


def factorisers(A):
    """``{name: factory}``: each factory returns a callable that factorises ``A`` afresh."""
    import scipy.sparse.linalg as sla

    ip = A.indptr.astype(np.int64)
    ix = A.indices.astype(np.int64)

    def cholmod_f():
        f = _CholmodFactor(ip, ix)
        return lambda: f.factorize(A)

    def qdldl_f():
        f = _QdldlFactor(ip, ix)
        return lambda: f.factorize(A)

    def superlu_f():
        return lambda: sla.splu(A, permc_spec="MMD_AT_PLUS_A")

    return {"cholmod (cvxopt)": cholmod_f, "qdldl": qdldl_f, "SuperLU (scipy)": superlu_f}


def amg(A, rtol: float, reps: int) -> dict:
    """pyamg smoothed aggregation as CG preconditioner on one right-hand side; CHOLMOD beside."""
    try:
        import pyamg
    except ImportError:
        return {"skipped": "pyamg is not installed (pip install pyamg)"}
    n = A.shape[0]
    rigid = np.kron(np.ones((n // 3, 1)), np.eye(3))  # per particle: x, y, rotation
    b = np.random.default_rng(0).standard_normal(n)
    Ar = A.tocsr()
    setup = _median(lambda: pyamg.smoothed_aggregation_solver(Ar, B=rigid,
                                                              symmetry="hermitian"), reps)
    ml = pyamg.smoothed_aggregation_solver(Ar, B=rigid, symmetry="hermitian")
    res = []
    x = ml.solve(b, tol=rtol, accel="cg", maxiter=1000, residuals=res)
    solve = _median(lambda: ml.solve(b, tol=rtol, accel="cg", maxiter=1000), reps)
    ip, ix = A.indptr.astype(np.int64), A.indices.astype(np.int64)
    f = _CholmodFactor(ip, ix)
    f.factorize(A)
    B2, X2 = np.column_stack([b, b]), np.empty((n, 2))
    return {"pyamg": pyamg.__version__, "setup_ms": setup, "cg_iterations": len(res) - 1,
            "solve_ms": solve,
            "relative_residual": float(np.linalg.norm(b - Ar @ x) / np.linalg.norm(b)),
            "cholmod_numeric_ms": _median(lambda: f.factorize(A), reps),
            "cholmod_solve2_ms": _median(lambda: f.solve(B2, X2), reps)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1600, 6400])
    ap.add_argument("--phis", type=float, nargs="+", default=[0.76])
    ap.add_argument("--warm", type=float, default=0.02)
    ap.add_argument("--reps", type=int, default=7)
    ap.add_argument("--out", type=Path, default=ROOT / "docs" / "bench" /
                    "solver_alternatives.json")
    a = ap.parse_args(argv)
    out = {"_meta": {"date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
                     "command": "python scripts/bench/bench_solver_alternatives.py "
                                + " ".join(sys.argv[1:] if argv is None else argv),
                     "machine": f"{platform.machine()}, {os.cpu_count()} cores",
                     "load_average": os.getloadavg()[0],
                     "OPENBLAS_NUM_THREADS": os.environ.get("OPENBLAS_NUM_THREADS")}}
    for phi in a.phis:
        for n in a.sizes:
            A, rtol = warmed_matrix(n, phi, a.warm)
            row = {"order": int(A.shape[0]), "matrix_entries": int(A.nnz), "solver_rtol": rtol,
                   "gil": {name: gil_speedup(make, a.reps)
                           for name, make in factorisers(A).items()},
                   "amg": amg(A, rtol, a.reps)}
            out[f"phi={phi:g},N={n}"] = row
            print(f"phi={phi:g} N={n}: " + json.dumps(row), flush=True)
            atomic_write_text(a.out, json.dumps(out, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
