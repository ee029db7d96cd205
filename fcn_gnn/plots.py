"""Figures of a training run (Agg backend, PNG files).

* ``training_curves.png``: loss and accuracy against epoch (the paper's Fig. 2);
* ``accuracy_vs_<param>.png``: accuracy and MCC of every model against each test parameter
  (Fig. 4a style; the validation set is drawn at the training value when it has one);
* ``rheology_vs_<param>.png``: mean eta_r and Z_mu of the conditions (Figs. 3, 5, 7, 9);
* ``snapshot_val.png``, ``snapshot_<test>.png``: FCN snapshots with misclassified
  particles in red (Fig. 4c-n style), drawn by :func:`fcn_env.render.draw_fcn`.

Figures of a study: :func:`study_accuracy` and :func:`study_rheology` (the paper studies,
:mod:`fcn_gnn.study`), :func:`beyond_figure` (the studies beyond the paper,
:mod:`fcn_gnn.beyond`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from fcn_common.fileio import atomic_write
from fcn_env.render import draw_fcn
from fcn_gnn.beyond_specs import PAIR_STUDIES, STUDY_MODELS

__all__ = ["BEYOND_FIGURES", "beyond_figure", "plot_history", "plot_vs_param", "plot_rheology",
           "plot_snapshot", "make_all", "study_accuracy", "study_rheology"]


def _figure(w=8.0, h=3.5, ncols=2):
    fig = Figure(figsize=(w, h))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, ncols)
    return fig, np.atleast_1d(axes)


def plot_history(history, path) -> Path:
    if not history:
        raise ValueError("plot_history: empty history")
    ep = [r["epoch"] for r in history]
    fig, (a, b) = _figure()
    a.plot(ep, [r["train_loss"] for r in history], label="train")
    a.plot(ep, [r["val_loss"] for r in history], label="validation")
    a.set_xlabel("epoch")
    a.set_ylabel("BCE loss")
    a.set_yscale("log")
    a.legend()
    b.plot(ep, [r["train_accuracy"] for r in history], label="train")
    b.plot(ep, [r["val_accuracy"] for r in history], label="validation")
    best = [r["epoch"] for r in history if r.get("best")]
    if best:
        for ax in (a, b):
            ax.axvline(best[-1], color="grey", ls=":", lw=1)
    b.set_xlabel("epoch")
    b.set_ylabel("accuracy (mean over graphs)")
    b.legend()
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def _xscale(ax, values):
    v = np.asarray([x for x in values if x is not None], dtype=float)
    pos = v[v > 0]
    if pos.size >= 2 and pos.max() / pos.min() > 50:
        if np.any(v <= 0):
            ax.set_xscale("symlog", linthresh=float(pos.min()))
        else:
            ax.set_xscale("log")


def plot_vs_param(metrics: dict, param: str, path, keys=("accuracy", "mcc")) -> Path:
    """Every model's ``keys`` against the value of ``param`` over the test conditions."""
    conds = [(n, e) for n, e in metrics["conditions"].items()
             if e["param"] == param and e["value"] is not None]
    if not conds:
        raise ValueError(f"plot_vs_param: no condition has param {param!r}")
    models = list(conds[0][1]["models"])
    fig, axes = _figure(4.0 * len(keys), 3.5, len(keys))
    for ax, key in zip(axes, keys, strict=True):
        for mi, m in enumerate(models):
            pts = sorted((float(e["value"]), e["models"][m][key], n == "val") for n, e in conds)
            x = [p[0] for p in pts]
            ax.plot(x, [p[1] for p in pts], marker="os^vD"[mi % 5], label=m)
            for xv, yv, is_val in pts:
                if is_val:
                    ax.scatter([xv], [yv], s=120, facecolors="none", edgecolors="k", zorder=3)
        _xscale(ax, [float(e["value"]) for _, e in conds])
        ax.set_xlabel(param)
        ax.set_ylabel(key)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    fig.suptitle("circled: validation (training condition)", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def plot_rheology(metrics: dict, param: str, path) -> Path:
    """Mean eta_r and Z_mu of the conditions against ``param`` (paper's Figs. 3, 5, 7, 9)."""
    conds = sorted(((float(e["value"]), e["rheology"]) for e in metrics["conditions"].values()
                    if e["param"] == param and e["value"] is not None and "rheology" in e),
                   key=lambda t: t[0])
    if not conds:
        raise ValueError(f"plot_rheology: no condition has param {param!r}")
    fig, axes = _figure()
    for ax, key, label in ((axes[0], "eta_r", r"$\eta_r$"), (axes[1], "z_mu", r"$Z_\mu$")):
        pts = [(x, r[key], r[f"{key}_std"]) for x, r in conds if r.get(key) is not None]
        if pts:
            ax.errorbar([p[0] for p in pts], [p[1] for p in pts], yerr=[p[2] for p in pts],
                        marker="o", capsize=3)
        _xscale(ax, [x for x, _ in conds])
        ax.set_xlabel(param)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].set_yscale("log")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def plot_snapshot(graph, predicted, path, title=None) -> Path:
    """FCN of one graph: frictional contacts, FCN particles outlined, errors in red."""
    fig, (ax,) = _figure(5.0, 5.0, 1)
    pairs = graph.fcn_pairs.numpy().reshape(-1, 2)
    fr = graph.fcn_states.numpy() >= 2
    y = graph.y.numpy() > 0.5
    predicted = np.asarray(predicted, dtype=bool)
    err = int(np.sum(predicted != y))
    draw_fcn(graph.pos.numpy(), graph.radius.numpy(), graph.box.numpy().reshape(-1),
             float(graph.shift.item()), pairs, fr, node_labels=y, predicted=predicted, ax=ax)
    ax.set_title(f"{title or ''}  misclassified: {err}/{len(y)}", fontsize=9)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


