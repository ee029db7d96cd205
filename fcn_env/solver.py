"""SPD solves of the resistance matrix with factor reuse.

The resistance matrix changes a little every step (gaps change by ~disp_max), but its sparse
pattern only changes when the neighbour list is rebuilt.  A fresh sparse LDL^T factorisation
(qdldl, AMD ordering, symbolic analysis reused by ``update``) costs ~1.5 ms for N = 400, about as
much as the rest of a step.  So in ``auto`` mode the last factor is kept as the preconditioner of
a conjugate-gradient solve (:mod:`fcn_env.pcg`: numba, both right-hand sides in lockstep,
so each sweep through the matrix and the factor serves both); when CG needs more than
``refactor_iters`` iterations, the next matrix is factorised afresh and solved directly.
``direct`` mode factorises every step (the reference for tests and benchmarks).

The result does not depend on the solve path beyond the CG tolerance: the stress-control identity
is enforced from the velocities actually used, so it holds to round-off either way.

Two factorisation backends (``backend``): ``"qdldl"`` (simplicial LDL^T, the solves in numba) and
``"cholmod"`` (CHOLMOD's supernodal LL^T through ``cvxopt.cholmod``, BLAS-3 on dense supernodes,
symbolic analysis once per pattern, its own triangular solves).  The supernodal numeric
factorisation is ~4x cheaper than qdldl's from N ~ 1600 on
(docs/benchmarks/simulator_scaling.md); at N = 400 the two cost about the same and qdldl's
all-numba CG is cheaper per iteration.
``"auto"`` picks by the matrix order alone (:data:`CHOLMOD_MIN_ORDER`), so a run's solve path is
a function of its config and N, never of timings.
"""

from __future__ import annotations

import time

import numpy as np
import qdldl
import scipy.sparse as sp
from cvxopt import cholmod, matrix, spmatrix

from fcn_env.pcg import ldl_solve2, pcg2, pcg2_ldl

#: factorisation backends of :class:`ResistanceSolver`
BACKENDS = ("auto", "qdldl", "cholmod")

#: ``backend="auto"`` uses CHOLMOD for matrices of at least this order (3 N unknowns), qdldl
#: below: measured crossover of a step's cost (docs/benchmarks/simulator_scaling.md) lies
#: between N = 400 (qdldl's all-numba CG is cheaper; factorisations cost about the same) and
#: N = 1600 (CHOLMOD's supernodal factorisation ~4x cheaper)
CHOLMOD_MIN_ORDER = 3 * 1000

#: CG iterations allowed with the CHOLMOD backend (:attr:`ResistanceSolver.max_cg_iters`): a cost
#: ratio measured once and fixed here, so the solver's decisions depend on iteration counts
#: only, never on timings
CHOLMOD_BREAK_EVEN_ITERS = 8


class _QdldlFactor:
    """qdldl's LDL^T (AMD ordering; symbolic analysis kept by ``update``), numba solves."""

    name = "qdldl"
    #: a factorisation costs more CG iterations (~12 at N = 400, ~16 at N = 1600) than the cap
    #: 3 * refactor_iters at the default refactor_iters = 5: no further cap
    break_even_iters = None

    def __init__(self, indptr, indices):
        self._qd = None
        self.arrays = None  # (Lp, Li, Lx, D, perm) of the current factor

    def factorize(self, A):
        """Numeric factorisation of the csc matrix ``A`` (the pattern's full symmetric matrix)."""
        if self._qd is None:
            self._qd = qdldl.Solver(A)
        else:
            self._qd.update(A)
        L, D, perm = self._qd.factors()
        L = L.tocsc()
        self.arrays = (np.ascontiguousarray(L.indptr, dtype=np.int64),
                       np.ascontiguousarray(L.indices, dtype=np.int64),
                       np.ascontiguousarray(L.data, dtype=np.float64),
                       np.ascontiguousarray(D, dtype=np.float64),
                       np.ascontiguousarray(perm, dtype=np.int64))

    @property
    def nnz(self) -> int:
        """Nonzeros of the factor L below its diagonal (0 before a factorisation)."""
        return 0 if self.arrays is None else int(self.arrays[1].shape[0])

    def solve(self, B, X):
        """X = A^-1 B for B, X of shape (n, 2), C order."""
        ldl_solve2(*self.arrays, B, X, np.empty_like(B))

    def pcg(self, indptr, indices, data, B, X, rtol, max_iter):
        return pcg2_ldl(indptr, indices, data, *self.arrays, B, X, rtol, max_iter)


