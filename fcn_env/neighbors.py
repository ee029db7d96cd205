"""Lees–Edwards-aware cell lists and the Verlet pair list.

A pair (i, j) is *listed* when ``r_ij < (a_i + a_j) * (1 + max_gap / 2) + skin``, i.e. when its
reduced gap ``xi = 2 h / (a_i + a_j)`` is within the lubrication range plus a skin.  The list stays
valid while no pair can have closed the skin: the simulator tracks the non-affine displacement of
every particle and the strain since the last build (affine motion changes a listed pair's
separation by at most ``d_strain * r_list``), see :func:`list_is_stale`.

Cells: a grid of ``nx x ny`` cells no smaller than the largest list distance.  A cell row that wraps
through the y boundary is shifted by the Lees–Edwards offset, so the three candidate columns are
centred on ``x_i - k * shift`` for the image ``k = +-1`` (freud and LAMMPS use the same idea).
Systems too small for a 3 x 3 grid fall back to an all-pairs search.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fcn_env.geometry import min_image


@njit(cache=True, inline="always")
def _add_if_close(pos, radii, i, j, Lx, Ly, shift, factor, skin, out, count):
    """Record (i, j) if r_ij < (a_i + a_j) * factor + skin; returns the new count.

    Counting continues past ``capacity`` (= len(out)) so the caller knows how much room to give.
    """
    dx, dy, _k = min_image(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], Lx, Ly, shift)
    cut = (radii[i] + radii[j]) * factor + skin
    if dx * dx + dy * dy < cut * cut:
        if count < out.shape[0]:
            out[count, 0] = i
            out[count, 1] = j
        count += 1
    return count


@njit(cache=True)
def _cell_pairs(pos, radii, Lx, Ly, shift, factor, skin, capacity):
    """Pairs i < j with r < (a_i + a_j) * factor + skin.  Returns (pairs, count).

    If count > capacity the arrays are truncated and the caller retries with more room.
    """
    n = pos.shape[0]
    amax = radii.max()
    wmin = 2.0 * amax * factor + skin
    nx = int(np.floor(Lx / wmin))
    ny = int(np.floor(Ly / wmin))
    out = np.empty((capacity, 2), dtype=np.int64)
    count = 0
    if nx < 3 or ny < 3:
        for i in range(n):
            for j in range(i + 1, n):
                count = _add_if_close(pos, radii, i, j, Lx, Ly, shift, factor, skin, out, count)
        return out, count
    wx = Lx / nx
    wy = Ly / ny
    ncell = nx * ny
    head = -np.ones(ncell, dtype=np.int64)
    nxt = -np.ones(n, dtype=np.int64)
    for i in range(n):
        cx = min(int(pos[i, 0] / wx), nx - 1)
        cy = min(int(pos[i, 1] / wy), ny - 1)
        c = cy * nx + cx
        nxt[i] = head[c]
        head[c] = i
    for i in range(n):
        cy = min(int(pos[i, 1] / wy), ny - 1)
        for dyc in range(-1, 2):
            row = cy + dyc
            k = 0
            if row < 0:
                row += ny
                k = -1
            elif row >= ny:
                row -= ny
                k = 1
            xs = pos[i, 0] - k * shift
            xs = xs - np.floor(xs / Lx) * Lx
            cstar = min(int(xs / wx), nx - 1)
            for dxc in range(-1, 2):
                col = (cstar + dxc) % nx
                j = head[row * nx + col]
                while j >= 0:
                    if j > i:
                        count = _add_if_close(pos, radii, i, j, Lx, Ly, shift, factor, skin,
                                              out, count)
                    j = nxt[j]
    return out, count


def find_pairs(pos, radii, box, shift, max_gap, skin=0.0) -> np.ndarray:
    """Sorted (i < j, lexicographic) pairs with r < (a_i + a_j)(1 + max_gap/2) + skin."""
    Lx, Ly = float(box[0]), float(box[1])
    n = len(radii)
    capacity = max(16, 8 * n)
    factor = 1.0 + 0.5 * max_gap
    while True:
        pairs, count = _cell_pairs(np.ascontiguousarray(pos, dtype=np.float64),
                                   np.ascontiguousarray(radii, dtype=np.float64),
                                   Lx, Ly, float(shift), factor, float(skin), capacity)
        if count <= capacity:
            break
        capacity = count + 16
    pairs = pairs[:count]
    order = np.argsort(pairs[:, 0] * n + pairs[:, 1], kind="stable")
    return np.ascontiguousarray(pairs[order])


@njit(cache=True)
def pair_separations(pos, pairs, Lx, Ly, shift):
    """(dx, dy, r, k) of r_i - r_j for each listed pair (minimum image, k = y-images crossed)."""
    m = pairs.shape[0]
    dx = np.empty(m)
    dy = np.empty(m)
    r = np.empty(m)
    kk = np.empty(m)
    for p in range(m):
        i = pairs[p, 0]
        j = pairs[p, 1]
        a, b, k = min_image(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], Lx, Ly, shift)
        dx[p] = a
        dy[p] = b
        r[p] = np.sqrt(a * a + b * b)
        kk[p] = k
    return dx, dy, r, kk


def pairs_within(positions, radii, box, shift, max_gap):
    """All pairs with reduced gap xi = 2h/(a_i + a_j) < max_gap (h = r - a_i - a_j).

    Returns ``(pairs (m, 2) int64 with i < j, dx, dy, r)`` where ``(dx, dy) = r_i - r_j`` is the
    Lees–Edwards minimum image.  This is the public entry point for graph builders.
    """
    radii = np.ascontiguousarray(radii, dtype=np.float64)
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    pairs = find_pairs(pos, radii, box, shift, max_gap, skin=0.0)
    dx, dy, r, _k = pair_separations(pos, pairs, float(box[0]), float(box[1]), float(shift))
    # find_pairs uses "<" on the cutoff already; recheck exactly with the reduced gap
    s = radii[pairs[:, 0]] + radii[pairs[:, 1]]
    keep = 2.0 * (r - s) / s < max_gap
    return pairs[keep], dx[keep], dy[keep], r[keep]


def list_is_stale(max_nonaffine_disp: float, strain_since: float, r_list_max: float,
                  skin: float) -> bool:
    """True when some pair may have moved across the skin since the list was built.

    Two particles approach by at most twice the largest non-affine displacement plus the affine
    change of their separation, ``|d strain| * r`` for a pair at distance r <= r_list_max.
    """
    return 2.0 * max_nonaffine_disp + abs(strain_since) * r_list_max > skin
