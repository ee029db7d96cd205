"""Reports: JSON, CSV, Markdown and figures of a training run and of a study.

Run level (:mod:`fcn_gnn.train`): :func:`write_metrics` writes ``metrics.json`` /
``metrics.csv`` / ``metrics.md``; :func:`write_plots` the figures of :mod:`fcn_gnn.plots`.

Study level (:mod:`fcn_gnn.study`): :func:`write_summary` turns the rows of a study (one per
training condition x test condition x input set x model, keys :data:`SUMMARY_KEYS`) into
``summary.json`` / ``summary.csv`` / ``summary.md``; :func:`study_figures` draws accuracy
against the test parameter (one line per training condition, baselines dashed) and the
rheology; ``python -m fcn_gnn.report docs`` regenerates ``docs/studies.md`` from every
``results/<study>/`` (tables from ``summary.json``, never typed by hand; its prose from the
Markdown template ``fcn_gnn/templates/studies_intro.md``, :func:`template`).  The tables and
document of the studies beyond the paper: :mod:`fcn_gnn.beyond_report`.

Every file is written atomically (temporary name, then rename).
"""

from __future__ import annotations

import argparse
import csv
import io
import json
import math
import os
import statistics
from importlib import resources
from pathlib import Path

from fcn_common.fileio import atomic_write_text
from fcn_gnn import plots
from fcn_gnn.metrics import METRIC_NAMES
from fcn_gnn.studies import BASE_SIM, N_LARGE, STUDIES

__all__ = ["atomic_text", "main", "template", "write_metrics", "metrics_markdown", "write_plots",
           "SUMMARY_KEYS", "write_summary", "summary_markdown", "study_figures",
           "study_cost_markdown", "write_studies_doc", "study_rows_by_key",
           "outside_arrested_markdown"]

CSV_FIELDS = ["condition", "param", "value", "model"] + list(METRIC_NAMES)
#: keys of every row of ``results/<study>/summary.json`` (``model_dir`` only on deepgcn rows):
#: ``train``/``test`` every parameter of the condition; ``accuracy`` the paper's (per graph,
#: averaged over graphs) with ``accuracy_ci`` its 95 % bootstrap interval; ``mcc``
#: and ``prevalence`` pooled over particles; ``n_graphs`` scored test graphs; ``n_particles``
#: the system size N; ``n_train_graphs`` the training split (validation graphs excluded);
#: ``jammed`` true where the test condition shear-jams (metrics null)
SUMMARY_KEYS = ("train", "test", "inputs", "model", "accuracy", "accuracy_ci", "mcc",
                "prevalence", "n_graphs", "n_particles", "n_train_graphs", "jammed",
                "model_dir")
#: keys of rows scored since 2026-12-17: ``ci_over`` ("starts": ``accuracy_ci`` and ``mcc_ci``
#: resample independent starts, or "graphs") and ``n_starts`` (independent test starts); rows
#: scored before lack them and their intervals are over graphs.  Since the arrest rule 2
#: (``fcn_gnn.study.RULE_VERSION``): ``state`` ("flowing": frames of flowing starts;
#: "arrested": frames at confirmed arrest, a shear-jammed state, scored although ``jammed``),
#: ``n_arrested`` (starts of the test condition that arrested), ``n_resumed_episodes``
OPTIONAL_SUMMARY_KEYS = ("ci_over", "n_starts", "state", "n_arrested", "n_resumed_episodes")


def atomic_text(path: Path, text: str) -> None:
    """Write ``text`` atomically (:func:`fcn_common.fileio.atomic_write_text`)."""
    atomic_write_text(path, text)


# ---------------------------------------------------------------------------- run level
def write_metrics(metrics: dict, out_dir: Path) -> None:
    out_dir = Path(out_dir)
    atomic_text(out_dir / "metrics.json", json.dumps(metrics, indent=2, sort_keys=False))
    buf = io.StringIO()
    w = csv.DictWriter(buf, CSV_FIELDS)
    w.writeheader()
    for cond, entry in metrics["conditions"].items():
        for model, m in entry["models"].items():
            w.writerow({"condition": cond, "param": entry["param"], "value": entry["value"],
                        "model": model, **{k: m[k] for k in METRIC_NAMES}})
    atomic_text(out_dir / "metrics.csv", buf.getvalue())
    atomic_text(out_dir / "metrics.md", metrics_markdown(metrics))


