"""Bit-for-bit regression of short trajectories (refactors must not change a single bit).

The reference arrays in ``tests/data/reference_trajectories.npz`` were recorded with the
simulator before the issue-7 reshaping.  Regenerate them only when the physics is meant to change
(and say so in the commit)::

    python tests/test_reference_trajectories.py --regenerate
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

from fcn_env import SimConfig, Simulator

DATA = Path(__file__).parent / "data" / "reference_trajectories.npz"
# spring_dt_fraction=None: the time-step rule the references were recorded with; "euler_cap" is
# the spring time-step cap (recorded when the cap was added)
#: springs="explicit": the stored trajectories predate the implicit springs
BASE = dict(n_particles=100, phi=0.76, stress=10.0, seed=4, disp_max=2e-3, spring_dt_fraction=None,
            springs="explicit")
#: name -> config changes; each run is sheared by STRAIN from its seed's packing
RUNS = {
    "euler": {},
    "pc": dict(integrator="predictor_corrector"),
    "euler_mu_r": dict(mu_r=0.1),
    "pc_mu_r": dict(integrator="predictor_corrector", mu_r=0.1),
    "euler_F0_0": dict(critical_load=0.0),
    "pc_F0_0": dict(integrator="predictor_corrector", critical_load=0.0),
    "euler_cap": dict(spring_dt_fraction=1.0),
}
STRAIN = 0.1


def run(name):
    sim = Simulator(SimConfig(**{**BASE, **RUNS[name]}))
    sim.advance(strain=STRAIN)
    return {"positions": sim.pos.copy(), "angles": sim.angles.copy(),
            "steps": np.array(sim.steps), "strain": np.array(sim.strain),
            "time": np.array(sim.time)}


def regenerate(names=None):
    old = dict(np.load(DATA)) if DATA.exists() else {}
    for name in names or RUNS:
        for k, v in run(name).items():
            old[f"{name}/{k}"] = v
    DATA.parent.mkdir(parents=True, exist_ok=True)
    np.savez(DATA, **old)


@pytest.mark.parametrize("name", list(RUNS))
def test_trajectory_is_bit_identical(name):
    """Final positions, angles, step count, strain and time equal the recorded ones exactly."""
    ref = np.load(DATA)
    got = run(name)
    for k, v in got.items():
        assert np.array_equal(v, ref[f"{name}/{k}"]), f"{name}: {k} differs from the reference"


if __name__ == "__main__":
    if "--regenerate" in sys.argv:
        regenerate([a for a in sys.argv[1:] if not a.startswith("--")] or None)
        print(f"wrote {DATA}")
