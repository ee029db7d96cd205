"""Block averages: weights, errors and edge cases."""

import numpy as np
import pytest

from fcn_env import SimConfig, Simulator
from fcn_env.analysis import block_average, steady_state


def test_weighted_mean_of_piecewise_series():
    # value 1 on strain (0, 1], value 3 on (1, 2], sampled with uneven steps
    s = np.concatenate([np.linspace(0, 1, 11), np.linspace(1.01, 2, 1000)])
    v = np.where(s <= 1, 1.0, 3.0)
    mean, se, blocks = block_average(s, v, n_blocks=2)
    np.testing.assert_allclose(blocks, [1.0, 3.0], rtol=0, atol=2e-2)
    assert mean == pytest.approx(2.0, abs=1e-2)
    assert se == pytest.approx(1.0, abs=1e-2)  # std of (1, 3) / sqrt(2)


def test_standard_error_of_independent_blocks():
    rng = np.random.default_rng(0)
    s = np.arange(1, 200_001) * 1e-4
    v = 5.0 + rng.normal(0, 1, s.size)
    mean, se, blocks = block_average(s, v, n_blocks=20)
    # each block averages 10_000 iid samples: SE of the mean ~ 1/sqrt(200_000)
    assert mean == pytest.approx(5.0, abs=5 * 1 / np.sqrt(200_000))
    assert len(blocks) == 20
    # consistency check: the error is that of the block means (ddof = 1)
    assert se == pytest.approx(blocks.std(ddof=1) / np.sqrt(20), rel=1e-12)
    # one series pins se only to ~16 % (20 blocks: relative error 1/sqrt(2 * 19)); the mean of
    # se^2 over R = 2000 series of n = 2000 samples is sigma^2/n to sqrt(2/19/R) = 0.73 %:
    # bound 3 % (4 standard errors; measured 0.998).  ddof = 0 (-5 %) or dividing by
    # sqrt(n_blocks - 1) (+5.3 %) fail.
    R, n = 2000, 2000
    x = rng.normal(0.0, 1.0, (R, n))
    s = np.arange(1, n + 1) * 1e-3
    se2 = np.array([block_average(s, row, n_blocks=20)[1] ** 2 for row in x])
    assert se2.mean() * n == pytest.approx(1.0, rel=0.03)


def test_standard_error_of_correlated_samples():
    """Successive samples correlated (AR(1), rho = 0.9, unit variance): the variance of the mean
    of n samples is (1/n)(1 + rho)/(1 - rho) = 19/n, 19 times what independent samples give.
    Blocks of 1000 samples (correlation length ~ 10) reproduce it up to a bias of ~2 % (the
    O(tau/L) terms); the mean of se^2 over 200 series is known to sqrt(2/19/200) = 2.3 %:
    bound 12 % (measured +1.6 %).  The naive error std(values)/sqrt(n) is off by a factor 19 in se^2."""
    rng = np.random.default_rng(1)
    R, n, rho = 200, 20_000, 0.9
    x = np.empty((R, n))
    x[:, 0] = rng.normal(0.0, 1.0, R)
    e = rng.normal(0.0, np.sqrt(1 - rho**2), (R, n))
    for k in range(1, n):
        x[:, k] = rho * x[:, k - 1] + e[:, k]
    s = np.arange(1, n + 1) * 1e-4
    se2 = np.array([block_average(s, row, n_blocks=20)[1] ** 2 for row in x])
    assert se2.mean() * n / 19.0 == pytest.approx(1.0, rel=0.12)


def test_non_finite_values_are_skipped_and_bad_input_named():
    s = np.linspace(0, 1, 101)
    v = np.ones_like(s)
    v[10] = np.inf
    assert block_average(s, v, 4)[0] == pytest.approx(1.0)
    with pytest.raises(ValueError, match="n_blocks"):
        block_average(s, v, 0)
    with pytest.raises(ValueError, match="equal 1D shapes"):
        block_average(s, v[:-1])


def test_steady_state_of_a_simulation():
    sim = Simulator(SimConfig(n_particles=40, phi=0.7, stress=10.0, seed=1))
    sim.advance(strain=0.06)
    st = steady_state(sim.rheology(), start_strain=0.02, n_blocks=4)
    assert set(st) == {"shear_rate", "eta_r", "Z", "Z_mu"}
    eta, se = st["eta_r"]
    assert eta > 1 and np.isfinite(se)
    with pytest.raises(ValueError, match="start_strain"):
        steady_state(sim.rheology(), start_strain=5.0)


def test_steady_state_starts_at_start_strain():
    """A series starting at strain 0.5 with a transient (100) up to 1.5, then 2 on (1.5, 2.5]
    and 4 on (2.5, 3.5]: from start_strain 1.5 in 4 blocks the mean is 3 and the error
    std(2, 2, 4, 4)/2 = 1/sqrt(3) (1e-9).  Ignoring start_strain, or measuring it from the
    series' first strain (which would start at 2.0), gives other numbers."""
    s = np.arange(3001) / 1000 + 0.5  # exact at 1.5, 2.5 and the block edges
    v = np.where(s <= 1.5, 100.0, np.where(s <= 2.5, 2.0, 4.0))
    rheo = {"strain": s, "time": s / 10, "eta_r": v, "Z": 2 * v}
    st = steady_state(rheo, start_strain=1.5, n_blocks=4)
    assert set(st) == {"eta_r", "Z"}
    assert st["eta_r"][0] == pytest.approx(3.0, rel=1e-9)
    assert st["eta_r"][1] == pytest.approx(1 / np.sqrt(3), rel=1e-9)
    assert st["Z"][0] == pytest.approx(6.0, rel=1e-9)