def metrics_markdown(metrics: dict, keys=("accuracy", "mcc", "f1", "balanced_accuracy",
                                          "prevalence")) -> str:
    lines = ["| condition | param | value | model | " + " | ".join(keys) + " | graphs |",
             "|---|---|---|---|" + "---|" * len(keys) + "---|"]
    for cond, entry in metrics["conditions"].items():
        for model, m in entry["models"].items():
            vals = " | ".join(f"{m[k]:.4f}" for k in keys)
            lines.append(f"| {cond} | {entry['param']} | {entry['value']} | {model} | {vals} | "
                         f"{m['n_graphs']} |")
    return "\n".join(lines) + "\n"


def template(name: str) -> str:
    """The text of the Markdown template ``fcn_gnn/templates/<name>`` (a document's prose)."""
    return (resources.files("fcn_gnn") / "templates" / name).read_text(encoding="utf-8")


def write_plots(plot_dir, history, metrics, graphs_by_cond, predictions) -> list:
    return plots.make_all(plot_dir, history, metrics, graphs_by_cond, predictions)


# ---------------------------------------------------------------------------- study level
def _fmt(v, nd=4):
    if v is None:
        return "–"
    if isinstance(v, float):
        return f"{v:.{nd}f}" if math.isfinite(v) else str(v)
    return str(v)


def _cond_label(d: dict, param: str) -> str:
    return f"{param}={d.get(param):g}" if isinstance(d.get(param), (int, float)) else str(d)


def _check_rows(rows, extra_keys=()) -> None:
    for i, r in enumerate(rows):
        want = set(SUMMARY_KEYS) - ({"model_dir"} if r.get("model") != "deepgcn" else set())
        if set(r) - set(extra_keys) - set(OPTIONAL_SUMMARY_KEYS) != want:
            raise ValueError(f"summary row {i} has keys {sorted(r)}; expected {sorted(want)}"
                             + (f" plus any of {sorted(extra_keys)}" if extra_keys else ""))


#: intervals over fewer starts than this are marked ``‡`` (:func:`ci_text`): the percentile
#: bootstrap of 2 or 3 start means holds the true mean in about 51 % or 76 % of draws, not 95 %
#: (docs/bench/bootstrap_coverage.json)
FEW_STARTS = 4


def ci_text(ci, over=None, digits: int = 3, n_starts=None) -> str:
    """``[lo, hi]`` of an interval (``digits`` decimals); ``†`` marks one over graphs (rows
    written before intervals resampled independent starts), ``‡`` one over fewer than
    :data:`FEW_STARTS` starts (``n_starts``); ``[n/a]`` where fewer than two starts give
    none."""
    if ci is None or ci[0] is None:
        return "[n/a]"
    mark = "†" if over != "starts" else (
        "‡" if n_starts is not None and int(n_starts) < FEW_STARTS else "")
    return f"[{ci[0]:.{digits}f}, {ci[1]:.{digits}f}]" + mark


def row_ci(r: dict, key: str = "accuracy_ci", digits: int = 3) -> str:
    """:func:`ci_text` of a summary row's interval ``key`` (its ``ci_over`` and ``n_starts``)."""
    return ci_text(r[key], r.get("ci_over"), digits, r.get("n_starts"))


#: the note under every table whose intervals may be over graphs
CI_NOTE = ("Intervals: 95 % percentile bootstrap over independent starts (each start's frames "
           "resampled together); † marks an interval over graphs, from rows scored before "
           "2026-12-17 (frames of one start are correlated, so those are too narrow); ‡ marks "
           "one over 2 or 3 starts, which holds the mean in about 51 % or 76 % of draws rather "
           "than 95 % (docs/bench/bootstrap_coverage.json): read it as a spread, not an "
           "interval.")


