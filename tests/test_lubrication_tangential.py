"""Tangential lubrication (Y^A, Y^B, Y^C) against Jeffrey & Onishi (1984), and torque balance.

The reference here does not use fcn_env.hydro's coefficient array or its matrix layout: forces
and torques on the two particles for prescribed motions are built from JO's tensor relations

    F_1 = -(A_11 U_1 + A_12 U_2 + B~_11 W_1 + B~_12 W_2),  T_1 = -(B_11 U_1 + ... + C_12 W_2), ...

with A = 6 pi mu a X^A dd + Y^A (I - dd), B_ij = 4 pi mu a^2 Y^B eps_ijk d_k,
C = 8 pi mu a^3 (X^C dd + Y^C (I - dd)), B~_ab = B_ba^T, d = (x_2 - x_1)/r, the published
leading-order functions of lambda = a_2/a_1 (JO 1984 eqs. for X^A_11, Y^A_11, Y^B_11, Y^C_11,
Y^C_12) and their symmetry relations, and compared with the code's pair response ``-M q``.
The equal-sphere constants (1/4, 1/6, -1/4, 1/5, 1/20, the classical near-contact values
tabulated e.g. by Kim & Karrila 1991, ch. 9) are checked as plain numbers.
"""

from __future__ import annotations

import numpy as np
import pytest

from fcn_env import hydro

DELTA = 1e-3
#: 6 pi mu = 1
MU = 1.0 / (6.0 * np.pi)


def jo_functions(lam, xi, delta=DELTA):
    """Leading singular parts of JO's X^A_11, Y^A_11, Y^B_11, Y^C_11, Y^C_12 (JO normalisation),
    regularised like the simulator (1/xi -> 1/(xi + delta), log likewise, clipped at 0)."""
    inv = 1.0 / (max(xi, 0.0) + delta)
    log = max(np.log(inv), 0.0)
    l1 = 1.0 + lam
    return {
        "XA11": 2.0 * lam**2 / l1**3 * inv,
        "YA11": 4.0 * lam * (2.0 + lam + 2.0 * lam**2) / (15.0 * l1**3) * log,
        "YB11": -lam * (4.0 + lam) / (5.0 * l1**2) * log,
        "YC11": 2.0 * lam / (5.0 * l1) * log,
        "YC12": 4.0 * lam**2 / (5.0 * l1**4) * log,
    }


def jo_response(a1, a2, d, xi, U1, W1, U2, W2):
    """(F_1, T_1, F_2, T_2) in the plane (force 2-vectors, torques z) from JO's tensors."""
    lam = a2 / a1
    f = jo_functions(lam, xi)
    g = jo_functions(1.0 / lam, xi)  # the same functions seen from particle 2
    am = 0.5 * (a1 + a2)
    dd = np.outer(d, d)
    P = np.eye(2) - dd
    # JO symmetry relations at leading order: X^A_12 = -2/(1+lam) X^A_11,
    # Y^A_12 = -2/(1+lam) Y^A_11, Y^B_12 = -(4/(1+lam)^2) Y^B_11, Y^B_22(lam) = -Y^B_11(1/lam),
    # Y^B_21 = -(4 lam^2/(1+lam)^2) Y^B_22 ... so that B_11 + B_12 = 0 and B_21 + B_22 = 0
    A11 = 6 * np.pi * MU * a1 * (f["XA11"] * dd + f["YA11"] * P)
    A22 = 6 * np.pi * MU * a2 * (g["XA11"] * dd + g["YA11"] * P)
    A12 = 6 * np.pi * MU * am * (-2.0 / (1 + lam)) * (f["XA11"] * dd + f["YA11"] * P)
    A21 = A12.T
    # B_ij = c eps_ijk d_k; acting on an in-plane U the torque is z: (B U)_z = c (U_x d_y - U_y d_x)
    yb11 = 4 * np.pi * MU * a1**2 * f["YB11"]
    yb12 = 4 * np.pi * MU * am**2 * (-(4.0 / (1 + lam) ** 2) * f["YB11"])
    yb22 = 4 * np.pi * MU * a2**2 * (-g["YB11"])
    yb21 = 4 * np.pi * MU * am**2 * (-(4.0 * lam**2 / (1 + lam) ** 2) * (-g["YB11"]))

    def B(c, U):
        return c * (U[0] * d[1] - U[1] * d[0])

    def Bt(c, w):  # B~ = B^T acting on a z rotation: (B^T w)_i = c eps_zik d_k w
        return c * w * np.array([d[1], -d[0]])

    yc11 = 8 * np.pi * MU * a1**3 * f["YC11"]
    yc22 = 8 * np.pi * MU * a2**3 * g["YC11"]
    yc12 = 8 * np.pi * MU * am**3 * f["YC12"]
    F1 = -(A11 @ U1 + A12 @ U2 + Bt(yb11, W1) + Bt(yb21, W2))
    F2 = -(A21 @ U1 + A22 @ U2 + Bt(yb12, W1) + Bt(yb22, W2))
    T1 = -(B(yb11, U1) + B(yb12, U2) + yc11 * W1 + yc12 * W2)
    T2 = -(B(yb21, U1) + B(yb22, U2) + yc12 * W1 + yc22 * W2)
    return F1, T1, F2, T2


