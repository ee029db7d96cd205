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
    assert se == pytest.approx(1 / np.sqrt(200_000), rel=0.5)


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
