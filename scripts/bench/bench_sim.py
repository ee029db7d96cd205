"""Simulator benchmarks: speed, speed against error, rheology curves and hard cases.

Each section writes ``docs/bench/<section>.json``; ``report`` turns them into
``docs/benchmarks/simulator.md`` and the plots in ``docs/benchmarks/figures/``.  Run on an otherwise idle machine::

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench/bench_sim.py reference
    ... scaling | convergence | rheology | hard | all
    python scripts/bench/bench_sim.py report

The scaling benchmark (issue 20) takes ``--sizes 400,1600,6400 --phis 0.80 --variants
default,qdldl --repeats 2 --state-dir DIR --tag threads2``; ``scaling-report`` rewrites only its
section of docs/benchmarks/simulator.md; ``ordering`` compares CHOLMOD's AMD with METIS (pymetis).

CPU time is ``time.process_time`` of this process (one thread); medians are over blocks of
strain inside one run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from functools import partial
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fcn_common.fileio import atomic_write_text  # noqa: E402
from fcn_env import SimConfig, SimulationError, Simulator  # noqa: E402
from fcn_env.analysis import block_average  # noqa: E402
from fcn_env.geometry import periodic_difference_x  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "docs" / "bench"
DOCS = ROOT / "docs" / "benchmarks"
PAGE = DOCS / "simulator.md"
FIG = DOCS / "figures"

REFERENCE = dict(n_particles=400, phi=0.76, stress=10.0, mu_s=0.5, mu_r=0.0, critical_load=1.0,
                 kn=10_000.0, kt_ratio=0.5, lub_delta=1e-3, lub_max_gap=0.5, disp_max=1e-3,
                 integrator="euler", seed=1)


def save(name, data):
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
    sim = Simulator(cfg)
    sim.advance(strain=strain)
    return sim


# ----------------------------------------------------------------------------- sections
def sec_reference(args):
    cfg = SimConfig(**REFERENCE)
    t = time.process_time()
    sim = warm(cfg, 1.0)
    warm_cpu = time.process_time() - t
    out = {"config": cfg.to_dict(), "warmup_cpu_s": warm_cpu, "strain": args.strain,
           "warmup": args.warmup, "variant_strain": args.variant_strain}
    state = OUT / "reference_state.h5"
    sim.save(state)
    out["reference"] = measure(sim, args.strain)
    # the same state with a fresh factorisation every step (the factor-reuse gain)
    d = with_solver(Simulator.load(state), "direct")
    out["direct_solver"] = measure(d, min(0.2, args.strain), n_blocks=2)
    # factorisation floor: one qdldl update of the reference matrix
    import qdldl

    A = sim.solver.matrix(sim.pairlist.buf.data)
    qd = qdldl.Solver(A)
    ts = []
    for _ in range(50):
        t0 = time.perf_counter()
        qd.update(A)
        ts.append(time.perf_counter() - t0)
    out["factorization_ms_median"] = 1e3 * float(np.median(ts))
    out["matrix"] = {"n": int(A.shape[0]), "nnz": int(A.nnz),
                     "nnz_L": int(qd.factors()[0].nnz)}
    if args.no_variants and _load("reference"):
        out["variants"] = _load("reference")["variants"]
        save("reference", out)
        return
    variants = {
        "phi=0.70": dict(phi=0.70),
        "phi=0.80": dict(phi=0.80),
        "sigma=100": dict(stress=100.0, kn=100_000.0),
        "mu_r=0.1 (rolling on)": dict(mu_r=0.1),
        "F0=0 (no CLM branch)": dict(critical_load=0.0),
        "mu_s=0 (frictionless)": dict(mu_s=0.0),
        "predictor_corrector": dict(integrator="predictor_corrector"),
    }
    out["variants"] = {}
    for name, ch in variants.items():
        print("variant", name, flush=True)
        try:
            s = warm(cfg.replace(**ch), args.warmup)
            out["variants"][name] = measure(s, args.variant_strain)
        except SimulationError as e:
            out["variants"][name] = {"error": str(e)}
        out["variants"][name]["changes"] = ch
    save("reference", out)


def sec_terms(args):
    """What an unused term costs: the same state with the machinery off and on-but-inert."""
    state = OUT / "reference_state.h5"
    if not state.exists():
        warm(SimConfig(**REFERENCE), 1.0).save(state)
    pairs = {
        "rolling": ({"mu_r": 0.0}, {"mu_r": 1e-9}),
        "critical load": ({"critical_load": 1.0}, {"critical_load": 1.0 + 1e-12}),
    }
    out = {}
    for name, (off, on) in pairs.items():
        for label, ch in (("off", off), ("on", on)):
            sim = with_solver(Simulator.load(state), "auto", **ch)
            res = measure(sim, 0.1, n_blocks=2)
            out[f"{name}: {label}"] = {"changes": ch, "ms_per_step": res["ms_per_step"],
                                       "contacts_ms": res["phase_ms_per_step"]["contacts"],
                                       "steps": res["steps"]}
    save("terms", out)


#: the scaling benchmark's scenes: phi -> disp_max converged there (docs/convergence.md: the
#: default 2e-3 at phi = 0.76, 5e-4 near jamming), sigma/sigma0 = 10, other fields at defaults
SCALING_PHIS = {0.76: 2e-3, 0.80: 5e-4}
#: measured strain window per N and phi (kept short at 6400 for cost: about 300-700 steps each)
SCALING_WINDOW = {0.76: {400: 0.05, 1600: 0.03, 6400: 0.01},
                  0.80: {400: 0.01, 1600: 0.006, 6400: 0.002}}
#: warm-up strain from the random packing (shorter at 6400 for cost: it is said in the table)
SCALING_WARMUP = {400: 0.2, 1600: 0.2, 6400: 0.05}
#: solver variants measured on the same warmed state, one change at a time against the default
SCALING_VARIANTS = {"default": {}, "qdldl": {"solver_backend": "qdldl"},
                    "cholmod": {"solver_backend": "cholmod"},
                    "direct": {"solver": "direct"}}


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


def sec_scaling(args):
    """ms/step against N at phi = 0.76 and 0.80 (sigma/sigma0 = 10, converged disp_max), each
    solver variant from the same warmed state, variants alternated ``--repeats`` times."""
    import tempfile

    sizes = [int(x) for x in args.sizes.split(",")]
    variants = args.variants.split(",")
    unknown = sorted(set(variants) - set(SCALING_VARIANTS))
    if unknown:
        raise SystemExit(f"--variants: unknown {unknown}; allowed: {sorted(SCALING_VARIANTS)}")
    name = "scaling" if args.tag == "" else f"scaling_{args.tag}"
    old = _load(name) or {}
    out = old if old.get("format") == 2 else {"format": 2, "runs": {}}
    out["threads"] = {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "NUMBA_NUM_THREADS")}
    out["load_average"] = os.getloadavg()
    tmp = Path(args.state_dir) if args.state_dir else Path(tempfile.mkdtemp(prefix="scaling_"))
    tmp.mkdir(parents=True, exist_ok=True)
    for phi, dm in SCALING_PHIS.items():
        if args.phis and f"{phi:.2f}" not in args.phis.split(","):
            continue
        for n in sizes:
            key = f"phi={phi:.2f},N={n}"
            print(key, flush=True)
            cfg = SimConfig(n_particles=n, phi=phi, stress=10.0, disp_max=dm, seed=7)
            state = tmp / f"{key}.h5"
            t = time.process_time()
            if state.exists():  # a warmed state kept by --state-dir (same config: checked)
                sim = Simulator.load(state)
                if sim.config != cfg:
                    raise SystemExit(f"{state}: config differs from {cfg}; remove the file")
                warm_cpu = old.get("runs", {}).get(key, {}).get("warmup_cpu_s", float("nan"))
            else:
                sim = warm(cfg, SCALING_WARMUP.get(n, 0.05))
                warm_cpu = time.process_time() - t
                sim.save(state)
            window = SCALING_WINDOW[phi].get(n, SCALING_WINDOW[phi][6400])
            reps = {v: [] for v in variants}
            for _ in range(args.repeats):
                for v in variants:
                    ch = dict(SCALING_VARIANTS[v])
                    s = with_solver(Simulator.load(state), ch.pop("solver", "auto"), **ch)
                    reps[v].append(measure_steps(s, window))
                    print(" ", v, f"{reps[v][-1]['ms_per_step']:.2f} ms/step", flush=True)
            A = sim.solver.matrix(sim.pairlist.buf.data)
            res = {"config": cfg.to_dict(), "warmup_strain": SCALING_WARMUP.get(n, 0.05),
                   "warmup_cpu_s": warm_cpu, "window": window, "n_unknowns": int(A.shape[0]),
                   "nnz": int(A.nnz), "variants": {}}
            prev = out["runs"].get(key, {})
            if args.state_dir and prev.get("window") == window:  # same state: keep the others
                res["variants"] = {v: m for v, m in prev["variants"].items() if v not in reps}
            for v, runs in reps.items():
                med = dict(runs[0])
                for k in ("ms_per_step", "wall_ms_per_step", "cpu_s_per_strain",
                          "wall_s_per_strain"):
                    med[k] = float(np.median([r[k] for r in runs]))
                    med[k + "_runs"] = [r[k] for r in runs]
                med["split_ms_per_step"] = {
                    k: float(np.median([r["split_ms_per_step"][k] for r in runs]))
                    for k in runs[0]["split_ms_per_step"]}
                res["variants"][v] = med
            out["runs"][key] = res
            save(name, out)
            if not args.state_dir:
                state.unlink()


def _metis_particle_order(indptr, indices):
    """Nested dissection (METIS through pymetis) of the particle graph, each particle's three
    unknowns kept together: the fill-reducing permutation of the 3 N unknowns."""
    import pymetis
    import scipy.sparse as sp

    n = len(indptr) - 1
    cols = np.repeat(np.arange(n), np.diff(indptr))
    g = sp.csr_matrix((np.ones(len(indices)), (indices // 3, cols // 3)), shape=(n // 3,) * 2)
    g.setdiag(0)
    g.eliminate_zeros()
    g.sort_indices()
    order, _ = pymetis.nested_dissection(adjacency=pymetis.CSRAdjacency(g.indptr, g.indices))
    order = np.asarray(order, dtype=np.int64)
    return (3 * order[:, None] + np.arange(3)[None, :]).ravel()


def _median_ms(fn, k=7):
    ts = []
    for _ in range(k):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return 1e3 * float(np.median(ts))


def sec_ordering(args):
    """CHOLMOD with its AMD against METIS nested dissection of the particle graph (pymetis, not
    a dependency: ``pip install pymetis``) on the resistance matrix of phi = 0.76 after strain
    0.02: stored factor entries, numeric factorisation and two-column solve (median ms)."""
    from fcn_env.solver import ResistanceSolver

    out = {}
    rng = np.random.default_rng(0)
    for n in [int(x) for x in args.sizes.split(",")]:
        sim = warm(SimConfig(n_particles=n, phi=0.76, stress=10.0, seed=7), 0.02)
        B = rng.standard_normal((3 * n, 2))
        row = {}
        for name, perm in (("AMD (CHOLMOD)", None), ("METIS ND (particles)", _metis_particle_order)):
            s = ResistanceSolver("direct", backend="cholmod", perm=perm)
            t = time.perf_counter()
            s.set_pattern(sim.pairlist.indptr, sim.pairlist.indices)
            s.factorize(sim.pairlist.buf.data)  # the first one includes the symbolic analysis
            first = 1e3 * (time.perf_counter() - t)
            f, A, X = s._fac, s.matrix(sim.pairlist.buf.data), np.empty_like(B)
            row[name] = {"first_factorisation_ms": first,
                         "numeric_ms": _median_ms(partial(f.factorize, A)),
                         "solve2_ms": _median_ms(partial(f.solve, B, X)),
                         "factor_entries": s.factor_nnz}
            print(n, name, row[name], flush=True)
        out[str(n)] = row
    save("ordering", out)


def ordering_lines(od):
    L = ["Fill-reducing ordering (`python scripts/bench/bench_sim.py ordering --sizes 1600,6400`, "
         "needs `pip install pymetis`): CHOLMOD's AMD against METIS nested dissection of the "
         "particle graph (a particle's three unknowns together), φ = 0.76 after strain 0.02, "
         "medians of 7 (wall ms, one thread).", "",
         "| N | ordering | factor entries | first factorisation (with analysis) ms | numeric ms | two-column solve ms |",
         "|---|---|---|---|---|---|"]
    for n, row in od.items():
        for name, r in row.items():
            L.append(f"| {n} | {name} | {r['factor_entries']} | {r['first_factorisation_ms']:.1f} | "
                     f"{r['numeric_ms']:.1f} | {r['solve2_ms']:.2f} |")
    return L + [""]


def _fit_exponent(ns, ys):
    """Least-squares slope of log y against log N."""
    return float(np.polyfit(np.log(ns), np.log(ys), 1)[0])


def scaling_lines(sc, fig_path=None):
    """The 'Cost against N' section of docs/benchmarks/simulator.md from ``scaling.json`` (format 2);
    draws the log-log plot to ``fig_path`` when given."""
    L = ["## Cost against N", "",
         "σ/σ0 = 10, μs = 0.5, CLM, all other fields at their defaults, seed 7; disp_max 2e-3 at "
         "φ = 0.76 and 5e-4 at φ = 0.80 (the converged step of each, docs/convergence.md).  Each "
         "N is warmed up from its random packing (strain 0.2; 0.05 at N = 6400, for cost), saved, "
         "and every solver variant continues from that same state over the window given; "
         "variants alternate, ms/step is the median over the repeats (CPU time of the process, "
         "one thread unless said).  `default`: the current defaults (solver 'auto' with "
         "solver_backend 'auto': qdldl below N = 1000, CHOLMOD from there on, whose CG is "
         "capped at 8 iterations); `qdldl`: "
         "factorisations by qdldl (what every N used before); `cholmod`: CHOLMOD at every N; "
         "`direct`: a fresh factorisation every step.  Split of a step (CPU ms): list = "
         "pair-list rebuilds, solves = the CG iterations and triangular solves.", "",
         "`python scripts/bench/bench_sim.py scaling --sizes 400,1600,6400 --repeats 2` "
         "(`--phis 0.80` for one scene, `--variants default,qdldl`), then "
         "`python scripts/bench/bench_sim.py scaling-report`.", ""]
    meta = sc.get("load_average")
    runs = sc["runs"]
    windows = "; ".join(f"{k}: {r['window']:g} (warm-up {r['warmup_strain']:g})"
                        for k, r in runs.items())
    L += [f"Measured strain windows: {windows}.", ""]
    if meta:
        L += [f"Load average when the last of the runs merged here started: {meta[0]:.1f} "
              "(2 cores, shared with other work).", ""]
    L += ["| φ | N | variant | ms/step | ms/step runs | steps/strain | CPU s/strain | factorisations/step | CG it./step | list rebuilds/strain | list | contacts | assembly | factorisation | solves | stress+integr. | other |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    series = {}
    for key, r in runs.items():
        phi = float(key.split(",")[0].split("=")[1])
        n = r["config"]["n_particles"]
        for v in sorted(r["variants"], key=list(SCALING_VARIANTS).index):
            m = r["variants"][v]
            sp = m["split_ms_per_step"]
            runs_txt = " / ".join(f"{x:.2f}" for x in m["ms_per_step_runs"])
            L.append(f"| {phi:.2f} | {n} | {v}{' (jammed)' if m['jammed'] else ''} | "
                     f"{m['ms_per_step']:.2f} | {runs_txt} | {m['steps_per_strain']:.0f} | "
                     f"{m['cpu_s_per_strain']:.0f} | {m['factorizations_per_step']:.3f} | "
                     f"{m['cg_iterations_per_step']:.2f} | {m['list_rebuilds_per_strain']:.0f} | "
                     + " | ".join(f"{sp[k]:.3f}" for k in (
                         "list", "contacts", "assembly", "factorisation", "solves",
                         "stress and integration", "other (Python)")) + " |")
            series.setdefault((phi, v), []).append((n, m["ms_per_step"]))
    L.append("")
    fits = []
    for (phi, v), pts in sorted(series.items()):
        pts = sorted(pts)
        if len(pts) >= 2:
            ns, ys = zip(*pts, strict=True)
            ratios = ", ".join(f"{ys[i + 1] / ys[i]:.1f}× ({ns[i]}→{ns[i + 1]})"
                               for i in range(len(ns) - 1))
            fits.append(f"φ = {phi:.2f}, {v}: ms/step ∝ N^{_fit_exponent(ns, ys):.2f}; "
                        f"per 4× N: {ratios}")
    L += ["Fitted exponents (least squares over the sizes measured) and the step-cost ratios:",
          ""] + [f"- {f}" for f in fits] + [""]
    if fig_path is not None:
        import matplotlib
        import matplotlib.ticker

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, ax = plt.subplots(figsize=(5, 3.6))
        for (phi, v), pts in sorted(series.items()):
            if v not in ("default", "qdldl") or len(pts) < 2:
                continue
            ns, ys = zip(*sorted(pts), strict=True)
            ax.loglog(ns, ys, "o-" if v == "default" else "s--",
                      label=f"φ={phi:.2f} {v} (N^{_fit_exponent(ns, ys):.2f})")
        ns = sorted({n for pts in series.values() for n, _ in pts})
        base = min(y for pts in series.values() for n, y in pts if n == ns[0])
        ax.loglog(ns, [base * n / ns[0] for n in ns], "k:", lw=0.8, label="∝ N")
        ax.set_xticks(ns, [str(n) for n in ns])
        ax.xaxis.set_minor_formatter(matplotlib.ticker.NullFormatter())
        ax.set_xlabel("N")
        ax.set_ylabel("CPU ms per step")
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(fig_path, dpi=120)
        plt.close(fig)
        L += [f"![cost against N](figures/{Path(fig_path).name})", ""]
    return L


def scaling_extras():
    """What follows the scaling table: the 2-thread run, the ordering table, the notes."""
    L = []
    for tag in ("threads2",):
        t2 = _load(f"scaling_{tag}")
        if t2 and t2.get("format") == 2:
            L += thread_lines(t2, _load("scaling"))
    od = _load("ordering")
    if od:
        L += ordering_lines(od)
    notes = OUT / "scaling_notes.md"
    if notes.exists():
        L += [notes.read_text().rstrip("\n"), ""]
    return L


def thread_lines(t2, t1):
    """2 threads (OPENBLAS_NUM_THREADS=2 for CHOLMOD's BLAS) against the 1-thread table."""
    L = ["Two threads (`OPENBLAS_NUM_THREADS=2 NUMBA_NUM_THREADS=2 python scripts/bench/bench_sim.py "
         "scaling --tag threads2 ...`, same states and windows): CPU is the process's CPU time "
         "(both threads), wall the elapsed time; the 1-thread figures from the table above.", "",
         "| φ | N | variant | 1 thread CPU ms/step | 1 thread wall ms/step | 2 threads CPU ms/step | 2 threads wall ms/step | 2 threads wall s/strain |",
         "|---|---|---|---|---|---|---|---|"]
    for key, r in t2["runs"].items():
        for v, m in r["variants"].items():
            one = (t1 or {}).get("runs", {}).get(key, {}).get("variants", {}).get(v)
            a = f"{one['ms_per_step']:.2f} | {one['wall_ms_per_step']:.2f}" if one else "– | –"
            L.append(f"| {key.split(',')[0][4:]} | {r['config']['n_particles']} | {v} | {a} | "
                     f"{m['ms_per_step']:.2f} | {m['wall_ms_per_step']:.2f} | "
                     f"{m['wall_s_per_strain']:.0f} |")
    return L + [""]


def sec_scaling_report(args):
    """Rewrite only the 'Cost against N' section of docs/benchmarks/simulator.md (and its plot)."""
    sc = _load("scaling")
    if not sc or sc.get("format") != 2:
        raise SystemExit("docs/bench/scaling.json (format 2) missing: run the scaling section")
    FIG.mkdir(parents=True, exist_ok=True)
    lines = scaling_lines(sc, FIG / "scaling.png") + scaling_extras()
    doc = PAGE
    text = doc.read_text().split("\n")
    start = text.index("## Cost against N")
    end = next(i for i in range(start + 1, len(text)) if text[i].startswith("## "))
    atomic_write_text(doc, "\n".join(text[:start] + lines + text[end:]))
    print(f"wrote the scaling section of {doc}")


def sec_convergence(args):
    base = SimConfig(**REFERENCE)
    start = warm(base, 1.0)
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "convergence_state.h5"
    start.save(path)
    runs = {}
    grid = [(i, dm) for i in ("euler", "predictor_corrector") for dm in (4e-3, 2e-3, 1e-3, 5e-4)]
    short = 0.05
    tiny = 0.005
    labels = {}
    tiny_labels = {}
    for integ, dm in grid + [("predictor_corrector", 2.5e-4)]:
        name = f"{integ}:{dm:g}"
        print("run", name, flush=True)
        sim = with_solver(Simulator.load(path), "auto", disp_max=dm, integrator=integ)
        t = time.process_time()
        sim.advance(strain=tiny)
        o = sim.observe()
        tiny_labels[name] = (o.node_labels.copy(), sim.pos.copy())
        sim.advance(strain=short - tiny)
        obs = sim.observe()
        labels[name] = (obs.node_labels.copy(), sim.pos.copy())
        cpu_short = time.process_time() - t
        res = {"cpu_s_short": cpu_short}
        if dm >= 5e-4:
            res.update(measure(sim, args.strain, n_blocks=5))
        runs[name] = res
    for suffix, table in (("short", labels), ("tiny", tiny_labels)):
        ref_lab, ref_pos = table["predictor_corrector:0.00025"]
        for name, (lab, pos) in table.items():
            runs[name][f"label_agreement_{suffix}"] = float(np.mean(lab == ref_lab))
            d = periodic_difference_x(pos - ref_pos, start.Lx)
            runs[name][f"position_error_{suffix}"] = float(np.abs(d).max())
    save("convergence", {"short_strain": short, "tiny_strain": tiny, "long_strain": args.strain,
                         "runs": runs})


def sec_seeds(args):
    """eta_r against disp_max over independent starts: systematic bias against run-to-run spread."""
    out = {}
    for dm in (4e-3, 2e-3, 1e-3, 5e-4):
        vals = []
        for seed in (21, 22, 23):
            print("disp_max", dm, "seed", seed, flush=True)
            cfg = SimConfig(**{**REFERENCE, "disp_max": dm, "seed": seed})
            sim = warm(cfg, 0.5)
            res = measure(sim, 1.5, n_blocks=3)
            vals.append({"seed": seed, "eta_r": res["eta_r"][0], "Z_mu": res["Z_mu"][0],
                         "cpu_s_per_strain": res["cpu_s_per_strain_median"]})
        eta = np.array([v["eta_r"] for v in vals])
        out[f"{dm:g}"] = {"runs": vals, "eta_r_mean": float(eta.mean()),
                          "eta_r_se": float(eta.std(ddof=1) / np.sqrt(len(eta))),
                          "Z_mu_mean": float(np.mean([v["Z_mu"] for v in vals])),
                          "cpu_s_per_strain": float(np.median([v["cpu_s_per_strain"]
                                                               for v in vals]))}
        save("seeds", out)


def sec_rheology(args):
    sigmas = [float(x) for x in args.sigmas.split(",")]
    # one file per (disp_max[, sigma]) so that runs of different sigma can go in parallel;
    # the report merges the files of one disp_max
    name_out = "rheology" if args.disp_max == 2e-3 else f"rheology_dm{args.disp_max:g}"
    if len(sigmas) == 1:
        name_out += f"_s{sigmas[0]:g}"
    out = {}
    for sigma in sigmas:
        for phi in (0.70, 0.72, 0.74, 0.76, 0.78, 0.80):
            name = f"sigma={sigma:g},phi={phi:.2f}"
            print(name, flush=True)
            cfg = SimConfig(n_particles=400, phi=phi, stress=sigma, mu_s=0.5, mu_r=0.0,
                            critical_load=1.0, disp_max=args.disp_max, seed=11)
            try:
                sim = warm(cfg, args.warmup)
                res = measure(sim, args.strain, n_blocks=4)
                obs = sim.observe()
                res.update(Z_nr=obs.Z_nr, Z_mu_nr=obs.Z_mu_nr, mean_overlap=obs.mean_overlap,
                           max_overlap=obs.max_overlap)
            except SimulationError as e:
                res = {"error": str(e)}
            res.update(phi=phi, sigma=sigma, disp_max=args.disp_max, warmup=args.warmup,
                       strain=args.strain)
            out[name] = res
            save(name_out, out)


def sec_hard(args):
    cases = {
        "phi=0.80, sigma=100, mu_s=0.5, CLM": dict(phi=0.80, stress=100.0),
        "phi=0.80, F0=0, mu_s=10": dict(phi=0.80, critical_load=0.0, mu_s=10.0),
        "phi=0.70, mu_s=0.5, mu_r=0.5": dict(phi=0.70, mu_r=0.5),
        "phi=0.76, kn x10": dict(kn=10 * SimConfig(stress=10.0).kn_value),
    }
    out = (_load("hard") or {}) if args.only else {}
    for name, ch in cases.items():
        if args.only and args.only not in name:
            continue
        print(name, flush=True)
        cfg = SimConfig(**{"n_particles": 400, "stress": 10.0, "seed": 4, **ch})
        t = time.process_time()
        sim = Simulator(cfg)
        mean_ov, max_ov = [], []
        res = {"changes": ch, "kn": cfg.kn_value, "strain_target": args.strain,
               "disp_max": cfg.disp_max, "springs": cfg.springs}
        try:
            while sim.strain < args.strain - 1e-9:
                r = sim.advance(strain=min(0.1, args.strain - sim.strain))
                o = sim.observe()
                mean_ov.append(o.mean_overlap)
                max_ov.append(o.max_overlap)
                if r["jammed"]:
                    break
            res.update(strain=sim.strain, jammed=sim.jammed, steps=sim.steps,
                       finite=bool(np.all(np.isfinite(sim.pos))),
                       mean_overlap_mean=float(np.mean(mean_ov)),
                       max_overlap_max=float(np.max(max_ov)), eta_r_last=o.eta_r, Z_mu=o.Z_mu)
        except SimulationError as e:
            res["error"] = str(e)
        res["cpu_s"] = time.process_time() - t
        out[name] = res
        save("hard", out)


# ----------------------------------------------------------------------------- report
def _load(name):
    """The section's results without its ``_meta`` record (None if not run yet)."""
    p = OUT / f"{name}.json"
    if not p.exists():
        return None
    d = json.loads(p.read_text())
    d.pop("_meta", None)
    return d


def fmt(x, n=3):
    return "–" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{n}g}"