def summary_markdown(rows, param: str) -> str:
    """One table per input set: rows = training condition x test condition, columns = models
    (accuracy [95 % CI] / MCC); jammed test conditions say so."""
    models = ["deepgcn", "gap_exact", "gap_fitted", "majority"]
    out = []
    for inputs in sorted({r["inputs"] for r in rows}, key=lambda s: (s != "paper", s)):
        sub = [r for r in rows if r["inputs"] == inputs]
        out.append(f"**inputs = {inputs}** (accuracy = mean over graphs [95 % bootstrap "
                   f"interval] / MCC)\n\n{CI_NOTE}\n")
        out.append("| train | test | prevalence | " + " | ".join(models) + " | graphs |")
        out.append("|---|---|---|" + "---|" * len(models) + "---|")
        keyf = lambda r: (json.dumps(r["train"], sort_keys=True), r["test"].get(param, 0))  # noqa: E731
        # a training condition is named by what varies between the study's training conditions
        varying = [k for k in sub[0]["train"] if len({r["train"][k] for r in rows}) > 1] \
            or [param]
        seen = {}
        base_n = plots.base_size(sub)
        for r in sorted(sub, key=keyf):
            seen.setdefault((json.dumps(r["train"], sort_keys=True),
                             json.dumps(r["test"], sort_keys=True),
                             r.get("state", "flowing"), r.get("n_particles")), {})[r["model"]] = r
        for (tr, te, state, n), by_model in seen.items():
            tr, te = json.loads(tr), json.loads(te)
            train_l = ", ".join(f"{k}={tr[k]:g}" for k in tr if k in varying)
            test_l = ", ".join(f"{k}={te[k]:g}" for k in te if te[k] != tr.get(k))
            if n is not None and n != base_n:  # the training parameters at another size
                test_l = (test_l or "same parameters") + f", N={n}"
            test_l = test_l or "(training condition)"
            any_r = next(iter(by_model.values()))
            if state == "arrested":
                test_l += f" (arrested: {any_r.get('n_arrested')} starts)"
            if any_r["accuracy"] is None and (any_r["jammed"] or state == "arrested"):
                cells = ["shear-jammed" if any_r["jammed"] else "no start arrested"] * len(models)
                prev = "–"
            else:
                cells = []
                for m in models:
                    r = by_model.get(m)
                    if r is None:
                        cells.append("–")
                        continue
                    cells.append(f"{r['accuracy']:.4f} "
                                 f"{row_ci(r, digits=4)} / "
                                 f"{r['mcc']:.3f}")
                prev = _fmt(any_r["prevalence"], 3)
            out.append(f"| {train_l} | {test_l} | {prev} | " + " | ".join(cells) +
                       f" | {any_r['n_graphs']} |")
        out.append("")
    return "\n".join(out) + "\n"


def write_summary(rows, out_dir: Path, param: str, extra_keys=(), markdown=None) -> None:
    """``summary.json`` (the rows), ``summary.csv`` (train/test flattened as ``train.phi`` ...)
    and ``summary.md`` in ``out_dir``.  ``extra_keys``: row keys allowed beside
    :data:`SUMMARY_KEYS` (written as CSV columns after them, e.g. ``level``); ``markdown``: the
    text of ``summary.md`` (default :func:`summary_markdown`)."""
    rows = list(rows)
    _check_rows(rows, extra_keys)
    out_dir = Path(out_dir)
    atomic_text(out_dir / "summary.json", json.dumps(rows, indent=1) + "\n")
    tkeys = sorted({k for r in rows for k in r["train"]})
    skeys = sorted({k for r in rows for k in r["test"]})
    fields = ([f"train.{k}" for k in tkeys] + [f"test.{k}" for k in skeys] +
              ["inputs", "model", "accuracy", "accuracy_ci_low", "accuracy_ci_high", "mcc",
               "prevalence", "n_graphs", "n_particles", "n_train_graphs", "jammed", "model_dir",
               *OPTIONAL_SUMMARY_KEYS, *extra_keys])
    buf = io.StringIO()
    w = csv.DictWriter(buf, fields)
    w.writeheader()
    for r in rows:
        ci = r["accuracy_ci"] or [None, None]
        w.writerow({**{f"train.{k}": r["train"].get(k) for k in tkeys},
                    **{f"test.{k}": r["test"].get(k) for k in skeys},
                    **{k: r.get(k) for k in ("inputs", "model", "accuracy", "mcc", "prevalence",
                                             "n_graphs", "n_particles", "n_train_graphs",
                                             "jammed", "model_dir", *OPTIONAL_SUMMARY_KEYS,
                                             *extra_keys)},
                    "accuracy_ci_low": ci[0], "accuracy_ci_high": ci[1]})
    atomic_text(out_dir / "summary.csv", buf.getvalue())
    atomic_text(out_dir / "summary.md",
                summary_markdown(rows, param) if markdown is None else markdown)


