"""Arrest near jamming, classified with confirmation: writes docs/arrest.md and
docs/bench/arrest_summary.json from the runs of ``scripts/bench/bench_convergence.py run``.

The runs (issue 19 section 1): the same scenes, packings (seeds) and settings as the earlier
convergence runs near jamming, sheared again under the arrest monitor (fcn_env.arrest: a window
that meets the jamming criterion is a candidate, arrested only when ``jam_confirm_windows``
further windows meet it too; a window that flows in between is a slow episode and the run goes
on).  Each start is set beside its earlier classification by the criterion alone (the first
window below the threshold stopped the run)::

    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench/bench_convergence.py run \\
        --scenes phi0.80_s10 --integrators euler_implicit --disp-max 5e-4 \\
        --seeds 11 12 13 14 15 16 17 18 19 --out docs/bench/arrest_n400
    OPENBLAS_NUM_THREADS=1 NUMBA_NUM_THREADS=1 python scripts/bench/bench_convergence.py run \\
        --scenes phi0.80_s100 --integrators euler_implicit --disp-max 5e-4 \\
        --seeds 11 12 13 --n-particles 1600 --out docs/bench/arrest_n1600
    python scripts/results/arrest_report.py

Two last sections list the scores of arrested conditions outside the studies
(``docs/bench/arrested_scores_*.json`` of ``scripts/results/score_arrested.py``) and the learning
curve over arrested training starts (``docs/bench/arrested_learning_curve.json`` of
``scripts/results/arrested_learning_curve.py``).

Counts per scene: ``n_starts``, ``n_arrested``, ``n_resumed_episodes`` (slow episodes that met the
criterion and flowed again, over all starts), the strain at arrest (median and range), and the
viscosity of the starts that flowed through the whole run (mean and standard error over them).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from fcn_common.fileio import atomic_write_text  # noqa: E402
from fcn_gnn.report import study_rows_by_key  # noqa: E402
from fcn_gnn.studies import STUDIES  # noqa: E402

#: (folder of the new runs, folder of the earlier runs of the same starts, N)
SETS = (("arrest_n400", "convergence", 400), ("arrest_n1600", "convergence_n1600", 1600))


def _runs(folder: Path) -> list:
    return [json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))
            if not p.name.endswith(".partial.json")]


def _end_strain(r) -> float:
    return float(r["strain_at_window_start"] + max(r["strain_measured"], 0.0))


def _mean_se(v):
    v = np.asarray([x for x in v if x is not None], dtype=float)
    if v.size == 0:
        return None, None
    return float(v.mean()), (float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else None)


def start_rows(new_dir: Path, old_dir: Path, n: int) -> list:
    """One row per start of the new runs with the earlier run of the same start beside it."""
    old = {(r["scene"], r["integrator"], r["disp_max"], r["seed"]): r for r in _runs(old_dir)}
    rows = []
    for r in _runs(new_dir):
        o = old.get((r["scene"], r["integrator"], r["disp_max"], r["seed"]))
        eps = r.get("resumed_episodes", [])
        rows.append(dict(
            scene=r["scene"], n_particles=n, seed=r["seed"], disp_max=r["disp_max"],
            state=r.get("arrest_state", "arrested" if r["jammed"] else "flowing"),
            strain_at_arrest=r.get("strain_at_arrest"), end_strain=_end_strain(r),
            window_strains=r.get("arrest_window_strains", []),
            n_resumed_episodes=len(eps),
            episode_strains=[[e["start_strain"], e["end_strain"]] for e in eps],
            eta_g=r["eta_g"] if not r["jammed"] else None, Z_mu=r["Z_mu"],
            cpu_s=r["cpu_warmup"] + r["cpu_window"],
            old_jammed=None if o is None else bool(o["jammed"]),
            old_end_strain=None if o is None else _end_strain(o)))
    return rows


def summary(rows) -> list:
    out = []
    for scene, n in sorted({(r["scene"], r["n_particles"]) for r in rows}):
        rs = [r for r in rows if r["scene"] == scene and r["n_particles"] == n]
        arrested = [r for r in rs if r["state"] == "arrested"]
        flowing = [r for r in rs if r["state"] != "arrested"]
        at = sorted(r["strain_at_arrest"] for r in arrested if r["strain_at_arrest"] is not None)
        eta, eta_se = _mean_se([r["eta_g"] for r in flowing])
        out.append(dict(
            scene=scene, n_particles=n, n_starts=len(rs), n_arrested=len(arrested),
            n_resumed_episodes=sum(r["n_resumed_episodes"] for r in rs),
            starts_with_resumed_episodes=sum(r["n_resumed_episodes"] > 0 for r in rs),
            strain_at_arrest_median=float(np.median(at)) if at else None,
            strain_at_arrest_range=[at[0], at[-1]] if at else None,
            eta_g_flowing=eta, eta_g_flowing_se=eta_se, n_flowing=len(flowing),
            old_n_jammed=sum(bool(r["old_jammed"]) for r in rs if r["old_jammed"] is not None),
            old_n_compared=sum(r["old_jammed"] is not None for r in rs),
            cpu_s=sum(r["cpu_s"] for r in rs)))
    return out


def _g(x, fmt="{:.3g}"):
    return "–" if x is None else fmt.format(x)


def markdown(rows, summ) -> str:
    lines = ["# Shear arrest near jamming, confirmed", "",
             "Generated by `python scripts/results/arrest_report.py` from the runs listed in its "
             "docstring (`scripts/bench/bench_convergence.py run`, converged settings: implicit "
             "tangential springs, disp_max = 5e-4; warm-up 1 strain, then a window of 2).  "
             "A start is **arrested** when the mean shear rate stayed below jam_rate·σ over a "
             "window of jam_strain = 0.02 at that rate (the criterion) and over the "
             "jam_confirm_windows = 3 windows after it (fcn_env.arrest); a window that flows "
             "again in between makes a **resumed** slow episode, logged, and the run goes on.  "
             "'earlier' is the same start (same packing, settings and step) classified by the "
             "criterion alone, which stopped the run at the first window below the threshold (those "
             "runs date from 2026-12-15/16: the solver changed since at round-off level, and the "
             "dynamics near jamming are chaotic, so the two trajectories part; compare counts, "
             "not strains).  "
             "η_g = σ·T/Δγ over the window of the starts that flowed through it (mean ± standard "
             "error over those starts).  CPU-s: process time of a start, on a 2-core machine "
             "shared with other jobs.", "",
             "| scene | N | starts | arrested | earlier: jammed | resumed episodes (starts) | "
             "γ at arrest, median (range) | η_g of flowing starts | CPU-s |",
             "|---|---|---|---|---|---|---|---|---|"]
    for s in summ:
        rng = s["strain_at_arrest_range"]
        at = "–" if rng is None else (f"{s['strain_at_arrest_median']:.2f} "
                                      f"({rng[0]:.2f}–{rng[1]:.2f})")
        eta = ("–" if s["eta_g_flowing"] is None else
               f"{s['eta_g_flowing']:.4g} ± {_g(s['eta_g_flowing_se'])} ({s['n_flowing']})")
        lines.append(f"| {s['scene']} | {s['n_particles']} | {s['n_starts']} | "
                     f"{s['n_arrested']} | {s['old_n_jammed']} of {s['old_n_compared']} | "
                     f"{s['n_resumed_episodes']} ({s['starts_with_resumed_episodes']}) | {at} | "
                     f"{eta} | {s['cpu_s']:.0f} |")
    lines += ["", "Per start (Δγ per window: the strain of the candidate window and of the "
              "confirmation windows; episodes: strain where the criterion was met → strain "
              "where the sample flowed again):", "",
              "| scene | N | seed | state | γ at arrest / end | Δγ per window | resumed episodes | "
              "earlier | η_g | Z_μ |", "|---|---|---|---|---|---|---|---|---|---|"]
    for r in sorted(rows, key=lambda r: (r["scene"], r["n_particles"], r["seed"])):
        w = ", ".join(f"{x:.1e}" for x in r["window_strains"]) or "–"
        eps = "; ".join(f"{a:.3f}→{b:.3f}" for a, b in r["episode_strains"]) or "–"
        g = r["strain_at_arrest"] if r["state"] == "arrested" else r["end_strain"]
        old = ("–" if r["old_jammed"] is None else
               (f"jammed at {r['old_end_strain']:.3f}" if r["old_jammed"] else "flowing"))
        lines.append(f"| {r['scene']} | {r['n_particles']} | {r['seed']} | {r['state']} | "
                     f"{g:.3f} | {w} | {eps} | {old} | {_g(r['eta_g'], '{:.4g}')} | "
                     f"{_g(r['Z_mu'], '{:.3f}')} |")
    return "\n".join(lines) + "\n"


def partial_markdown(bench: Path) -> list:
    """Lines of the section on arrested conditions still being sampled (the JSON files of
    ``scripts/results/score_arrested.py --out docs/bench/arrested_scores_*.json``)."""
    files = sorted(bench.glob("arrested_scores_*.json"))
    if not files:
        return []
    lines = ["", "## Arrested conditions scored by scripts/results/score_arrested.py", "",
             "Committed models scored on the arrested starts in the cache (sampler mode "
             "`arrest`: one frame per start at confirmed arrest; intervals resample starts), by "
             "`python scripts/results/score_arrested.py` (no baselines).  A condition becomes a "
             "study row, with `gap_exact`, `gap_fitted` and `majority` beside the network, through "
             "`python -m fcn_gnn.study`; the last column names the study whose "
             "`rheology.json` already scores the same data (cache key) as a study row.", "",
             "| file | cache key | starts arrested (flowed) | γ at arrest, median (range) | "
             "FCN fraction | model | accuracy [95 % over starts] | MCC [95 %] | study row |",
             "|---|---|---|---|---|---|---|---|---|"]
    rows_of = study_rows_by_key(ROOT / "results", STUDIES)
    for f in files:
        d = json.loads(f.read_text())
        g = d["strain_at_arrest"]
        for m, v in d["models"].items():
            lines.append(
                f"| {f.name} | {d['cache_key']} | {d['n_frames']} ({d['n_starts_flowed']}) | "
                f"{g['median']:.2f} ({g['min']:.2f}–{g['max']:.2f}) | {d['fcn_fraction']:.3f} | "
                f"{Path(m).name} | {v['accuracy']:.4f} [{v['accuracy_ci_low']:.4f}, "
                f"{v['accuracy_ci_high']:.4f}] | {v['mcc']:.4f} [{v['mcc_ci'][0]:.4f}, "
                f"{v['mcc_ci'][1]:.4f}] | {rows_of.get(d['cache_key'], '–')} |")
    return lines


def learning_curve_markdown(bench: Path) -> list:
    """Lines of the section on training from arrested starts
    (``scripts/results/arrested_learning_curve.py --out docs/bench/arrested_learning_curve.json``):
    per training-set size, the held-out accuracy of each model seed and the other pools'."""
    f = bench / "arrested_learning_curve.json"
    if not f.is_file():
        return []
    d = json.loads(f.read_text())
    sets = list(d["sets"])
    conds = d.get("set_conditions", {})

    def label(k):
        c = conds.get(k)
        what = k if c is None else (f"φ {c['phi']:g}, σ/σ0 {c['stress']:g}, μs {c['mu_s']:g}"
                                    + ("" if c["critical_load"] else ", no CLM"))
        return ("held out: " if k == "held_out" else "") + f"{what} ({d['sets'][k]} starts)"

    head = " | ".join(label(k) for k in sets)
    lines = ["", "## Training on arrested starts: does more help?", "",
             f"`{d['command']}`: the paper's DeepGCN (`+inputs={d['inputs']}`, the study "
             f"trainer) trained on k arrested starts of cache key {d['pool']} (one graph per "
             "start; 20 % of them for validation, split by start) and scored on "
             f"{d['sets']['held_out']} held-out starts of the same pool and on the other pools "
             "of arrested starts (every start).  Per k: the mean accuracy over the model seeds, "
             "the seeds' range in parentheses; `reference` rows are committed models trained on "
             "flowing frames (their accuracy and its 95 % interval over starts).", "",
             f"| training set | model seeds | training graphs | {head} |",
             "|---|---|---|" + "---|" * len(sets)]
    for m, v in d["reference"].items():
        cells = [f"{v[k]['accuracy']:.4f} [{v[k]['accuracy_ci_low']:.4f}, "
                 f"{v[k]['accuracy_ci_high']:.4f}]" for k in sets]
        lines.append(f"| reference: {Path(m).name} | – | – | " + " | ".join(cells) + " |")
    by_k = {}
    for r in d["runs"].values():
        by_k.setdefault(r["n_starts"], []).append(r)

    def acc(k, name):  # the accuracies of the model seeds trained on k starts
        return [r["scores"][name]["accuracy"] for r in by_k[k]]

    for k, runs in sorted(by_k.items()):
        cells = [f"{np.mean(acc(k, n)):.4f} ({min(acc(k, n)):.4f}–{max(acc(k, n)):.4f})"
                 for n in sets]
        ntr = sorted({r["n_train_graphs"] for r in runs})
        lines.append(f"| {k} arrested starts | {len(runs)} | "
                     f"{', '.join(map(str, ntr))} | " + " | ".join(cells) + " |")
    maj = next(iter(d["runs"].values()))["majority"] if d["runs"] else None
    if maj:
        lines.append("| majority (of a training set) | – | – | " + " | ".join(
            f"{maj[k]['accuracy']:.4f}" for k in sets) + " |")
    if len(by_k) > 1:
        lo, hi = min(by_k), max(by_k)
        parts = []
        for name in sets:
            a_lo, a_hi = acc(lo, name), acc(hi, name)
            sep = ("the seeds' ranges do not overlap" if min(a_hi) > max(a_lo) or
                   max(a_hi) < min(a_lo) else "the seeds' ranges overlap")
            parts.append(f"{label(name)}: {np.mean(a_hi) - np.mean(a_lo):+.4f} ({sep})")
        lines += ["", f"From {lo} to {hi} training starts the mean accuracy changes by: "
                  + "; ".join(parts) + "."]
    cpu = sum(r["training_cpu_s"] for r in d["runs"].values())
    lines += ["", f"Training CPU, all {len(d['runs'])} models: {cpu:.0f} CPU-s (one thread, "
              "machine shared with the samplers)."]
    return lines


def main():
    bench = ROOT / "docs" / "bench"
    rows = []
    for new, old, n in SETS:
        if (bench / new).is_dir():
            rows += start_rows(bench / new, bench / old, n)
    summ = summary(rows)
    atomic_write_text(bench / "arrest_summary.json",
                      json.dumps({"scenes": summ, "starts": rows}, indent=1))
    text = (markdown(rows, summ) + "\n".join(partial_markdown(bench) + learning_curve_markdown(bench))
            + "\n")
    atomic_write_text(ROOT / "docs" / "arrest.md", text.rstrip("\n") + "\n")
    print(text)


if __name__ == "__main__":
    main()
