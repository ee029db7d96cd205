"""Tables and the document of the studies beyond the paper (:mod:`fcn_gnn.beyond`).

:func:`study_markdown` is a study's ``summary.md`` (rows = inputs x training x test
condition, columns = the study's models); :func:`write_study_outputs` writes a study's
``summary.json`` / ``.csv`` / ``.md`` and its figure (:func:`fcn_gnn.plots.beyond_figure`)
from the job records ``rows/<job>.json``; :func:`write_doc` regenerates ``docs/beyond.md``
from ``results/{noise,edges,sliding,future,size}/`` (its prose from the Markdown templates
``fcn_gnn/templates/beyond_*.md``, every number from the results);
:func:`half_turn_markdown` is the half-turn table of ``results/noise/half_turn.json``
(``scripts/results/noise_half_turn.py``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

from fcn_gnn.beyond_specs import PAIR_STUDIES, STUDY_MODELS, STUDY_NAMES
from fcn_gnn.plots import beyond_figure
from fcn_gnn.report import atomic_text, row_ci, template, write_summary

__all__ = ["EXTRA_KEYS", "STUDY_PARAMS", "cost_lines", "half_turn_markdown", "model_meta",
           "read_records", "size_cost_table", "study_markdown", "write_doc",
           "write_study_outputs"]

#: row keys beside the paper studies': ``level`` ("node" / "edge"), ``mcc_ci`` (95 % bootstrap
#: interval of the MCC, over independent starts or, in rows scored before, over graphs)
EXTRA_KEYS = ("level", "mcc_ci")
#: the test parameter of each study's ``summary.md`` and figure
STUDY_PARAMS = {"noise": "noise_sigma", "edges": "noise_sigma", "sliding": "noise_sigma",
                "future": "delta_strain", "size": "n_particles"}
#: the condition parameters that label a table row: (training, test)
SHOW = {"noise": (("noise_sigma",), ("phi", "noise_sigma")),
         "edges": (("noise_sigma",), ("phi", "noise_sigma")),
         "sliding": (("noise_sigma",), ("phi", "noise_sigma")),
         "future": (("stress", "delta_strain"), ("phi", "stress", "delta_strain")),
         "size": ((), ("n_particles",))}

def read_records(out: Path) -> list:
    """The job records ``out/rows/*.json`` of a study folder, in file-name order."""
    return [json.loads(p.read_text()) for p in sorted((out / "rows").glob("*.json"))]


def _label(d, keys) -> str:
    out = []
    for k in keys:
        v = d.get(k)
        out.append(f"{k}=mix" if isinstance(v, list) else f"{k}={v:g}")
    return ", ".join(out) or "–"


def study_markdown(study: str, rows) -> str:
    """Tables of a study: rows = (inputs, train, test), columns = models, cells
    accuracy [95 % CI] / MCC."""
    tk, sk = SHOW[study]
    models = STUDY_MODELS[study]
    lines = [f"level = {rows[0]['level'] if rows else '?'}; accuracy = mean over graphs "
             "[95 % bootstrap interval] / MCC (pooled) [95 % bootstrap interval over "
             "independent starts; † over graphs, rows scored before 2026-12-17]\n",
             "| inputs | train | test | prevalence | " + " | ".join(models) + " | graphs |",
             "|---|---|---|---|" + "---|" * len(models) + "---|"]
    cells = {}
    for r in rows:
        key = (r["inputs"], _label(r["train"], tk), _label(r["test"], sk))
        cells.setdefault(key, {})[r["model"]] = r
    for (inputs, tr, te), by in cells.items():
        any_r = next(iter(by.values()))
        if any_r["jammed"]:
            cs, prev = ["shear-jammed"] * len(models), "–"
        else:
            cs = []
            for m in models:
                r = by.get(m)
                cs.append("–" if r is None or r["accuracy"] is None else
                          f"{r['accuracy']:.4f} {row_ci(r)} / "
                          f"{r['mcc']:.3f} {row_ci(r, 'mcc_ci')}")
            prev = f"{any_r['prevalence']:.3f}"
        lines.append(f"| {inputs} | {tr} | {te} | {prev} | " + " | ".join(cs) +
                     f" | {any_r['n_graphs']} |")
    return "\n".join(lines) + "\n"


def write_study_outputs(study: str, out: Path) -> list:
    """``summary.json`` / ``.csv`` / ``.md`` and the figure of a study folder from its job
    records; returns the rows."""
    rows = [r for rec in read_records(out) for r in rec["rows"]]
    extra = (*EXTRA_KEYS, "edge_target") if study == "sliding" else EXTRA_KEYS
    write_summary(rows, out, STUDY_PARAMS[study], extra_keys=extra,
                  markdown=study_markdown(study, rows) if rows else "no rows yet\n")
    if rows:
        beyond_figure(study, rows, out)
    return rows


def _cell(r, acc=True) -> str:
    if r is None:
        return "–"
    if r["jammed"] or r["mcc"] is None:
        return "shear-jammed"
    m = f"{r['mcc']:.3f} {row_ci(r, 'mcc_ci')}"
    if not acc:
        return m
    return f"{r['accuracy']:.4f} {row_ci(r)} / {m}"


def _noise_tables(rows, models, phis) -> list:
    """MCC [95 % CI] against sigma_x per test phi; a per-level model and the mixture model
    in separate columns."""
    out = []
    mixed = lambda r: isinstance(r["train"]["noise_sigma"], list)  # noqa: E731
    cols = []  # (model, trained on the mixture?: None = either, the model does not depend)
    for m in models:
        flags = [mx for mx in (False, True) if any(r["model"] == m and mixed(r) == mx
                                                   for r in rows)]
        if m in ("gap_exact", "majority") or len(flags) == 1:
            flags = [None] if m in ("gap_exact", "majority") else flags
            cols += [(m, f) for f in flags]
        else:
            cols += [(m, f) for f in flags]
    both = any(f is True for _, f in cols) and any(f is False for _, f in cols)

    def head(m, f):
        return m if f is None or not both else f"{m} ({'mixture' if f else 'level'})"

    for phi in phis:
        sub = [r for r in rows if abs(r["test"]["phi"] - phi) < 1e-9]
        if not sub:
            continue
        out.append(f"Test φ = {phi:g}: MCC [95 % interval]"
                   + ("; (level) = trained at the test's σ_x, (mixture) = trained on all "
                      "levels" if both else "") + "\n")
        out.append("| σ_x / a | prevalence | " + " | ".join(head(m, f) for m, f in cols)
                   + " |")
        out.append("|---|---|" + "---|" * len(cols))
        for sig in sorted({r["test"]["noise_sigma"] for r in sub}):
            at = [r for r in sub if r["test"]["noise_sigma"] == sig]
            cells = []
            for m, mx in cols:  # noqa: B007
                r = next((r for r in at if r["model"] == m
                          and (mx is None or mixed(r) == mx)), None)
                cells.append(_cell(r, acc=False))
            prev = next((r["prevalence"] for r in at if r["prevalence"] is not None), None)
            out.append(f"| {sig:g} | {'–' if prev is None else f'{prev:.3f}'} | "
                       + " | ".join(cells) + " |")
        out.append("")
    return out


def _findings(study: str, rows) -> list:
    """A few sentences computed from the rows (so that no number in them is typed)."""
    ok = [r for r in rows if r["mcc"] is not None]

    def pick(model, **test):
        return [r for r in ok if r["model"] == model and all(
            abs(r["test"].get(k, -1) - v) < 1e-12 for k, v in test.items())]

    out = []
    if study in ("noise", "edges"):
        goal = 1e-2
        for phi in (0.80, 0.70):
            cands = {m: pick(m, phi=phi, noise_sigma=goal) for m in STUDY_MODELS[study]}
            if not cands["deepgcn"]:
                continue
            best = max(cands["deepgcn"], key=lambda r: r["mcc"])
            mix = ("mixture model" if isinstance(best["train"]["noise_sigma"], list)
                   else "level model" if study == "noise"
                   else "pair head fitted at the level on the mixture node model")
            others = ", ".join(f"{m} {max(r['mcc'] for r in v):.3f}" for m, v in cands.items()
                               if v and m != "deepgcn")
            out.append(f"At σ_x = 1e-2 a, test φ = {phi:g}: best DeepGCN ({mix}) MCC "
                       f"{best['mcc']:.3f} {row_ci(best, 'mcc_ci')}, "
                       f"accuracy {best['accuracy']:.4f}; {others}"
                       + (f"; the issue's goal MCC ≥ 0.8 is {'met' if best['mcc'] >= 0.8 else 'not met'}"
                          if study == "noise" else "") + ".")
        return [" ".join(out) + "\n"] if out else []
    if study == "sliding":
        for phi in sorted({r["test"]["phi"] for r in pick("deepgcn", noise_sigma=0.0)}):
            at = {m: pick(m, phi=phi, noise_sigma=0.0) for m in STUDY_MODELS[study]}
            if not at["deepgcn"]:
                continue
            d = at["deepgcn"][0]
            out.append(f"Clean positions, test φ = {phi:g} (sliding fraction "
                       f"{d['prevalence']:.3f}): " + ", ".join(
                           f"{m} {v[0]['mcc']:.3f} {row_ci(v[0], 'mcc_ci')}"
                           for m, v in at.items() if v) + ".")
        return [" ".join(out) + "\n"] if out else []
    if study == "future":
        wins, ties, losses = [], [], []
        for r in pick("deepgcn"):
            p = next((q for q in pick("persistence") if q["test"] == r["test"]), None)
            if p is None:
                continue
            lab = (f"φ = {r['test']['phi']:g}, σ/σ0 = {r['test']['stress']:g}, "
                   f"Δγ = {r['test']['delta_strain']:g} ({r['mcc']:.3f} vs {p['mcc']:.3f})")
            if None in (*r["mcc_ci"], *p["mcc_ci"]):  # a single test start: no interval
                ties.append(lab)
            elif r["mcc_ci"][0] > p["mcc_ci"][1]:
                wins.append(lab)
            elif r["mcc_ci"][1] < p["mcc_ci"][0]:
                losses.append(lab)
            else:
                ties.append(lab)
        out.append("DeepGCN against persistence by MCC (95 % intervals apart = a win or a "
                   f"loss): wins at {'; '.join(wins) or 'none'}; losses at "
                   f"{'; '.join(losses) or 'none'}; overlapping intervals at "
                   f"{'; '.join(ties) or 'none'}.  By accuracy the DeepGCN is above persistence "
                   f"in {sum(r['accuracy'] > next(q['accuracy'] for q in pick('persistence') if q['test'] == r['test']) for r in pick('deepgcn'))} "
                   f"of {len(pick('deepgcn'))} conditions.\n")
    return out


def _variant_lines(d: Path, rows) -> list:
    """The DeepGCN of a variant (``results/noise/variants/NAME/noise/``, trained with other
    model settings on the same graphs) beside the default one, per test condition."""
    out = []
    for summ in sorted(d.glob("variants/*/noise/summary.json")):
        name = summ.parent.parent.name
        try:
            vrows = [r for r in json.loads(summ.read_text()) if r["model"] == "deepgcn"]
            rec = next(iter(json.loads(p.read_text())
                            for p in (summ.parent / "rows").glob("*.json")))
        except (OSError, ValueError, StopIteration):
            continue
        over = list(rec.get("overrides", []))
        if not over:  # a record without them: the model settings that differ from the default
            try:
                mk = [json.loads((m / rec["key"] / "model.json").read_text())["model_kwargs"]
                      for m in (summ.parent / "models", d / "models")]
                over = [f"model.{k}={mk[0][k]}" for k in sorted(mk[0])
                        if mk[0][k] != mk[1].get(k)]
            except (OSError, ValueError, KeyError):
                over = [name]
        cmd = (f"`python -m fcn_gnn.beyond noise --results results/noise/variants/{name} "
               f"--only '{rec['key']}$' {' '.join(over)}`")
        dk = model_meta(summ.parent / "models" / rec["key"]).get("data_key")
        if dk is None or dk != model_meta(d / "models" / rec["key"]).get("data_key"):
            out.append(f"Variant `{name}` ({', '.join(over) or name}): trained on data of "
                       "another sampling than the default model (made before the study was "
                       f"resampled), so not compared here; to compare, rerun {cmd}.\n")
            continue
        out.append(f"Variant `{name}` ({', '.join(over)}; command: {cmd}), DeepGCN against "
                   "the default one (MCC [95 % interval] / accuracy):\n")
        out.append("| train σ_x | test φ | test σ_x | default | variant |\n|---|---|---|---|---|")
        for v in sorted(vrows, key=lambda r: r["test"]["phi"]):
            base = next((r for r in rows if r["model"] == "deepgcn" and r["train"] == v["train"]
                         and r["test"] == v["test"]), None)
            fmt = lambda r: "–" if r is None or r["mcc"] is None else (  # noqa: E731
                f"{r['mcc']:.3f} {row_ci(r, 'mcc_ci')} / "
                f"{r['accuracy']:.4f}")
            out.append(f"| {v['train']['noise_sigma']:g} | {v['test']['phi']:g} | "
                       f"{v['test']['noise_sigma']:g} | {fmt(base)} | {fmt(v)} |")
        out.append("")
    return out


