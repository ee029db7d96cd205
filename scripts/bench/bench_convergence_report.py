"""The report of bench_convergence.py: its per-run JSON files aggregated into
``<name>_summary.json`` beside their folder, the page ``docs/<name>.md`` and the plots
``docs/figures/<name>_eta.png`` and ``<name>_speed_error.png`` (``<name>``: the folder's name;
``docs/bench/convergence`` gives docs/convergence.md).  Nothing is simulated here.

    python scripts/bench/bench_convergence.py report
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]

#: what the runs near jamming show (their numbers are in the table above; the step-limit
#: measurements in docs/benchmarks/simulator_step_limits.md, python scripts/bench/bench_step_limits.py)
NEAR_JAMMING = (
    "**Correction (2026-12-17): the 'jammed' counts in this table used the jamming criterion "
    "alone**, which stopped a run at the first window whose mean shear rate fell below "
    "10⁻⁴·σ.  Rerun from the same packings with the arrest confirmed over three more windows "
    "([arrest.md](arrest.md), `python scripts/results/arrest_report.py`), 1 of the 9 N = 400 starts at "
    "σ/σ0 = 10, disp_max 5e-4 arrests and 8 flow through γ = 3 (η_g = 1609 ± 120 over those 8); "
    "the criterion alone had called 7 of them jammed, mostly slow episodes that flow on.  "
    "{n1600_s100}The text below is the earlier reading of these rows.  "
    "**Near jamming (φ = 0.80).**  At σ/σ0 = 10 and N = 400 most starts shear-jam under every "
    "converged scheme: 2 of 3 at each disp_max of 2e-3, 1e-3 and the capped explicit springs, "
    "and 7 of 9 at disp_max 5e-4 ('γ at jam': 3 during the warm-up, 4 in the window; which "
    "starts jam changes with the step, the dynamics are chaotic).  The starts still flowing at "
    "γ = 3 are survivors of a jamming process, so the η_g of that row (two starts) is a "
    "viscosity conditional on not having jammed yet, not a steady value.  The jamming is "
    "a finite-size effect, as far as three starts show: at N = 1600 all three starts flow "
    "through γ = 3 (at N = 400's survival of 2 in 9, three survivors in three had a 1 % chance; "
    "same protocol, "
    "`python scripts/bench/bench_convergence.py run --scenes phi0.80_s10 --integrators euler_implicit "
    "--disp-max 5e-4 --n-particles 1600 --out docs/bench/convergence_n1600`; "
    "[convergence_n1600.md](convergence_n1600.md)), and their η_g over the window is the "
    "steady value at φ = 0.80 (the N = 400 survivors sit above it).  At σ/σ0 = 100 every start "
    "shear-jams within the warm-up, at both sizes: 3 of 3 by γ = 0.33 at N = 400 (disp_max "
    "2e-3) and 3 of 3 by γ = 0.62 at N = 1600 (disp_max 5e-4, median 0.38; same command with "
    "`--scenes phi0.80_s100`), with Z_μ = 2.82 at jam at both sizes.  This scene has no "
    "steady viscosity to converge to: it lies beyond shear jamming, where the paper calls it "
    "'nearly shear-jammed' with Z_μ ≈ 3.  The old uncapped rule keeps every start flowing: coarse "
    "steps fluidise the sample.  With implicit springs the step near jamming is set by the slip "
    "speed of sliding contacts (`Simulator.step_limits`: the slip limit and the implicit "
    "step's rung bind more than 95 % of the steps, the fastest particle the rest), and that "
    "speed grows with the step: halving disp_max from 2e-3 to 5e-4 cuts the CPU time per "
    "strain instead of doubling it (docs/benchmarks/simulator_step_limits.md, `python scripts/bench/bench_step_limits.py`, "
    "and the CPU-s/strain column above).  Near jamming use disp_max = 5e-4: the cheapest of the "
    "values tried there (2.5e-4 costs more again) and, over one window from one state, within "
    "4 % of 2.5e-4 in η_g where 1e-3 and 2e-3 are 18-21 % below it.  The default (2e-3) is "
    "converged at φ = 0.76.")



def _arrest_summary() -> dict:
    path = ROOT / "docs" / "bench" / "arrest_summary.json"
    return json.loads(path.read_text()) if path.is_file() else {"scenes": [], "starts": []}


def _starts_of(d: dict, scene: str, n_particles: int) -> list:
    """The starts of ``arrest_summary.json`` (``d``) of one scene and size, by seed."""
    return sorted((r for r in d["starts"] if (r["scene"], r["n_particles"]) ==
                   (scene, n_particles)), key=lambda r: r["seed"])


def n1600_s100_text(d: dict) -> str:
    """The sentence of :data:`NEAR_JAMMING` on N = 1600, σ/σ0 = 100 rerun with confirmation,
    from ``arrest_summary.json`` (``d``): how many of the starts arrest, their η_g and Z_μ."""
    s = next((x for x in d["scenes"] if (x["scene"], x["n_particles"]) ==
              ("phi0.80_s100", 1600)), None)
    if s is None:
        return ""
    starts = _starts_of(d, "phi0.80_s100", 1600)
    seeds = ", ".join(str(r["seed"]) for r in starts)
    flow = [r for r in starts if r["state"] == "flowing"]
    etas = [f"{r['eta_g']:.0f}" for r in flow if r.get("eta_g") is not None]
    zmu = [r["Z_mu"] for r in flow if r.get("Z_mu")]
    nums = ([f"η_g = {', '.join(etas[:-1])}{' and ' if len(etas) > 1 else ''}{etas[-1]} over "
             "the window"] if etas else []) + ([f"Z_μ = {np.mean(zmu):.2f}"] if zmu else [])
    what = (f"{s['n_flowing']} of them flow through γ = 3" if s["n_arrested"] == 0 else
            f"{s['n_arrested']} arrest and {s['n_flowing']} flow through γ = 3")
    return (f"At σ/σ0 = 100 and N = 1600, {s['n_starts']} starts rerun with confirmation "
            f"(seeds {seeds}; the criterion alone had stopped {s['old_n_jammed']} of "
            f"{s['old_n_compared']} of them as jammed by γ = 0.62): {what}, with "
            f"{s['n_resumed_episodes']} slow episodes that resumed"
            + (f" ({', '.join(nums)})" if nums else "") + ", [arrest.md](arrest.md)).  ")


def confirmed_lines(n_parts) -> list:
    """Lines on this size's scenes rerun with the arrest confirmation (docs/bench/
    arrest_summary.json of ``scripts/results/arrest_report.py``): the table above has the
    jamming criterion alone for them."""
    d = _arrest_summary()
    scenes = [s for s in d["scenes"] if s["n_particles"] in n_parts]
    if not scenes:
        return []
    out = ["", "**Rerun with the arrest confirmed** over three more windows (the 'jammed' "
           "counts above used the jamming criterion alone, which stopped a run at the first "
           "window below 10⁻⁴·σ; per start: [arrest.md](arrest.md), `python "
           "scripts/results/arrest_report.py`):", ""]
    for s in scenes:
        rng = s["strain_at_arrest_range"]
        at = ("" if rng is None else f", at γ = {s['strain_at_arrest_median']:.2f} "
              f"({rng[0]:.2f}–{rng[1]:.2f})")
        eta = ("" if s["eta_g_flowing"] is None else
               f"; η_g of the {s['n_flowing']} flowing through γ = 3: {s['eta_g_flowing']:.4g}"
               + ("" if s["eta_g_flowing_se"] is None else f" ± {s['eta_g_flowing_se']:.2g}"))
        zmu = [r["Z_mu"] for r in _starts_of(d, s["scene"], s["n_particles"])
               if r["state"] == "flowing" and r.get("Z_mu")]
        eta += f", Z_μ {np.mean(zmu):.3f}" if zmu else ""
        out.append(f"* {s['scene']}, N = {s['n_particles']}: {s['n_arrested']} of "
                   f"{s['n_starts']} starts arrest{at} (the criterion alone: "
                   f"{s['old_n_jammed']} of {s['old_n_compared']}), "
                   f"{s['n_resumed_episodes']} slow episodes resumed{eta}; "
                   f"{s['cpu_s'] / 60:.0f} CPU-min.")
    return out

def _mean_se(v):
    v = np.asarray([x for x in v if x is not None and np.isfinite(x)], dtype=float)
    if v.size == 0:
        return None, None, 0
    se = float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else None
    return float(v.mean()), se, int(v.size)


def _jam_text(strains, z_mu=()) -> str:
    """Median (range) of the strains at jam, and the mean Z_μ at jam where it was measured."""
    if not strains:
        return "–"
    med = float(np.median(strains))
    txt = f"{med:.2f}" if len(strains) == 1 else f"{med:.2f} ({min(strains):.2f}–{max(strains):.2f})"
    if len(z_mu):
        txt += f"; Z_μ {np.mean(z_mu):.2f}" + (f" ({len(z_mu)})" if len(z_mu) < len(strains) else "")
    return txt


def _load_runs(out) -> list:
    """Every finished run's JSON in ``out`` (the checkpoints of unfinished runs left out)."""
    return [json.loads(p.read_text()) for p in sorted(out.glob("*.json"))
            if not p.name.endswith(".partial.json")]


