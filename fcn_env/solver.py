"""SPD solves of the resistance matrix with factor reuse.

The resistance matrix changes a little every step (gaps change by ~disp_max), but its sparse
pattern only changes when the neighbour list is rebuilt.  A fresh sparse LDL^T factorisation
(qdldl, AMD ordering, symbolic analysis reused by ``update``) costs ~1.5 ms for N = 400, about as
much as the rest of a step.  So in ``auto`` mode the last factor is kept as the preconditioner of
a conjugate-gradient solve (numba, both right-hand sides in lockstep, so each sweep through
the matrix and the factor serves both); when CG needs more than ``refactor_iters``
iterations, the next matrix is factorised afresh and solved directly.
``direct`` mode factorises every step (the reference for tests and benchmarks).

The result does not depend on the solve path beyond the CG tolerance: the stress-control identity
is enforced from the velocities actually used, so it holds to round-off either way.
"""

from __future__ import annotations

import time

import numpy as np
import qdldl
import scipy.sparse as sp
from numba import njit


@njit(cache=True)
def _matvec2(indptr, indices, data, X, Y):
    """Y = A X for X of shape (n, 2): one sweep through A serves both columns."""
    Y[:, :] = 0.0
    for c in range(X.shape[0]):
        x0 = X[c, 0]
        x1 = X[c, 1]
        for k in range(indptr[c], indptr[c + 1]):
            r = indices[k]
            a = data[k]
            Y[r, 0] += a * x0
            Y[r, 1] += a * x1


@njit(cache=True)
def _ldl_solve2(Lp, Li, Lx, D, perm, B, out, work):
    """out = A^{-1} B for B of shape (n, 2), both columns in one sweep through L."""
    n = B.shape[0]
    for k in range(n):
        work[k, 0] = B[perm[k], 0]
        work[k, 1] = B[perm[k], 1]
    for j in range(n):
        w0 = work[j, 0]
        w1 = work[j, 1]
        for k in range(Lp[j], Lp[j + 1]):
            i = Li[k]
            l = Lx[k]
            work[i, 0] -= l * w0
            work[i, 1] -= l * w1
    for j in range(n):
        work[j, 0] /= D[j]
        work[j, 1] /= D[j]
    for j in range(n - 1, -1, -1):
        s0 = work[j, 0]
        s1 = work[j, 1]
        for k in range(Lp[j], Lp[j + 1]):
            i = Li[k]
            l = Lx[k]
            s0 -= l * work[i, 0]
            s1 -= l * work[i, 1]
        work[j, 0] = s0
        work[j, 1] = s1
    for k in range(n):
        out[perm[k], 0] = work[k, 0]
        out[perm[k], 1] = work[k, 1]


@njit(cache=True)
def _pcg2(indptr, indices, data, Lp, Li, Lx, D, perm, B, X, rtol, max_iter):
    """Two preconditioned CG solves in lockstep (B, X of shape (n, 2)); X is overwritten.

    Each column keeps its own step lengths; a converged column stops changing.  Returns the
    iteration count, or -1 if a column did not converge within max_iter.
    """
    n = B.shape[0]
    R = np.empty((n, 2))
    Z = np.empty((n, 2))
    P = np.zeros((n, 2))
    Q = np.empty((n, 2))
    work = np.empty((n, 2))
    bn = np.zeros(2)
    rz = np.zeros(2)
    active = np.zeros(2, dtype=np.bool_)
    _matvec2(indptr, indices, data, X, Q)
    for c in range(2):
        s = 0.0
        t = 0.0
        for k in range(n):
            R[k, c] = B[k, c] - Q[k, c]
            s += B[k, c] * B[k, c]
            t += R[k, c] * R[k, c]
        bn[c] = np.sqrt(s)
        active[c] = np.sqrt(t) > rtol * bn[c]
        if bn[c] == 0.0:
            X[:, c] = 0.0
            active[c] = False
    if not (active[0] or active[1]):
        return 0
    _ldl_solve2(Lp, Li, Lx, D, perm, R, Z, work)
    for c in range(2):
        if active[c]:
            s = 0.0
            for k in range(n):
                P[k, c] = Z[k, c]
                s += R[k, c] * Z[k, c]
            rz[c] = s
    it = 0
    while it < max_iter:
        it += 1
        _matvec2(indptr, indices, data, P, Q)
        for c in range(2):
            if not active[c]:
                continue
            pq = 0.0
            for k in range(n):
                pq += P[k, c] * Q[k, c]
            alpha = rz[c] / pq
            t = 0.0
            for k in range(n):
                X[k, c] += alpha * P[k, c]
                R[k, c] -= alpha * Q[k, c]
                t += R[k, c] * R[k, c]
            if np.sqrt(t) <= rtol * bn[c]:
                active[c] = False
        if not (active[0] or active[1]):
            return it
        _ldl_solve2(Lp, Li, Lx, D, perm, R, Z, work)
        for c in range(2):
            if not active[c]:
                continue
            s = 0.0
            for k in range(n):
                s += R[k, c] * Z[k, c]
            beta = s / rz[c]
            rz[c] = s
            for k in range(n):
                P[k, c] = Z[k, c] + beta * P[k, c]
    return -1