def model_meta(model_dir: Path) -> dict:
    """The ``meta`` of a model folder's ``model.json`` ({} if unreadable)."""
    try:
        return json.loads((Path(model_dir) / "model.json").read_text()).get("meta", {})
    except (OSError, ValueError, AttributeError):
        return {}


def cost_lines(d: Path) -> list:
    """The cost lines of a beyond study in ``docs/beyond.md`` from study folder ``d``: per job
    that trained its epochs and seconds (its rows file), then the totals, ``data_cpu_s`` and
    ``data_files`` of ``d/cost.json`` (:func:`fcn_gnn.runner.write_cost`, or a file written
    before it: the same keys); none without a readable ``cost.json``."""
    try:
        c = json.loads((d / "cost.json").read_text())
    except (OSError, ValueError):
        return []
    per = []
    for rec in read_records(d):
        cj, fit = rec.get("cost", {}), rec.get("fit", {})
        if "training_cpu_s" in cj:
            per.append(f"| `{rec['key']}` | {fit.get('epochs_run', '–')} | "
                       f"{fit.get('best_epoch', '–')} | {cj['training_cpu_s']:.0f} | "
                       f"{cj['training_wall_s']:.0f} | {cj.get('wall_s', 0):.0f} |")
    lines = []
    if per:
        lines = ["| job | epochs run | best epoch | training CPU-s | training wall-s | job "
                 "wall-s (graphs, baselines, evaluation included) |",
                 "|---|---|---|---|---|---|", *per, ""]
    t = c.get("totals", {})
    parts = [f"{k.replace('_', ' ')} {v:.0f}" for k, v in t.items()]
    return lines + [f"Measured cost on this 2-core machine, shared with other jobs (seconds, "
                    f"summed over the study's jobs): {', '.join(parts)}; simulation CPU of the "
                    f"run files the study reads: {c.get('data_cpu_s', 0):.0f} CPU-s "
                    f"({c.get('data_files', 0)} runs).\n"]


