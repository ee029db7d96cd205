"""Contact springs: normal repulsion, Cundall–Strack sliding and Luding-style rolling friction.

Conventions (code units: force F0 = 1, length a = 1):

* A listed pair (i, j) is in contact when ``overlap = a_i + a_j - r_ij > 0``;
  ``n = (r_i - r_j)/r`` points from j to i and ``t = z x n``.
* Contact law (``SimConfig.contact_law``).  ``"lfdem"`` (default, the law of the LF-DEM code the
  paper's data come from): every spring scales with the pair's mean radius
  ``abar = (a_i + a_j)/2``, i.e. ``F_N = kn abar overlap n``, ``F_T = -kt abar xi``,
  ``F_R = kr abar psi``, and the rolling quasi-force acts with the lever ``a_i`` on i and ``a_j``
  on j.  ``"unscaled"``: ``F_N = kn overlap n``, ``F_T = -kt xi``, ``F_R = kr psi`` with the reduced
  radius ``a_ij`` as lever on both particles (equal and opposite rolling torques).  The CLM
  threshold is therefore the overlap ``F0 / (kn abar)`` (lfdem) or ``F0 / kn`` (unscaled).
* Sliding: the stretch ``xi`` (a 2-vector) accumulates the tangential slip velocity of the contact
  points, ``slip = U_i - U_j - (a_i Omega_i + a_j Omega_j) t`` (full velocities, Lees–Edwards image
  velocity included), and is re-projected on the current tangent line before use.  Force on i
  ``F_T = -kt xi``; torques ``-a_i (n x F_T)`` on i and ``-a_j (n x F_T)`` on j.
* Rolling: ``psi`` accumulates ``a_ij (Omega_j - Omega_i) t`` with ``a_ij = 2 a_i a_j/(a_i + a_j)``;
  the quasi-force ``F_R`` gives the torque ``l_i (n x F_R)`` on i and ``-l_j (n x F_R)`` on j and no
  force, with levers ``l_i = a_i, l_j = a_j`` (lfdem) or ``l_i = l_j = a_ij`` (unscaled).  Only the
  unscaled form makes the rolling torque power the exact conjugate of ``d psi/dt``; LF-DEM's
  levers differ from it by O(a_i - a_j) on unequal pairs.
* Coulomb: ``|F_T| <= mu_s F_lim``, ``|F_R| <= mu_r F_lim``; beyond, the stretch is rescaled onto the
  cone and the contact is sliding.  Critical Load Model: friction acts only when
  ``F_N > F0``, with ``F_lim = F_N - F0`` (as LF-DEM); below it the contact is
  frictionless and its stretches are reset.  With F0 = 0, ``F_lim = F_N``.
* States: 0 no contact, 1 frictionless contact, 2 frictional sticking, 3 frictional sliding: the
  *tangential* spring is at its Coulomb cap.  Whether the *rolling* spring is at its cap is a
  separate flag (``roll_cap``), so a frictional contact can stick tangentially while it rolls;
  only tangential sliding enters the time step (the slip speed of state-3 contacts).

Unused terms cost nothing: the kernels are specialised on the flags ``use_slide`` / ``use_roll``
(both False when mu_s = mu_r = 0) so a frictionless scene never touches the stretch arrays.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fcn_env.hydro import add_block


@njit(cache=True, inline="always")
def _spring_force(stretch, p, nx, ny, k, cap):
    """Force ``k * stretch[p]`` of a tangential spring, Coulomb-capped.

    The stretch is first re-projected on the current tangent line (n may have turned); if the
    force exceeds ``cap`` the stretch is rescaled onto the cap.  Returns (fx, fy, sliding).
    """
    d = stretch[p, 0] * nx + stretch[p, 1] * ny
    stretch[p, 0] -= d * nx
    stretch[p, 1] -= d * ny
    fx = k * stretch[p, 0]
    fy = k * stretch[p, 1]
    mag = np.sqrt(fx * fx + fy * fy)
    if mag > cap:
        s = cap / mag
        stretch[p, 0] *= s
        stretch[p, 1] *= s
        return fx * s, fy * s, True
    return fx, fy, False


@njit(cache=True)
def contact_forces(radii, pairs, dx, dy, r, xi, psi, kn, kt, kr, mu_s, mu_r, F0,
                   use_slide, use_roll, lfdem, F, fn_out, ft_out, fr_out, state, roll_cap, S):
    """Spring forces for the current geometry; caps and resets the stretches in place.

    ``lfdem`` selects the contact law (module docstring): springs ``k * abar`` and rolling
    levers a_i, a_j when True; unscaled springs and the reduced-radius lever when False.

    Writes the generalized force ``F`` (3N: Fx, Fy, Tz), per-pair normal force magnitude,
    tangential force on i (m, 2), rolling quasi-force (m, 2), state, the rolling-cap flag
    ``roll_cap`` (1 where the rolling spring is at mu_r F_lim), and the virial
    ``S = sum r_ij (x) f_i`` (2x2; stress is -sym(S)/V).  Returns (n_contacts, max_overlap).
    """
    F[:] = 0.0
    S[:, :] = 0.0
    n_contact = 0
    max_ov = 0.0
    for p in range(pairs.shape[0]):
        i = pairs[p, 0]
        j = pairs[p, 1]
        ai = radii[i]
        aj = radii[j]
        ov = ai + aj - r[p]
        fn_out[p] = 0.0
        ft_out[p, 0] = 0.0
        ft_out[p, 1] = 0.0
        fr_out[p, 0] = 0.0
        fr_out[p, 1] = 0.0
        roll_cap[p] = 0
        if ov <= 0.0:
            state[p] = 0
            # written out (not a helper): passing the stretch arrays to a function for every
            # listed pair tripled this kernel's time (measured 7 -> 22 us at N = 400)
            if use_slide:
                xi[p, 0] = 0.0
                xi[p, 1] = 0.0
            if use_roll:
                psi[p, 0] = 0.0
                psi[p, 1] = 0.0
            continue
        n_contact += 1
        if ov > max_ov:
            max_ov = ov
        nx = dx[p] / r[p]
        ny = dy[p] / r[p]
        ks = 0.5 * (ai + aj) if lfdem else 1.0
        fn = kn * ks * ov
        fn_out[p] = fn
        fx = fn * nx
        fy = fn * ny
        st = 1
        flim = fn - F0
        if (use_slide or use_roll) and flim > 0.0:
            st = 2
            if use_slide:
                tx, ty, slid = _spring_force(xi, p, nx, ny, -kt * ks, mu_s * flim)
                if slid:
                    st = 3
                ft_out[p, 0] = tx
                ft_out[p, 1] = ty
                fx += tx
                fy += ty
                # torque of the tangential force at the contact point: z.(n x F_T)
                nxt = nx * ty - ny * tx
                F[3 * i + 2] -= ai * nxt
                F[3 * j + 2] -= aj * nxt
            if use_roll:
                rx, ry, rolled = _spring_force(psi, p, nx, ny, kr * ks, mu_r * flim)
                if rolled:
                    roll_cap[p] = 1
                fr_out[p, 0] = rx
                fr_out[p, 1] = ry
                nxr = nx * ry - ny * rx
                if lfdem:
                    F[3 * i + 2] += ai * nxr
                    F[3 * j + 2] -= aj * nxr
                else:
                    aij = 2.0 * ai * aj / (ai + aj)
                    F[3 * i + 2] += aij * nxr
                    F[3 * j + 2] -= aij * nxr
        else:
            if use_slide:
                xi[p, 0] = 0.0
                xi[p, 1] = 0.0
            if use_roll:
                psi[p, 0] = 0.0
                psi[p, 1] = 0.0
        state[p] = st
        F[3 * i] += fx
        F[3 * i + 1] += fy
        F[3 * j] -= fx
        F[3 * j + 1] -= fy
        S[0, 0] += dx[p] * fx
        S[0, 1] += dx[p] * fy
        S[1, 0] += dy[p] * fx
        S[1, 1] += dy[p] * fy
    return n_contact, max_ov


@njit(cache=True)
def contact_velocities(radii, pairs, dx, dy, r, state, U, shear_rate, use_slide, use_roll,
                       slip, roll):
    """Slip and rolling velocities of frictional contacts for non-affine velocities U.

    Full velocities: affine relative velocity ``shear_rate * dy`` (minimum image, so the
    Lees–Edwards image velocity is included) and ambient rotation ``-shear_rate/2``.
    Returns the largest tangential slip speed among sliding contacts.
    """
    vmax = 0.0
    om_inf = -0.5 * shear_rate
    for p in range(pairs.shape[0]):
        if state[p] < 2:
            continue
        i = pairs[p, 0]
        j = pairs[p, 1]
        ai = radii[i]
        aj = radii[j]
        nx = dx[p] / r[p]
        ny = dy[p] / r[p]
        tx, ty = -ny, nx
        oi = U[3 * i + 2] + om_inf
        oj = U[3 * j + 2] + om_inf
        if use_slide:
            ux = U[3 * i] - U[3 * j] + shear_rate * dy[p]
            uy = U[3 * i + 1] - U[3 * j + 1]
            w = ai * oi + aj * oj
            sx = ux - w * tx
            sy = uy - w * ty
            d = sx * nx + sy * ny
            sx -= d * nx
            sy -= d * ny
            slip[p, 0] = sx
            slip[p, 1] = sy
            if state[p] == 3:
                v = np.sqrt(sx * sx + sy * sy)
                if v > vmax:
                    vmax = v
        if use_roll:
            aij = 2.0 * ai * aj / (ai + aj)
            roll[p, 0] = aij * (oj - oi) * tx
            roll[p, 1] = aij * (oj - oi) * ty
    return vmax


@njit(cache=True)
def advance_springs(state, xi, psi, slip, roll, dt, use_slide, use_roll):
    """Stretch increments of frictional contacts: xi += slip dt, psi += roll dt."""
    for p in range(state.shape[0]):
        if state[p] < 2:
            continue
        if use_slide:
            xi[p, 0] += slip[p, 0] * dt
            xi[p, 1] += slip[p, 1] * dt
        if use_roll:
            psi[p, 0] += roll[p, 0] * dt
            psi[p, 1] += roll[p, 1] * dt


@njit(cache=True)
def transfer_springs(old_keys, old_xi, old_psi, new_keys, new_xi, new_psi):
    """Carry stretches of pairs present in both sorted key lists (key = i * N + j)."""
    new_xi[:, :] = 0.0
    new_psi[:, :] = 0.0
    a = 0
    for b in range(new_keys.shape[0]):
        k = new_keys[b]
        while a < old_keys.shape[0] and old_keys[a] < k:
            a += 1
        if a < old_keys.shape[0] and old_keys[a] == k:
            new_xi[b, 0] = old_xi[a, 0]
            new_xi[b, 1] = old_xi[a, 1]
            new_psi[b, 0] = old_psi[a, 0]
            new_psi[b, 1] = old_psi[a, 1]


# ---------------------------------------------------------------- implicit tangential springs
# Backward Euler, linearised, for the tangential springs of sticking contacts (state 2).  Over a
# step of length h the scalar stretch along t grows by h v_t with the slip rate
#     v_t = g . U + rate * c,   g = (t, -a_i; -t, -a_j) on (U_i, Omega_i; U_j, Omega_j),
#     c = dy t_x + (a_i + a_j)/2  (affine relative velocity and ambient rotation -rate/2),
# and the force on the generalized coordinates is f g with f = -k (xi_t + h v_t), k = kt * ks.
# The part -h k (g . U) g moves to the left-hand side, R + h sum_p k g g^T (symmetric positive
# semi-definite, the pattern of R), and -h k c g joins the strain forcing F_E.  Explicit Euler
# is stable only for h < 2 tau_t (SimConfig.spring_step_cap); this form is stable for any h.


@njit(cache=True, inline="always")
def _tangent_vector(radii, pairs, dx, dy, r, p, lfdem, g):
    """Fill ``g`` (6) for pair p; return (c, ks): the rate coefficient and the spring scale."""
    i = pairs[p, 0]
    j = pairs[p, 1]
    ai = radii[i]
    aj = radii[j]
    tx = -dy[p] / r[p]
    ty = dx[p] / r[p]
    g[0] = tx
    g[1] = ty
    g[2] = -ai
    g[3] = -tx
    g[4] = -ty
    g[5] = -aj
    ks = 0.5 * (ai + aj) if lfdem else 1.0
    return dy[p] * tx + 0.5 * (ai + aj), ks


@njit(cache=True)
def implicit_tangential_stiffness(radii, pairs, dx, dy, r, state, kt, lfdem, h, indptr,
                                  loc_ii, loc_ij, loc_ji, data, F_E):
    """Add ``h kt ks g g^T`` of every sticking contact to R (CSC ``data``, the pattern of
    :func:`fcn_env.hydro.assemble`) and ``-h kt ks c g`` to the strain forcing ``F_E``.
    Returns the number of contacts treated implicitly."""
    g = np.empty(6)
    M = np.empty((6, 6))
    count = 0
    for p in range(pairs.shape[0]):
        if state[p] != 2:
            continue
        count += 1
        i = pairs[p, 0]
        j = pairs[p, 1]
        c, ks = _tangent_vector(radii, pairs, dx, dy, r, p, lfdem, g)
        kh = kt * ks * h
        for a in range(6):
            for b in range(6):
                M[a, b] = kh * g[a] * g[b]
        add_block(data, indptr, i, loc_ii[i], M, 0, 0)
        add_block(data, indptr, j, loc_ii[j], M, 3, 3)
        add_block(data, indptr, i, loc_ij[p], M, 3, 0)  # rows j, cols i
        add_block(data, indptr, j, loc_ji[p], M, 0, 3)  # rows i, cols j
        for a in range(3):
            F_E[3 * i + a] -= kh * c * g[a]
            F_E[3 * j + a] -= kh * c * g[3 + a]
    return count


@njit(cache=True)
def implicit_tangential_virial(radii, pairs, dx, dy, r, state, kt, lfdem, h, U, rate):
    """Virial ``sum dx (x) f t`` (2x2; stress -sym/V) of the implicit part
    ``f = -h kt ks v_t`` of the tangential force (on i) of every sticking contact, for
    velocities ``U`` at shear rate ``rate``."""
    g = np.empty(6)
    S = np.zeros((2, 2))
    for p in range(pairs.shape[0]):
        if state[p] != 2:
            continue
        i = pairs[p, 0]
        j = pairs[p, 1]
        c, ks = _tangent_vector(radii, pairs, dx, dy, r, p, lfdem, g)
        v = rate * c
        for a in range(3):
            v += g[a] * U[3 * i + a] + g[3 + a] * U[3 * j + a]
        f = -kt * ks * h * v
        fx = f * g[0]
        fy = f * g[1]
        S[0, 0] += dx[p] * fx
        S[0, 1] += dx[p] * fy
        S[1, 0] += dy[p] * fx
        S[1, 1] += dy[p] * fy
    return S


# ---------------------------------------------------------------- implicit rolling springs
# The same linearised backward Euler for the rolling springs of frictional contacts below their
# rolling cap (state >= 2, roll_cap 0, stretched).  Over a step h the scalar rolling stretch along t grows
# by h a_ij (Omega_j - Omega_i) (the ambient rotation cancels: no strain forcing), and the
# quasi-force f = kr ks (psi_t + h a_ij (Omega_j - Omega_i)) gives the torques l_i f on i and
# -l_j f on j.  Moved to the left-hand side, its implicit part is
#     c [[l_i, -l_i], [-l_j, l_j]] on (Omega_i, Omega_j),   c = h kr ks a_ij,
# symmetric only for equal levers (the unscaled law, or equal radii).  The factorised SPD solve
# needs a symmetric matrix, so the step uses the mean lever lbar = (l_i + l_j)/2 for both
# torques of the increment, c lbar e e^T with e = (1, -1): a linearly implicit Euler step with an
# approximate Jacobian (a W-method), first-order consistent like the exact one and exact for
# equal levers.  For an isolated pair with isotropic rotational drag it gives the exact relative
# rotation (e^T diag(l) e = 2 lbar); it differs from the exact linearisation by the net torque
# c (l_i - l_j)/2 (Omega_i - Omega_j) of LF-DEM's unequal levers, of order h
# (tests/test_implicit_rolling.py compares both with a dense solve of the exact linearisation).


@njit(cache=True, inline="always")
def _rolling_implicit(state, roll_cap, psi, p):
    """Whether pair p's rolling spring is treated implicitly: frictional, below its cap and
    stretched.  A new spring (zero stretch, zero force) takes its first step explicitly, so an
    inert mu_r, whose every stretched spring is at its cap, never adds stiffness to the solve."""
    return state[p] >= 2 and roll_cap[p] == 0 and (psi[p, 0] != 0.0 or psi[p, 1] != 0.0)


@njit(cache=True)
def implicit_rolling_stiffness(radii, pairs, state, roll_cap, psi, kr, lfdem, h, indptr, loc_ii,
                               loc_ij, loc_ji, data):
    """Add ``h kr ks a_ij lbar e e^T`` of every implicit rolling spring (:func:`_rolling_implicit`)
    to the rotational entries of R (CSC ``data``; levers as in :func:`contact_forces`).
    Returns the number of springs treated implicitly."""
    count = 0
    for p in range(pairs.shape[0]):
        if not _rolling_implicit(state, roll_cap, psi, p):
            continue
        count += 1
        i = pairs[p, 0]
        j = pairs[p, 1]
        ai = radii[i]
        aj = radii[j]
        aij = 2.0 * ai * aj / (ai + aj)
        if lfdem:
            v = kr * h * 0.5 * (ai + aj) * aij * 0.5 * (ai + aj)  # ks = lbar = abar
        else:
            v = kr * h * aij * aij  # ks = 1, l_i = l_j = a_ij
        data[indptr[3 * i + 2] + loc_ii[i] + 2] += v
        data[indptr[3 * j + 2] + loc_ii[j] + 2] += v
        data[indptr[3 * i + 2] + loc_ij[p] + 2] -= v  # row j, column i
        data[indptr[3 * j + 2] + loc_ji[p] + 2] -= v  # row i, column j
    return count
