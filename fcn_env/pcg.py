"""Two conjugate-gradient solves in lockstep: the kernels of
:class:`fcn_env.solver.ResistanceSolver`.

The simulator solves ``R [U_H, U_C] = [F_E, F_C + F_ext]``: two right-hand sides with one matrix.
Every kernel here works on ``(n, 2)`` arrays so that each sweep through the matrix (CSC:
``indptr``, ``indices``, ``data``) or through a factor serves both columns; each column keeps
its own CG step lengths and stops on its own relative residual ``|r| <= rtol |b|``.

* :func:`ldl_solve2` — ``A^-1 B`` with an LDL^T factor (qdldl's arrays, numba);
* :func:`pcg2_ldl` — preconditioned CG with that factor as the preconditioner, all in numba;
* :func:`pcg2` — the same algorithm for a preconditioner outside numba (a Python callable:
  the CHOLMOD backend's triangular solves).
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["ldl_solve2", "pcg2_ldl", "pcg2"]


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
def ldl_solve2(Lp, Li, Lx, D, perm, B, out, work):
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
def _cg_start(B, Q, R, bn, rtol, active):
    """R = B - Q (Q = A X0); column norms of B into bn; active columns (as in
    :func:`pcg2_ldl`).

    Returns whether a column is still active.  A column of B that is zero is not active."""
    n = B.shape[0]
    for c in range(2):
        s = 0.0
        t = 0.0
        for k in range(n):
            R[k, c] = B[k, c] - Q[k, c]
            s += B[k, c] * B[k, c]
            t += R[k, c] * R[k, c]
        bn[c] = np.sqrt(s)
        active[c] = np.sqrt(t) > rtol * bn[c] and bn[c] != 0.0
    return active[0] or active[1]


@njit(cache=True, inline="always")
def _col_dot(A, B, c):
    """<A[:, c], B[:, c]>, summed in row order (the CG kernels' one dot product)."""
    s = 0.0
    for k in range(A.shape[0]):
        s += A[k, c] * B[k, c]
    return s


@njit(cache=True)
def _cg_direction(R, Z, P, rz, active, first):
    """P = Z + beta P for each active column (P = Z on the first sweep); rz = <R, Z>."""
    n = R.shape[0]
    for c in range(2):
        if not active[c]:
            continue
        s = _col_dot(R, Z, c)
        beta = 0.0 if first else s / rz[c]
        rz[c] = s
        for k in range(n):
            P[k, c] = Z[k, c] + beta * P[k, c]


@njit(cache=True)
def _cg_update(P, Q, X, R, rz, bn, rtol, active):
    """X += alpha P, R -= alpha Q for each active column; returns whether one is still active."""
    n = R.shape[0]
    for c in range(2):
        if not active[c]:
            continue
        alpha = rz[c] / _col_dot(P, Q, c)
        t = 0.0
        for k in range(n):
            X[k, c] += alpha * P[k, c]
            R[k, c] -= alpha * Q[k, c]
            t += R[k, c] * R[k, c]
        if np.sqrt(t) <= rtol * bn[c]:
            active[c] = False
    return active[0] or active[1]


@njit(cache=True)
def pcg2_ldl(indptr, indices, data, Lp, Li, Lx, D, perm, B, X, rtol, max_iter):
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
    any_active = _cg_start(B, Q, R, bn, rtol, active)
    for c in range(2):
        if bn[c] == 0.0:
            X[:, c] = 0.0
    if not any_active:
        return 0
    ldl_solve2(Lp, Li, Lx, D, perm, R, Z, work)
    _cg_direction(R, Z, P, rz, active, True)
    it = 0
    while it < max_iter:
        it += 1
        _matvec2(indptr, indices, data, P, Q)
        if not _cg_update(P, Q, X, R, rz, bn, rtol, active):
            return it
        ldl_solve2(Lp, Li, Lx, D, perm, R, Z, work)
        _cg_direction(R, Z, P, rz, active, False)
    return -1


def pcg2(indptr, indices, data, precondition, B, X, rtol, max_iter, R, Z):
    """Two preconditioned CG solves in lockstep, the preconditioner a Python callable.

    The algorithm of :func:`pcg2_ldl` (same stopping rule, per-column step lengths), for
    preconditioners outside numba: ``precondition()`` sets ``Z = M^-1 R`` for the arrays ``R``
    and ``Z`` (n, 2) given here (any memory layout; they may be views of the preconditioner's
    own buffers).  ``X`` (n, 2) holds the initial guess and is overwritten.  Returns the
    iteration count, or -1 if a column did not converge within ``max_iter``."""
    n = B.shape[0]
    P = np.zeros((n, 2))
    Q = np.empty((n, 2))
    bn = np.zeros(2)
    rz = np.zeros(2)
    active = np.zeros(2, dtype=np.bool_)
    _matvec2(indptr, indices, data, X, Q)
    any_active = _cg_start(B, Q, R, bn, rtol, active)
    X[:, bn == 0.0] = 0.0
    if not any_active:
        return 0
    precondition()
    _cg_direction(R, Z, P, rz, active, True)
    it = 0
    while it < max_iter:
        it += 1
        _matvec2(indptr, indices, data, P, Q)
        if not _cg_update(P, Q, X, R, rz, bn, rtol, active):
            return it
        precondition()
        _cg_direction(R, Z, P, rz, active, False)
    return -1