def sec_report(args):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    FIG.mkdir(parents=True, exist_ok=True)
    L = ["# Benchmarks", "",
         "All numbers measured on the project's 2-core CI machine class (one thread, "
         "`OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1`), CPU time of the process.  "
         "Regenerate with `python scripts/bench/bench_sim.py all && python scripts/bench/bench_sim.py report`.",
         "",
         "**Provenance.**  Each table below is only as current as its JSON in `docs/bench/` "
         "(its `_meta` names date and command).  The reference scene's main table is measured "
         "with the current defaults (implicit springs); its variants and the scenes, unused "
         "terms, cost against N, η_r against disp_max and rheology tables were "
         "measured before "
         "the LF-DEM contact law (`contact_law`) and the spring time-step cap "
         "(`spring_dt_fraction`) became the defaults, i.e. with F_N = kn·overlap and dt set by "
         "disp_max alone, with explicit springs; the sections written by other scripts name "
         "their own settings.  The current default integrates the sticking tangential springs "
         "implicitly (`springs=\"auto\"` with Euler): its speed against the explicit rules is "
         "in the section 'Implicit springs on the reference scene'.  The hard cases were "
         "rerun with the current defaults on 2026-12-17.  Converged rheology: "
         "[convergence.md](../convergence.md).",
         ""]
    ref = _load("reference")
    if ref:
        r = ref["reference"]
        L += ["## Reference scene", "",
              "N = 400, φ = 0.76, σ/σ0 = 10, μs = 0.5, μr = 0, CLM (F0 = 1), kn = 10⁴ F0/a, "
              "kt = 0.5 kn, δ = 1e-3, ξ_max = 0.5, contact dashpot = lubrication at contact, "
              f"disp_max = 1e-3 a, Euler; warm-up to strain 1, measured over Δγ = {ref['strain']:g} "
              "in 5 blocks (`python scripts/bench/bench_sim.py reference`).", "",
              "| quantity | value |", "|---|---|",
              f"| CPU s per unit strain (median of blocks) | **{r['cpu_s_per_strain_median']:.1f}** |",
              f"| speed-up over the reference C++ LF-DEM (110 CPU-s/strain, measured here by the issue author) | {110 / r['cpu_s_per_strain_median']:.1f}× |",
              f"| steps per unit strain | {r['steps_per_strain_median']:.0f} |",
              f"| ms per step | {r['ms_per_step']:.3f} |",
              f"| factorisations per step | {r['factorizations_per_step']:.3f} |",
              f"| CG iterations per solve (2 right-hand sides in lockstep) | {r['cg_iterations_per_solve']:.2f} |",
              f"| one sparse LDLᵀ factorisation (qdldl, 3N = {ref['matrix']['n']}, nnz {ref['matrix']['nnz']}, nnz(L) {ref['matrix']['nnz_L']}) | {ref['factorization_ms_median']:.2f} ms |",
              f"| η_r (mean ± s.e., block averages) | {r['eta_r'][0]:.1f} ± {r['eta_r'][1]:.1f} |",
              f"| Z, Z_μ | {r['Z'][0]:.2f}, {r['Z_mu'][0]:.2f} |", ""]
        if "direct_solver" in ref:
            d = ref["direct_solver"]
            L += [f"Factorising every step instead (`solver='direct'`, same state): "
                  f"{d['cpu_s_per_strain_median']:.1f} CPU-s/strain, {d['ms_per_step']:.3f} ms/step; "
                  f"factor reuse gains {d['ms_per_step'] / r['ms_per_step']:.2f}×.  "
                  f"A step costs {r['ms_per_step'] / ref['factorization_ms_median']:.2f}× one "
                  "factorisation: the factorisation floor is beaten by reusing the factor as a "
                  "CG preconditioner.", ""]
        L += ["Per-step breakdown (CPU ms; the solve includes the occasional factorisation, "
              "shown separately below it):", "", "| phase | ms/step |", "|---|---|"]
        for k, v in r["phase_ms_per_step"].items():
            L.append(f"| {k} | {v:.4f} |")
            if k == "solve" and "factorization_ms_per_step" in r:
                f = r["factorization_ms_per_step"]
                L.append(f"| … of which factorisation | {f:.4f} |")
                L.append(f"| … of which CG solves (2 right-hand sides) | {v - f:.4f} |")
        other = r["ms_per_step"] - sum(r["phase_ms_per_step"].values())
        # (phases are thread CPU time, the total is process CPU time of the same thread)
        L += [f"| Python overhead and bookkeeping | {other:.4f} |", ""]
        L += ["### Scenes", "", "| scene | CPU s/strain | steps/strain | ms/step | η_r | Z_μ |",
              "|---|---|---|---|---|---|",
              f"| reference | {r['cpu_s_per_strain_median']:.1f} | {r['steps_per_strain_median']:.0f} | {r['ms_per_step']:.3f} | {r['eta_r'][0]:.1f} | {r['Z_mu'][0]:.2f} |"]
        for name, v in ref["variants"].items():
            if "error" in v:
                L.append(f"| {name} | error: {v['error'][:80]} | | | | |")
                continue
            L.append(f"| {name} | {v['cpu_s_per_strain_median']:.1f} | {v['steps_per_strain_median']:.0f} | {v['ms_per_step']:.3f} | {v['eta_r'][0]:.1f} | {v['Z_mu'][0]:.2f} |")
        L += ["", f"Variants are warmed up for strain {ref['warmup']:g} and measured over "
              f"Δγ = {ref['variant_strain']:g}, so their η_r is "
              "indicative; their ms/step is what shows what an unused term costs (μr = 0 skips "
              "the rolling arrays, F0 = 0 skips nothing measurable, μs = 0 skips all springs "
              "but the normal one).", ""]
    tr = _load("terms")
    if tr:
        L += ["### What an unused term costs", "",
              "The reference state sheared by Δγ = 0.1 with a term's machinery off (as the "
              "scene needs) and switched on with an inert value (μr = 1e-9: rolling springs "
              "tracked and capped at ~0; F0 = 1 + 1e-12: same branch, for scale).  "
              "`python scripts/bench/bench_sim.py terms`.", "",
              "| term | ms/step | contact springs ms/step | steps |", "|---|---|---|---|"]
        for name, v in tr.items():
            L.append(f"| {name} | {v['ms_per_step']:.3f} | {v['contacts_ms']:.4f} | {v['steps']} |")
        L.append("")
    sc = _load("scaling")
    if sc and sc.get("format") == 2:
        L += scaling_lines(sc, FIG / "scaling.png") + scaling_extras()
    cv = _load("convergence")
    if cv:
        L += ["## Speed against error", "",
              f"From one steady-state configuration of the reference scene (strain 1): label "
              f"agreement and largest position error after Δγ = {cv['short_strain']} against a "
              f"predictor–corrector run at disp_max = 2.5e-4; η_r and Z_μ over the following "
              f"Δγ = {cv['long_strain']} (block averages).  "
              "`python scripts/bench/bench_sim.py convergence`.", "",
              "| integrator | disp_max | CPU s/strain | η_r ± s.e. | Z_μ | label agreement Δγ=0.05 | position error Δγ=0.05 | position error Δγ=0.005 |",
              "|---|---|---|---|---|---|---|---|"]
        pts = {}
        for name, v in cv["runs"].items():
            integ, dm = name.split(":")
            if "cpu_s_per_strain_median" not in v:
                continue
            L.append(f"| {integ} | {dm} | {v['cpu_s_per_strain_median']:.1f} | {v['eta_r'][0]:.1f} ± {v['eta_r'][1]:.1f} | {v['Z_mu'][0]:.3f} | {v['label_agreement_short']:.4f} | {v['position_error_short']:.2e} | {fmt(v.get('position_error_tiny'))} |")
            pts.setdefault(integ, []).append((v["cpu_s_per_strain_median"],
                                              v["position_error_short"],
                                              1 - v["label_agreement_short"]))
        L.append("")
        fig, axs = plt.subplots(1, 2, figsize=(8, 3))
        for integ, p in pts.items():
            p = np.array(sorted(p))
            axs[0].loglog(p[:, 0], p[:, 1], "o-", label=integ)
            axs[1].semilogx(p[:, 0], p[:, 2], "o-", label=integ)
        axs[0].set_xlabel("CPU s per strain")
        axs[0].set_ylabel("max position error (a)")
        axs[1].set_xlabel("CPU s per strain")
        axs[1].set_ylabel("node-label disagreement")
        axs[0].legend()
        fig.tight_layout()
        fig.savefig(FIG / "speed_vs_error.png", dpi=120)
        plt.close(fig)
        L += ["![speed against error](figures/speed_vs_error.png)", ""]
    sd = _load("seeds")
    if sd:
        L += ["### η_r against disp_max over independent starts", "",
              "Three packings (seeds 21–23) of the reference scene per disp_max, Euler, warm-up "
              "0.5, measured over Δγ = 1.5; mean ± standard error over the three runs "
              "(`python scripts/bench/bench_sim.py seeds`).  This separates the bias of a coarse step "
              "from run-to-run scatter, which the single-start table above cannot.", "",
              "| disp_max | η_r (3 runs) | Z_μ | CPU s/strain |", "|---|---|---|---|"]
        for dm, v in sd.items():
            L.append(f"| {dm} | {v['eta_r_mean']:.1f} ± {v['eta_r_se']:.1f} | {v['Z_mu_mean']:.3f} | {v['cpu_s_per_strain']:.1f} |")
        L.append("")
        dms = sorted(sd, key=float)
        fig, ax = plt.subplots(figsize=(4, 3))
        ax.errorbar([float(d) for d in dms], [sd[d]["eta_r_mean"] for d in dms],
                    [sd[d]["eta_r_se"] for d in dms], marker="o")
        ax.set_xscale("log")
        ax.set_xlabel("disp_max (a)")
        ax.set_ylabel("η_r (mean of 3 starts)")
        fig.tight_layout()
        fig.savefig(FIG / "eta_vs_dispmax.png", dpi=120)
        plt.close(fig)
        L += ["![eta_r against disp_max](figures/eta_vs_dispmax.png)", ""]
        fine = sd[dms[0]]
        notes = []
        for d in dms[1:]:
            bias = sd[d]["eta_r_mean"] / fine["eta_r_mean"] - 1
            zb = sd[d]["Z_mu_mean"] / fine["Z_mu_mean"] - 1
            notes.append(f"disp_max = {d}: η_r {100 * bias:+.0f}%, Z_μ {100 * zb:+.1f}%")
        L += [f"Against disp_max = {dms[0]}: " + "; ".join(notes) + ".  η_r is biased low by "
              "coarse steps while Z_μ (and so the labels' statistics) hardly moves: a step of "
              "2e-3 a (the default, DESIGN §2.5) lets gaps of order δ·ā = 1e-3 a close and "
              "overlaps of order 4e-4 a form within one step, so squeeze and contact forces are "
              "under-resolved.  Use disp_max ≤ 1e-3 for viscosities; 2e-3 is fine for contact "
              "networks.  The predictor–corrector does not buy accuracy per CPU second here: "
              "its error is dominated by non-smooth contact events (contacts opening and "
              "closing, Coulomb and critical-load switching), where both schemes are first "
              "order; it is second order on smooth problems (the two-sphere squeeze test: "
              "relative error 2.2e-3 Euler against 4.5e-6 predictor–corrector at the same step).",
              ""]
    # hand-written sections of measurements made by other scripts (each names its command)
    for p in sorted((OUT / "sections").glob("*.md")):
        L += [p.read_text().rstrip("\n"), ""]
    groups = {}
    for p in sorted(OUT.glob("rheology*.json")):
        for k, v in _load(p.stem).items():
            groups.setdefault(v.get("disp_max", 2e-3), {})[k] = v
    for dm, rh in sorted(groups.items()):
        rname = f"rheology_dm{dm:g}"
        any_v = next(iter(rh.values()))
        L += [f"## Rheology (disp_max = {dm:g})", "",
              f"N = 400, μs = 0.5, μr = 0, CLM, disp_max = {dm:g}, automatic kn = 1000 σ/σ0, "
              f"warm-up {any_v.get('warmup', 1):g}, measured over Δγ = {any_v.get('strain', 2):g}; "
              "η_r and Z_μ are strain-weighted block averages (mean ± standard error of 4 "
              "blocks) after a warm-up.  Z_μ counts all particles (LF-DEM's convention); "
              "Z_nr and Z_μ,nr count non-rattlers only (particles with ≥ 2 frictional contacts), "
              f"taken from the final frame.  `python scripts/bench/bench_sim.py rheology --disp-max {dm:g}`."
              + ("  **This step size biases η_r low** (see Speed against error): the table is "
                 "kept to show by how much near jamming." if dm > 1e-3 else ""), "",
              "| σ/σ0 | φ | η_r | Z_μ | Z | Z_μ,nr | mean / max overlap (a) | CPU s/strain |",
              "|---|---|---|---|---|---|---|---|"]
        fig, axs = plt.subplots(1, 2, figsize=(8, 3))
        for sigma in (10.0, 100.0):
            rows = [v for v in rh.values() if v.get("sigma") == sigma and "eta_r" in v]
            for v in rows:
                L.append(f"| {sigma:g} | {v['phi']:.2f} | {v['eta_r'][0]:.1f} ± {v['eta_r'][1]:.1f} | {v['Z_mu'][0]:.2f} ± {v['Z_mu'][1]:.2f} | {v['Z'][0]:.2f} | {v['Z_mu_nr']:.2f} | {v['mean_overlap']:.1e} / {v['max_overlap']:.1e} | {v['cpu_s_per_strain_median']:.0f} |")
            for v in rh.values():
                if v.get("sigma") == sigma and "error" in v:
                    L.append(f"| {sigma:g} | {v['phi']:.2f} | stopped: {v['error'][:70]} | | | | | |")
            if rows:
                ph = [v["phi"] for v in rows]
                axs[0].errorbar(ph, [v["eta_r"][0] for v in rows],
                                [v["eta_r"][1] for v in rows], marker="o", label=f"σ/σ0={sigma:g}")
                axs[1].errorbar(ph, [v["Z_mu"][0] for v in rows],
                                [v["Z_mu"][1] for v in rows], marker="o", label=f"σ/σ0={sigma:g}")
        axs[0].set_yscale("log")
        axs[0].set_xlabel("φ")
        axs[0].set_ylabel("η_r")
        axs[1].set_xlabel("φ")
        axs[1].set_ylabel("Z_μ")
        axs[0].legend()
        fig.tight_layout()
        fig.savefig(FIG / f"{rname}.png", dpi=120)
        plt.close(fig)
        L += ["", f"![rheology](figures/{rname}.png)", ""]
    hd = _load("hard")
    if hd:
        targets = sorted({v.get("strain_target", 2.0) for v in hd.values()})
        dms = sorted({v.get("disp_max", 2e-3) for v in hd.values()})
        settings = (f"current defaults (disp_max {', '.join(f'{d:g}' for d in dms)}, springs "
                    f"{', '.join(sorted({str(v['springs']) for v in hd.values()}))})"
                    if all("springs" in v for v in hd.values()) else
                    "the step rule of the time (see Provenance)")
        L += ["## Hard cases", "",
              f"N = 400, up to {' / '.join(f'{t:g}' for t in targets)} strain units each, "
              f"seed 4, {settings}; a run stops when it shear-jams, and its η_r is then "
              "not given (the shear rate has fallen to ~0) "
              "(`python scripts/bench/bench_sim.py hard --strain 2`).",
              "", "| case | kn | outcome | strain | mean overlap | max overlap | η_r (last) | CPU s |",
              "|---|---|---|---|---|---|---|---|"]
        for name, v in hd.items():
            if "error" in v:
                L.append(f"| {name} | {v['kn']:g} | stopped: {v['error'][:90]} | | | | | {v['cpu_s']:.0f} |")
                continue
            outcome = "shear-jammed" if v["jammed"] else "flows"
            # a jammed run stops where the shear rate has fallen to ~0 (either sign): its last
            # sigma / shear rate is no viscosity
            eta = "–" if v["jammed"] else fmt(v["eta_r_last"])
            L.append(f"| {name} | {v['kn']:g} | {outcome} | {v['strain']:.2f} | {v['mean_overlap_mean']:.1e} | {v['max_overlap_max']:.1e} | {eta} | {v['cpu_s']:.0f} |")
        L.append("")
    # the sampler's and the trainer's benchmark pages (written by their own scripts) are
    # embedded so that all measured numbers are on this page, one heading level down
    for extra in ("sampling.md", "training.md"):
        p = DOCS / extra
        if p.exists():
            for line in p.read_text().splitlines():
                L.append("#" + line if line.startswith("#") else line)
            L += ["", f"(From [{extra}]({extra}).)", ""]
    PAGE.write_text("\n".join(L))
    print(f"wrote {PAGE.relative_to(ROOT)}")


