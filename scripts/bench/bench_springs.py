"""Explicit against implicit springs (tangential, or rolling), measured in one run.

The reference scene of ``scripts/bench/bench_sim.py`` (N = 400, phi = 0.76, sigma/sigma0 = 10,
mu_s = 0.5, CLM, kn = 1e4, seed 1) is warmed by ``--warmup`` strain with the default springs and
saved; from that one state every rule shears ``--strain``, ``--repeats`` times in alternation
(medians reported, so drifting machine load hits every rule alike):

* ``explicit, cap 1.0``: the previous default (explicit Euler springs, dt capped at tau_t);
* ``explicit, no cap``: the old rule (dt from disp_max alone; biased near jamming);
* ``implicit``: ``springs="implicit"`` (the new default with Euler) at several disp_max.

``--scene rolling`` does the same for the rolling springs where they matter most: the mu_r
study's hardest condition (N = 400, phi = 0.70, sigma/sigma0 = 10, mu_s = mu_r = 0.5, CLM,
automatic kn, seed 1; tangential springs implicit throughout), rules ``ROLLING_RULES``.

Writes ``docs/bench/springs.json`` (``springs_rolling.json``) and prints a Markdown table (CPU-s per strain, steps per
strain, factorisations per step, eta_g over the window).  eta_g of one short window from one
state is not a converged viscosity (docs/convergence.md has those): it shows that the rules
follow the same trajectory statistics over the window.

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench/bench_springs.py
    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench/bench_springs.py --scene rolling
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
from fcn_env import SimConfig, Simulator  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
REFERENCE = dict(n_particles=400, phi=0.76, stress=10.0, mu_s=0.5, mu_r=0.0, critical_load=1.0,
                 kn=10_000.0, kt_ratio=0.5, lub_delta=1e-3, lub_max_gap=0.5, integrator="euler",
                 seed=1)
#: label -> SimConfig overrides
RULES = {
    "explicit, cap 1.0, disp_max 1e-3": dict(springs="explicit", spring_dt_fraction=1.0,
                                             disp_max=1e-3),
    "explicit, no cap, disp_max 1e-3": dict(springs="explicit", spring_dt_fraction=None,
                                            disp_max=1e-3),
    "implicit, disp_max 1e-3": dict(springs="implicit", disp_max=1e-3),
    "implicit, disp_max 2e-3": dict(springs="implicit", disp_max=2e-3),
}
#: the rolling scene: the mu_r study's mu_r = 0.5 condition (fcn_gnn.studies)
ROLLING = dict(n_particles=400, phi=0.70, stress=10.0, mu_s=0.5, mu_r=0.5, critical_load=1.0,
               seed=1)
ROLLING_RULES = {
    "explicit rolling, cap 1.0, disp_max 2e-3": dict(rolling_springs="explicit",
                                                     spring_dt_fraction=1.0, disp_max=2e-3),
    "explicit rolling, cap 0.5, disp_max 1e-3": dict(rolling_springs="explicit",
                                                     spring_dt_fraction=0.5, disp_max=1e-3),
    "implicit rolling, disp_max 2e-3": dict(rolling_springs="implicit", disp_max=2e-3),
    "implicit rolling, disp_max 1e-3": dict(rolling_springs="implicit", disp_max=1e-3),
}


def shear(scene, state, overrides, strain):
    sim = Simulator(SimConfig(**scene, **overrides))
    st = {**state, "simulator": {**state["simulator"],
                                 "config": json.dumps(sim.config.to_dict())}}
    sim.load_state_dict(st)
    f0, n0, t0, g0 = sim.solver.n_factor, sim.steps, sim.time, sim.strain
    c0 = time.process_time()
    sim.advance(strain=strain)
    cpu = time.process_time() - c0
    dg = sim.strain - g0
    steps = sim.steps - n0
    return dict(cpu_s_per_strain=cpu / dg, steps_per_strain=steps / dg,
                factors_per_step=(sim.solver.n_factor - f0) / max(steps, 1),
                eta_g=sim.target_stress * (sim.time - t0) / dg,
                # share of the steps each time-step limit bound (Simulator.step_limits)
                step_limits={k: v / max(steps, 1) for k, v in sorted(sim.step_limits.items())})


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--scene", choices=("reference", "rolling"), default="reference")
    ap.add_argument("--warmup", type=float, default=1.0)
    ap.add_argument("--strain", type=float, default=0.3)
    ap.add_argument("--repeats", type=int, default=2)
    ap.add_argument("--phi", type=float, default=None, help="area fraction (default the scene's)")
    ap.add_argument("--seed", type=int, default=None, help="packing seed (default the scene's)")
    ap.add_argument("--only", default=None,
                    help="regular expression: run only the rules whose label matches")
    ap.add_argument("--out", default=None,
                    help="JSON (default docs/bench/springs.json, springs_rolling.json)")
    a = ap.parse_args(argv)
    rolling = a.scene == "rolling"
    scene = dict(ROLLING if rolling else REFERENCE)
    scene.update({k: v for k, v in (("phi", a.phi), ("seed", a.seed)) if v is not None})
    out_path = Path(a.out or ROOT / "docs" / "bench" / ("springs_rolling.json" if rolling
                                                        else "springs.json"))
    load0 = os.getloadavg()[0]
    # the warm-up: the simulator's defaults for the rolling scene, disp_max 1e-3 for the other
    warm = Simulator(SimConfig(**scene, **({} if rolling else dict(disp_max=1e-3))))
    c0 = time.process_time()
    warm.advance(strain=a.warmup)
    warm_cpu = time.process_time() - c0
    state = warm.state_dict()
    import re

    rules = {k: v for k, v in (ROLLING_RULES if rolling else RULES).items()
             if a.only is None or re.search(a.only, k)}
    runs = {k: [] for k in rules}
    for _ in range(a.repeats):
        for label, ov in rules.items():
            runs[label].append(shear(scene, state, ov, a.strain))
            print(label, runs[label][-1], flush=True)
    if warm.jammed:
        print("warning: the warm-up shear-jammed; the rates below are of a jammed sample")
    rows = []
    for label, rs in runs.items():
        row = {"rule": label, **rules[label], "runs": rs}
        for key in ("cpu_s_per_strain", "steps_per_strain", "factors_per_step", "eta_g"):
            row[key] = float(np.median([r[key] for r in rs]))
        rows.append(row)
    base = rows[0]["cpu_s_per_strain"]
    for r in rows:
        r["speedup_vs_explicit_cap"] = base / r["cpu_s_per_strain"]
    out = dict(scene=scene, warmup=a.warmup, warmup_cpu_s=warm_cpu,
               warmup_jammed=bool(warm.jammed), strain=a.strain,
               repeats=a.repeats, rows=rows, load_before=load0, load_after=os.getloadavg()[0],
               date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
               command="python scripts/bench/bench_springs.py " + " ".join(argv or []))
    atomic_write_text(out_path, json.dumps(out, indent=1))
    print(f"wrote {out_path}")
    print("| rule | CPU-s/strain | × vs explicit cap | steps/strain | factorisations/step | η_g |")
    print("|---|---|---|---|---|---|")
    for r in rows:
        print(f"| {r['rule']} | {r['cpu_s_per_strain']:.1f} | {r['speedup_vs_explicit_cap']:.2f} | "
              f"{r['steps_per_strain']:.0f} | {r['factors_per_step']:.2f} | {r['eta_g']:.1f} |")


if __name__ == "__main__":
    main()
