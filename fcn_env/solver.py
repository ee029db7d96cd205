"""SPD solves of the resistance matrix with factor reuse.

The resistance matrix changes a little every step (gaps change by ~disp_max), but its sparse
pattern only changes when the neighbour list is rebuilt.  A fresh sparse LDL^T factorisation
(qdldl, AMD ordering, symbolic analysis reused by ``update``) costs ~1.5 ms for N = 400, about as
much as the rest of a step.  So in ``auto`` mode the last factor is kept as the preconditioner of
a conjugate-gradient solve (numba, both right-hand sides at once); when CG needs more than
``refactor_iters`` iterations, the current matrix is factorised again and solved directly.
``direct`` mode factorises every step (the reference for tests and benchmarks).

The result does not depend on the solve path beyond the CG tolerance: the stress-control identity
is enforced from the velocities actually used, so it holds to round-off either way.
"""

from __future__ import annotations

import numpy as np
import qdldl
import scipy.sparse as sp
from numba import njit


@njit(cache=True)
def _matvec(indptr, indices, data, x, y):
    # A is symmetric and stored in full, so the CSC product is the ordinary product
    y[:] = 0.0
    for c in range(x.shape[0]):
        xc = x[c]
        if xc == 0.0:
            continue
        for k in range(indptr[c], indptr[c + 1]):
            y[indices[k]] += data[k] * xc


@njit(cache=True)
def _ldl_solve(Lp, Li, Lx, D, perm, b, out, work):
    """out = A^{-1} b with P A P^T = L D L^T (L unit lower, CSC, strict part stored)."""
    n = b.shape[0]
    for k in range(n):
        work[k] = b[perm[k]]
    for j in range(n):
        wj = work[j]
        if wj != 0.0:
            for k in range(Lp[j], Lp[j + 1]):
                work[Li[k]] -= Lx[k] * wj
    for j in range(n):
        work[j] /= D[j]
    for j in range(n - 1, -1, -1):
        s = work[j]
        for k in range(Lp[j], Lp[j + 1]):
            s -= Lx[k] * work[Li[k]]
        work[j] = s
    for k in range(n):
        out[perm[k]] = work[k]


@njit(cache=True)
def _pcg(indptr, indices, data, Lp, Li, Lx, D, perm, B, X, rtol, max_iter):
    """Preconditioned CG on each row of B (nrhs, n), starting from X; X is overwritten.

    Returns the largest iteration count, or -1 if some column did not converge.
    """
    nrhs, n = B.shape
    r = np.empty(n)
    z = np.empty(n)
    p = np.empty(n)
    q = np.empty(n)
    work = np.empty(n)
    worst = 0
    for c in range(nrhs):
        b = B[c]
        x = X[c].copy()
        bnorm = np.sqrt(np.dot(b, b))
        if bnorm == 0.0:
            X[c] = 0.0
            continue
        _matvec(indptr, indices, data, x, q)
        for k in range(n):
            r[k] = b[k] - q[k]
        rn = np.sqrt(np.dot(r, r))
        it = 0
        if rn > rtol * bnorm:
            _ldl_solve(Lp, Li, Lx, D, perm, r, z, work)
            p[:] = z
            rz = np.dot(r, z)
            while it < max_iter:
                it += 1
                _matvec(indptr, indices, data, p, q)
                alpha = rz / np.dot(p, q)
                for k in range(n):
                    x[k] += alpha * p[k]
                    r[k] -= alpha * q[k]
                rn = np.sqrt(np.dot(r, r))
                if rn <= rtol * bnorm:
                    break
                _ldl_solve(Lp, Li, Lx, D, perm, r, z, work)
                rz_new = np.dot(r, z)
                beta = rz_new / rz
                rz = rz_new
                for k in range(n):
                    p[k] = z[k] + beta * p[k]
            if rn > rtol * bnorm:
                return -1
        X[c] = x
        if it > worst:
            worst = it
    return worst


class ResistanceSolver:
    """Solves R X = B for the simulator's resistance matrix, reusing factorisations.

    Call :meth:`set_pattern` when the sparsity pattern changes, then :meth:`solve` with the
    current values every step.  Counters (``n_factor``, ``n_solve``, ``cg_iters``) feed the
    benchmarks.
    """

    def __init__(self, mode: str = "auto", refactor_iters: int = 8, rtol: float = 1e-8):
        if mode not in ("auto", "direct"):
            raise ValueError(f"solver mode={mode!r}; allowed: 'auto', 'direct'")
        self.mode = mode
        self.refactor_iters = int(refactor_iters)
        self.rtol = float(rtol)
        self.indptr = None
        self.indices = None
        self._qd = None
        self._factor = None
        self.factor_data = None  # matrix values of the current factor (saved in checkpoints)
        self.n_factor = 0
        self.n_solve = 0
        self.cg_iters = 0

    def set_pattern(self, indptr, indices):
        self.indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        self.indices = np.ascontiguousarray(indices, dtype=np.int64)
        self._qd = None
        self._factor = None
        self.factor_data = None

    def _csc(self, data):
        n = len(self.indptr) - 1
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(n, n))

    def factorize(self, data):
        A = self._csc(data)
        if self._qd is None:
            self._qd = qdldl.Solver(A)
        else:
            self._qd.update(A)
        L, D, perm = self._qd.factors()
        L = L.tocsc()
        self._factor = (np.ascontiguousarray(L.indptr, dtype=np.int64),
                        np.ascontiguousarray(L.indices, dtype=np.int64),
                        np.ascontiguousarray(L.data, dtype=np.float64),
                        np.ascontiguousarray(D, dtype=np.float64),
                        np.ascontiguousarray(perm, dtype=np.int64))
        self.factor_data = np.array(data, copy=True)
        self.n_factor += 1

    def _direct(self, B, X):
        Lp, Li, Lx, D, perm = self._factor
        work = np.empty(B.shape[1])
        for c in range(B.shape[0]):
            _ldl_solve(Lp, Li, Lx, D, perm, B[c], X[c], work)

    def solve(self, data, B, X0=None):
        """Solve R x = b for each row b of B (k, n); R given by ``data`` on the current pattern."""
        B = np.ascontiguousarray(B, dtype=np.float64)
        X = np.zeros_like(B) if X0 is None else np.array(X0, dtype=np.float64, order="C")
        self.n_solve += 1
        if self.mode == "direct" or self._factor is None:
            self.factorize(data)
            self._direct(B, X)
            return X
        Lp, Li, Lx, D, perm = self._factor
        it = _pcg(self.indptr, self.indices, data, Lp, Li, Lx, D, perm, B, X, self.rtol,
                  self.refactor_iters)
        if it < 0:
            self.factorize(data)
            self._direct(B, X)
            return X
        self.cg_iters += it
        return X