class _CholmodFactor:
    """CHOLMOD's supernodal LL^T through ``cvxopt.cholmod``: symbolic analysis (AMD, or the
    fill-reducing permutation ``perm`` given) once per pattern, numeric factorisation per matrix.

    CHOLMOD reads the upper triangle of the pattern's full symmetric matrix; ``cvxopt`` keeps
    the triangle's values in its own (column-sorted) order, ``self._order`` maps them."""

    name = "cholmod"
    #: CG iterations that cost about a factorisation and its solve (measured ratio ~6 at
    #: N = 400 and 1600, one thread; 8 leaves CG its chance): the CG cap
    break_even_iters = CHOLMOD_BREAK_EVEN_ITERS

    def __init__(self, indptr, indices, perm=None):
        n = len(indptr) - 1
        cols = np.repeat(np.arange(n, dtype=np.int64), np.diff(indptr))
        self._upper = np.flatnonzero(indices <= cols)
        k = self._upper.shape[0]
        # entry t of cvxopt's storage holds upper entry order[t] (ranks are exact in float64)
        self._M = spmatrix(matrix(np.arange(k, dtype=np.float64)),
                           matrix(np.ascontiguousarray(indices[self._upper], dtype=np.int64)),
                           matrix(cols[self._upper]), (n, n))
        self._order = self._upper[np.asarray(self._M.V).ravel().astype(np.int64)]
        self._perm = None if perm is None else matrix(np.asarray(perm, dtype=np.int64))
        self._F = None
        self.factored = False
        self._Rm = matrix(0.0, (n, 2))  # the CG path's residual and preconditioned residual,
        self._Zm = matrix(0.0, (n, 2))  # held by cvxopt; R, Z are numpy views (column order)
        self.R = np.asarray(self._Rm)
        self.Z = np.asarray(self._Zm)

    def _options(self):
        """Set CHOLMOD's (global) options for this factor's analysis."""
        cholmod.options["supernodal"] = 2  # LL^T on supernodes (BLAS-3)
        cholmod.options["postorder"] = True
        # a given permutation is used as it is (nmethods = 1); otherwise CHOLMOD's default
        # (AMD here: the wheel's CHOLMOD has no METIS)
        cholmod.options["nmethods"] = 0 if self._perm is None else 1

    def _symbolic(self):
        if self._perm is None:
            return cholmod.symbolic(self._M, uplo="U")
        return cholmod.symbolic(self._M, p=self._perm, uplo="U")

    def factorize(self, A):
        """Numeric factorisation of the csc matrix ``A`` on this pattern (its values used).

        Raises numpy.linalg.LinAlgError when the matrix is not positive definite."""
        self._options()
        self._M.V = matrix(np.ascontiguousarray(A.data[self._order]))
        if self._F is None:
            self._F = self._symbolic()
        try:
            cholmod.numeric(self._M, self._F)
        except ArithmeticError as e:
            self.factored = False
            raise np.linalg.LinAlgError(
                f"resistance matrix not positive definite (CHOLMOD stopped at column {e})"
            ) from e
        self.factored = True

    @property
    def nnz(self) -> int:
        """Stored entries of L (supernodal storage: diagonal and the supernodes' padding
        included), 0 before a factorisation.  For benchmarks: it costs a factorisation, made
        on a copy of the analysis (``cholmod.getfactor`` turns the factor it reads simplicial,
        which would make later numeric factorisations ~3x slower)."""
        if not self.factored:
            return 0
        self._options()
        F = self._symbolic()
        cholmod.numeric(self._M, F)
        return int(len(cholmod.getfactor(F).V))

    def solve(self, B, X):
        """X = A^-1 B for B, X of shape (n, 2)."""
        Xm = matrix(B)
        cholmod.solve(self._F, Xm)
        X[:, :] = np.asarray(Xm)

    def _precondition(self):
        self.Z[:, :] = self.R
        cholmod.solve(self._F, self._Zm)

    def pcg(self, indptr, indices, data, B, X, rtol, max_iter):
        return pcg2(indptr, indices, data, self._precondition, B, X, rtol, max_iter,
                    self.R, self.Z)