class ResistanceSolver:
    """Solves R X = B for the simulator's resistance matrix, reusing factorisations.

    Call :meth:`set_pattern` when the sparsity pattern changes, then :meth:`solve` with the
    current values every step.  Counters (``n_factor``, ``n_solve``, ``cg_iters``,
    ``cg_failures``) feed the benchmarks.

    Policy of ``mode="auto"``: preconditioned CG with the last factor; a solve that needs more
    than ``refactor_iters`` iterations has the next matrix factored afresh; a CG that does not
    converge within ``3 * refactor_iters`` iterations is replaced by a direct solve, and the
    next solves go straight to the factorisation, for 1, 2, 4, ... (at most
    :attr:`MAX_BACKOFF`) solves after consecutive failures, back to CG after a success.
    Where the stale factor never suffices (stiff springs, whose implicit term changes with
    every step), CG's failed iterations are thus not paid at every step.
    """

    #: longest run of direct solves after consecutive CG failures
    MAX_BACKOFF = 32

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
        self._refactor_next = False
        self._backoff = 0  # length of the last run of direct solves after a CG failure
        self._direct_left = 0  # direct solves left in the current run
        self.n_factor = 0
        self.n_solve = 0
        self.cg_iters = 0
        self.cg_failures = 0
        self.factor_time = 0.0  # CPU seconds spent in factorisations (symbolic + numeric)

    def set_pattern(self, indptr, indices):
        self.indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        self.indices = np.ascontiguousarray(indices, dtype=np.int64)
        self._qd = None
        self._factor = None
        self.factor_data = None
        self._refactor_next = False

    def state_dict(self) -> dict:
        """``factor_data`` (matrix values of the current factor, empty if none),
        ``refactor_next`` and the failure back-off (``backoff``, ``direct_left``); with the
        pattern this restores the solver bit for bit."""
        fd = np.zeros(0) if self.factor_data is None else self.factor_data.copy()
        return {"factor_data": fd, "refactor_next": bool(self._refactor_next),
                "backoff": int(self._backoff), "direct_left": int(self._direct_left)}

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` on the current pattern (call :meth:`set_pattern` first).

        Raises ValueError when the factor's values do not fit the pattern."""
        fd = np.asarray(state["factor_data"], dtype=np.float64)
        if fd.size:
            if fd.shape != self.indices.shape or not np.all(np.isfinite(fd)):
                raise ValueError(f"factor_data has shape {fd.shape} (pattern holds "
                                 f"{self.indices.shape[0]} entries) or non-finite values")
            self.factorize(fd)
        self._refactor_next = bool(state["refactor_next"])
        # checkpoints written before the back-off existed lack it: none pending
        self._backoff = int(state.get("backoff", 0))
        self._direct_left = int(state.get("direct_left", 0))

    def _csc(self, data):
        n = len(self.indptr) - 1
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(n, n))

    def factorize(self, data):
        t0 = time.thread_time()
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
        self.factor_time += time.thread_time() - t0

    def _direct(self, B, X):
        Lp, Li, Lx, D, perm = self._factor
        _ldl_solve2(Lp, Li, Lx, D, perm, B, X, np.empty_like(B))

    def solve(self, data, B, X0=None):
        """Solve R x = b for both rows b of B (2, n); R given by ``data`` on the current pattern.

        ``X0`` (2, n) is the initial guess of the iterative path (the previous step's solution).
        """
        Bt = np.ascontiguousarray(np.asarray(B, dtype=np.float64).T)
        Xt = np.zeros_like(Bt) if X0 is None else np.ascontiguousarray(np.asarray(X0).T)
        self.n_solve += 1
        if (self.mode == "direct" or self._factor is None or self._refactor_next
                or self._direct_left > 0):
            self._refactor_next = False
            self._direct_left = max(self._direct_left - 1, 0)
            self.factorize(data)
            self._direct(Bt, Xt)
            return np.ascontiguousarray(Xt.T)
        Lp, Li, Lx, D, perm = self._factor
        it = _pcg2(self.indptr, self.indices, data, Lp, Li, Lx, D, perm, Bt, Xt, self.rtol,
                   3 * self.refactor_iters)
        if it < 0:
            self.cg_failures += 1
            self._backoff = min(max(2 * self._backoff, 1), self.MAX_BACKOFF)
            self._direct_left = self._backoff
            self.factorize(data)
            self._direct(Bt, Xt)
            return np.ascontiguousarray(Xt.T)
        self._backoff = 0
        self.cg_iters += it
        # the stale factor has stopped paying: factor the next matrix afresh
        if it > self.refactor_iters:
            self._refactor_next = True
        return np.ascontiguousarray(Xt.T)