def _group_row(scene, integ, frac, dm, rs) -> dict:
    """One table row: the starts ``rs`` of one (scene, integrator, spring cap, disp_max), the
    jammed ones counted apart, means and standard errors over the flowing ones."""
    jam_at = sorted(r["strain_at_window_start"] + max(r["strain_measured"], 0.0)
                    for r in rs if r["jammed"] and "strain_at_window_start" in r)
    row = dict(scene=scene, integrator=integ, spring_dt_fraction=frac, disp_max=dm,
               n_starts=len(rs),
               jammed=sum(bool(r["jammed"]) for r in rs),
               # strain (warm-up included) at which each jammed start jammed
               jam_strains=jam_at,
               # Z_mu of the starts that jammed in the warm-up: their window is the state
               # at jam (a start that jammed later averaged Z_mu over its flowing part)
               # (runs of the first version jammed without recording Z_mu)
               jam_Z_mu=[float(r["Z_mu"]) for r in rs if r["jammed"]
                         and r.get("Z_mu") is not None
                         and r.get("strain_measured", 1.0) < 1e-3])
    flowing = [r for r in rs if not r["jammed"]]
    for key in ("eta_g", "eta_t", "Z", "Z_mu", "prevalence", "sliding_fraction",
                "cpu_per_strain",
                "spring_bound_fraction"):
        m, se, n = _mean_se([r[key] for r in flowing])
        row[key], row[key + "_se"] = m, se
    return row