def study_figures(rows, rheology: dict, out_dir: Path, param: str, groups) -> list:
    """``accuracy_vs_<param>.png`` (one panel per group x input set; DeepGCN solid, one line per
    training condition; gap_fitted and majority dashed in the same colour; gap_exact dashed
    black) and ``rheology_vs_<param>.png`` (eta_r, Z, Z_mu of every condition with standard
    errors over starts, one line per group).  ``groups``: list of (label, fixed dict)."""
    out_dir = Path(out_dir)
    paths = []
    try:  # panels in the order of their fixed values (sigma/sigma0 = 5, 10, 50, 100)
        groups = sorted(groups, key=lambda g: tuple(sorted((k, float(v))
                                                           for k, v in g[1].items())))
    except (TypeError, ValueError):
        pass
    if rows:
        paths.append(plots.study_accuracy(rows, param, groups,
                                          out_dir / f"accuracy_vs_{param}.png"))
    if rheology:
        paths.append(plots.study_rheology(rheology, param, groups,
                                          out_dir / f"rheology_vs_{param}.png"))
    return paths


# ---------------------------------------------------------------------------- docs


def _grid_markdown(study) -> str:
    """The study's grid from fcn_gnn.studies (groups, training and test conditions)."""
    lines = ["| group | train | test | graphs per test condition |", "|---|---|---|---|"]
    for fixed, trains, tests in study.group_conditions():
        lab = ", ".join(f"{k}={v:g}" for k, v in fixed.items()) or "–"
        ps = [c.params(study.param) for c in trains]
        vary = [k for k in ps[0] if len({p[k] for p in ps}) > 1] or [study.param]
        tr = "; ".join(", ".join(f"{k}={p[k]:g}" for k in vary) for p in ps)
        base_n = trains[0].sim["n_particles"]
        te = ", ".join(f"{c.params(study.param)[study.param]:g}"
                       + (" (arrested)" if c.arrested else "")
                       + (f" (N = {c.sim['n_particles']})" if c.sim["n_particles"] != base_n
                          else "") for c in tests)
        lines.append(f"| {lab} | {tr} | {study.param} = {te} | "
                     f"{sorted({c.n_graphs for c in tests})} |")
    return "\n".join(lines) + "\n"


def _scored(rows, study, train, test) -> bool:
    """Whether ``rows`` hold a DeepGCN row with numbers for training condition ``train`` on
    test condition ``test`` (same parameters, size and state)."""
    tp, sp = train.params(study.param), test.params(study.param)
    state = "arrested" if test.arrested else "flowing"
    return any(r["model"] == "deepgcn" and r["train"] == tp and r["test"] == sp
               and r.get("n_particles", 400) == test.sim["n_particles"]
               and r.get("state", "flowing") == state and r.get("accuracy") is not None
               for r in rows)


def pending_markdown(study, rows: list, cost: dict) -> str:
    """The study's grid points without numbers at this commit, by cause: training conditions
    with no model (not sampled or trained yet; or every start arrested, from ``cost.json``)
    and test conditions no model has scored yet (a flowing test condition whose every start
    arrested has a jammed row, its numbers on its arrested condition: not pending), each with
    the command that samples it; empty when every grid point has numbers."""
    untrainable = {u["train"] for sit in cost.get("sittings", [])
                   for u in sit.get("untrainable", [])}
    jammed = {(json.dumps(r["test"], sort_keys=True), r.get("n_particles", 400))
              for r in rows if r.get("jammed") and r.get("state", "flowing") == "flowing"}
    no_model, no_test = [], []
    for _, trains, tests in study.group_conditions():
        for tr in trains:
            if not any(r["train"] == tr.params(study.param) for r in rows) \
                    and tr.name not in untrainable:
                no_model.append(tr.name)
        for te in tests:
            if (json.dumps(te.params(study.param), sort_keys=True),
                    te.sim["n_particles"]) in jammed and not te.arrested:
                continue
            if not any(_scored(rows, study, tr, te) for tr in trains):
                no_test.append(te.name)
    if not no_model and not no_test:
        return ""
    out = ["Grid points without numbers at this commit (their data are being sampled; "
           f"`python -m fcn_gnn.studies status {study.name}` shows what the cache holds, "
           f"`python -m fcn_gnn.studies sample {study.name} --only '^NAME$'` samples one "
           f"condition, then `python -m fcn_gnn.study {study.name} --no-sample` trains and "
           "scores):\n"]
    if no_model:
        out.append("* training conditions with no model yet: "
                   + ", ".join(f"`{n}`" for n in no_model))
    if no_test:
        out.append("* test conditions no model has scored yet: "
                   + ", ".join(f"`{n}`" for n in no_test))
    return "\n".join(out) + "\n"


