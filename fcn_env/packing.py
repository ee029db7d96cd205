"""Random non-overlapping bidisperse packings by growing disks and relaxing overlaps.

Random sequential addition stalls near phi ~ 0.55, far below the paper's phi = 0.80.  We place
disks uniformly at random, then inflate their radii in stages from a dilute value to the target
(times ``1 + margin``), removing overlaps after each stage with FIRE minimisation of the harmonic
overlap energy ``sum 1/2 overlap^2`` (Bitzek et al. 2006).  The result has every gap >= 0 with the
true radii.  Random bidisperse disks jam near phi_J ~ 0.84, so the generator is asked for at
most 0.85 and reports failure (instead of returning overlapping disks) if it cannot finish.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from fcn_env.geometry import min_image, wrap_positions
from fcn_env.neighbors import find_pairs


class PackingError(RuntimeError):
    """The generator could not remove all overlaps (phi too close to jamming)."""


@njit(cache=True)
def _fire(pos, radii, pairs, Lx, Ly, tol, max_iter, max_disp):
    """FIRE on the overlap energy with a fixed pair list.

    Stops when the largest overlap < tol, after max_iter iterations, or when some particle has
    moved more than max_disp (the caller then rebuilds the pair list).  Returns (iters, max_overlap).
    """
    n = pos.shape[0]
    m = pairs.shape[0]
    v = np.zeros((n, 2))
    f = np.zeros((n, 2))
    start = pos.copy()
    dt = 0.05
    dtmax = 0.5
    alpha = 0.1
    npos = 0
    worst = 0.0
    for it in range(max_iter):
        f[:] = 0.0
        worst = 0.0
        for p in range(m):
            i = pairs[p, 0]
            j = pairs[p, 1]
            dx, dy, _k = min_image(pos[i, 0] - pos[j, 0], pos[i, 1] - pos[j, 1], Lx, Ly, 0.0)
            r = np.sqrt(dx * dx + dy * dy)
            ov = radii[i] + radii[j] - r
            if ov > 0.0 and r > 0.0:
                if ov > worst:
                    worst = ov
                fx = ov * dx / r
                fy = ov * dy / r
                f[i, 0] += fx
                f[i, 1] += fy
                f[j, 0] -= fx
                f[j, 1] -= fy
        if worst < tol:
            return it, worst
        power = 0.0
        vn = 0.0
        fn = 0.0
        for i in range(n):
            power += f[i, 0] * v[i, 0] + f[i, 1] * v[i, 1]
            vn += v[i, 0] ** 2 + v[i, 1] ** 2
            fn += f[i, 0] ** 2 + f[i, 1] ** 2
        vn = np.sqrt(vn)
        fn = np.sqrt(fn)
        if power > 0.0:
            if fn > 0.0:
                for i in range(n):
                    v[i, 0] = (1.0 - alpha) * v[i, 0] + alpha * vn * f[i, 0] / fn
                    v[i, 1] = (1.0 - alpha) * v[i, 1] + alpha * vn * f[i, 1] / fn
            npos += 1
            if npos > 5:
                dt = min(dt * 1.1, dtmax)
                alpha *= 0.99
        else:
            v[:] = 0.0
            dt *= 0.5
            alpha = 0.1
            npos = 0
        moved = 0.0
        for i in range(n):
            v[i, 0] += f[i, 0] * dt
            v[i, 1] += f[i, 1] * dt
            pos[i, 0] += v[i, 0] * dt
            pos[i, 1] += v[i, 1] * dt
            d = (pos[i, 0] - start[i, 0]) ** 2 + (pos[i, 1] - start[i, 1]) ** 2
            if d > moved:
                moved = d
        if np.sqrt(moved) > max_disp:
            return it + 1, worst
    return max_iter, worst


def relax_overlaps(pos, radii, box, tol=1e-9, max_iter=200_000, skin=0.5):
    """Remove overlaps of ``radii`` in place (no Lees–Edwards shift).  Returns max overlap."""
    Lx, Ly = box
    done = 0
    worst = np.inf
    while done < max_iter:
        wrap_positions(pos, Lx, Ly, 0.0)
        pairs = find_pairs(pos, radii, box, 0.0, 0.0, skin=skin)
        it, worst = _fire(pos, radii, pairs, Lx, Ly, tol, min(20_000, max_iter - done), 0.5 * skin)
        done += max(it, 1)
        if worst < tol:
            break
    wrap_positions(pos, Lx, Ly, 0.0)
    return worst


def random_packing(radii: np.ndarray, box: tuple[float, float], rng: np.random.Generator,
                   margin: float = 1e-3, stages: int = 12) -> np.ndarray:
    """Positions (N, 2) of non-overlapping disks with the given radii in the box.

    Disks are grown to ``radii * (1 + margin)`` so that the returned packing has strictly
    positive gaps with the true radii.
    """
    radii = np.asarray(radii, dtype=np.float64)
    Lx, Ly = box
    n = len(radii)
    phi = np.pi * np.sum(radii**2) / (Lx * Ly)
    pos = np.column_stack([rng.uniform(0, Lx, n), rng.uniform(0, Ly, n)])
    phi_start = min(0.4, phi)
    s_start = np.sqrt(phi_start / phi)
    # slower growth packs denser before jamming: retry with more stages near phi_J
    for n_stages in (stages, 4 * stages, 16 * stages):
        start = pos.copy()
        for s in np.linspace(s_start, 1.0 + margin, n_stages):
            relax_overlaps(pos, radii * s, box, tol=1e-6 * s)
        worst = relax_overlaps(pos, radii * (1.0 + margin), box, tol=1e-12)
        # verify with the true radii: every gap must be positive
        pairs = find_pairs(pos, radii, box, 0.0, 0.0, skin=0.0)
        if worst <= 1e-9 and len(pairs) == 0:
            break
        pos = start
    if worst > 1e-9 or len(pairs) > 0:
        raise PackingError(
            f"could not remove overlaps at phi={phi:.4f} (largest overlap {worst:.3g} a, "
            f"{len(pairs)} overlapping pairs); random bidisperse disks jam near phi ~ 0.84")
    return pos