def _rows(runs) -> list:
    """The table rows, grouped by (scene, integrator, spring cap, disp_max) and sorted by
    scene, integrator, then the largest cap and disp_max first ('none' before any cap)."""
    groups = {}
    for r in runs:
        r.setdefault("spring_dt_fraction", None)
        groups.setdefault((r["scene"], r["integrator"], r["spring_dt_fraction"], r["disp_max"]),
                          []).append(r)

    def order(kv):
        scene, integ, frac, dm = kv[0]
        return (scene, integ, -1.0 if frac is None else -frac, -dm)

    return [_group_row(scene, integ, frac, dm, rs)
            for (scene, integ, frac, dm), rs in sorted(groups.items(), key=order)]


def _mark_converged(rows) -> None:
    """Add ``eta_g_rel_to_finest`` to the Euler rows of each scene: eta_g over that of the
    finest explicit-Euler setting with data (smallest spring cap fraction, then disp_max)."""
    for scene in sorted({r["scene"] for r in rows}):
        sub = [r for r in rows if r["scene"] == scene and r["integrator"] == "euler"
               and r["eta_g"] is not None]
        if not sub:
            continue
        sub += [r for r in rows if r["scene"] == scene and r["integrator"] == "euler_implicit"
                and r["eta_g"] is not None]
        # reference: explicit Euler at the smallest spring cap fraction, then the smallest
        # disp_max
        finest = min((r for r in sub if r["integrator"] == "euler"),
                     key=lambda r: (r["spring_dt_fraction"] is None,
                                    r["spring_dt_fraction"] or 0.0, r["disp_max"]))
        for r in sub:
            r["eta_g_rel_to_finest"] = r["eta_g"] / finest["eta_g"]