def size_cost_table(d: Path) -> list:
    """The size study's cost per configuration against N (from ``cost.json``; what was read
    before an unreadable entry)."""
    out = []
    try:
        per, pw = {}, {}
        for j in json.loads((d / "cost.json").read_text())["jobs"].values():
            per.update(j.get("per_size", {}))
        out.append("| N | simulator CPU-s per unit strain | simulator CPU-s per "
                   "new steady configuration (0.05 strain apart) | simulator CPU-s "
                   "per saved frame, warm-up of 1 strain included | predictor wall-s "
                   "per configuration (graph + DeepGCN, paper / engineered inputs, "
                   "1 thread) |\n|---|---|---|---|---|")
        jobs_cost = json.loads((d / "cost.json").read_text())["jobs"]
        for _, j in sorted(jobs_cost.items(), key=lambda kv: "engineered" in kv[0]):
            for n, v in j.get("per_size", {}).items():
                pw.setdefault(n, []).append(f"{v['predict_wall_s_per_config']:.3f}")
        for n, v in sorted(per.items(), key=lambda kv: int(kv[0])):
            out.append(f"| {n} | {v['sim_cpu_s_per_strain']:.1f} | "
                       f"{0.05 * v['sim_cpu_s_per_strain']:.2f} | "
                       f"{v['sim_cpu_s_per_frame']:.1f} | {' / '.join(pw[n])} |")
        out.append("")
    except (OSError, ValueError, KeyError):
        pass
    return out


