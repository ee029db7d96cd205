"""Hydrodynamics: Stokes drag and pairwise lubrication (Jeffrey & Onishi 1984, leading terms).

Units: ``6 pi eta0 = 1``, lengths in the small radius ``a``.  In 2D each particle has three
unknowns (U_x, U_y, Omega_z); the resistance matrix R (3N x 3N) is

    R = R_drag + sum over lubricating pairs of M_pair,

``R_drag = diag(a_i, a_i, 4/3 a_i^3)`` (one-body drag on the non-affine motion) and ``M_pair`` the
6x6 pair matrix below.  Force balance for the non-affine velocities ``U'`` reads

    R U' = shear_rate * F_E + F_contact + F_external,

where ``F_E = -sum M_pair v_E`` is the lubrication force of the imposed *strain* (the R_FE:E term):
``v_E`` moves particle i with the relative ambient strain velocity ``E . r_ij`` (E_xy = E_yx = 1/2),
all else at rest.  Pair matrices annihilate rigid translations, so only relative motion enters, and
the Lees–Edwards image velocity is carried by using the minimum-image ``r_ij`` in ``v_E``.

Pair matrix, Jeffrey–Onishi conventions: particle 1 = i, 2 = j, ``d = (r_j - r_i)/r``,
``t = z x d``, ``lambda = a_j / a_i``, reduced gap ``xi = 2h/(a_i + a_j)``, ``D = 1/(xi + delta)``,
``L = max(log(1/(xi + delta)), 0)``; at contact (xi <= 0) both are frozen at xi = 0 (the contact
dashpot).  In the local basis (U_i.d, U_i.t, Omega_i, U_j.d, U_j.t, Omega_j) the force exerted on the
fluid is ``M q`` with

* squeeze  ``X = a_i g1(lambda) D``, ``g1 = 2 lambda^2 / (1+lambda)^3``: rows d are X (U_i - U_j).d;
* tangential 4x4 block over (U_i.t, Omega_i, U_j.t, Omega_j)::

      [  Y,   -b11,  -Y,  -b21 ]
      [ -b11,  c11,  b11,  c12 ]
      [ -Y,    b11,   Y,   b21 ]
      [ -b21,  c12,  b21,  c22 ]

  with ``Y = a_i gYA(lambda) L`` (Y^A), ``b11 = 2/3 a_i^2 gYB(lambda) L`` and
  ``b21 = 2/3 a_j^2 gYB(1/lambda) L`` (Y^B; B_12 = -B_11 and B_22 = -B_21 from the symmetry
  relations), ``c11 = 4/3 a_i^3 gYC(lambda) L``, ``c22 = 4/3 a_j^3 gYC(1/lambda) L``,
  ``c12 = 1/6 (a_i + a_j)^3 g4(lambda) L`` (Y^C).

The lubrication stress is the virial of the pair forces, ``-1/V sum sym(r_ij (x) f_i)``; at leading
order it equals the Jeffrey–Onishi stresslets (X^M, Y^M, and the G, H couplings) summed over the
two particles, and it makes the power balance exact (tested).
"""

from __future__ import annotations

import numpy as np
from numba import njit

# ----------------------------------------------------------------------------- coefficients


@njit(cache=True, inline="always")
def g_xa(lam):
    """Squeeze X^A_11 leading coefficient (multiplies 1/xi)."""
    return 2.0 * lam * lam / (1.0 + lam) ** 3


@njit(cache=True, inline="always")
def g_ya(lam):
    """Shear Y^A_11 leading coefficient (multiplies log(1/xi))."""
    return (4.0 / 15.0) * lam * (2.0 + lam + 2.0 * lam * lam) / (1.0 + lam) ** 3


@njit(cache=True, inline="always")
def g_yb(lam):
    """Pump Y^B_11 leading coefficient (multiplies log(1/xi))."""
    return -0.2 * lam * (4.0 + lam) / (1.0 + lam) ** 2


@njit(cache=True, inline="always")
def g_yc(lam):
    """Rotation Y^C_11 leading coefficient (multiplies log(1/xi))."""
    return 0.4 * lam / (1.0 + lam)


@njit(cache=True, inline="always")
def g_yc12(lam):
    """Rotation cross term Y^C_12 leading coefficient (multiplies log(1/xi))."""
    return 0.8 * lam * lam / (1.0 + lam) ** 4


