"""Simulator benchmarks: speed, speed against error, rheology curves and hard cases.

Each section writes ``docs/bench/<section>.json``; ``report`` turns them into one page per
benchmark, ``docs/benchmarks/simulator_<section>.md``, their index ``docs/benchmarks/simulator.md``
and the plots in ``docs/benchmarks/figures/`` (bench_sim_report.py).  Run on an otherwise idle
machine::

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench/bench_sim.py reference
    ... scaling | convergence | rheology | hard | all
    python scripts/bench/bench_sim.py report

The scaling benchmark (issue 20) takes ``--sizes 400,1600,6400 --phis 0.80 --variants
default,qdldl --repeats 2 --state-dir DIR --tag threads2``; ``scaling-report`` rewrites only its
page (docs/benchmarks/simulator_scaling.md) and the ordering page; ``ordering`` compares
CHOLMOD's AMD with METIS (pymetis).

CPU time is ``time.process_time`` of this process (one thread); medians are over blocks of
strain inside one run.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from functools import partial
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")

import numpy as np  # noqa: E402

from fcn_env import SimConfig, SimulationError, Simulator  # noqa: E402
from fcn_env.geometry import periodic_difference_x  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # bench_sim_measure, _pages, _report
from bench_sim_measure import measure, measure_steps, save, warm, with_solver  # noqa: E402
from bench_sim_pages import OUT, load  # noqa: E402
from bench_sim_report import write_report, write_scaling_pages  # noqa: E402

REFERENCE = dict(n_particles=400, phi=0.76, stress=10.0, mu_s=0.5, mu_r=0.0, critical_load=1.0,
                 kn=10_000.0, kt_ratio=0.5, lub_delta=1e-3, lub_max_gap=0.5, disp_max=1e-3,
                 integrator="euler", seed=1)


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
    if args.no_variants and load("reference"):
        out["variants"] = load("reference")["variants"]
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
    old = load(name) or {}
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
            warm_strain = (SCALING_WARMUP.get(n, 0.05) if args.scaling_warmup is None
                           else args.scaling_warmup)
            state = tmp / (f"{key}.h5" if args.scaling_warmup is None
                           else f"{key},warm={warm_strain:g}.h5")
            t = time.process_time()
            if state.exists():  # a warmed state kept by --state-dir (same config: checked)
                sim = Simulator.load(state)
                if sim.config != cfg:
                    raise SystemExit(f"{state}: config differs from {cfg}; remove the file")
                warm_cpu = old.get("runs", {}).get(key, {}).get("warmup_cpu_s", float("nan"))
            else:
                sim = warm(cfg, warm_strain)
                warm_cpu = time.process_time() - t
                sim.save(state)
            window = (SCALING_WINDOW[phi].get(n, SCALING_WINDOW[phi][6400])
                      if args.scaling_window is None else args.scaling_window)
            reps = {v: [] for v in variants}
            for _ in range(args.repeats):
                for v in variants:
                    ch = dict(SCALING_VARIANTS[v])
                    s = with_solver(Simulator.load(state), ch.pop("solver", "auto"), **ch)
                    reps[v].append(measure_steps(s, window))
                    print(" ", v, f"{reps[v][-1]['ms_per_step']:.2f} ms/step", flush=True)
            A = sim.solver.matrix(sim.pairlist.buf.data)
            res = {"config": cfg.to_dict(), "warmup_strain": warm_strain,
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
            f, A, X = s.factorization, s.matrix(sim.pairlist.buf.data), np.empty_like(B)
            row[name] = {"first_factorisation_ms": first,
                         "numeric_ms": _median_ms(partial(f.factorize, A)),
                         "solve2_ms": _median_ms(partial(f.solve, B, X)),
                         "factor_entries": s.factor_nnz}
            print(n, name, row[name], flush=True)
        out[str(n)] = row
    save("ordering", out)


def sec_scaling_report(args):
    """Rewrite only the 'Cost against N' and ordering pages (and the scaling plot)."""
    write_scaling_pages(SCALING_VARIANTS)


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
    out = (load("hard") or {}) if args.only else {}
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


def sec_report(args):
    """Every benchmark page docs/benchmarks/simulator_*.md and the index simulator.md."""
    write_report(SCALING_VARIANTS)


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
    ap.add_argument("--scaling-warmup", type=float, default=None,
                    help="scaling: warm-up strain from the random packing (default: 0.2, 0.05 "
                         "at N = 6400)")
    ap.add_argument("--scaling-window", type=float, default=None,
                    help="scaling: measured strain window (default: per phi and N, the page's)")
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
