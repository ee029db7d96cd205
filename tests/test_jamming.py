"""Shear jamming is an outcome, not a crash; bad states stop with a diagnosis."""

import numpy as np
import pytest

from fcn_env import SimConfig, SimulationError, Simulator


def test_sample_that_cannot_flow_is_reported_jammed():
    """A tiny imposed stress on a dense frictional packing: the shear rate collapses and the
    simulator reports jamming instead of integrating forever or returning NaN."""
    cfg = SimConfig(n_particles=60, phi=0.83, stress=10.0, mu_s=10.0, critical_load=0.0,
                    seed=2, jam_strain=1e-3, jam_rate=1e-2)
    sim = Simulator(cfg)
    sim.advance(strain=0.05)
    r = sim.advance(strain=0.05)
    if not r["jammed"]:
        pytest.fail(f"expected jamming at phi=0.83, mu_s=10; eta_r={r['eta_r']:.3g}")
    assert np.all(np.isfinite(sim.pos))
    obs = sim.observe()
    assert obs.jammed and obs.shear_rate < cfg.jam_rate * cfg.stress


def test_flowing_sample_is_not_jammed():
    sim = Simulator(SimConfig(n_particles=60, phi=0.70, stress=10.0, seed=2))
    r = sim.advance(strain=0.05)
    assert not r["jammed"] and r["shear_rate"] > 0


def test_blow_up_stops_with_diagnosis():
    # absurdly soft springs at high stress: overlaps exceed the abort threshold
    cfg = SimConfig(n_particles=60, phi=0.78, stress=100.0, kn=5.0, max_overlap_abort=0.05)
    sim = Simulator(cfg)
    with pytest.raises(SimulationError, match=r"overlap .* exceeds max_overlap_abort.*kn"):
        sim.advance(strain=0.5)


@pytest.mark.parametrize("changes", [
    dict(phi=0.80, stress=100.0),
    dict(phi=0.80, critical_load=0.0, mu_s=10.0),
    dict(phi=0.70, mu_r=0.5),
    dict(kn=100_000.0),
], ids=["phi0.80-sigma100", "F0=0-mu_s10", "mu_r0.5", "kn-x10"])
def test_hard_cases_stay_finite_with_small_overlaps(changes):
    """Short versions of the benchmark's hard cases (the 2-strain runs are in
    scripts/bench/bench_sim.py hard): finite state, mean overlap < 0.5% a, max < 5% a."""
    cfg = SimConfig(**{"n_particles": 100, "phi": 0.76, "stress": 10.0, "seed": 4, **changes})
    sim = Simulator(cfg)
    sim.advance(strain=0.03)
    obs = sim.observe()
    assert np.all(np.isfinite(sim.pos)) and np.isfinite(obs.shear_rate)
    assert obs.mean_overlap < 5e-3 and obs.max_overlap < 5e-2
