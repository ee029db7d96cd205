"""Rate control against stress control: impose the mean shear rate a stress-controlled run
measured and compare the mean stress with the imposed one (same kn, set explicitly).

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench/bench_rate.py PHI F0 [STRAIN]

N = 100, sigma/sigma0 = 10, kn = 1e4, disp_max = 2e-3, spring_dt_fraction = None, warm-up 0.5
then STRAIN (default 2) measured in 5 blocks.  Prints <rate>, eta_r of the stress run and
<sigma> +- s.e. of the rate run.
"""

from __future__ import annotations

import os
import sys

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

from fcn_env import SimConfig, Simulator  # noqa: E402
from fcn_env.analysis import block_average  # noqa: E402


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    phi, f0 = float(argv[0]), float(argv[1])
    strain = float(argv[2]) if len(argv) > 2 else 2.0
    cfg = SimConfig(n_particles=100, phi=phi, stress=10.0, seed=3, disp_max=2e-3, kn=1e4,
                    critical_load=f0, spring_dt_fraction=None)
    s = Simulator(cfg)
    s.advance(strain=0.5)
    s.rheology(clear=True)
    g0, t0 = s.strain, s.time
    s.advance(strain=strain)
    rate = (s.strain - g0) / (s.time - t0)
    rh = s.rheology()
    eta = block_average(rh["strain"], rh["eta_r"], 5)[:2]
    r = Simulator(cfg.replace(control="rate", shear_rate=rate))
    r.advance(strain=0.5)
    r.rheology(clear=True)
    r.advance(strain=strain)
    rr = r.rheology()
    sig = block_average(rr["strain"], rr["eta_r"] * rr["shear_rate"], 5)[:2]
    print(f"phi={phi} F0={f0}: stress control <rate>={rate:.4g}, eta_r={eta[0]:.1f} +- "
          f"{eta[1]:.1f}; rate control at that rate: <sigma>/sigma0 = {sig[0]:.2f} +- {sig[1]:.2f}"
          " (imposed 10)")


if __name__ == "__main__":
    main()