def _safe(name):
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name))


def make_all(plot_dir, history, metrics, graphs_by_cond, predictions) -> list[Path]:
    plot_dir = Path(plot_dir)
    plot_dir.mkdir(parents=True, exist_ok=True)
    out = [plot_history(history, plot_dir / "training_curves.png")]
    params = []
    for n, e in metrics["conditions"].items():
        if n != "val" and e["param"] is not None and e["param"] not in params:
            params.append(e["param"])
    for p in params:
        out.append(plot_vs_param(metrics, p, plot_dir / f"accuracy_vs_{_safe(p)}.png"))
        if p != "noise_sigma":
            out.append(plot_rheology(metrics, p, plot_dir / f"rheology_vs_{_safe(p)}.png"))
    tests = [n for n in metrics["conditions"] if n != "val"]
    for name in ["val"] + tests[-1:]:
        g = graphs_by_cond[name][0]
        m = metrics["conditions"][name]["models"]["deepgcn"]
        title = f"{name} (deepgcn acc {m['accuracy']:.3f})"
        if not math.isnan(m["accuracy"]):
            out.append(plot_snapshot(g, predictions[name]["deepgcn"][0],
                                     plot_dir / f"snapshot_{_safe(name)}.png", title))
    return out


# ---------------------------------------------------------------------------- studies
_DASH = {"gap_exact": (0, (5, 2)), "gap_fitted": (0, (2, 2)), "majority": (0, (1, 2))}


def _matches(params: dict, fixed: dict) -> bool:
    return all(abs(float(params.get(k, math.nan)) - float(v)) < 1e-12 for k, v in fixed.items())


def study_accuracy(rows, param: str, groups, path) -> Path:
    """Accuracy against the test parameter in the paper's form: one panel per group (columns)
    and input set (rows); the DeepGCN solid, one colour per training condition; gap_fitted and
    majority (fitted on that training condition) dashed/dotted in its colour; gap_exact dashed
    black; jammed test conditions without scores marked 'J' at the bottom; test conditions of
    arrested starts (rows ``state: "arrested"``) as unconnected markers of their own
    (:data:`ARRESTED_MARKERS`: a star for the DeepGCN)."""
    fig = _accuracy_figure(rows, param, groups)
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


