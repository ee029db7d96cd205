"""The factorisation backends of fcn_env.solver (issue 20): CHOLMOD's supernodal Cholesky
(through cvxopt) beside qdldl, each solve path checked against the direct reference.

* residuals of the direct and the reused-factor (CG) paths of every backend on the simulator's
  own resistance matrix, and their agreement with a scipy solve;
* a short trajectory at N = 1600 with each backend and mode against qdldl ``direct``;
* a CHOLMOD run continued from its checkpoint is bit-identical to the uninterrupted one;
* the new config field: validation, ``auto``'s choice by N, and the cache key at its default.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from fcn_env import ConfigError, SimConfig, Simulator
from fcn_env.geometry import min_image_array
from fcn_env.solver import BACKENDS, CHOLMOD_MIN_ORDER, ResistanceSolver, resolve_backend


def _sheared(n, seed=3, strain=0.004, **kw):
    sim = Simulator(SimConfig(n_particles=n, phi=0.76, stress=10.0, seed=seed, **kw))
    sim.advance(strain=strain)
    return sim


@pytest.fixture(scope="module")
def sim400():
    return _sheared(400)


def _diagonal_perturbed(solver, data, rng, scale=1e-2):
    """The values with each diagonal entry scaled by 1 + U(0, scale): symmetric, SPD."""
    n = len(solver.indptr) - 1
    cols = np.repeat(np.arange(n), np.diff(solver.indptr))
    diag = solver.indices == cols
    out = data.copy()
    out[diag] *= 1.0 + scale * rng.random(int(diag.sum()))
    return out


@pytest.mark.parametrize("backend", ["qdldl", "cholmod"])
def test_backend_solve_paths_against_a_direct_solve(sim400, backend):
    """N = 400 resistance matrix R (phi = 0.76, sheared 0.004) and two random right-hand sides:
    the factorised path solves to round-off (relative residual <= 1e-12; measured ~6e-15 with
    both backends) and matches scipy's spsolve to 1e-10; the CG path, preconditioned by the
    factor of R while solving R' (R's diagonal scaled by up to 0.1 %: a stale factor), converges to
    its rtol = 1e-8 without a new factorisation."""
    sim = sim400
    rtol = 1e-8
    s = ResistanceSolver("auto", 50, rtol, backend=backend)
    s.set_pattern(sim.pairlist.indptr, sim.pairlist.indices)
    assert s.backend_used == backend
    A = s.matrix(sim.pairlist.buf.data)
    rng = np.random.default_rng(0)
    B = rng.standard_normal((2, A.shape[0]))
    X = s.solve(sim.pairlist.buf.data, B)
    assert s.n_factor == 1 and s.cg_iters == 0
    Xd = spla.spsolve(A.tocsc(), B.T).T
    for c in range(2):
        assert np.linalg.norm(A @ X[c] - B[c]) <= 1e-12 * np.linalg.norm(B[c])
        assert np.abs(X[c] - Xd[c]).max() <= 1e-10 * np.abs(Xd[c]).max()
    data2 = _diagonal_perturbed(s, sim.pairlist.buf.data, rng, scale=1e-3)
    X2 = s.solve(data2, B)
    A2 = s.matrix(data2)
    assert s.n_factor == 1 and s.cg_iters > 1  # the reused-factor path ran
    for c in range(2):
        assert np.linalg.norm(A2 @ X2[c] - B[c]) <= rtol * np.linalg.norm(B[c])
    # a zero right-hand side gives zero, also on the CG path
    B0 = B.copy()
    B0[1] = 0.0
    X3 = s.solve(data2, B0, X2)
    assert np.all(X3[1] == 0.0) and np.linalg.norm(A2 @ X3[0] - B0[0]) <= rtol * np.linalg.norm(B0[0])


def _trajectory(n, strain, **kw):
    sim = Simulator(SimConfig(n_particles=n, phi=0.76, stress=10.0, seed=3, **kw))
    start = sim.pos.copy()
    sim.advance(strain=strain)
    return sim, start


def test_trajectories_at_n1600_agree_with_qdldl_direct():
    """N = 1600, phi = 0.76, sigma/sigma0 = 10, from the seed-3 packing over strain 0.002
    (13 steps of disp_max 2e-3): CHOLMOD direct, CHOLMOD with factor reuse (``auto``, the
    default backend at this N) and qdldl with factor reuse take the same steps as qdldl direct;
    largest position difference (minimum image, units of a): direct against direct <= 1e-11
    (measured 1.4e-14), reuse paths <= steps * solver_rtol * disp_max = 2.6e-8 (measured
    8.1e-9: CG stops at a relative residual of solver_rtol)."""
    ref, start = _trajectory(1600, 0.002, solver="direct", solver_backend="qdldl")
    moved = float(np.abs(min_image_array(ref.pos - start, ref.box, ref.shift)).max())
    assert moved > 1e-3 and ref.solver.backend_used == "qdldl"
    runs = {("cholmod", "direct"): 1e-11,
            ("auto", "auto"): ref.steps * ref.config.solver_rtol * ref.config.disp_max,
            ("qdldl", "auto"): ref.steps * ref.config.solver_rtol * ref.config.disp_max}
    for (backend, mode), tol in runs.items():
        sim, _ = _trajectory(1600, 0.002, solver=mode, solver_backend=backend)
        assert sim.solver.backend_used == ("qdldl" if backend == "qdldl" else "cholmod")
        if mode == "auto":
            assert sim.solver.cg_iters > 0 and sim.solver.n_factor < sim.steps
        assert sim.steps == ref.steps
        d = float(np.abs(min_image_array(sim.pos - ref.pos, ref.box, ref.shift)).max())
        assert d <= tol, (backend, mode, d, tol)
        assert np.abs(sim.angles - ref.angles).max() <= 10 * tol


def test_cholmod_run_continues_bit_for_bit_from_its_checkpoint(tmp_path):
    """N = 400 with solver_backend='cholmod' (factor reuse): sheared by 0.02, saved, sheared by
    a further 0.01; the checkpoint loaded and sheared by 0.01 gives the same bits (positions,
    angles, steps, strain, the solver's counters of the continuation)."""
    sim = _sheared(400, seed=2, strain=0.02, solver_backend="cholmod")
    assert sim.solver.backend_used == "cholmod" and sim.solver.cg_iters > 0
    path = tmp_path / "ck.h5"
    sim.save(path)
    n0 = (sim.solver.n_factor, sim.solver.cg_iters)
    sim.advance(strain=0.01)
    back = Simulator.load(path)
    assert back.config.solver_backend == "cholmod" and back.solver.backend_used == "cholmod"
    back.advance(strain=0.01)
    assert back.steps == sim.steps and back.strain == sim.strain
    assert np.array_equal(back.pos, sim.pos) and np.array_equal(back.angles, sim.angles)
    # the loaded solver refactors the saved matrix once (load_state_dict), then runs as the
    # original did
    assert back.solver.cg_iters == sim.solver.cg_iters - n0[1]
    assert back.solver.n_factor - 1 == sim.solver.n_factor - n0[0]


def test_checkpoint_of_845cc14_loads_and_continues_bit_for_bit():
    """tests/data/solver_checkpoint_845cc14.h5: N = 100, phi = 0.76, sigma/sigma0 = 10, seed 5,
    sheared by 0.05 and saved by the code of commit 845cc14 (before solver_backend existed);
    ``..._continued.npz`` holds that code's state after a further 0.01 of strain (163 steps in
    all).  Loaded now, the config takes solver_backend's legacy value 'auto' (qdldl at this N)
    and the continuation is bit-identical."""
    from pathlib import Path

    data = Path(__file__).parent / "data"
    sim = Simulator.load(data / "solver_checkpoint_845cc14.h5")
    assert sim.config.solver_backend == "auto" and sim.solver.backend_used == "qdldl"
    sim.advance(strain=0.01)
    ref = np.load(data / "solver_checkpoint_845cc14_continued.npz")
    assert sim.steps == int(ref["steps"]) == 163
    for k, v in (("positions", sim.pos), ("angles", sim.angles), ("strain", sim.strain),
                 ("time", sim.time)):
        assert np.array_equal(v, ref[k]), k


def test_solver_backend_field_choice_and_cache_key():
    """``solver_backend``: bad values are refused naming the field; ``auto`` is qdldl below
    CHOLMOD_MIN_ORDER unknowns (3 N) and CHOLMOD from there on; a stored config without the
    field reads as ``auto``; the sampler's cache key leaves the field out at ``auto`` (so no
    committed dataset is resampled) and includes any other value."""
    from fcn_gnn.keys import config_content
    from fcn_gnn.sample import sampling_key

    with pytest.raises(ConfigError, match="solver_backend='umfpack'.*'auto', 'qdldl' or 'cholmod'"):
        SimConfig(solver_backend="umfpack")
    with pytest.raises(ValueError, match="backend='umfpack'"):
        ResistanceSolver(backend="umfpack")
    for b in BACKENDS:  # consistency check: the config accepts exactly the solver's backends
        assert SimConfig(solver_backend=b).solver_backend == b
    assert resolve_backend("auto", 3 * 400) == "qdldl"
    assert resolve_backend("auto", CHOLMOD_MIN_ORDER - 1) == "qdldl"
    assert resolve_backend("auto", CHOLMOD_MIN_ORDER) == "cholmod"
    assert resolve_backend("qdldl", 3 * 6400) == "qdldl"
    d = SimConfig().to_dict()
    del d["solver_backend"]
    assert SimConfig.from_stored(d).solver_backend == "auto"
    assert "solver_backend" not in config_content(SimConfig())
    kw = dict(warmup_strain=1.0, frame_interval=0.05)
    keys = {b: sampling_key(SimConfig(solver_backend=b), "steady", 20, **kw) for b in BACKENDS}
    assert keys["auto"] == sampling_key(SimConfig(), "steady", 20, **kw)
    assert len(set(keys.values())) == 3


def test_cholmod_with_a_given_ordering(sim400):
    """A fill-reducing permutation handed to the CHOLMOD backend (here scipy's reverse
    Cuthill-McKee of the pattern, a band ordering) is the one used: the factor holds other
    nonzeros than with CHOLMOD's AMD (measured 59217 with AMD, 144780 with RCM at N = 400)
    and still solves to round-off."""
    from scipy.sparse.csgraph import reverse_cuthill_mckee

    def rcm(indptr, indices):
        n = len(indptr) - 1
        A = sp.csc_matrix((np.ones(len(indices)), indices, indptr), shape=(n, n))
        return reverse_cuthill_mckee(A, symmetric_mode=True)

    sim = sim400
    nnz = {}
    rng = np.random.default_rng(1)
    B = rng.standard_normal((2, 3 * sim.n))
    for name, perm in (("amd", None), ("rcm", rcm)):
        s = ResistanceSolver("direct", backend="cholmod", perm=perm)
        s.set_pattern(sim.pairlist.indptr, sim.pairlist.indices)
        X = s.solve(sim.pairlist.buf.data, B)
        A = s.matrix(sim.pairlist.buf.data)
        for c in range(2):
            assert np.linalg.norm(A @ X[c] - B[c]) <= 1e-12 * np.linalg.norm(B[c])
        nnz[name] = s.factor_nnz
    assert nnz["amd"] > 0 and nnz["rcm"] > 1.5 * nnz["amd"], nnz


def test_cholmod_caps_cg_at_the_cost_of_a_factorisation(sim400):
    """With CHOLMOD, CG may take at most CHOLMOD_BREAK_EVEN_ITERS iterations (about what a
    factorisation and its solve cost) before the solve falls back to factorising; with qdldl
    the cap stays 3 * refactor_iters.  R's diagonal scaled by up to 2 % after factorising R,
    rtol 1e-8: qdldl's CG converges in 12 iterations (measured); CHOLMOD's stops at the cap,
    factorises the new matrix, solves it directly (residual at round-off) and backs off."""
    from fcn_env.solver import CHOLMOD_BREAK_EVEN_ITERS

    sim = sim400
    rng = np.random.default_rng(0)
    B = rng.standard_normal((2, 3 * sim.n))
    seen = {}
    for backend in ("qdldl", "cholmod"):
        s = ResistanceSolver("auto", 5, 1e-8, backend=backend)
        s.set_pattern(sim.pairlist.indptr, sim.pairlist.indices)
        s.solve(sim.pairlist.buf.data, B)
        data2 = _diagonal_perturbed(s, sim.pairlist.buf.data, np.random.default_rng(1), scale=0.02)
        X = s.solve(data2, B)
        A2 = s.matrix(data2)
        res = max(np.linalg.norm(A2 @ X[c] - B[c]) / np.linalg.norm(B[c]) for c in range(2))
        assert res <= 1e-8
        seen[backend] = (s.max_cg_iters, s.cg_iters, s.cg_failures, s.n_factor, res < 1e-12)
    assert seen["qdldl"] == (15, 12, 0, 1, False), seen
    assert seen["cholmod"] == (CHOLMOD_BREAK_EVEN_ITERS, 0, 1, 2, True), seen