def near_jamming_markdown(summary_path: Path) -> str:
    """The opening statement of docs/studies.md: the arrest counts near jamming measured with
    confirmation (``docs/bench/arrest_summary.json``, written by ``scripts/results/arrest_report.py``);
    empty when that file does not exist."""
    summary_path = Path(summary_path)
    if not summary_path.is_file():
        return ""
    scenes = json.loads(summary_path.read_text())["scenes"]
    out = ["**Near jamming, measured.**  A sample counts as shear-arrested only when the mean "
           "shear rate stays below 10⁻⁴·σ over a window of strain 0.02 at that rate and over "
           "the three windows after it (fcn_env.arrest); a window that flows in between is a "
           "slow episode, logged, and the run goes on.  Converged step (implicit springs, "
           "disp_max = 5e-4), warm-up 1 strain and a window of 2, the same packings as the "
           "earlier runs that used the criterion alone:"]
    for sc in scenes:
        phi, stress = sc["scene"].removeprefix("phi").split("_s")
        eta = ("" if sc["eta_g_flowing"] is None else
               f"; η_r of the flowing starts {sc['eta_g_flowing']:.4g}"
               + (f" ± {sc['eta_g_flowing_se']:.2g}" if sc["eta_g_flowing_se"] else ""))
        at = ("" if sc["strain_at_arrest_median"] is None else
              f", at γ = {sc['strain_at_arrest_median']:.2f} (median)")
        out.append(f"φ = {phi}, σ/σ0 = {stress}, N = {sc['n_particles']}: "
                   f"{sc['n_arrested']} of {sc['n_starts']} starts arrest{at}, "
                   f"{sc['n_resumed_episodes']} slow episodes resumed in "
                   f"{sc['starts_with_resumed_episodes']} starts (the criterion alone had called "
                   f"{sc['old_n_jammed']} of {sc['old_n_compared']} of these starts jammed)"
                   f"{eta}; {sc['cpu_s'] / 60:.0f} CPU-min.")
    flowed_on = sum(max(sc["old_n_jammed"] - sc["n_arrested"], 0) for sc in scenes)
    out.append((f"{flowed_on} starts that the criterion alone called jammed flowed on after a "
                "slow episode.  " if flowed_on else "") +
               "Per start, the commands and the Δγ of the confirmation windows: "
               "[arrest.md](arrest.md).  The paper's flowing φ = 0.80 data come from a coarser "
               "step, which fluidises dense frictional samples (docs/convergence.md).")
    return " ".join(out[:1]) + "\n\n" + "\n".join(f"* {x}" for x in out[1:-1]) + "\n\n" \
        + out[-1] + "\n"


#: the per-start statistics of docs/bench/step_labels.json, as the table heads them
_STEP_STATS = {"prevalence": "prevalence", "Z_mu": "Z_μ",
               "frictional_fraction": "frictional fraction of contacts",
               "gap_exact_accuracy": "gap_exact accuracy", "eta_r": "η_r"}


def step_labels_markdown(path: Path) -> str:
    """Issue 19 section 4 in docs/studies.md: the labels' statistics of the same test packings
    at the beyond studies' step (2e-3) and the paper studies' converged one (5e-4), from
    ``docs/bench/step_labels.json`` (``scripts/results/step_labels.py``); empty when that file
    does not exist."""
    path = Path(path)
    if not path.is_file():
        return ""
    d = json.loads(path.read_text())
    out = ["\n**The time step and the labels.**  The studies beyond the paper keep the 2e-3 data "
           "they were run on; the same test packings (seeds 1000–1003) sampled at both steps, "
           "per start the mean over its frames, then mean ± standard error over the flowing "
           f"starts (`{d['command']}`):\n",
           "| condition | disp_max | starts (arrested) | "
           + " | ".join(_STEP_STATS.values()) + " |",
           "|---|---|---|" + "---|" * len(_STEP_STATS)]
    moved = []
    for c in d["conditions"]:
        for step in sorted(c["steps"], key=float, reverse=True):
            st = c["steps"][step]
            cells = []
            for k in _STEP_STATS:
                v = st["summary"][k]
                cells.append("–" if v["mean"] is None else f"{v['mean']:.4g}" + (
                    f" ± {v['se']:.2g}" if v["se"] else ""))
            out.append(f"| {c['condition']} | {step} | {st['n_starts']} ({st['n_arrested']}) | "
                       + " | ".join(cells) + " |")
        far = [f"{_STEP_STATS[k]} (z = {v['z']:+.1f})" for k, v in c["difference"].items()
               if v and v["z"] is not None and abs(v["z"]) > 2]
        if far:
            moved.append(f"{c['condition']}: " + ", ".join(far))
    arrests = "; ".join(f"{c['condition']} " + ", ".join(
        f"{st['n_arrested']} of {st['n_starts']} at {step}"
        for step, st in sorted(c["steps"].items(), key=lambda x: -float(x[0])))
        for c in d["conditions"])
    out.append("")
    out.append("Beyond twice the combined standard error between the steps: "
               + ("; ".join(moved) if moved else "nothing") + ".  Starts arrested: "
               + arrests + "."
               + (f"  Not in the cache at both steps yet: {', '.join(d['missing'])}."
                  if d.get("missing") else ""))
    return "\n".join(out) + "\n\n"