#: markers of the scores on arrested test conditions (shear-jammed states), per model
ARRESTED_MARKERS = {"deepgcn": "*", "gap_fitted": "x", "majority": "+", "gap_exact": "*"}


def _is_arrested(r) -> bool:
    return r.get("state") == "arrested"


#: marker of scores and rheology at another system size than the training one (N = 1600)
LARGE_N_MARKER = "s"


def base_size(items) -> int | None:
    """The system size most rows (or rheology entries) have, i.e. the training size: items
    at another N (``n_particles``; issue 19 section 3's N = 1600 test conditions) are drawn
    and labelled apart; None when none says."""
    sizes = [r.get("n_particles") for r in items if r.get("n_particles") is not None]
    return max(set(sizes), key=sizes.count) if sizes else None


def _other_size(r, base) -> bool:
    return base is not None and r.get("n_particles", base) != base


def _large_points(ax, sub, tr, model, col, label, base) -> None:
    """Scores of ``model`` trained on ``tr`` at another system size than ``base`` (gid
    ``large_n``): unconnected squares, labelled with their N."""
    pts = sorted((float(r["test"][ax._fcn_param]), r["accuracy"], r["n_particles"]) for r in sub
                 if r["train"] == tr and r["model"] == model and _other_size(r, base)
                 and r["accuracy"] is not None and not _is_arrested(r))
    for x, y, n in pts:
        ax.plot([x], [y], ls="none", marker=LARGE_N_MARKER, ms=6, color=col, mfc="none",
                gid="large_n",
                label=f"{model}, train {label}, N = {n}" if model == "deepgcn" else None)


def _arrested_points(ax, sub, tr, model, col, label) -> bool:
    """Scores of ``model`` trained on ``tr`` on the arrested test conditions of ``sub``, as
    markers (gid ``arrested``); True when there were any."""
    pts = sorted((float(r["test"][ax._fcn_param]), r["accuracy"]) for r in sub
                 if r["train"] == tr and r["model"] == model and _is_arrested(r)
                 and r["accuracy"] is not None)
    if not pts:
        return False
    exact = model == "gap_exact"
    ax.plot(*zip(*pts, strict=True), ls="none", marker=ARRESTED_MARKERS[model],
            ms=10 if model == "deepgcn" or exact else 7, color="k" if exact else col,
            mfc="none" if exact else col, gid="arrested",
            label=f"{'gap_exact' if exact else model + ', train ' + label}, arrested")
    return True