@njit(cache=True)
def pair_coefficients(ai, aj, r, delta, xi_max):
    """(X, Y, b11, b21, c11, c12, c22) of one pair in 6 pi eta0 = 1 units; zeros out of range."""
    out = np.zeros(7)
    xi = 2.0 * (r - ai - aj) / (ai + aj)
    if xi >= xi_max:
        return out
    if xi < 0.0:
        xi = 0.0
    D = 1.0 / (xi + delta)
    L = np.log(D)
    if L < 0.0:
        L = 0.0
    lam = aj / ai
    il = 1.0 / lam
    out[0] = ai * g_xa(lam) * D
    out[1] = ai * g_ya(lam) * L
    out[2] = (2.0 / 3.0) * ai * ai * g_yb(lam) * L
    out[3] = (2.0 / 3.0) * aj * aj * g_yb(il) * L
    out[4] = (4.0 / 3.0) * ai ** 3 * g_yc(lam) * L
    out[5] = (1.0 / 6.0) * (ai + aj) ** 3 * g_yc12(lam) * L
    out[6] = (4.0 / 3.0) * aj ** 3 * g_yc(il) * L
    return out


@njit(cache=True)
def pair_matrix(coef, cx, cy):
    """Global 6x6 pair matrix (Ux_i, Uy_i, Om_i, Ux_j, Uy_j, Om_j) from coefficients and d=(cx,cy)."""
    X, Y, b11, b21, c11, c12, c22 = coef[0], coef[1], coef[2], coef[3], coef[4], coef[5], coef[6]
    tx, ty = -cy, cx
    K = np.empty((2, 2))
    K[0, 0] = X * cx * cx + Y * tx * tx
    K[0, 1] = X * cx * cy + Y * tx * ty
    K[1, 0] = K[0, 1]
    K[1, 1] = X * cy * cy + Y * ty * ty
    M = np.zeros((6, 6))
    for a in range(2):
        for b in range(2):
            M[a, b] = K[a, b]
            M[3 + a, 3 + b] = K[a, b]
            M[a, 3 + b] = -K[a, b]
            M[3 + a, b] = -K[a, b]
    t = (tx, ty)
    for a in range(2):
        M[a, 2] = -b11 * t[a]
        M[2, a] = -b11 * t[a]
        M[a, 5] = -b21 * t[a]
        M[5, a] = -b21 * t[a]
        M[3 + a, 2] = b11 * t[a]
        M[2, 3 + a] = b11 * t[a]
        M[3 + a, 5] = b21 * t[a]
        M[5, 3 + a] = b21 * t[a]
    M[2, 2] = c11
    M[5, 5] = c22
    M[2, 5] = c12
    M[5, 2] = c12
    return M


# ----------------------------------------------------------------------------- sparse pattern


@njit(cache=True)
def build_pattern(n, pairs):
    """CSC pattern of the full symmetric 3N x 3N matrix with 3x3 blocks on listed pairs.

    Returns (indptr, indices, loc_ii, loc_ij, loc_ji): entry (row 3J+b, col 3I+a) lives at
    ``indptr[3I+a] + loc + b`` with loc the block offset of J inside particle I's columns.
    """
    m = pairs.shape[0]
    deg = np.ones(n, dtype=np.int64)
    for p in range(m):
        deg[pairs[p, 0]] += 1
        deg[pairs[p, 1]] += 1
    start = np.zeros(n + 1, dtype=np.int64)
    for i in range(n):
        start[i + 1] = start[i] + deg[i]
    nb = np.empty(start[n], dtype=np.int64)
    fill = start[:-1].copy()
    for i in range(n):
        nb[fill[i]] = i
        fill[i] += 1
    for p in range(m):
        i = pairs[p, 0]
        j = pairs[p, 1]
        nb[fill[i]] = j
        fill[i] += 1
        nb[fill[j]] = i
        fill[j] += 1
    for i in range(n):
        nb[start[i]:start[i + 1]] = np.sort(nb[start[i]:start[i + 1]])
    indptr = np.zeros(3 * n + 1, dtype=np.int64)
    for i in range(n):
        for a in range(3):
            c = 3 * i + a
            indptr[c + 1] = indptr[c] + 3 * deg[i]
    indices = np.empty(indptr[3 * n], dtype=np.int64)
    loc_ii = np.empty(n, dtype=np.int64)
    for i in range(n):
        for a in range(3):
            c = 3 * i + a
            base = indptr[c]
            for q in range(deg[i]):
                J = nb[start[i] + q]
                for b in range(3):
                    indices[base + 3 * q + b] = 3 * J + b
        for q in range(deg[i]):
            if nb[start[i] + q] == i:
                loc_ii[i] = 3 * q
    loc_ij = np.empty(m, dtype=np.int64)
    loc_ji = np.empty(m, dtype=np.int64)
    for p in range(m):
        i = pairs[p, 0]
        j = pairs[p, 1]
        for q in range(deg[i]):
            if nb[start[i] + q] == j:
                loc_ij[p] = 3 * q
        for q in range(deg[j]):
            if nb[start[j] + q] == i:
                loc_ji[p] = 3 * q
    return indptr, indices, loc_ii, loc_ij, loc_ji