def _scored_studies(results_dir: Path, studies):
    """``(name, study, rheology.json, summary.json rows)`` of every paper study (not the
    smoke study) that has a ``rheology.json`` under ``results_dir``; rows ``[]`` without a
    summary."""
    for name, study in studies.items():
        d = Path(results_dir) / name
        if name == "smoke" or not (d / "rheology.json").is_file():
            continue
        summ = d / "summary.json"
        yield (name, study, json.loads((d / "rheology.json").read_text()),
               json.loads(summ.read_text()) if summ.is_file() else [])


def arrested_markdown(results_dir: Path, studies) -> str:
    """The shear-jammed states of the studies' arrested conditions, one line each: how many
    independent starts arrested, the strain at arrest, Z_mu of the network at arrest (from
    ``results/<study>/rheology.json``) and the DeepGCN's score on them with its interval over
    starts (``summary.json``, paper inputs, every training condition); empty when no study
    has scored one yet."""
    lines = []
    for name, _, rheo, rows in _scored_studies(results_dir, studies):
        for cname, e in rheo.items():
            if e.get("state") != "arrested" or not e.get("n_starts"):
                continue
            g = [x for x in e.get("strain_at_arrest") or [] if x is not None]
            at = (f", at γ = {statistics.median(g):.2f} (median; {min(g):.2f}–{max(g):.2f})"
                  if g else "")
            scores = _paper_scores(rows, e["params"], lambda r: r.get("state") == "arrested")
            par = ", ".join(f"{k} = {v:g}" for k, v in e["params"].items())
            lines.append(f"{name} {par} ({cname}): {e.get('n_arrested')} of {e['n_starts']} "
                         f"independent starts arrest{at}, {e.get('n_resumed_episodes', 0)} slow "
                         f"episodes resumed on the way; Z_μ at arrest {e['Z_mu']:.2f} ± "
                         f"{e['Z_mu_err']:.2g} (standard error over starts).  Its frictional "
                         "contact network, DeepGCN (paper inputs): "
                         + ("; ".join(scores) or "not scored yet") + ".")
    if not lines:
        return ""
    return ("\nThe shear-jammed states themselves (arrested conditions: one frame per "
            "independent start at confirmed arrest, N = 400, disp_max = 5e-4):\n\n"
            + "\n".join(f"* {x}" for x in lines) + "\n\n")


def large_system_markdown(results_dir: Path, studies) -> str:
    """The test conditions at a larger N than their study's (the grid points where N = 400
    shear-jams, :data:`fcn_gnn.studies.N_LARGE`), one line each: how many independent starts
    arrest and how many slow episodes resumed, eta_r and Z_mu over the starts' frames (mean
    ± standard error over starts, ``rheology.json``), the frames' strain window, and the
    DeepGCN's score (paper inputs, trained at the study's N) with its interval over starts;
    empty when no study has one."""
    lines = []
    for name, study, rheo, rows in _scored_studies(results_dir, studies):
        base_n = study.base.get("n_particles", BASE_SIM["n_particles"])
        for c in study.conditions("test"):
            e = rheo.get(c.name)
            if not e or e.get("role") != "test" or c.sim["n_particles"] == base_n:
                continue
            smp = c.sampling
            g0 = smp.get("warmup_strain", 0.0)
            g1 = g0 + smp.get("frame_interval", 0.0) * (smp["n_frames"] - 1)
            scores = _paper_scores(
                rows, e["params"], lambda r, n=c.sim["n_particles"]: r.get("n_particles") == n,
                same="these parameters")
            par = ", ".join(f"{k} = {v:g}" for k, v in e["params"].items())
            err = e.get("eta_r_err")
            err = "–" if err is None else f"{err:.0f}" if err >= 10 else f"{err:.2g}"
            eta = (f"η_r {e['eta_r']:.0f} ± {err}, Z_μ {e['Z_mu']:.2f} ± "
                   f"{e['Z_mu_err']:.2g} (mean ± standard error over starts; per start its "
                   f"frames at γ = {g0:g}–{g1:g})" if e.get("eta_r") is not None
                   else "no flowing frames")
            lines.append(f"{name} {par}, N = {c.sim['n_particles']} ({c.name}): "
                         f"{e.get('n_arrested', 0)} of {e['n_starts']} independent starts "
                         f"arrest, {e.get('n_resumed_episodes', 0)} slow episodes resumed; "
                         f"{eta}.  DeepGCN (paper inputs, trained at N = {base_n}): "
                         + ("; ".join(scores) or "not scored yet") + ".")
    if not lines:
        return ""
    return ("\nWhere N = 400 shear-jams, the larger system (test conditions at N = "
            f"{N_LARGE}; disp_max 2e-3 below φ = 0.78, 5e-4 at φ ≥ 0.78, as at N = 400):\n\n"
            + "\n".join(f"* {x}" for x in lines) + "\n\n")


