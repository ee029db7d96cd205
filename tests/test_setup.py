"""Configuration validation, packings and Lees–Edwards neighbour search.

Validation: the area a packing covers, counted on a grid, against the target phi; the neighbour
search against brute force.  Consistency check (holds by construction): phi recomputed from the
box that ``box_for`` made from phi.
"""

import math

import numpy as np
import pytest

from fcn_env import ConfigError, SimConfig, Simulator
from fcn_env.geometry import bidisperse_radii, box_for, min_image
from fcn_env.neighbors import find_pairs, pairs_within
from fcn_env.packing import random_packing


@pytest.mark.parametrize("field,value,words", [
    ("phi", 0.9, "area fraction"),
    ("phi", 0.0, "area fraction"),
    ("phi", float("nan"), "finite"),
    ("mu_s", -0.1, "sliding friction"),
    ("mu_r", -1.0, "rolling friction"),
    ("n_particles", 1, "integer >= 2"),
    ("kn", 0.0, "spring constant"),
    ("kn", -5.0, "spring constant"),
    ("integrator", "rk4", "euler"),
    ("control", "strain", "stress"),
    ("stress", float("inf"), "finite"),
    ("critical_load", -1.0, "critical load"),
    ("disp_max", 0.5, "displacement"),
])
def test_bad_config_names_field_value_and_allowed(field, value, words):
    with pytest.raises(ConfigError) as e:
        SimConfig(**{field: value})
    msg = str(e.value)
    assert f"SimConfig.{field}=" in msg and words in msg and repr(value) in msg


def test_unknown_key_is_rejected():
    with pytest.raises(ConfigError, match="unknown SimConfig field.*'phii'"):
        SimConfig.from_dict({"phii": 0.7})


def test_kn_automatic_and_units():
    assert SimConfig(stress=10).kn_value == 10_000
    assert SimConfig(stress=0.1).kn_value == 1000  # never below kn_per_stress * 1
    assert SimConfig(kn=123.0).kt_value == pytest.approx(61.5)


def test_bidisperse_composition():
    r = bidisperse_radii(400, 1.4)
    assert (r == 1).sum() == 265 and (r == 1.4).sum() == 135
    # equal total area of each species within one particle
    assert abs((r == 1).sum() * 1 - (r == 1.4).sum() * 1.96) < 1.96


@pytest.mark.parametrize("n,phi", [(400, 0.70), (400, 0.82), (100, 0.83)])
def test_packing_is_non_overlapping_at_target_phi(n, phi):
    r = bidisperse_radii(n, 1.4)
    box = box_for(r, phi)
    pos = random_packing(r, box, np.random.default_rng(1))
    # consistency check: the box is made from phi by this formula
    assert np.pi * np.sum(r**2) / (box[0] * box[1]) == pytest.approx(phi, rel=1e-12)
    assert len(find_pairs(pos, r, box, 0.0, 0.0)) == 0  # no pair with r < a_i + a_j
    assert np.all((pos >= 0) & (pos < np.array(box)))
    # validation: the area the placed disks cover (periodic), counted at 1000 x 1000 cell
    # centres, is phi.  A lattice count of a disk errs by ~ h^1.5 a^0.5 (h = L/1000 ~ 0.05 a),
    # independently from disk to disk: measured |error| <= 9e-5 relative; bound 5e-4
    assert covered_fraction(pos, r, box) == pytest.approx(phi, rel=5e-4)


def covered_fraction(pos, radii, box, cells=1000):
    """Fraction of the periodic box ``[0, Lx) x [0, Ly)`` covered by the disks, counted at the
    centres of ``cells x cells`` grid cells (each covered point counted once)."""
    lx, ly = box
    hx, hy = lx / cells, ly / cells
    grid = np.zeros((cells, cells), bool)
    for (x, y), a in zip(pos, radii, strict=True):
        i = np.arange(int(np.floor((x - a) / hx)), int(np.ceil((x + a) / hx)) + 1)
        j = np.arange(int(np.floor((y - a) / hy)), int(np.ceil((y + a) / hy)) + 1)
        inside = ((i + 0.5) * hx - x)[:, None] ** 2 + ((j + 0.5) * hy - y)[None, :] ** 2 <= a * a
        grid[np.ix_(i % cells, j % cells)] |= inside
    return float(grid.mean())


def brute_pairs(pos, radii, box, shift, max_gap):
    Lx, Ly = box
    out = {}
    n = len(radii)
    for i in range(n):
        for j in range(i + 1, n):
            d = pos[i] - pos[j]
            k = math.floor(d[1] / Ly + 0.5)
            dy = d[1] - k * Ly
            dx = d[0] - k * shift
            dx -= math.floor(dx / Lx + 0.5) * Lx
            r = math.hypot(dx, dy)
            s = radii[i] + radii[j]
            if 2 * (r - s) / s < max_gap:
                out[(i, j)] = (dx, dy, r)
    return out


@pytest.mark.parametrize("n,shift", [(400, 0.0), (400, 13.37), (400, 40.1), (12, 3.3)])
def test_pairs_within_matches_brute_force_under_lees_edwards(n, shift):
    r = bidisperse_radii(n, 1.4)
    box = box_for(r, 0.7 if n > 20 else 0.3)
    pos = np.random.default_rng(2).uniform(0, 1, (n, 2)) * np.array(box)
    shift = shift % box[0]
    pairs, dx, dy, rr = pairs_within(pos, r, box, shift, 0.5)
    ref = brute_pairs(pos, r, box, shift, 0.5)
    assert {tuple(p) for p in pairs} == set(ref)
    across = 0
    for p, (i, j) in enumerate(pairs):
        np.testing.assert_allclose((dx[p], dy[p], rr[p]), ref[(i, j)], rtol=1e-12, atol=1e-12)
        across += abs(pos[i, 1] - pos[j, 1]) > box[1] / 2
    if n > 20:
        assert across > 0  # the test really exercises the sheared boundary


def test_min_image_counts_boxes():
    dx, dy, k = min_image(1.0, 9.5, 10.0, 10.0, 3.0)
    assert (dx, dy, k) == (pytest.approx(-2.0), pytest.approx(-0.5), 1.0)


def test_from_arrays_validates():
    cfg = SimConfig(n_particles=2, phi=0.1)
    with pytest.raises(ConfigError, match="positions must have shape"):
        Simulator.from_arrays(cfg, np.zeros(4), np.ones(2), (10, 10))
    with pytest.raises(ConfigError, match="NaN"):
        Simulator.from_arrays(cfg, np.full((2, 2), np.nan), np.ones(2), (10, 10))
    with pytest.raises(ConfigError, match="radii"):
        Simulator.from_arrays(cfg, np.zeros((2, 2)), -np.ones(2), (10, 10))
    with pytest.raises(ConfigError, match="box"):
        Simulator.from_arrays(cfg, np.zeros((2, 2)), np.ones(2), (0, 10))