@njit(cache=True, inline="always")
def add_block(data, indptr, I, loc, M, r0, c0):
    """Add the 3x3 block of the 6x6 pair matrix ``M`` at rows ``r0..`` / columns ``c0..`` to the
    CSC values ``data``: columns of particle ``I``, rows found through ``loc`` (the hydrodynamic
    assembly and the implicit contact stiffnesses share it)."""
    # block rows r0.., cols c0.. of M go to rows of particle J (via loc) and cols of particle I
    for a in range(3):
        base = indptr[3 * I + a] + loc
        for b in range(3):
            data[base + b] += M[r0 + b, c0 + a]


# ----------------------------------------------------------------------------- assembly


@njit(cache=True)
def assemble(radii, pairs, dx, dy, r, delta, xi_max, indptr, loc_ii, loc_ij, loc_ji,
             data, F_E, coef):
    """Fill R (CSC ``data``), the strain forcing ``F_E`` (shear rate 1) and per-pair ``coef``.

    Returns the number of lubricating pairs.
    """
    n = radii.shape[0]
    data[:] = 0.0
    F_E[:] = 0.0
    for i in range(n):
        a = radii[i]
        base = loc_ii[i]
        data[indptr[3 * i] + base] += a
        data[indptr[3 * i + 1] + base + 1] += a
        data[indptr[3 * i + 2] + base + 2] += (4.0 / 3.0) * a ** 3
    active = 0
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        c = pair_coefficients(radii[i], radii[j], r[p], delta, xi_max)
        coef[p, :] = c
        if c[0] == 0.0:
            continue
        active += 1
        cx = -dx[p] / r[p]
        cy = -dy[p] / r[p]
        M = pair_matrix(c, cx, cy)
        add_block(data, indptr, i, loc_ii[i], M, 0, 0)
        add_block(data, indptr, j, loc_ii[j], M, 3, 3)
        add_block(data, indptr, i, loc_ij[p], M, 3, 0)  # rows j, cols i
        add_block(data, indptr, j, loc_ji[p], M, 0, 3)  # rows i, cols j
        # strain forcing: particle i moves with E.r_ij relative to j, E_xy = E_yx = 1/2
        wx = 0.5 * dy[p]
        wy = 0.5 * dx[p]
        for row in range(6):
            val = M[row, 0] * wx + M[row, 1] * wy
            if row < 3:
                F_E[3 * i + row] -= val
            else:
                F_E[3 * j + row - 3] -= val
    return active


@njit(cache=True)
def lubrication_forces(pairs, dx, dy, r, coef, U, shear_rate, out_f):
    """Per-pair lubrication force on i (translation, 2 comps) for non-affine U and shear rate.

    Writes ``out_f`` (m, 2) and returns the virial stress (2x2, code units times volume).
    """
    S = np.zeros((2, 2))
    for p in range(pairs.shape[0]):
        out_f[p, 0] = 0.0
        out_f[p, 1] = 0.0
        if coef[p, 0] == 0.0:
            continue
        i = pairs[p, 0]
        j = pairs[p, 1]
        X, Y, b11, b21 = coef[p, 0], coef[p, 1], coef[p, 2], coef[p, 3]
        cx = -dx[p] / r[p]
        cy = -dy[p] / r[p]
        tx, ty = -cy, cx
        ux = U[3 * i] - U[3 * j] + shear_rate * 0.5 * dy[p]
        uy = U[3 * i + 1] - U[3 * j + 1] + shear_rate * 0.5 * dx[p]
        un = ux * cx + uy * cy
        ut = ux * tx + uy * ty
        # force on the fluid (M q, translation rows of i); the particle feels minus that
        rot = -b11 * U[3 * i + 2] - b21 * U[3 * j + 2]
        fn = X * un
        ft = Y * ut + rot
        fx = -(fn * cx + ft * tx)
        fy = -(fn * cy + ft * ty)
        out_f[p, 0] = fx
        out_f[p, 1] = fy
        S[0, 0] += dx[p] * fx
        S[0, 1] += dx[p] * fy
        S[1, 0] += dy[p] * fx
        S[1, 1] += dy[p] * fy
    return S


@njit(cache=True)
def lubrication_dissipation(pairs, dx, dy, r, coef, U, shear_rate):
    """Power dissipated by lubrication, sum over pairs of q^T M q (q: relative velocities)."""
    P = 0.0
    q = np.zeros(6)
    for p in range(pairs.shape[0]):
        if coef[p, 0] == 0.0:
            continue
        i = pairs[p, 0]
        j = pairs[p, 1]
        M = pair_matrix(coef[p], -dx[p] / r[p], -dy[p] / r[p])
        for a in range(3):
            q[a] = U[3 * i + a]
            q[3 + a] = U[3 * j + a]
        q[0] += shear_rate * 0.5 * dy[p]
        q[1] += shear_rate * 0.5 * dx[p]
        for a in range(6):
            for b in range(6):
                P += q[a] * M[a, b] * q[b]
    return P