def _intro(summary, args, n_parts) -> list:
    """The page's title and the paragraph saying how the table was made and what it shows."""
    return ["# Converged rheology near jamming", "",
            f"Generated by `python scripts/bench/bench_convergence.py report{args}` from the runs of "
            f"`python scripts/bench/bench_convergence.py run{args}` "
            f"(N = {' and '.join(map(str, n_parts))}, μs = 0.5, CLM F0 = 1, automatic "
            "kn = 1000·σ/σ0, LF-DEM contact law).  Integrators: `euler` = explicit springs (spring "
            "cap as listed; 'none' = dt from disp_max alone, the old rule), `euler_implicit` = "
            "Euler with the sticking tangential springs by linearised backward Euler (the "
            "default, `springs=\"auto\"`), `predictor_corrector`.  Each start: warm-up "
            f"{summary['warmup']} strain from its random packing, then a window of "
            f"{summary['window']} strain.  η_g = σ/⟨γ̇⟩_t over the window (= strain-averaged "
            "η_r), η_t = time average of η_r(t); Z, Z_μ strain-weighted.  ± = standard error over "
            "independent starts (flowing starts only; jammed starts counted apart).  'spring' = "
            "fraction of steps whose dt was set by the contact stability cap rather than "
            "disp_max.  The table holds the runs finished so far: `run` resumes where it "
            "stopped (finished runs are skipped, an unfinished one continues from its last "
            "block).  CPU-s/strain is the process's CPU time; runs made while the 2-core "
            "machine was shared (the first sitting ran at load 3–14) cost more per step than "
            "on an idle one.  'γ at jam': the strain (warm-up included) at which the jammed "
            "starts jammed, median and range, and the mean Z_μ at jam of the starts that "
            "jammed within the warm-up (their count in brackets where not all did).", ""]


def _pm(m, se, fmt="{:.3g}") -> str:
    """``m ± se`` in ``fmt`` ('–' without a mean, no ± without an error)."""
    if m is None:
        return "–"
    return fmt.format(m) + (f" ± {fmt.format(se)}" if se is not None else "")


def _table(rows) -> list:
    """The Markdown table, one line per row of :func:`_rows`."""
    lines = ["| scene | integrator | spring cap | disp_max | starts (jammed) | γ at jam | η_g | η_t "
             "| Z | Z_μ | FCN fraction | sliding | η_g / finest | spring | CPU-s/strain |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        lines.append(
            f"| {r['scene']} | {r['integrator']} | "
            f"{'none' if r['spring_dt_fraction'] is None else r['spring_dt_fraction']} | "
            f"{r['disp_max']:g} | {r['n_starts']} "
            f"({r['jammed']}) | {_jam_text(r['jam_strains'], r['jam_Z_mu'])} | {_pm(r['eta_g'], r['eta_g_se'])} | {_pm(r['eta_t'], r['eta_t_se'])} "
            f"| {_pm(r['Z'], r['Z_se'])} | {_pm(r['Z_mu'], r['Z_mu_se'])} | "
            f"{_pm(r['prevalence'], r['prevalence_se'])} | "
            f"{_pm(r['sliding_fraction'], r['sliding_fraction_se'])} | "
            f"{r.get('eta_g_rel_to_finest', float('nan')):.3f} | "
            f"{r['spring_bound_fraction'] or 0:.2f} | {_pm(r['cpu_per_strain'], None, '{:.1f}')} |")
    return lines


