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

Cells are assigned from positions in the box: :func:`find_pairs` and :func:`pairs_within` wrap
their input first (on a copy), so positions in any periodic image give the pairs of the
wrapped configuration (binning unwrapped positions used to drop pairs, or index outside the
cell arrays).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fcn_env.geometry import check_box_shift, check_disks, min_image, wrapped_positions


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
    """Sorted (i < j, lexicographic) pairs with r < (a_i + a_j)(1 + max_gap/2) + skin.

    ``pos`` may lie in any periodic image (it is wrapped into the box first, on a copy:
    :func:`fcn_env.geometry.wrapped_positions`); NaN/inf positions raise ValueError.
    """
    lx, ly, shift = check_box_shift(box, shift)
    return _find_pairs_in_box(wrapped_positions(pos, (lx, ly), shift),
                              np.ascontiguousarray(radii, dtype=np.float64), lx, ly, shift,
                              max_gap, skin)


def _find_pairs_in_box(pos, radii, lx, ly, shift, max_gap, skin) -> np.ndarray:
    """:func:`find_pairs` of float64 positions already in ``[0, Lx) x [0, Ly)``."""
    n = len(radii)
    if n == 0:
        return np.zeros((0, 2), dtype=np.int64)
    capacity = max(16, 8 * n)
    factor = 1.0 + 0.5 * max_gap
    while True:
        pairs, count = _cell_pairs(pos, radii, lx, ly, shift, factor, float(skin), capacity)
        if count <= capacity:
            break
        capacity = count + 16
    pairs = pairs[:count]
    order = np.argsort(pairs[:, 0] * n + pairs[:, 1], kind="stable")
    return np.ascontiguousarray(pairs[order])


def check_cutoff(radii, box, max_gap) -> float:
    """The largest pair distance of reduced gap ``max_gap``, ``2 a_max (1 + max_gap/2)``
    (units of a), after checking that ``max_gap`` is a finite number > 0 and that the box is at
    least twice that long in x and y (else the minimum image is not unique and pairs are lost:
    the same rule as the simulator's pair list).  Raises ValueError naming the values."""
    try:
        gap = float(max_gap)
    except (TypeError, ValueError):
        gap = float("nan")
    if not (np.isfinite(gap) and gap > 0):
        raise ValueError(f"max_gap={max_gap!r} is invalid: must be a finite number > 0")
    rad = np.asarray(radii, dtype=np.float64)
    lx, ly, _ = check_box_shift(box, 0.0)
    amax = float(rad.max()) if rad.size else 0.0
    cut = 2.0 * amax * (1.0 + 0.5 * gap)
    if min(lx, ly) < 2.0 * cut:
        raise ValueError(
            f"box {lx:.10g} x {ly:.10g} is smaller than twice the graph cut-off 2 * "
            f"{cut:.10g} = {2.0 * cut:.10g} (cut-off = 2 a_max (1 + max_gap/2), a_max={amax!r}, "
            f"max_gap={gap!r}): the minimum image would not be unique and pairs would be "
            "lost; use a box at least that large in x and y, or a smaller max_gap")
    return cut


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

    ``positions`` (N, 2) may lie in any periodic image (box-centred coordinates, unwrapped
    trajectories): they are wrapped into ``[0, Lx) x [0, Ly)`` under Lees–Edwards first (on a
    copy), so the result is that of the wrapped configuration.  Raises ValueError for NaN/inf
    positions, a non-finite ``shift``, ``max_gap`` <= 0 or a box shorter than twice the
    cut-off (:func:`check_cutoff`).
    """
    pos, radii, (lx, ly) = check_disks(positions, radii, box)
    lx, ly, shift = check_box_shift((lx, ly), shift)
    pos = wrapped_positions(pos, (lx, ly), shift)
    check_cutoff(radii, (lx, ly), max_gap)
    max_gap = float(max_gap)
    pairs = _find_pairs_in_box(pos, radii, lx, ly, shift, max_gap, 0.0)
    dx, dy, r, _k = pair_separations(pos, pairs, lx, ly, shift)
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
