"""Why disp_max alone does not converge near jamming: the sticking springs' stability edge.

From one steady-state frame of the phi/sigma study's phi = 0.80, sigma/sigma0 = 10 training
condition (N = 400, mu_s = 0.5, CLM; the frame is taken from the study cache, or sampled if
absent), shear by ``--settle`` strain, then measure over ``--strain`` with several time-step rules:
``disp_max`` alone (``spring_dt_fraction=None``, the old rule) at two disp_max, and the spring
cap (``spring_dt_fraction`` = 1 and 0.5), and the implicit tangential springs
(``springs="implicit"``, no cap) at disp_max 4e-3 ... 5e-4.  Writes ``docs/bench/spring_cap.json`` and prints a
Markdown table: eta_g = sigma/<gamma_dot> over the window, median dt, the cap, steps, CPU s.

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench/bench_spring_cap.py
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fcn_common.fileio import atomic_write_text  # noqa: E402
from fcn_env import Simulator  # noqa: E402
from fcn_gnn.io import read_run  # noqa: E402
from fcn_gnn.sample import ensure_dataset  # noqa: E402
from fcn_gnn.studies import STUDIES  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
#: (label, disp_max, spring_dt_fraction, springs)
RULES = (("disp_max 2e-3, no cap", 2e-3, None, "explicit"),
         ("disp_max 5e-4, no cap", 5e-4, None, "explicit"),
         ("disp_max 2e-3, cap 1.0", 2e-3, 1.0, "explicit"),
         ("disp_max 2e-3, cap 0.5", 2e-3, 0.5, "explicit"),
         ("implicit springs, disp_max 4e-3", 4e-3, None, "implicit"),
         ("implicit springs, disp_max 2e-3", 2e-3, None, "implicit"),
         ("implicit springs, disp_max 1e-3", 1e-3, None, "implicit"),
         ("implicit springs, disp_max 5e-4", 5e-4, None, "implicit"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--condition", default="train_phi0.8_stress10")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--settle", type=float, default=0.005)
    ap.add_argument("--strain", type=float, default=0.01)
    ap.add_argument("--cache-dir", default=os.environ.get("FCN_CACHE", "data/cache"))
    ap.add_argument("--rules", nargs="*", default=[],
                    help="only the rules whose label contains one of these strings")
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "spring_cap.json"))
    a = ap.parse_args(argv)
    cond = next(c for c in STUDIES["phi_sigma"].conditions() if c.name == a.condition)
    samp = dict(cond.sampling)
    mode, n_frames = samp.pop("mode"), samp.pop("n_frames")
    (path,) = ensure_dataset(cond.sim_config(), mode, n_frames, [a.seed], a.cache_dir,
                             progress=False, **samp)
    run = read_run(path)
    fr = run.frames[-1]
    rows = []
    for label, dm, frac, springs in RULES:
        if a.rules and not any(k in label for k in a.rules):
            continue
        cfg = run.config.replace(disp_max=dm, spring_dt_fraction=frac, springs=springs)
        sim = Simulator.from_arrays(cfg, fr.positions, fr.radii, fr.box, strain=fr.strain)
        sim.advance(strain=a.settle)
        sim.rheology(clear=True)
        g0, t0, n0, c0 = sim.strain, sim.time, sim.steps, time.process_time()
        sim.advance(strain=a.strain)
        cpu = time.process_time() - c0
        dt = np.diff(np.concatenate([[t0], sim.rheology(clear=True)["time"]]))
        rows.append(dict(rule=label, disp_max=dm, spring_dt_fraction=frac, springs=springs,
                         eta_g=sim.target_stress * (sim.time - t0) / (sim.strain - g0),
                         dt_median=float(np.median(dt)), dt_cap=float(sim.policy.dt_spring),
                         steps=int(sim.steps - n0), cpu_s=cpu))
    out = dict(run_file=str(path), frame_strain=float(fr.strain), settle=a.settle,
               window=a.strain, rows=rows, date=time.strftime("%Y-%m-%d %H:%M"),
               command="python scripts/bench/bench_spring_cap.py")
    atomic_write_text(Path(a.out), json.dumps(out, indent=1))
    print("| rule | η_g | median dt | spring cap | steps | CPU s |\n|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['rule']} | {r['eta_g']:.0f} | {r['dt_median']:.2e} | {r['dt_cap']:.2e} | "
              f"{r['steps']} | {r['cpu_s']:.1f} |")


if __name__ == "__main__":
    main()
