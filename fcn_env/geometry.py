"""Lees–Edwards periodic box: the one place that defines minimum image, wrapping and the offset.

Convention: the box is ``[0, Lx) x [0, Ly)``; the periodic image of the box at ``y + Ly`` is
displaced by ``+shift`` in x, where ``shift = strain * Ly`` (mod Lx, :func:`lees_edwards_shift`)
and it moves with velocity ``+shear_rate * Ly`` relative to the box.  Simple shear:
``u_inf = shear_rate * y * x_hat``.

Minimum image (one rounding rule everywhere: ``k = floor(x + 1/2)``): :func:`min_image` for one
separation inside numba kernels, :func:`min_image_array` for NumPy arrays of separations.
Kernels take the box explicitly (``Lx, Ly, shift``) and are numba-compiled.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True, inline="always")
def min_image(dx, dy, Lx, Ly, shift):
    """Lees–Edwards minimum image of a separation (dx, dy) = r_i - r_j.

    Returns (dx, dy, k) where k is the number of boxes crossed in y (the image of j that is
    nearest to i sits k boxes above the box, so its affine velocity is shear_rate * k * Ly higher).
    """
    k = np.floor(dy / Ly + 0.5)
    dy = dy - k * Ly
    dx = dx - k * shift
    dx = dx - np.floor(dx / Lx + 0.5) * Lx
    return dx, dy, k


def min_image_array(d, box, shift):
    """Minimum images of separations ``d`` (m, 2) = r_i - r_j (a new array), same rule as
    :func:`min_image`: ``k = floor(dy/Ly + 1/2)``, ``dy -= k Ly``, ``dx -= k shift``, then x."""
    lx, ly = float(box[0]), float(box[1])
    d = np.array(d, dtype=np.float64, copy=True).reshape(-1, 2)
    k = np.floor(d[:, 1] / ly + 0.5)
    d[:, 1] -= k * ly
    d[:, 0] -= k * shift
    d[:, 0] -= np.floor(d[:, 0] / lx + 0.5) * lx
    return d


def periodic_difference_x(dx, lx):
    """``dx`` brought into [-Lx/2, Lx/2) (e.g. to compare two runs' positions in one box)."""
    return dx - np.floor(dx / lx + 0.5) * lx


def lees_edwards_shift(strain, Lx, Ly) -> float:
    """Offset of the image above the box, ``strain * Ly`` reduced into [0, Lx)."""
    return float(np.fmod(strain * Ly, Lx) % Lx)


@njit(cache=True)
def wrap_positions(pos, Lx, Ly, shift):
    """Bring positions back into the box ``[0, Lx) x [0, Ly)`` in place, applying the
    Lees–Edwards shift.

    A disk that leaves through the top (y >= Ly) re-enters at y - Ly with x - shift; one that
    is ``ky`` boxes above (below: ky < 0) moves by ``(-ky * shift, -ky * Ly)`` and then by whole
    boxes in x.  Positions already in the box are returned unchanged (bit for bit), so the
    wrap is idempotent.  Round-off is corrected with the x shift that goes with it: a
    coordinate that would land on the upper edge counts as one more box crossed.
    Positions only are changed: velocities are stored as non-affine, which are continuous
    across the boundary.
    """
    n = pos.shape[0]
    for i in range(n):
        y = pos[i, 1]
        ky = np.floor(y / Ly)
        y = y - ky * Ly
        if y >= Ly:
            y -= Ly
            ky += 1.0
        elif y < 0.0:
            y += Ly
            ky -= 1.0
            if y >= Ly:  # -tiny + Ly rounded up to Ly: the point is on the lower edge
                y = 0.0
                ky += 1.0
        pos[i, 1] = y
        x = pos[i, 0]
        if ky != 0.0:
            x -= ky * shift
        x = x - np.floor(x / Lx) * Lx
        if x >= Lx:
            x -= Lx
        elif x < 0.0:
            x += Lx
            if x >= Lx:
                x = 0.0
        pos[i, 0] = x


def wrapped_positions(positions, box, shift, name: str = "positions") -> np.ndarray:
    """A new float64 (N, 2) array of ``positions`` brought into ``[0, Lx) x [0, Ly)`` under
    Lees–Edwards (:func:`wrap_positions`): the entrance of every public function that takes
    users' positions (any periodic image, e.g. box-centred coordinates).

    Raises ValueError naming ``name`` when the array is not (N, 2) or holds NaN/inf, and when
    ``box`` or ``shift`` is not finite (:func:`check_box_shift`).
    """
    lx, ly, shift = check_box_shift(box, shift)
    pos = np.array(positions, dtype=np.float64, copy=True)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise ValueError(f"{name} must have shape (N, 2), got {pos.shape}")
    _check_finite_positions(pos, name, ValueError)
    wrap_positions(pos, lx, ly, shift)
    return pos


def check_box_shift(box, shift, error=ValueError) -> tuple[float, float, float]:
    """``(Lx, Ly, shift)`` as floats; raises ``error`` naming the value when the box is not two
    positive finite lengths or the Lees–Edwards shift is not a finite number (units of a)."""
    b = np.asarray(box, dtype=np.float64)
    if b.shape != (2,) or not np.all(np.isfinite(b)) or np.any(b <= 0):
        raise error(f"box must be (Lx, Ly) with positive finite entries, got {box!r}")
    try:
        s = float(shift)
    except (TypeError, ValueError):
        raise error(f"shift={shift!r} is invalid: must be a finite number (the Lees-Edwards "
                    "offset of the image above the box, units of a)") from None
    if not np.isfinite(s):
        raise error(f"shift={shift!r} is invalid: must be a finite number (the Lees-Edwards "
                    "offset of the image above the box, units of a)")
    return float(b[0]), float(b[1]), s


def _check_finite_positions(pos, name, error):
    bad = ~np.all(np.isfinite(pos), axis=1)
    if np.any(bad):
        i = int(np.argmax(bad))
        raise error(f"{name} contain NaN or inf: {int(bad.sum())} of {len(pos)} particle(s), "
                    f"first particle {i} at {pos[i].tolist()}; every coordinate must be finite")


def half_turn(pos, box, shift) -> np.ndarray:
    """Positions rotated by 180 degrees about the origin, wrapped back into the box (a new
    float64 array).

    The half-turn ``r -> -r`` maps simple shear ``u = shear_rate * y * x_hat`` onto itself and
    a Lees-Edwards box with offset ``shift`` onto one with the same offset (the image above,
    at ``+shift``, becomes the image below, at ``-shift``), so the rotated configuration is
    another state of the same flow: pair gaps are unchanged and every separation changes
    sign.  Labels that depend on the state alone (frictional contacts, the FCN) are carried
    over unchanged, particle by particle.
    """
    out = -np.array(pos, dtype=np.float64, copy=True).reshape(-1, 2)
    wrap_positions(out, float(box[0]), float(box[1]), float(shift))
    return out


def box_for(radii: np.ndarray, phi: float, aspect: float = 1.0) -> tuple[float, float]:
    """Box (Lx, Ly) holding disks of the given radii at area fraction phi, Ly = aspect * Lx."""
    area = float(np.pi * np.sum(radii**2))
    Lx = np.sqrt(area / (phi * aspect))
    return float(Lx), float(aspect * Lx)


def bidisperse_radii(n: int, size_ratio: float) -> np.ndarray:
    """Radii 1 and size_ratio with equal total area of each species (small ones first).

    N_small / N_large = size_ratio**2 (1.96 for 1.4: 265 small, 135 large for N = 400).
    """
    n_small = int(round(n * size_ratio**2 / (1.0 + size_ratio**2)))
    n_small = min(max(n_small, 1 if n > 1 else n), n)
    if size_ratio == 1.0:
        n_small = n
    radii = np.ones(n)
    radii[n_small:] = size_ratio
    return radii


def check_disks(positions, radii, box, error=ValueError):
    """Validated float64 copies of (positions (N, 2), radii (N,), box (Lx, Ly)).

    Raises ``error`` naming the argument and what is allowed.
    """
    pos = np.ascontiguousarray(positions, dtype=np.float64)
    rad = np.ascontiguousarray(radii, dtype=np.float64)
    if pos.ndim != 2 or pos.shape[1] != 2:
        raise error(f"positions must have shape (N, 2), got {pos.shape}")
    if rad.shape != (pos.shape[0],):
        raise error(f"radii must have shape ({pos.shape[0]},), got {rad.shape}")
    _check_finite_positions(pos, "positions", error)
    if not np.all(np.isfinite(rad)) or np.any(rad <= 0):
        raise error("radii must be finite and > 0")
    lx, ly, _ = check_box_shift(box, 0.0, error)
    return pos, rad, (lx, ly)