def _accuracy_figure(rows, param: str, groups):
    """The figure of :func:`study_accuracy` (not saved)."""
    inputs = sorted({r["inputs"] for r in rows}, key=lambda s: (s != "paper", s))
    groups = [(lab, f) for lab, f in groups
              if any(_matches(r["test"], f) for r in rows)] or [("all", {})]
    fig = Figure(figsize=(4.2 * len(groups), 3.4 * len(inputs)))
    FigureCanvasAgg(fig)
    axes = np.atleast_2d(fig.subplots(len(inputs), len(groups), squeeze=False))
    colours = ["C0", "C1", "C2", "C3", "C4", "C5"]
    for ii, inp in enumerate(inputs):
        for gi, (lab, fixed) in enumerate(groups):
            ax = axes[ii, gi]
            ax._fcn_param = param
            sub = [r for r in rows if r["inputs"] == inp and _matches(r["test"], fixed)]
            trains = []
            for r in sub:
                if r["train"] not in trains:
                    trains.append(r["train"])
            xs_all = sorted({float(r["test"][param]) for r in sub})
            base = base_size(sub)
            exact_done = arrested_exact_done = False
            for ti, tr in enumerate(trains):
                col = colours[ti % len(colours)]
                label = f"{param}={tr[param]:g}"
                for model in ("deepgcn", "gap_fitted", "majority", "gap_exact"):
                    if not (model == "gap_exact" and arrested_exact_done):
                        arrested_exact_done |= (_arrested_points(ax, sub, tr, model, col, label)
                                                and model == "gap_exact")
                    if model in ("deepgcn", "gap_fitted"):
                        _large_points(ax, sub, tr, model, col, label, base)
                    if model == "gap_exact" and exact_done:
                        continue
                    pts = sorted((float(r["test"][param]), r["accuracy"]) for r in sub
                                 if r["train"] == tr and r["model"] == model
                                 and not _is_arrested(r) and not _other_size(r, base)
                                 and r["accuracy"] is not None)
                    if not pts:
                        continue
                    kw = dict(marker="o" if model == "deepgcn" else None, ms=4)
                    if model == "deepgcn":
                        ax.plot(*zip(*pts, strict=True), color=col, label=f"DeepGCN, train {label}",
                                **kw)
                    elif model == "gap_exact":
                        exact_done = True
                        ax.plot(*zip(*pts, strict=True), color="k", ls=_DASH[model], lw=1,
                                label="gap_exact")
                    else:
                        ax.plot(*zip(*pts, strict=True), color=col, ls=_DASH[model], lw=1,
                                label=f"{model}, train {label}")
                ax.axvline(float(tr[param]), color=col, lw=0.6, alpha=0.4)
            jammed_x = sorted({float(r["test"][param]) for r in sub
                               if r["jammed"] and r["accuracy"] is None})
            for x in jammed_x:
                ax.annotate("J", (x, 0.0), xycoords=("data", "axes fraction"), ha="center",
                            va="bottom", color="r")
            _xscale(ax, xs_all)
            if jammed_x and ax.get_xscale() == "linear":  # keep the J marks inside the panel
                lo, hi = ax.get_xlim()
                pad = 0.05 * (max(xs_all) - min(xs_all) or 1.0)
                ax.set_xlim(min(lo, min(jammed_x) - pad), max(hi, max(jammed_x) + pad))
            ax.set_xlabel(f"test {param}")
            ax.set_ylabel("accuracy")
            ax.set_title(f"inputs={inp}, {lab}", fontsize=9)
            ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=6)
    fig.tight_layout()
    return fig


def study_rheology(rheology: dict, param: str, groups, path) -> Path:
    """eta_r = sigma/<shear rate>, Z and Z_mu of every condition of a study against ``param``,
    standard errors over independent starts as error bars, one line per group (paper's
    Figs. 3, 5, 7, 9); jammed conditions as open markers; conditions of arrested starts (``state``
    "arrested": Z and Z_mu of the network at arrest, no viscosity) as stars off the lines."""
    fig, axes = _figure(12.0, 3.5, 3)
    groups = list(groups) or [("all", {})]
    any_jam = any_arr = False
    base = base_size(rheology.values())
    for gi, (lab, fixed) in enumerate(groups):
        pts, arr, large = {}, [], []
        for e in rheology.values():
            if _matches(e["params"], fixed) and param in e["params"] and _is_arrested(e):
                arr.append((float(e["params"][param]), e))
            elif _matches(e["params"], fixed) and param in e["params"] and _other_size(e, base):
                large.append((float(e["params"][param]), e))
            elif _matches(e["params"], fixed) and param in e["params"]:
                x = float(e["params"][param])
                if x not in pts or (e.get("n_starts") or 0) > (pts[x].get("n_starts") or 0):
                    pts[x] = e  # train and test condition at one x: the one with more starts
        xs = sorted(pts)
        for ax, key in ((axes[1], "Z"), (axes[2], "Z_mu")):
            sel = [(x, e[key]) for x, e in arr if e.get(key) is not None]
            if sel:
                ax.plot(*zip(*sel, strict=True), ls="none", marker="*", ms=10, color=f"C{gi}",
                        gid="arrested", label="arrested starts" if not any_arr else None)
                any_arr = True
        for ax, key in ((axes[0], "eta_r"), (axes[1], "Z"), (axes[2], "Z_mu")):
            sel = [(x, e) for x, e in large if e.get(key) is not None]
            for x, e in sel:
                ax.errorbar([x], [e[key]], yerr=[e.get(f"{key}_err") or 0.0], ls="none",
                            marker=LARGE_N_MARKER, mfc="none", capsize=3, color=f"C{gi}",
                            gid="large_n", label=f"{lab}, N = {e['n_particles']}")
        if not xs:
            continue
        for ax, key, label in ((axes[0], "eta_r", r"$\eta_r = \sigma/\langle\dot\gamma\rangle$"),
                               (axes[1], "Z", "Z"), (axes[2], "Z_mu", r"$Z_\mu$")):
            sel = [(x, pts[x]) for x in xs if pts[x].get(key) is not None]
            if not sel:
                continue
            ax.errorbar([x for x, _ in sel], [e[key] for _, e in sel],
                        yerr=[e.get(f"{key}_err") or 0.0 for _, e in sel], marker="o",
                        capsize=3, color=f"C{gi}", label=lab)
            jam = [(x, e[key]) for x, e in sel if e.get("jammed")]
            if jam:  # labelled once, in the first panel's legend
                first = key == "eta_r" and not any_jam
                ax.scatter(*zip(*jam, strict=True), s=80, facecolors="none", edgecolors="r",
                           zorder=3, label="shear-jammed" if first else None)
                any_jam = any_jam or first
            _xscale(ax, xs)
            ax.set_xlabel(param)
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
    axes[0].set_yscale("log")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=120)
    return path