def half_turn_markdown(doc: dict) -> str:
    """The half-turn averaging table of ``results/noise/half_turn.json`` (``{"_meta":
    {"command", "date", "cpu_s"}, "rows": [...]}``, written by
    ``scripts/results/noise_half_turn.py``)."""
    meta = doc["_meta"]
    lines = ["Half-turn averaging (`FCNPredictor.predict(..., symmetrize=True)`, "
             "`python -m fcn_gnn.predict --symmetrize`): the logits of a configuration "
             "averaged with those of its half-turn r → −r, a symmetry of simple shear that "
             "the DeepGCN's signed edge features do not have; the saved models, no "
             f"retraining.  `{meta['command']}` ({meta['date']}; evaluation "
             f"{meta['cpu_s']:.0f} CPU-s, test data cached); "
             "test graphs as above; Δ with its paired 95 % bootstrap interval over "
             + ("independent starts (the same resampled starts for both)"
                if doc["rows"] and all(r.get("ci_over") == "starts" for r in doc["rows"])
                else "graphs (frames of one start are correlated: too narrow)") + ".", "",
             "| model | test φ | σ_x | MCC plain [95 %] | MCC half-turn averaged [95 %] | "
             "Δ [95 %] |",
             "|---|---|---|---|---|---|"]

    def ci(v):
        return f"[{v[0]:.3f}, {v[1]:.3f}]"

    for r in doc["rows"]:
        lines.append(f"| {r['model']} | {r['test_phi']:g} | {r['test_noise_sigma']:g} | "
                     f"{r['mcc_plain']:.3f} {ci(r['mcc_plain_ci'])} | {r['mcc_half_turn']:.3f} "
                     f"{ci(r['mcc_half_turn_ci'])} | {r['delta']:+.3f} "
                     f"[{r['delta_ci'][0]:+.3f}, {r['delta_ci'][1]:+.3f}] |")
    return "\n".join(lines) + "\n"


