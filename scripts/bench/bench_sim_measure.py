"""How the simulator benchmarks of bench_sim.py measure and record: a warmed simulator, the
same state under another solver, the CPU time and counters of a strain window (``measure``
in blocks, ``measure_steps`` in one piece with the split of a step), and ``save`` of a
section's ``docs/bench/<name>.json`` with its ``_meta`` record.

CPU time is ``time.process_time`` of this process; ms are per simulator step, s per unit
strain.
"""

from __future__ import annotations

import json
import platform
import sys
import time
from pathlib import Path

import numpy as np

from fcn_common.fileio import atomic_write_text
from fcn_env import Simulator
from fcn_env.analysis import block_average

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench_sim_pages
from bench_sim_pages import OUT  # noqa: E402


def save(name, data):
    """Write ``docs/bench/<name>.json`` (atomically) with a ``_meta`` record: Python, machine,
    date and the command line of this call."""
    OUT.mkdir(parents=True, exist_ok=True)
    data["_meta"] = {"python": platform.python_version(), "machine": platform.machine(),
                     "date": time.strftime("%Y-%m-%d %H:%M"), "command": " ".join(sys.argv)}
    atomic_write_text(OUT / f"{name}.json", json.dumps(data, indent=1, default=float))
    print(f"wrote {OUT / name}.json", flush=True)


def measure(sim, strain, n_blocks=5):
    """Shear by ``strain`` in blocks; CPU time, steps and phase timings per block."""
    for k in sim.timings:
        sim.timings[k] = 0.0
    sim.rheology(clear=True)
    f0, s0, c0 = sim.solver.n_factor, sim.solver.n_solve, sim.solver.cg_iters
    ft0 = sim.solver.factor_time
    steps0 = sim.steps
    cpu = []
    steps = []
    jammed = False
    for _ in range(n_blocks):
        t = time.process_time()
        st = sim.steps
        r = sim.advance(strain=strain / n_blocks)
        cpu.append(time.process_time() - t)
        steps.append(sim.steps - st)
        if r["jammed"]:
            jammed = True
            break
    d_strain = strain / n_blocks
    n = sim.steps - steps0
    rh = sim.rheology()
    eta = block_average(rh["strain"], rh["eta_r"])
    zmu = block_average(rh["strain"], rh["Z_mu"])
    z = block_average(rh["strain"], rh["Z"])
    cpu_per_strain = np.array(cpu) / d_strain
    return {
        "cpu_s_per_strain_median": float(np.median(cpu_per_strain)),
        "cpu_s_per_strain_blocks": cpu_per_strain.tolist(),
        "steps_per_strain_median": float(np.median(np.array(steps) / d_strain)),
        "ms_per_step": float(1e3 * sum(cpu) / max(n, 1)),
        "phase_ms_per_step": {k: 1e3 * v / max(n, 1) for k, v in sim.timings.items()},
        "factorization_ms_per_step": 1e3 * (sim.solver.factor_time - ft0) / max(n, 1),
        "factorizations_per_step": (sim.solver.n_factor - f0) / max(n, 1),
        "cg_iterations_per_solve": (sim.solver.cg_iters - c0) / max(sim.solver.n_solve - s0, 1),
        "eta_r": eta[:2], "Z_mu": zmu[:2], "Z": z[:2], "steps": n, "jammed": jammed,
    }


def with_solver(sim, mode, **changes):
    """A loaded simulator switched to another solver mode / config values (benchmarks only):
    every piece built from the config follows the new values, the solver starts fresh."""
    return sim.reconfigured(solver=mode, **changes)


def warm(cfg, strain):
    """A simulator of ``cfg`` sheared from its random packing by ``strain``."""
    sim = Simulator(cfg)
    sim.advance(strain=strain)
    return sim


def measure_steps(sim, strain):
    """Counters and the split of a step over ``strain``: CPU (process) and wall time per step,
    steps per strain, factorisations and CG iterations per step, pair-list rebuilds per
    strain, phase CPU ms per step (the solve split into factorisation and the rest)."""
    for k in sim.timings:
        sim.timings[k] = 0.0
    s = sim.solver
    c0 = (s.n_factor, s.n_solve, s.cg_iters, s.cg_failures, s.n_pattern, s.factor_time)
    st0, g0 = sim.steps, sim.strain
    t, w = time.process_time(), time.perf_counter()
    r = sim.advance(strain=strain)
    cpu, wall = time.process_time() - t, time.perf_counter() - w
    n = max(sim.steps - st0, 1)
    g = max(sim.strain - g0, 1e-300)
    ph = {k: 1e3 * v / n for k, v in sim.timings.items()}
    fact = 1e3 * (s.factor_time - c0[5]) / n
    split = {"list": ph["neighbors"], "contacts": ph["contacts"], "assembly": ph["assembly"],
             "factorisation": fact, "solves": ph["solve"] - fact,
             "stress and integration": ph["stress"] + ph["integrate"]}
    split["other (Python)"] = 1e3 * cpu / n - sum(split.values())
    return {"ms_per_step": 1e3 * cpu / n, "wall_ms_per_step": 1e3 * wall / n,
            "cpu_s_per_strain": cpu / g, "wall_s_per_strain": wall / g,
            "steps": sim.steps - st0, "strain": sim.strain - g0, "steps_per_strain": n / g,
            "factorizations_per_step": (s.n_factor - c0[0]) / n,
            "cg_iterations_per_step": (s.cg_iters - c0[2]) / n,
            "cg_iterations_per_solve": (s.cg_iters - c0[2]) / max(s.n_solve - c0[1], 1),
            "cg_failures": s.cg_failures - c0[3],
            "list_rebuilds_per_strain": (s.n_pattern - c0[4]) / g,
            "split_ms_per_step": split, "backend": s.backend_used, "jammed": bool(r["jammed"])}