# ---------------------------------------------------------------------------- beyond studies
#: file name of each beyond study's figure (:func:`beyond_figure`)
BEYOND_FIGURES = {"noise": "mcc_vs_noise.png", "edges": "edge_mcc_vs_noise.png",
                  "sliding": "sliding_mcc_vs_noise.png", "future": "mcc_vs_delta_strain.png",
                  "size": "accuracy_vs_n_particles.png"}


def _panels(n: int, w: float, h: float = 3.6):
    """A figure of ``n`` panels in a row, ``w`` x ``h`` inches each: ``(fig, axes[0])``."""
    fig = Figure(figsize=(w * n, h))
    FigureCanvasAgg(fig)
    return fig, fig.subplots(1, n, squeeze=False)[0]


def _noise_mcc_figure(study: str, ok, models, colours):
    """MCC against sigma_x, a panel per test phi (0.70, 0.76, 0.80 where there are more); the
    per-level models solid, the mixture model dotted; sliding: clean inputs as thin lines."""
    phis = sorted({r["test"]["phi"] for r in ok})
    phis = [p for p in phis if round(p, 2) in (0.70, 0.76, 0.80)] or phis
    fig, axes = _panels(len(phis), 4.2)
    for ax, phi in zip(axes, phis, strict=True):
        for m in models:
            clean = [r["mcc"] for r in ok if r["model"] == m and r["test"]["phi"] == phi
                     and r["test"]["noise_sigma"] == 0]
            if clean and study == "sliding":  # clean inputs (no place on the log axis)
                ax.axhline(clean[0], color=colours[m], lw=0.8, alpha=0.5)
            for mix, ls in ((False, "-"), (True, ":")):
                pts = sorted((r["test"]["noise_sigma"], r["mcc"]) for r in ok
                             if r["model"] == m and r["test"]["phi"] == phi
                             and isinstance(r["train"]["noise_sigma"], list) == mix
                             and r["test"]["noise_sigma"] > 0)
                if pts:
                    x, y = zip(*pts, strict=True)
                    ax.plot(x, y, ls, marker="o", ms=3, color=colours[m],
                            label=m + (" (mixture)" if mix else ""))
        ax.set_xscale("log")
        ax.set_xlabel(r"$\sigma_x / a$")
        ax.set_ylabel("MCC (sliding | frictional contact)" if study == "sliding"
                      else f"MCC ({ok[0]['level']} level)")
        ax.set_title(f"test $\\phi$ = {phi:g}" + (" (thin lines: clean positions)"
                                                   if study == "sliding" else ""))
        ax.set_ylim(-0.05, 1.02)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    return fig