def study_rows_by_key(results_dir: Path, studies) -> dict:
    """``{cache key: "results/<study> (<condition>)"}`` of the arrested conditions that a
    paper study has scored (an entry with ``state: "arrested"`` in its ``rheology.json``)."""
    out = {}
    for name, study in studies.items():
        path = Path(results_dir) / name / "rheology.json"
        if name == "smoke" or not path.is_file():
            continue
        rheo = json.loads(path.read_text())
        for c in study.conditions():
            if c.arrested and rheo.get(c.name, {}).get("state") == "arrested":
                out[c.data_key()] = f"results/{name} ({c.name})"
    return out


def outside_arrested_markdown(bench_dir: Path, results_dir: Path, studies) -> str:
    """The arrested conditions scored so far only outside the studies (the
    ``arrested_scores_*.json`` of ``scripts/results/score_arrested.py`` whose cache key no
    study has scored), one line each: starts, strain at arrest, FCN fraction and each
    committed model's accuracy with its interval over starts; empty when there are none."""
    scored = study_rows_by_key(results_dir, studies)
    lines = []
    for f in sorted(Path(bench_dir).glob("arrested_scores_*.json")):
        d = json.loads(f.read_text())
        if d["cache_key"] in scored:
            continue
        c, g = d["sampling"]["config"], d["strain_at_arrest"]
        models = "; ".join(f"{Path(m).name} {v['accuracy']:.4f} [{v['accuracy_ci_low']:.4f}, "
                           f"{v['accuracy_ci_high']:.4f}]" for m, v in d["models"].items())
        lines.append(f"φ = {c['phi']:g}, σ/σ0 = {c['stress']:g}, μs = {c['mu_s']:g}, "
                     f"N = {c['n_particles']}: {d['n_frames']} starts arrested "
                     f"({d['n_starts_flowed']} flowed), at γ = {g['median']:.2f} (median; "
                     f"{g['min']:.2f}–{g['max']:.2f}), FCN fraction {d['fcn_fraction']:.3f}; "
                     f"{models} ([bench/{f.name}](bench/{f.name})).")
    if not lines:
        return ""
    return ("Arrested conditions scored so far only outside the studies, with committed "
            "models and no baselines (`python scripts/results/score_arrested.py`; their study "
            "rows wait for the training conditions of their group):\n\n"
            + "\n".join(f"* {x}" for x in lines) + "\n\n")


def _changed(train: dict, test: dict, same: str = "the same") -> str:
    """``"phi = 0.7"``: the training parameters that differ from the test's (``same`` when
    none does)."""
    return ", ".join(f"{k} = {v:g}" for k, v in train.items() if v != test.get(k)) or same


def _paper_scores(rows, params: dict, keep, same: str = "the same") -> list:
    """``"train phi = 0.7: 0.9991 [0.9989, 0.9992]"`` for every scored DeepGCN row with the
    paper's inputs on the test parameters ``params`` that ``keep(row)`` accepts."""
    return [f"train {_changed(r['train'], r['test'], same)}: {r['accuracy']:.4f} "
            f"{row_ci(r, digits=4)}"
            for r in rows if r["model"] == "deepgcn" and r["inputs"] == "paper"
            and r["test"] == params and r["accuracy"] is not None and keep(r)]