def code_response(a1, a2, d, xi, q):
    r = (a1 + a2) * (1.0 + 0.5 * xi)
    c = hydro.pair_coefficients(a1, a2, r, DELTA, 0.5)
    M = hydro.pair_matrix(c, d[0], d[1])  # force on the fluid; the particles feel -M q
    f = -M @ q
    return f[0:2], f[2], f[3:5], f[5]


def test_equal_sphere_constants():
    """JO's functions at lambda = 1 equal the classical near-contact constants
    (X^A_11 ~ 1/(4 xi), Y^A_11 ~ (1/6) log, Y^B_11 ~ -(1/4) log, Y^C_11 ~ (1/5) log,
    Y^C_12 ~ (1/20) log); tolerance 1e-14 relative."""
    f = jo_functions(1.0, 0.0, delta=np.exp(-1.0))  # log = 1, 1/(xi+delta) = e
    assert f["XA11"] == pytest.approx(np.e / 4, rel=1e-14)
    assert f["YA11"] == pytest.approx(1 / 6, rel=1e-14)
    assert f["YB11"] == pytest.approx(-1 / 4, rel=1e-14)
    assert f["YC11"] == pytest.approx(1 / 5, rel=1e-14)
    assert f["YC12"] == pytest.approx(1 / 20, rel=1e-14)


@pytest.mark.parametrize("lam", [1.0, 1.4, 1 / 1.4, 2.5])
@pytest.mark.parametrize("xi", [0.2, 0.02, 1e-3, -1e-3])
def test_pair_response_matches_jeffrey_onishi(lam, xi):
    """Forces and torques on both particles for random translations and rotations equal JO's
    tensor expressions to 1e-12 relative (of the largest entry), for four orientations."""
    rng = np.random.default_rng(7)
    a1, a2 = 1.0, lam
    for ang in (0.0, 0.7, 2.1, -2.9):
        d = np.array([np.cos(ang), np.sin(ang)])
        for _ in range(3):
            q = rng.normal(size=6)
            got = code_response(a1, a2, d, xi, q)
            ref = jo_response(a1, a2, d, xi, q[0:2], q[2], q[3:5], q[5])
            scale = max(np.abs(np.concatenate([np.ravel(x) for x in ref])).max(), 1e-300)
            for g_, r_ in zip(got, ref, strict=True):
                np.testing.assert_allclose(g_, r_, rtol=0, atol=1e-12 * scale)