def _future_mcc_figure(ok, models, colours):
    """MCC against delta_strain, a panel per (test phi, stress); persistence dashed."""
    panels = sorted({(r["test"]["phi"], r["test"]["stress"]) for r in ok})
    fig, axes = _panels(max(len(panels), 1), 4.2)
    for ax, (phi, s) in zip(axes, panels, strict=True):
        for m in models:
            pts = sorted((r["test"]["delta_strain"], r["mcc"]) for r in ok
                         if r["model"] == m and r["test"]["phi"] == phi
                         and r["test"]["stress"] == s)
            if pts:  # persistence dashed: on clean data rule_now lies on top of it
                x, y = zip(*pts, strict=True)
                ax.plot(x, y, "--" if m == "persistence" else "-",
                        marker="x" if m == "persistence" else "o", ms=4, color=colours[m],
                        label=m, zorder=3 if m == "persistence" else 2)
        ax.set_xscale("log")
        ax.set_xlabel(r"$\Delta\gamma$")
        ax.set_ylabel("MCC")
        ax.set_title(f"$\\phi$ = {phi:g}, $\\sigma/\\sigma_0$ = {s:g}")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    return fig


def _size_accuracy_figure(ok, models, colours):
    """Accuracy, and the error rate 1 - accuracy on a log scale (0 left out), against N;
    the DeepGCN per input set (engineered dashed)."""
    fig = Figure(figsize=(9.0, 3.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 2)
    sizes = sorted({r["test"]["n_particles"] for r in ok})
    for k, ax in enumerate(axes):
        for inputs in sorted({r["inputs"] for r in ok}):
            for m in models:
                if m != "deepgcn" and inputs != "paper":
                    continue
                pts = sorted((r["test"]["n_particles"],
                              r["accuracy"] if k == 0 else 1.0 - r["accuracy"])
                             for r in ok if r["model"] == m and r["inputs"] == inputs)
                pts = [p for p in pts if k == 0 or p[1] > 0]
                if pts:
                    x, y = zip(*pts, strict=True)
                    ax.plot(x, y, "-" if inputs == "paper" else "--", marker="o", ms=3,
                            color=colours[m], label=m + (
                                f" ({inputs})" if m == "deepgcn" else ""))
        ax.set_xscale("log")
        ax.set_xticks(sizes, [str(n) for n in sizes])
        ax.minorticks_off()
        ax.set_xlabel("N (test; trained at 400)")
        ax.set_ylabel("accuracy" if k == 0 else "1 - accuracy")
        if k == 1:
            ax.set_yscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    return fig


def beyond_figure(study: str, rows, out: Path) -> Path:
    """The figure of a study beyond the paper (:data:`BEYOND_FIGURES` in ``out``): noise,
    edges, sliding: MCC against sigma_x; future: MCC against delta_strain; size: accuracy
    against N (one colour per model of :data:`fcn_gnn.beyond_specs.STUDY_MODELS`); rows
    without scores (shear-jammed) left out.  Written atomically."""
    ok = [r for r in rows if r["mcc"] is not None]
    models = STUDY_MODELS[study]
    colours = {m: f"C{i}" for i, m in enumerate(models)}
    if study in ("noise", *PAIR_STUDIES):
        fig = _noise_mcc_figure(study, ok, models, colours)
    elif study == "future":
        fig = _future_mcc_figure(ok, models, colours)
    else:
        fig = _size_accuracy_figure(ok, models, colours)
    fig.tight_layout()
    path = Path(out) / BEYOND_FIGURES[study]
    with atomic_write(path, suffix=".tmp.png") as tmp:
        fig.savefig(tmp, dpi=110)
    return path
