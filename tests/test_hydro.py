"""Resistance functions and the assembled resistance matrix.

Reference values are computed here from the Jeffrey–Onishi leading terms as written in
DESIGN §2.2 (independently of fcn_env.hydro's helper functions), in 6 pi eta0 = 1 units.
"""

import numpy as np
import pytest
import scipy.sparse as sp

from fcn_env import SimConfig, Simulator, hydro

DELTA = 1e-3


def ref_coefficients(ai, aj, xi, delta=DELTA):
    lam = aj / ai
    D = 1.0 / (max(xi, 0.0) + delta)
    L = max(np.log(D), 0.0)

    def g1(l):
        return 2 * l**2 / (1 + l) ** 3

    def gya(l):
        return 4 / 15 * l * (2 + l + 2 * l**2) / (1 + l) ** 3

    def gyb(l):
        return -1 / 5 * l * (4 + l) / (1 + l) ** 2

    def gyc(l):
        return 2 / 5 * l / (1 + l)

    def g4(l):
        return 4 / 5 * l**2 / (1 + l) ** 4

    return {
        "A11": ai * g1(lam) * D, "A22": aj * g1(1 / lam) * D,
        "YA11": ai * gya(lam) * L, "YA22": aj * gya(1 / lam) * L,
        "B11": 2 / 3 * ai**2 * gyb(lam) * L,
        "B12": -1 / 6 * (ai + aj) ** 2 * (4 / (1 + lam) ** 2) * gyb(lam) * L,
        "B21": 1 / 6 * (ai + aj) ** 2 * (4 * lam**2 / (1 + lam) ** 2) * gyb(1 / lam) * L,
        "B22": -2 / 3 * aj**2 * gyb(1 / lam) * L,
        "C11": 4 / 3 * ai**3 * gyc(lam) * L, "C22": 4 / 3 * aj**3 * gyc(1 / lam) * L,
        "C12": 1 / 6 * (ai + aj) ** 3 * g4(lam) * L,
    }


@pytest.mark.parametrize("lam", [1.0, 1.4, 1 / 1.4])
@pytest.mark.parametrize("xi", [0.3, 0.05, 1e-3, -2e-3])
def test_coefficients_match_formulas(lam, xi):
    ai, aj = 1.0, lam
    r = (ai + aj) * (1 + xi / 2)
    c = hydro.pair_coefficients(ai, aj, r, DELTA, 0.5)
    ref = ref_coefficients(ai, aj, xi)
    X, Y, b11, b21, c11, c12, c22 = c
    rel = 1e-12
    assert X == pytest.approx(ref["A11"], rel=rel)
    assert X == pytest.approx(ref["A22"], rel=rel)  # A_22 = A_11 (symmetry relations)
    assert Y == pytest.approx(ref["YA11"], rel=rel)
    assert Y == pytest.approx(ref["YA22"], rel=rel)
    assert b11 == pytest.approx(ref["B11"], rel=rel)
    assert -b11 == pytest.approx(ref["B12"], rel=rel)  # B_12 = -B_11 (pairwise forces)
    assert b21 == pytest.approx(ref["B21"], rel=rel)
    assert -b21 == pytest.approx(ref["B22"], rel=rel)
    assert c11 == pytest.approx(ref["C11"], rel=rel)
    assert c12 == pytest.approx(ref["C12"], rel=rel)
    assert c22 == pytest.approx(ref["C22"], rel=rel)
    # squeeze identity: 6 pi eta0 a_eff^2 / (h + delta abar)
    h = max(r - ai - aj, 0.0)
    aeff = ai * aj / (ai + aj)
    assert X == pytest.approx(aeff**2 / (h + DELTA * (ai + aj) / 2), rel=1e-12)


def test_out_of_range_and_swap_symmetry():
    assert np.all(hydro.pair_coefficients(1.0, 1.4, 2.4 * 1.26, DELTA, 0.5) == 0)
    # swapping the particles mirrors the pair matrix exactly
    ai, aj, r = 1.0, 1.4, 2.43
    M = hydro.pair_matrix(hydro.pair_coefficients(ai, aj, r, DELTA, 0.5), 0.6, 0.8)
    Ms = hydro.pair_matrix(hydro.pair_coefficients(aj, ai, r, DELTA, 0.5), -0.6, -0.8)
    P = np.zeros((6, 6))
    P[:3, 3:] = np.eye(3)
    P[3:, :3] = np.eye(3)
    np.testing.assert_allclose(P @ Ms @ P, M, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("lam", [1.0, 1.4, 1 / 1.4])
def test_pair_matrix_psd_and_rigid_motions(lam):
    ai, aj = 1.0, lam
    h = 0.01
    r = ai + aj + h
    c = hydro.pair_coefficients(ai, aj, r, DELTA, 0.5)
    M = hydro.pair_matrix(c, 1.0, 0.0)
    np.testing.assert_array_equal(M, M.T)
    assert np.linalg.eigvalsh(M).min() > -1e-12 * np.abs(M).max()
    # rigid translations give no force
    for q in ([1, 0, 0, 1, 0, 0], [0, 1, 0, 0, 1, 0]):
        np.testing.assert_allclose(M @ np.array(q, float), 0, atol=1e-12)
    # rigid rotation (i at origin, j at (r, 0)): the leading terms see only the gap's own
    # motion, so the force is O(h) times the tangential (log) coefficients, not O(1)
    q = np.array([0, 0, 1, 0, r, 1.0])
    tang = np.abs(c[1:]).max()
    assert np.abs(M @ q).max() < 2 * h * tang


def small_sim(**kw):
    cfg = SimConfig(n_particles=60, phi=0.72, stress=10, **kw)
    return Simulator(cfg)


def test_assembled_matrix_is_spd_and_matches_dense_assembly():
    sim = small_sim()
    sim.advance(strain=0.01)
    sim.observe()  # fills data for the current state
    n = sim.n
    pl = sim.pairlist
    A = sp.csc_matrix((pl.buf.data, pl.indices, pl.indptr), shape=(3 * n, 3 * n)).toarray()
    np.testing.assert_allclose(A, A.T, rtol=0, atol=1e-12 * np.abs(A).max())
    assert np.linalg.eigvalsh(A).min() > 0
    # dense reference assembly from pair matrices
    from fcn_env.neighbors import pair_separations

    dx, dy, r, _ = pair_separations(sim.pos, sim.pairlist.pairs, sim.Lx, sim.Ly, sim.shift)
    R = np.zeros_like(A)
    for i, a in enumerate(sim.radii):
        R[3 * i, 3 * i] = R[3 * i + 1, 3 * i + 1] = a
        R[3 * i + 2, 3 * i + 2] = 4 / 3 * a**3
    for p, (i, j) in enumerate(sim.pairlist.pairs):
        c = hydro.pair_coefficients(sim.radii[i], sim.radii[j], r[p], DELTA, 0.5)
        if c[0] == 0:
            continue
        M = hydro.pair_matrix(c, -dx[p] / r[p], -dy[p] / r[p])
        idx = [3 * i, 3 * i + 1, 3 * i + 2, 3 * j, 3 * j + 1, 3 * j + 2]
        R[np.ix_(idx, idx)] += M
    np.testing.assert_allclose(A, R, rtol=1e-12, atol=1e-12)