@pytest.mark.parametrize("lam", [1.0, 1.4, 1 / 1.4, 2.5])
def test_torque_balance(lam):
    """Pair interactions exert no net torque on the pair: T_1 + T_2 + (r_1 x F_1 + r_2 x F_2)_z
    vanishes to 1e-12 of the largest force times a at contact, and is bounded by
    h |F_tangential| at gap h (the leading terms balance for r = a_1 + a_2 exactly).  A wrong
    Y^A / Y^B / Y^C combination breaks this."""
    rng = np.random.default_rng(3)
    a1, a2 = 1.0, lam
    for xi in (0.0, 1e-3, 0.05, 0.3):
        r = (a1 + a2) * (1.0 + 0.5 * xi)
        h = r - a1 - a2
        for ang in (0.3, 1.9):
            d = np.array([np.cos(ang), np.sin(ang)])
            r1 = np.array([0.3, -0.2])
            r2 = r1 + r * d
            for _ in range(4):
                q = rng.normal(size=6)
                F1, T1, F2, T2 = code_response(a1, a2, d, xi, q)
                tot = T1 + T2 + _cross(r1, F1) + _cross(r2, F2)
                t = np.array([-d[1], d[0]])
                ft = abs(F1 @ t)
                scale = max(np.abs(F1).max(), abs(T1), abs(T2)) * max(a1, a2)
                assert abs(tot) <= h * ft + 1e-12 * scale, (xi, tot, h * ft)
                np.testing.assert_allclose(F1 + F2, 0.0, atol=1e-12 * scale)


def _cross(a, b):
    return a[0] * b[1] - a[1] * b[0]


@pytest.mark.parametrize("lfdem", [True, False])
def test_contact_torque_balance(lfdem):
    """Contact forces and torques of a cluster (no periodic images): the total torque about the
    origin, sum_i T_i + (r_i x F_i)_z, equals what the contact law leaves unbalanced and nothing
    else: -overlap (n x F_T) per contact (levers a_i + a_j = r + overlap) plus (l_i - l_j)(n x F_R)
    of the rolling quasi-force (LF-DEM levers a_i, a_j; 0 with the reduced radius on both).
    Tolerance 1e-12 of the largest force times a.  Total force is 0 to the same tolerance."""
    from fcn_env import contacts

    rng = np.random.default_rng(11)
    radii = np.array([1.0, 1.4, 1.0, 1.4, 1.0])
    pos = np.array([[0.0, 0.0], [2.38, 0.1], [4.7, 0.4], [2.2, 2.35], [-0.3, 1.95]])
    pairs = np.array([[i, j] for i in range(5) for j in range(i + 1, 5)], dtype=np.int64)
    d = pos[pairs[:, 0]] - pos[pairs[:, 1]]
    dx, dy = d[:, 0].copy(), d[:, 1].copy()
    r = np.hypot(dx, dy)
    m = len(pairs)
    xi = rng.normal(scale=1e-3, size=(m, 2))
    psi = rng.normal(scale=1e-3, size=(m, 2))
    F = np.zeros(15)
    fn, ft, fr = np.zeros(m), np.zeros((m, 2)), np.zeros((m, 2))
    state, rcap, S = np.zeros(m, np.int8), np.zeros(m, np.int8), np.zeros((2, 2))
    n_contact, _ = contacts.contact_forces(radii, pairs, dx, dy, r, xi, psi, 1e4, 5e3, 5e3,
                                           1e6, 1e6, 0.0, True, True, lfdem, F, fn, ft, fr,
                                           state, rcap, S)
    assert n_contact >= 4 and np.all(state[state > 0] == 2)
    Fxy = F.reshape(5, 3)
    total = Fxy[:, 2].sum() + _cross(pos.T, Fxy[:, :2].T).sum()
    expected = 0.0
    for p in np.nonzero(state > 0)[0]:
        i, j = pairs[p]
        n = np.array([dx[p], dy[p]]) / r[p]
        overlap = radii[i] + radii[j] - r[p]
        expected -= overlap * _cross(n, ft[p])
        if lfdem:
            expected += (radii[i] - radii[j]) * _cross(n, fr[p])
    scale = np.abs(F).max() * radii.max()
    assert abs(total - expected) <= 1e-12 * scale, (total, expected)
    np.testing.assert_allclose(Fxy[:, :2].sum(axis=0), 0.0, atol=1e-12 * scale)
    assert abs(expected) > 1e-6 * scale  # the unbalanced part is really there