def study_cost_markdown(c: dict) -> list:
    """The cost lines of a paper study in ``docs/studies.md`` from its ``cost.json`` ``c``
    (:func:`fcn_gnn.runner.write_cost`; files written before it have the same phase keys):
    CPU and wall seconds per phase, the simulation CPU of its run files, and the training
    conditions that have no model because every start shear-jammed (latest sitting that
    tried them)."""
    parts = ["Measured cost on this machine (CPU seconds / wall seconds):\n",
             "| phase | CPU s | wall s |\n|---|---|---|"]
    for phase in ("sampling", "training", "evaluation"):
        p = c.get(phase, {})
        parts.append(f"| {phase} | {_fmt(p.get('cpu_s'), 0)} | {_fmt(p.get('wall_s'), 0)} |")
    if c.get("data_cpu_s") is not None:
        parts.append(f"| simulation CPU of the study's data (run files' metadata) | "
                     f"{c['data_cpu_s']:.0f} | – |")
    parts.append("")
    unt = {}
    for sit in c.get("sittings", []):
        for u in sit.get("untrainable", []):
            unt[u["train"]] = u
    for u in unt.values():
        parts.append(f"Training condition `{u['train']}`: all {u['starts']} starts "
                     f"shear-jammed ({u['frames']} frames), so it has no model and no rows.\n")
    return parts


def write_studies_doc(results_dir: Path, doc_path: Path, studies) -> Path:
    """Regenerate ``docs/studies.md``: per study its command, table, figures and cost; it
    opens with the near-jamming statement (:func:`near_jamming_markdown`)."""
    results_dir, doc_path = Path(results_dir), Path(doc_path)
    jamming = near_jamming_markdown(doc_path.parent / "bench" / "arrest_summary.json")
    jamming += step_labels_markdown(doc_path.parent / "bench" / "step_labels.json")
    jamming += arrested_markdown(results_dir, studies)
    jamming += large_system_markdown(results_dir, studies)
    jamming += outside_arrested_markdown(doc_path.parent / "bench", results_dir, studies)
    parts = [template("studies_intro.md").replace(
        "\n\nStudies beyond the paper", "\n\n" + jamming + "\nStudies beyond the paper", 1)]
    for name, study in studies.items():
        if name == "smoke":
            continue
        d = results_dir / name
        parts.append(f"\n## {name}\n")
        parts.append(f"```\npython -m fcn_gnn.study {name}\n```\n")
        parts.append(_grid_markdown(study))
        summ = d / "summary.json"
        if not summ.is_file():
            parts.append(f"Not run yet at this commit: no `results/{name}/summary.json`.\n")
            continue
        rows = json.loads(summ.read_text())
        n_train = len({(json.dumps(r["train"], sort_keys=True), r["inputs"]) for r in rows})
        parts.append(f"{n_train} trained models (training condition × input set) in this "
                     "summary.\n")
        cost = d / "cost.json"
        cost_d = json.loads(cost.read_text()) if cost.is_file() else {}
        pending = pending_markdown(study, rows, cost_d)
        if pending:
            parts.append(pending)
        parts.append(summary_markdown(rows, study.param))
        for fig in (f"accuracy_vs_{study.param}.png", f"rheology_vs_{study.param}.png"):
            if (d / fig).is_file():
                rel = os.path.relpath(d / fig, doc_path.parent)
                parts.append(f"![{fig}]({rel})\n")
        if cost_d:
            parts += study_cost_markdown(cost_d)
    bench = results_dir / "bench_parallel.json"
    if bench.is_file():
        b = json.loads(bench.read_text())
        parts.append("\n## Using both cores\n")
        parts.append(f"`{b['command']}` trains the two input sets' models of "
                     f"`{b['condition']}` ({b['graphs']} graphs) for {b['epochs']} epochs "
                     "both ways (load average "
                     f"{', '.join(f'{x:.1f}' for x in b['load_average'])} from other jobs):\n")
        parts.append("| layout | wall s |\n|---|---|")
        parts.append(f"| 2 joblib jobs x 1 torch thread (`--jobs 2 --threads 1`, default) | "
                     f"{b['jobs2_threads1_wall_s']:.1f} |")
        parts.append(f"| 1 job x 2 torch threads, one after the other (`--jobs 1 --threads 2`) | "
                     f"{b['jobs1_threads2_wall_s']:.1f} |\n")
        if b.get("note"):
            parts.append(b["note"] + "\n")
    atomic_text(doc_path, "\n".join(parts))
    return doc_path


def main(argv=None) -> int:
    """``python -m fcn_gnn.report docs [--results results] [--out FILE]``."""
    ap = argparse.ArgumentParser(description="Regenerate docs/studies.md from results/")
    ap.add_argument("command", choices=["docs"])
    ap.add_argument("--results", default="results")
    ap.add_argument("--out", default="docs/studies.md")
    a = ap.parse_args(argv)
    print(write_studies_doc(Path(a.results), Path(a.out), STUDIES))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
