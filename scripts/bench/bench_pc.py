"""Predictor–corrector against Euler: order on smooth and full scenes, spring stiffness, rheology.

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench/bench_pc.py [--seeds 1,2]

Writes ``docs/bench/predictor_corrector.json`` and prints the tables of the
predictor–corrector page, docs/benchmarks/simulator_predictor_corrector.md (written from
docs/bench/sections/10_predictor_corrector.md).  About 5 CPU-minutes.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from dataclasses import fields
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402
import scipy.sparse.linalg as spla  # noqa: E402

from fcn_common.fileio import atomic_write_text  # noqa: E402
from fcn_env import SimConfig, Simulator, contacts  # noqa: E402
from fcn_env.geometry import periodic_difference_x  # noqa: E402
from fcn_env.neighbors import pair_separations  # noqa: E402

OUT = Path(__file__).resolve().parents[2] / "docs" / "bench" / "predictor_corrector.json"
DMS = (4e-3, 2e-3, 1e-3, 5e-4, 2.5e-4)
#: the time-step rule without a spring cap, where the SimConfig has one
NO_CAP = ({"spring_dt_fraction": None}
          if "spring_dt_fraction" in {f.name for f in fields(SimConfig)} else {})


def run_for_time(cfg, state, T):
    """Advance a copy of ``state`` by time T; also count changes of the lubricating-pair set
    (coefficients jump at the cutoff xi_max) and the largest number of contacts."""
    s = Simulator(cfg)
    s.load_state_dict(state)
    t0, events, last, contacts_max = s.time, 0, None, 0
    while s.time < t0 + T - 1e-15:
        s.step(dt_limit=t0 + T - s.time)
        lub = set(s.pairlist.keys[s.pairlist.buf.coef[:, 0] != 0].tolist())
        events += last is not None and lub != last
        last = lub
        contacts_max = max(contacts_max, int(np.count_nonzero(s.pairlist.buf.cstate > 0)))
    return s, events, contacts_max


def order_study(base, T, warm):
    w = Simulator(base)
    if warm:
        w.advance(strain=warm)
    state = w.state_dict()
    ref, ev, cm = run_for_time(base.replace(integrator="predictor_corrector", disp_max=1e-5),
                               state, T)
    out = {"time": T, "reference_steps": ref.steps - w.steps, "lubrication_events": ev,
           "max_contacts": cm, "runs": {}}
    for integ in ("euler", "predictor_corrector"):
        rows = []
        for dm in DMS:
            s, ev, cm = run_for_time(base.replace(integrator=integ, disp_max=dm), state, T)
            d = periodic_difference_x(s.pos - ref.pos, s.Lx)
            rows.append({"disp_max": dm, "steps": s.steps - w.steps,
                         "error": float(np.sqrt((d**2).sum(1)).max()),
                         "lubrication_events": ev, "max_contacts": cm})
        errs = np.array([r["error"] for r in rows])
        out["runs"][integ] = {"rows": rows,
                              "orders": np.log2(errs[:-1] / errs[1:]).tolist()}
    return out


def spring_rates(cfg, warm):
    """Relaxation rate lambda_t = -d(slip)/d(stretch) of sticking tangential springs, from the
    assembled resistance matrix (all neighbours included), against the time step taken."""
    s = Simulator(cfg)
    s.advance(strain=warm)
    s.rheology(clear=True)
    s.advance(strain=0.05)
    dts = np.diff(s.rheology()["time"])
    s.observe()
    dx, dy, r, _ = pair_separations(s.pos, s.pairlist.pairs, s.Lx, s.Ly, s.shift)
    lu = spla.splu(s.solver.matrix(s.pairlist.buf.data).tocsc())
    m = len(s.pairlist.pairs)

    def forces(xi):
        F = np.zeros(3 * s.n)
        scratch = [np.zeros(m), np.zeros((m, 2)), np.zeros((m, 2)), np.zeros(m, np.int8),
                   np.zeros(m, np.int8), np.zeros((2, 2))]
        contacts.contact_forces(s.radii, s.pairlist.pairs, dx, dy, r, xi, s.state.psi.copy(), s.kn, s.kt,
                                s.kr, 1e12, 0.0, cfg.critical_load, True, False,
                                cfg.contact_law == "lfdem", F, *scratch)
        return F

    sticking = np.nonzero(s.pairlist.buf.cstate == 2)[0]
    F0 = forces(s.state.xi.copy())
    rates = []
    for p in sticking:
        t = np.array([-dy[p], dx[p]]) / r[p]
        xi = s.state.xi.copy()
        xi[p] += 1e-6 * t
        dU = lu.solve(forces(xi) - F0)
        slip, roll = np.zeros((m, 2)), np.zeros((m, 2))
        contacts.contact_velocities(s.radii, s.pairlist.pairs, dx, dy, r, np.full(m, 2, np.int8), dU,
                                    0.0, True, False, slip, roll)
        rates.append(-(slip[p] @ t) / 1e-6)
    rates = np.array(rates)
    return {"n_sticking": len(rates), "rate_median": float(np.median(rates)),
            "rate_max": float(rates.max()), "explicit_limit_2_over_max": float(2 / rates.max()),
            "dt_median": float(np.median(dts)), "dt_p90": float(np.percentile(dts, 90)),
            "dt_stable_normal": float(s.policy.dt_stable)}


def rheology(base, seed, dm, integ, cap):
    cfg = base.replace(seed=seed, disp_max=dm, integrator=integ, **({} if cap else NO_CAP))
    w = Simulator(base.replace(seed=seed, disp_max=1e-3, **NO_CAP))
    w.advance(strain=0.5)
    s = Simulator(cfg)
    s.load_state_dict(w.state_dict())
    g0, t0, st0 = s.strain, s.time, s.steps
    sliding, fric = [], []
    c = time.process_time()
    while s.strain < g0 + 1.0:
        s.step(strain_goal=g0 + 1.0)
        sliding.append(np.count_nonzero(s.pairlist.buf.cstate == 3))
        fric.append(np.count_nonzero(s.pairlist.buf.cstate >= 2))
    return {"seed": seed, "disp_max": dm, "integrator": integ, "spring_cap": cap,
            "eta_r": float(base.stress * (s.time - t0) / (s.strain - g0)),
            "sliding": float(np.mean(sliding)), "frictional": float(np.mean(fric)),
            "steps": s.steps - st0, "cpu_s": time.process_time() - c}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seeds", default="1,2")
    args = ap.parse_args(argv)
    seeds = [int(x) for x in args.seeds.split(",")]
    out = {"command": " ".join(sys.argv), "date": time.strftime("%Y-%m-%d %H:%M")}
    smooth = SimConfig(n_particles=100, phi=0.4, stress=10.0, seed=3, mu_s=0.0, solver="direct",
                       **NO_CAP)
    out["order_smooth"] = order_study(smooth, 0.002, 0.0)
    out["order_smooth_long"] = order_study(smooth, 0.01, 0.0)
    full = SimConfig(n_particles=100, phi=0.76, stress=10.0, seed=3, kn=1e4, solver="direct",
                     **NO_CAP)
    out["order_full"] = order_study(full, 0.03, 0.5)
    out["spring_rates"] = spring_rates(full.replace(solver="auto", disp_max=1e-3), 0.5)
    base = SimConfig(n_particles=100, phi=0.76, stress=10.0, kn=1e4)
    rows = []
    for seed in seeds:
        for dm in (2e-3, 1e-3, 5e-4):
            for integ in ("euler", "predictor_corrector"):
                rows.append(rheology(base, seed, dm, integ, cap=False))
                print(rows[-1], flush=True)
        if NO_CAP:
            for integ in ("euler", "predictor_corrector"):
                rows.append(rheology(base, seed, 1e-3, integ, cap=True))
                print(rows[-1], flush=True)
    out["rheology"] = rows
    atomic_write_text(OUT, json.dumps(out, indent=1, default=float))
    for k in ("order_smooth", "order_smooth_long", "order_full"):
        o = out[k]
        print(f"\n{k}: time {o['time']}, reference steps {o['reference_steps']}, lubrication-set "
              f"changes {o['lubrication_events']}, max contacts {o['max_contacts']}")
        for integ, v in o["runs"].items():
            print(f"  {integ:20s} errors " + " ".join(f"{r['error']:.2e}" for r in v["rows"])
                  + "  orders " + " ".join(f"{x:.2f}" for x in v["orders"]))
    print("\nspring rates", out["spring_rates"])
    print(f"wrote {OUT}")


if __name__ == "__main__":
    main()