SECTIONS = {"reference": sec_reference, "terms": sec_terms, "scaling": sec_scaling,
            "scaling-report": sec_scaling_report, "ordering": sec_ordering,
            "seeds": sec_seeds, "convergence": sec_convergence,
            "rheology": sec_rheology, "hard": sec_hard, "report": sec_report}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("section", choices=[*SECTIONS, "all"])
    ap.add_argument("--strain", type=float, default=1.0, help="measured strain window")
    ap.add_argument("--warmup", type=float, default=1.0, help="warm-up strain for variants")
    ap.add_argument("--variant-strain", type=float, default=0.5)
    ap.add_argument("--only", default="", help="hard: rerun only the cases containing this")
    ap.add_argument("--no-variants", action="store_true",
                    help="reference: keep the variants of the last run")
    ap.add_argument("--disp-max", type=float, default=2e-3, help="rheology: disp_max")
    ap.add_argument("--sigmas", default="10,100", help="rheology: comma-separated sigma/sigma0")
    ap.add_argument("--sizes", default="400,1600,6400", help="scaling: comma-separated N")
    ap.add_argument("--phis", default="", help="scaling: only these phi (e.g. 0.80)")
    ap.add_argument("--variants", default=",".join(SCALING_VARIANTS),
                    help=f"scaling: solver variants, of {','.join(SCALING_VARIANTS)}")
    ap.add_argument("--repeats", type=int, default=2, help="scaling: alternations of variants")
    ap.add_argument("--tag", default="", help="scaling: write scaling_<tag>.json instead")
    ap.add_argument("--state-dir", default="",
                    help="scaling: keep the warmed states here and reuse them (default: none)")
    args = ap.parse_args(argv)
    OUT.mkdir(parents=True, exist_ok=True)
    if args.section == "all":
        for name in ("reference", "terms", "scaling", "convergence", "seeds", "rheology",
                     "hard", "report"):
            SECTIONS[name](args)
    else:
        SECTIONS[args.section](args)


if __name__ == "__main__":
    main()