def _study_section(study: str, d: Path, doc_path: Path) -> list:
    """The parts of docs/beyond.md of one study folder ``d``."""
    parts = [f"\n## {study}\n\n```\npython -m fcn_gnn.beyond {study}\n```\n",
             template(f"beyond_{study}.md")]
    try:
        rows = json.loads((d / "summary.json").read_text())
    except (OSError, ValueError):
        rows = []
    if not rows:
        return [*parts, f"Not run yet at this commit: no rows in `results/{study}/`.\n"]
    jobs = sorted({p.stem for p in (d / "rows").glob("*.json")})
    parts.append(f"Finished jobs: {', '.join(f'`{j}`' for j in jobs)}.  Full table: "
                 f"[results/{study}/summary.md]"
                 f"({os.path.relpath(d / 'summary.md', doc_path.parent)}).\n")
    parts += _findings(study, rows)
    if study == "noise":
        parts += _variant_lines(d, rows)
        if (d / "half_turn.json").is_file():  # scripts/results/noise_half_turn.py
            parts += ["### Half-turn averaging\n",
                      half_turn_markdown(json.loads((d / "half_turn.json").read_text()))]
    if study in ("noise", *PAIR_STUDIES):
        phis = sorted({r["test"]["phi"] for r in rows}, reverse=True)
        if len(phis) > 3:  # the training phi, the middle and the far end
            phis = [p for p in phis if round(p, 2) in (0.70, 0.76, 0.80)]
        parts += _noise_tables(rows, STUDY_MODELS[study], phis)
    else:
        parts.append(study_markdown(study, rows))
    if study == "size":
        parts += size_cost_table(d)
    for fig in ("mcc_vs_noise.png", "edge_mcc_vs_noise.png", "sliding_mcc_vs_noise.png",
                "mcc_vs_delta_strain.png", "accuracy_vs_n_particles.png"):
        if (d / fig).is_file():
            parts.append(f"![{fig}]({os.path.relpath(d / fig, doc_path.parent)})\n")
    return parts + cost_lines(d)


def write_doc(results_dir="results", doc_path="docs/beyond.md") -> Path:
    """``docs/beyond.md`` from ``results/{noise,edges,sliding,future,size}/`` (tables never
    typed; prose from ``fcn_gnn/templates/beyond_*.md``)."""
    results_dir, doc_path = Path(results_dir), Path(doc_path)
    parts = [template("beyond_intro.md")]
    for study in STUDY_NAMES:
        parts += _study_section(study, results_dir / study, doc_path)
    atomic_text(doc_path, "\n".join(parts))
    return doc_path
