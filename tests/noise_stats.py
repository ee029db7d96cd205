"""Statistics of positional noise, shared by the tests of the learning inputs (test_episodes,
test_beyond): displacement samples against iid N(0, sigma^2) per coordinate."""

import numpy as np


def assert_isotropic_gaussian(d, sigma, k=5.0):
    """``d`` (n, 2) displacements (units of a) drawn iid N(0, sigma^2) per coordinate.

    Bounds, ``k`` standard errors each: the per-axis sample standard deviation within
    ``k / sqrt(2 (n - 1))`` (relative) of ``sigma``, each mean within ``k sigma / sqrt(n)`` of 0,
    the x-y correlation within ``k / sqrt(n)`` of 0.  For n >= 400 at k = 5 noise in one axis
    only, sigma split between the axes (sigma / sqrt(2) each, a 29 % error) or the same draw
    for x and y fail.
    """
    d = np.asarray(d, dtype=np.float64).reshape(-1, 2)
    n = len(d)
    np.testing.assert_allclose(d.std(axis=0, ddof=1), sigma, rtol=k / np.sqrt(2 * (n - 1)),
                               err_msg="per-axis standard deviation of the noise")
    mean = d.mean(axis=0)
    assert np.all(np.abs(mean) < k * sigma / np.sqrt(n)), f"noise mean {mean}"
    r = np.corrcoef(d.T)[0, 1]
    assert abs(r) < k / np.sqrt(n), f"x-y correlation of the noise {r}"