def resolve_backend(backend: str, order: int) -> str:
    """The backend a solver with ``backend`` uses for a matrix of ``order`` unknowns (3 N):
    ``"auto"`` is CHOLMOD from :data:`CHOLMOD_MIN_ORDER` on, qdldl below."""
    if backend not in BACKENDS:
        raise ValueError(f"solver backend={backend!r}; allowed: {', '.join(map(repr, BACKENDS))}")
    if backend == "auto":
        return "cholmod" if order >= CHOLMOD_MIN_ORDER else "qdldl"
    return backend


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

    ``backend`` (:data:`BACKENDS`) chooses the factorisation (module docstring); ``perm`` is an
    optional fill-reducing permutation for the CHOLMOD backend (a callable of the pattern
    ``(indptr, indices)`` returning it; None: CHOLMOD's AMD).
    """

    #: longest run of direct solves after consecutive CG failures
    MAX_BACKOFF = 32

    def __init__(self, mode: str = "auto", refactor_iters: int = 8, rtol: float = 1e-8,
                 backend: str = "qdldl", perm=None):
        if mode not in ("auto", "direct"):
            raise ValueError(f"solver mode={mode!r}; allowed: 'auto', 'direct'")
        resolve_backend(backend, 0)  # validates
        self.mode = mode
        self.refactor_iters = int(refactor_iters)
        self.rtol = float(rtol)
        self.backend = backend
        self._perm_fn = perm
        self.indptr = None
        self.indices = None
        self._fac = None
        self.factor_data = None  # matrix values of the current factor (saved in checkpoints)
        self._refactor_next = False
        self._backoff = 0  # length of the last run of direct solves after a CG failure
        self._direct_left = 0  # direct solves left in the current run
        self.n_factor = 0
        self.n_solve = 0
        self.cg_iters = 0
        self.cg_failures = 0
        self.n_pattern = 0  # set_pattern calls (new symbolic analyses)
        self.factor_time = 0.0  # CPU seconds spent in factorisations (symbolic + numeric)

    @classmethod
    def from_config(cls, config) -> ResistanceSolver:
        """The solver a :class:`fcn_env.config.SimConfig` asks for (``solver``,
        ``refactor_iters``, ``solver_rtol``, ``solver_backend``)."""
        return cls(config.solver, config.refactor_iters, config.solver_rtol,
                   config.solver_backend)

    @property
    def factorization(self):
        """The current factorisation object of this solver's pattern (None before
        :meth:`set_pattern`): a qdldl or CHOLMOD factor with ``name``, ``nnz``,
        ``factorize(A)``, ``solve(B, X)`` and ``pcg(...)``.  Read-only; for benchmarks that time
        a factorisation or a solve on their own (it is replaced at every :meth:`set_pattern`)."""
        return self._fac

    @property
    def backend_used(self) -> str | None:
        """The backend of the current pattern ("qdldl" or "cholmod"; None before a pattern)."""
        return None if self._fac is None else self._fac.name

    @property
    def factor_nnz(self) -> int:
        """Stored nonzeros of the current factor (0 if none)."""
        return 0 if self._fac is None else self._fac.nnz

    @property
    def max_cg_iters(self) -> int:
        """CG iterations allowed before a solve falls back to the factorisation:
        ``3 * refactor_iters``, at most the backend's ``break_even_iters`` (the iterations that
        cost about a factorisation and its solve: CG that has not converged by then is not
        expected to pay; qdldl's factorisation costs more than 3 * refactor_iters)."""
        cap = 3 * self.refactor_iters
        be = None if self._fac is None else self._fac.break_even_iters
        return cap if be is None else min(cap, be)

    def set_pattern(self, indptr, indices):
        self.indptr = np.ascontiguousarray(indptr, dtype=np.int64)
        self.indices = np.ascontiguousarray(indices, dtype=np.int64)
        name = resolve_backend(self.backend, len(self.indptr) - 1)
        if name == "cholmod":
            perm = None if self._perm_fn is None else self._perm_fn(self.indptr, self.indices)
            self._fac = _CholmodFactor(self.indptr, self.indices, perm)
        else:
            self._fac = _QdldlFactor(self.indptr, self.indices)
        self.factor_data = None
        self._refactor_next = False
        self.n_pattern += 1

    def state_dict(self) -> dict:
        """``factor_data`` (matrix values of the current factor, empty if none),
        ``refactor_next`` and the failure back-off (``backoff``, ``direct_left``); with the
        pattern this restores the solver bit for bit (the same backend refactors the same
        values into the same factor)."""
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

    def matrix(self, data):
        """The resistance matrix with values ``data`` on this solver's pattern (scipy CSC)."""
        n = len(self.indptr) - 1
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(n, n))

    def factorize(self, data):
        t0 = time.thread_time()
        self._fac.factorize(self.matrix(data))
        self.factor_data = np.array(data, copy=True)
        self.n_factor += 1
        self.factor_time += time.thread_time() - t0

    def _factor_and_solve(self, data, Bt, Xt):
        self.factorize(data)
        self._fac.solve(Bt, Xt)
        return np.ascontiguousarray(Xt.T)

    def solve(self, data, B, X0=None):
        """Solve R x = b for both rows b of B (2, n); R given by ``data`` on the current pattern.

        ``X0`` (2, n) is the initial guess of the iterative path (the previous step's solution).
        """
        Bt = np.ascontiguousarray(np.asarray(B, dtype=np.float64).T)
        Xt = np.zeros_like(Bt) if X0 is None else np.ascontiguousarray(np.asarray(X0).T)
        self.n_solve += 1
        if (self.mode == "direct" or self.factor_data is None or self._refactor_next
                or self._direct_left > 0):
            self._refactor_next = False
            self._direct_left = max(self._direct_left - 1, 0)
            return self._factor_and_solve(data, Bt, Xt)
        it = self._fac.pcg(self.indptr, self.indices, data, Bt, Xt, self.rtol,
                           self.max_cg_iters)
        if it < 0:
            self.cg_failures += 1
            self._back_off()
            return self._factor_and_solve(data, Bt, Xt)
        self.cg_iters += it
        self._backoff = 0
        # the stale factor has stopped paying: factor the next matrix afresh
        if it > self.refactor_iters:
            self._refactor_next = True
        return np.ascontiguousarray(Xt.T)

    def _back_off(self):
        """Direct solves for the next 1, 2, 4, ... (at most MAX_BACKOFF) solves."""
        self._backoff = min(max(2 * self._backoff, 1), self.MAX_BACKOFF)
        self._direct_left = self._backoff
