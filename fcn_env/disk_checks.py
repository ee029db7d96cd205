"""Checks of the disks a :class:`fcn_env.simulator.Simulator` starts from.

* :func:`given_disks` — disks a caller hands to :meth:`fcn_env.simulator.Simulator.from_arrays`:
  their arrays and box (:func:`fcn_env.geometry.check_disks`), at least two of them, a finite
  strain, wrapped into the box with that strain's Lees–Edwards offset, and no pair overlapping
  by more than ``max_overlap_abort`` (:func:`check_overlaps`);
* :func:`check_box` — any box, generated or given, must be at least twice the pair-list range
  (the minimum image is unique only for pairs closer than half the box).

Each raises :class:`fcn_env.config_checks.ConfigError` naming what is wrong.  Lengths are in
units of the small radius a.
"""

from __future__ import annotations

import numpy as np

from fcn_env.config_checks import ConfigError
from fcn_env.geometry import check_disks, lees_edwards_shift, wrap_positions
from fcn_env.neighbors import find_pairs, pair_separations

__all__ = ["given_disks", "check_overlaps", "check_box"]


def given_disks(positions, radii, box, angles, strain, max_overlap_abort):
    """``(positions, radii, box, angles, strain)`` of given disks, checked: positions (N, 2)
    wrapped into the box (copies), radii (N,), ``box = (Lx, Ly)``, the angles (zeros for None,
    else as given) and the strain as a float.

    Positions outside the box re-enter through the sheared boundary with the offset
    ``strain * Ly mod Lx`` of this strain."""
    pos, rad, box = check_disks(positions, radii, box, error=ConfigError)
    if pos.shape[0] < 2:
        raise ConfigError(f"need at least 2 particles, got {pos.shape[0]}")
    if angles is None:
        angles = np.zeros(len(rad))
    if not np.isfinite(strain):
        raise ConfigError(f"strain={strain!r} must be finite")
    shift = lees_edwards_shift(float(strain), box[0], box[1])
    wrap_positions(pos, box[0], box[1], shift)
    check_overlaps(pos, rad, box, shift, max_overlap_abort)
    return pos, rad, box, angles, float(strain)


def check_overlaps(pos, radii, box, shift, limit):
    """Refuse given disks (ConfigError naming the particles) of which a pair overlaps by more
    than ``limit`` (units of a; ``max_overlap_abort``, where a step would abort) or whose centres
    coincide (no contact normal exists)."""
    pairs = find_pairs(pos, radii, box, shift, 0.0)  # r < a_i + a_j
    r = pair_separations(pos, pairs, float(box[0]), float(box[1]), float(shift))[2]
    overlap = radii[pairs[:, 0]] + radii[pairs[:, 1]] - r
    bad = np.nonzero((overlap > limit) | (r == 0.0))[0]
    if len(bad):
        k = bad[np.argmax(overlap[bad])]
        i, j = (int(x) for x in pairs[k])
        what = "their centres coincide" if r[k] == 0.0 else f"centres {r[k]:.4g} a apart"
        raise ConfigError(
            f"positions: particles {i} and {j} overlap by {overlap[k]:.4g} a ({what}), more than "
            f"max_overlap_abort={limit} a; {len(bad)} pair(s) overlap that much. Allowed: "
            f"overlaps <= max_overlap_abort (separate the disks, or raise max_overlap_abort)")


def check_box(box, radii, r_list, lub_max_gap, skin):
    """Refuse a box ``(Lx, Ly)`` smaller than twice the pair-list range ``r_list`` (units of a;
    ``2 a_max (1 + lub_max_gap/2) + skin``, :attr:`fcn_env.pairlist.PairList.r_list`)."""
    if min(box) < 2.0 * r_list:
        raise ConfigError(
            f"box {box[0]:.4g} x {box[1]:.4g} a is smaller than twice the pair-list range "
            f"2 * {r_list:.4g} = {2.0 * r_list:.4g} a (2 a_max (1 + lub_max_gap/2) "
            f"+ skin, a_max={radii.max():g}, lub_max_gap={lub_max_gap}, "
            f"skin={skin}): the minimum image would not be unique; use a larger "
            f"box (more particles or lower phi) or a smaller lub_max_gap / skin")