def _plot_eta(plt, rows, name) -> None:
    """docs/figures/<name>_eta.png: eta_g against disp_max per scene, integrator and cap."""
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for scene in sorted({r["scene"] for r in rows}):
        for integ in sorted({r["integrator"] for r in rows}):
            for frac in sorted({r["spring_dt_fraction"] for r in rows},
                               key=lambda f: -1 if f is None else f):
                sub = [r for r in rows if r["scene"] == scene and r["integrator"] == integ
                       and r["eta_g"] is not None and r["spring_dt_fraction"] == frac]
                if sub:
                    ax.errorbar([r["disp_max"] for r in sub], [r["eta_g"] for r in sub],
                                yerr=[r["eta_g_se"] or 0 for r in sub], marker="o",
                                capsize=3, ls="--" if frac is None else "-",
                                label=f"{scene} {integ} cap={frac}")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("disp_max (a)")
    ax.set_ylabel(r"$\eta_r = \sigma/\langle\dot\gamma\rangle$")
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(ROOT / "docs" / "figures" / f"{name}_eta.png", dpi=120)
    plt.close(fig)


def _plot_speed_error(plt, rows, name) -> None:
    """docs/figures/<name>_speed_error.png: CPU-s per strain against |eta_g / finest - 1|
    per setting (floor 1e-3)."""
    fig, ax = plt.subplots(figsize=(5.5, 4))
    for scene in sorted({r["scene"] for r in rows}):
        for integ in sorted({r["integrator"] for r in rows}):
            sub = [r for r in rows if r["scene"] == scene and r["integrator"] == integ
                   and r.get("eta_g_rel_to_finest") is not None and r["cpu_per_strain"]]
            for r in sub:
                err = max(abs(r["eta_g_rel_to_finest"] - 1.0), 1e-3)
                cap = "none" if r["spring_dt_fraction"] is None else r["spring_dt_fraction"]
                ax.scatter(r["cpu_per_strain"], err, marker="o" if integ == "euler" else "s")
                ax.annotate(f"{scene} {integ}\ncap {cap} dm {r['disp_max']:g}",
                            (r["cpu_per_strain"], err), fontsize=5)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("CPU-s per strain (shared machine)")
    ax.set_ylabel(r"$|\eta_g/\eta_{g,\rm finest} - 1|$ (floor 1e-3)")
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(ROOT / "docs" / "figures" / f"{name}_speed_error.png", dpi=120)
    plt.close(fig)


def write_report(out: Path, default_out: bool, n_particles: int) -> None:
    """Aggregate the runs in the folder ``out`` into <name>_summary.json beside it,
    docs/<name>.md and docs/figures/<name>_eta.png, _speed_error.png (<name>: the folder's
    name).  ``default_out``: ``out`` is the study's own folder (the page then carries the
    reading near jamming and its command no --out); ``n_particles``: N of runs written before
    the field existed."""
    runs = _load_runs(out)
    rows = _rows(runs)
    # converged value: the finest disp_max with data; within-5% disp_max against it
    _mark_converged(rows)
    summary = dict(rows=rows, warmup=runs[0]["warmup"] if runs else None,
                   window=runs[0]["window"] if runs else None,
                   command=" ".join(sys.argv), date=time.strftime("%Y-%m-%d %H:%M"))
    # the default folder writes docs/convergence.md, convergence_summary.json and
    # figures/convergence_*.png; another --out writes the same files under its own name
    name = out.name
    # runs written before the field existed take --n-particles (all committed ones: 400)
    n_parts = sorted({int(r.get("n_particles", n_particles)) for r in runs}) or [n_particles]
    summary["n_particles"] = n_parts
    (out.parent / f"{name}_summary.json").write_text(json.dumps(summary, indent=1))
    args = ("" if default_out else
             f" --out {os.path.relpath(out.resolve(), ROOT)} --n-particles {n_parts[0]}")
    lines = _intro(summary, args, n_parts) + _table(rows)
    if default_out:
        lines += ["", NEAR_JAMMING.replace("{n1600_s100}", n1600_s100_text(_arrest_summary()))]
    else:
        lines += confirmed_lines(n_parts)
    (ROOT / "docs" / f"{name}.md").write_text("\n".join(lines) + "\n")
    print("\n".join(lines))
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        _plot_eta(plt, rows, name)
        _plot_speed_error(plt, rows, name)
    except ImportError:  # pragma: no cover
        pass
