"""The simulator benchmark pages' contents: one function per page of
``docs/benchmarks/simulator_*.md`` turning the committed JSON of ``docs/bench/`` into Markdown
lines (and drawing its plot in ``docs/benchmarks/figures/``).  Nothing is measured here;
bench_sim_report.py decides which pages exist and writes them with their index.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

import matplotlib
import matplotlib.ticker
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402  (after the backend is chosen)

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "docs" / "bench"
DOCS = ROOT / "docs" / "benchmarks"
FIG = DOCS / "figures"
CMD = "python scripts/bench/bench_sim.py"

#: results measured before this date used the rules of the time: F_N = kn·overlap (no
#: ``contact_law``), dt from disp_max alone (no ``spring_dt_fraction``), explicit springs
#: (commit 93dcc58 made the LF-DEM law the default on 2026-12-14 18:24 UTC)
CURRENT_RULES_SINCE = "2026-12-14 18:24"
OLD_RULES = ("before the LF-DEM contact law (`contact_law`) and the spring time-step "
             "cap (`spring_dt_fraction`) became the defaults, i.e. with F_N = kn·overlap and dt "
             "set by disp_max alone, with explicit springs")
MACHINE = ("All numbers measured on the project's 2-core CI machine class (one thread, "
           "`OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1`), CPU time of the process.")


def load(name):
    """The section's results ``docs/bench/<name>.json`` without its ``_meta`` record (None if
    not run yet)."""
    p = OUT / f"{name}.json"
    if not p.exists():
        return None
    d = json.loads(p.read_text())
    d.pop("_meta", None)
    return d


def meta(name):
    """The ``_meta`` record of ``docs/bench/<name>.json`` (date, command), {} if none."""
    p = OUT / f"{name}.json"
    return json.loads(p.read_text()).get("_meta", {}) if p.exists() else {}


def fmt(x, n=3):
    return "–" if x is None or (isinstance(x, float) and not np.isfinite(x)) else f"{x:.{n}g}"


def source_lines(*names):
    """The page's footer: each JSON it is written from, with the date and command of its
    ``_meta``, and the rules note for numbers older than :data:`CURRENT_RULES_SINCE`."""
    L = []
    for name in names:
        m = meta(name)
        old = m.get("date", "9999") < CURRENT_RULES_SINCE
        L.append(f"* `docs/bench/{name}.json`: measured {m.get('date', '?')} by "
                 f"`python {m.get('command', '?')}`" + (f", that is {OLD_RULES}." if old else "."))
    return ["Numbers from:", "", *L, "",
            f"This page is written by `{CMD} report` ([all simulator benchmarks](simulator.md)).",
            ""]


def promote(text):
    """Markdown ``text`` with every heading one level up (``## x`` -> ``# x``)."""
    return re.sub(r"^#(#+ )", r"\1", text, flags=re.M)


def save_figure(fig, name):
    """Lay out, write ``docs/benchmarks/figures/<name>`` (120 dpi) and close ``fig``."""
    FIG.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(FIG / name, dpi=120)
    plt.close(fig)


# ----------------------------------------------------------------------------- pages
def reference_page(ref):
    r = ref["reference"]
    L = ["# Reference scene", "", MACHINE, "",
         "N = 400, φ = 0.76, σ/σ0 = 10, μs = 0.5, μr = 0, CLM (F0 = 1), kn = 10⁴ F0/a, "
         "kt = 0.5 kn, δ = 1e-3, ξ_max = 0.5, contact dashpot = lubrication at contact, "
         f"disp_max = 1e-3 a, Euler; warm-up to strain 1, measured over Δγ = {ref['strain']:g} "
         f"in 5 blocks (`{CMD} reference`), with the current defaults (implicit springs).", "",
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
    return L + scenes_lines(ref) + source_lines("reference")


def scenes_lines(ref):
    """The variants of the reference scene (kept from an earlier run by ``--no-variants``)."""
    r = ref["reference"]
    L = ["## Scenes", "",
         f"The variants were kept from an earlier run (`{CMD} reference --no-variants` keeps "
         f"them) and were measured {OLD_RULES}; the first row is the current reference run above.", "",
         "| scene | CPU s/strain | steps/strain | ms/step | η_r | Z_μ |",
         "|---|---|---|---|---|---|",
         f"| reference | {r['cpu_s_per_strain_median']:.1f} | {r['steps_per_strain_median']:.0f} | {r['ms_per_step']:.3f} | {r['eta_r'][0]:.1f} | {r['Z_mu'][0]:.2f} |"]
    for name, v in ref["variants"].items():
        if "error" in v:
            L.append(f"| {name} | error: {v['error'][:80]} | | | | |")
            continue
        L.append(f"| {name} | {v['cpu_s_per_strain_median']:.1f} | {v['steps_per_strain_median']:.0f} | {v['ms_per_step']:.3f} | {v['eta_r'][0]:.1f} | {v['Z_mu'][0]:.2f} |")
    return L + ["", f"Variants are warmed up for strain {ref['warmup']:g} and measured over "
                f"Δγ = {ref['variant_strain']:g}, so their η_r is "
                "indicative; their ms/step is what shows what an unused term costs (μr = 0 skips "
                "the rolling arrays, F0 = 0 skips nothing measurable, μs = 0 skips all springs "
                "but the normal one).", ""]


def terms_page(tr):
    L = ["# What an unused term costs", "", MACHINE, "",
         "The [reference](simulator_reference.md) state sheared by Δγ = 0.1 with a term's "
         "machinery off (as the scene needs) and switched on with an inert value (μr = 1e-9: "
         "rolling springs tracked and capped at ~0; F0 = 1 + 1e-12: same branch, for scale).  "
         f"`{CMD} terms`.", "",
         "| term | ms/step | contact springs ms/step | steps |", "|---|---|---|---|"]
    for name, v in tr.items():
        L.append(f"| {name} | {v['ms_per_step']:.3f} | {v['contacts_ms']:.4f} | {v['steps']} |")
    return L + [""] + source_lines("terms")


def _fit_exponent(ns, ys):
    """Least-squares slope of log y against log N."""
    return float(np.polyfit(np.log(ns), np.log(ys), 1)[0])


SCALING_INTRO = (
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
    "pair-list rebuilds, solves = the CG iterations and triangular solves.")


def scaling_rows(sc, variant_order):
    """The table rows of ``scaling.json`` (format 2) and the series {(phi, variant): [(N,
    ms/step)]}."""
    L, series = [], {}
    for key, r in sc["runs"].items():
        phi = float(key.split(",")[0].split("=")[1])
        n = r["config"]["n_particles"]
        for v in sorted(r["variants"], key=list(variant_order).index):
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
    return L, series


def scaling_fits(series):
    fits = []
    for (phi, v), pts in sorted(series.items()):
        pts = sorted(pts)
        if len(pts) >= 2:
            ns, ys = zip(*pts, strict=True)
            ratios = ", ".join(f"{ys[i + 1] / ys[i]:.1f}× ({ns[i]}→{ns[i + 1]})"
                               for i in range(len(ns) - 1))
            fits.append(f"φ = {phi:.2f}, {v}: ms/step ∝ N^{_fit_exponent(ns, ys):.2f}; "
                        f"per 4× N: {ratios}")
    return ["Fitted exponents (least squares over the sizes measured) and the step-cost ratios:",
            ""] + [f"- {f}" for f in fits] + [""]


def scaling_figure(series, name="scaling.png"):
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
    save_figure(fig, name)
    return [f"![cost against N](figures/{name})", ""]


def scaling_page(sc, variant_order):
    """'Cost against N' from ``scaling.json`` (format 2), the 2-thread run and the notes."""
    L = ["# Cost against N", "", SCALING_INTRO, "",
         f"`{CMD} scaling --sizes 400,1600,6400 --repeats 2` "
         "(`--phis 0.80` for one scene, `--variants default,qdldl`), then "
         f"`{CMD} scaling-report`.", ""]
    windows = "; ".join(f"{k}: {r['window']:g} (warm-up {r['warmup_strain']:g})"
                        for k, r in sc["runs"].items())
    L += [f"Measured strain windows: {windows}.", ""]
    if sc.get("load_average"):
        L += [f"Load average when the last of the runs merged here started: "
              f"{sc['load_average'][0]:.1f} (2 cores, shared with other work).", ""]
    rows, series = scaling_rows(sc, variant_order)
    L += ["| φ | N | variant | ms/step | ms/step runs | steps/strain | CPU s/strain | factorisations/step | CG it./step | list rebuilds/strain | list | contacts | assembly | factorisation | solves | stress+integr. | other |",
          "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
          *rows, ""]
    L += scaling_fits(series) + scaling_figure(series)
    names = ["scaling"]
    t2 = load("scaling_threads2")
    if t2 and t2.get("format") == 2:
        L += thread_lines(t2, sc)
        names.append("scaling_threads2")
    notes = OUT / "scaling_notes.md"
    if notes.exists():
        L += [promote(notes.read_text().rstrip("\n")), ""]
    return L + ["The fill-reducing ordering (AMD against METIS) is on "
                "[its own page](simulator_ordering.md).", ""] + source_lines(*names)


def thread_lines(t2, t1):
    """2 threads (OPENBLAS_NUM_THREADS=2 for CHOLMOD's BLAS) against the 1-thread table."""
    L = ["## Two threads", "",
         f"`OPENBLAS_NUM_THREADS=2 NUMBA_NUM_THREADS=2 {CMD} "
         "scaling --tag threads2 ...`, same states and windows: CPU is the process's CPU time "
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


def ordering_page(od):
    L = ["# Fill-reducing ordering", "",
         f"`{CMD} ordering --sizes 1600,6400` (needs `pip install pymetis`): CHOLMOD's AMD "
         "against METIS nested dissection of the particle graph (a particle's three unknowns "
         "together), φ = 0.76 after strain 0.02, medians of 7 (wall ms, one thread).  The "
         "solver variants against N: [Cost against N](simulator_scaling.md).", "",
         "| N | ordering | factor entries | first factorisation (with analysis) ms | numeric ms | two-column solve ms |",
         "|---|---|---|---|---|---|"]
    for n, row in od.items():
        for name, r in row.items():
            L.append(f"| {n} | {name} | {r['factor_entries']} | {r['first_factorisation_ms']:.1f} | "
                     f"{r['numeric_ms']:.1f} | {r['solve2_ms']:.2f} |")
    return L + [""] + source_lines("ordering")


def convergence_page(cv):
    L = ["# Speed against error", "", MACHINE, "",
         f"From one steady-state configuration of the reference scene (strain 1): label "
         f"agreement and largest position error after Δγ = {cv['short_strain']} against a "
         f"predictor–corrector run at disp_max = 2.5e-4; η_r and Z_μ over the following "
         f"Δγ = {cv['long_strain']} (block averages).  `{CMD} convergence`.  Over independent "
         "starts: [η_r against disp_max](simulator_seeds.md).", "",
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
    save_figure(fig, "speed_vs_error.png")
    return L + ["![speed against error](figures/speed_vs_error.png)", ""] + source_lines(
        "convergence")


SEEDS_READING = (
    "η_r is biased low by "
    "coarse steps while Z_μ (and so the labels' statistics) hardly moves: a step of "
    "2e-3 a (the default, DESIGN §2.5) lets gaps of order δ·ā = 1e-3 a close and "
    "overlaps of order 4e-4 a form within one step, so squeeze and contact forces are "
    "under-resolved.  Use disp_max ≤ 1e-3 for viscosities; 2e-3 is fine for contact "
    "networks.  The predictor–corrector does not buy accuracy per CPU second here: "
    "its error is dominated by non-smooth contact events (contacts opening and "
    "closing, Coulomb and critical-load switching), where both schemes are first "
    "order; it is second order on smooth problems (the two-sphere squeeze test: "
    "relative error 2.2e-3 Euler against 4.5e-6 predictor–corrector at the same step).")


def seeds_page(sd):
    L = ["# η_r against disp_max over independent starts", "", MACHINE, "",
         "Three packings (seeds 21–23) of the reference scene per disp_max, Euler, warm-up "
         "0.5, measured over Δγ = 1.5; mean ± standard error over the three runs "
         f"(`{CMD} seeds`).  This separates the bias of a coarse step "
         "from run-to-run scatter, which the single-start table of "
         "[Speed against error](simulator_convergence.md) cannot.", "",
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
    save_figure(fig, "eta_vs_dispmax.png")
    L += ["![eta_r against disp_max](figures/eta_vs_dispmax.png)", ""]
    fine = sd[dms[0]]
    notes = []
    for d in dms[1:]:
        bias = sd[d]["eta_r_mean"] / fine["eta_r_mean"] - 1
        zb = sd[d]["Z_mu_mean"] / fine["Z_mu_mean"] - 1
        notes.append(f"disp_max = {d}: η_r {100 * bias:+.0f}%, Z_μ {100 * zb:+.1f}%")
    return L + [f"Against disp_max = {dms[0]}: " + "; ".join(notes) + ".  " + SEEDS_READING,
                ""] + source_lines("seeds")


def rheology_groups():
    """{disp_max: {scene: result}} merged over ``docs/bench/rheology*.json``, and the names of
    the files per disp_max."""
    groups, names = {}, {}
    for p in sorted(OUT.glob("rheology*.json")):
        for k, v in load(p.stem).items():
            dm = v.get("disp_max", 2e-3)
            groups.setdefault(dm, {})[k] = v
            names.setdefault(dm, {})[p.stem] = None  # (a set that keeps the file order)
    return dict(sorted(groups.items())), {dm: list(n) for dm, n in names.items()}


def rheology_lines(dm, rh):
    """The table and the plot of one disp_max."""
    any_v = next(iter(rh.values()))
    L = [f"## Rheology (disp_max = {dm:g})", "",
         f"N = 400, μs = 0.5, μr = 0, CLM, disp_max = {dm:g}, automatic kn = 1000 σ/σ0, "
         f"warm-up {any_v.get('warmup', 1):g}, measured over Δγ = {any_v.get('strain', 2):g}; "
         "η_r and Z_μ are strain-weighted block averages (mean ± standard error of 4 "
         "blocks) after a warm-up.  Z_μ counts all particles (LF-DEM's convention); "
         "Z_nr and Z_μ,nr count non-rattlers only (particles with ≥ 2 frictional contacts), "
         f"taken from the final frame.  `{CMD} rheology --disp-max {dm:g}`."
         + ("  **This step size biases η_r low** (see [Speed against error]"
            "(simulator_convergence.md)): the table is kept to show by how much near jamming."
            if dm > 1e-3 else ""), "",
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
    save_figure(fig, f"rheology_dm{dm:g}.png")
    return L + ["", f"![rheology](figures/rheology_dm{dm:g}.png)", ""]


def rheology_page(groups, names):
    L = ["# Rheology against φ and σ", "", MACHINE, ""]
    for dm, rh in groups.items():
        L += rheology_lines(dm, rh)
    return L + source_lines(*[n for dm in groups for n in names[dm]])


def hard_page(hd):
    targets = sorted({v.get("strain_target", 2.0) for v in hd.values()})
    dms = sorted({v.get("disp_max", 2e-3) for v in hd.values()})
    settings = (f"current defaults (disp_max {', '.join(f'{d:g}' for d in dms)}, springs "
                f"{', '.join(sorted({str(v['springs']) for v in hd.values()}))})"
                if all("springs" in v for v in hd.values()) else
                "the step rule of the time (see the date below)")
    L = ["# Hard cases", "", MACHINE, "",
         f"N = 400, up to {' / '.join(f'{t:g}' for t in targets)} strain units each, "
         f"seed 4, {settings}; a run stops when it shear-jams, and its η_r is then "
         "not given (the shear rate has fallen to ~0) "
         f"(`{CMD} hard --strain 2`).",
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
    return L + [""] + source_lines("hard")
