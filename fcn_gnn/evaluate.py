"""Evaluation: a trained model and the baselines on a list of conditions.

:func:`evaluate` scores the DeepGCN and every fitted baseline on each condition (metrics of
:func:`fcn_gnn.metrics.binary_metrics`, accuracy with its bootstrap interval) and summarises
the rheology the condition's frames measured.  Used by :mod:`fcn_gnn.train` (validation +
test conditions of one run) and :mod:`fcn_gnn.study` (every test condition of a study group).
"""

from __future__ import annotations

import time

import numpy as np

from fcn_gnn.fit import predict_graphs
from fcn_gnn.metrics import binary_metrics

__all__ = ["evaluate", "evaluate_model", "rheology_summary", "rheology_by_start",
           "start_groups"]


def start_groups(graphs) -> list | None:
    """The independent start of every graph, ``(run seed, packing seed)``, for intervals that
    resample starts; None when a graph does not say (then intervals resample graphs)."""
    if not all(hasattr(g, "seed") and hasattr(g, "packing_seed") for g in graphs):
        return None
    return [(int(g.seed.item()), int(g.packing_seed.item())) for g in graphs]


def evaluate_model(predict, graphs) -> dict:
    """Metrics of a predictor (callable graph -> bool array, or a list of predictions); the
    accuracy interval resamples the graphs' independent starts (:func:`start_groups`)."""
    preds = predict if isinstance(predict, list) else [predict(g) for g in graphs]
    labels = [g.y.numpy() > 0.5 for g in graphs]
    return binary_metrics(labels, preds, groups=start_groups(graphs))


def rheology_summary(graphs) -> dict:
    """Mean and standard deviation over graphs of Z_mu and the strain; eta_r as
    sigma / <shear rate> over the frames (the harmonic mean of the frames' eta_r: a frame
    caught with a momentarily negative shear rate has a negative eta_r, whose plain mean would
    mean nothing), with the standard deviation of the frames' 1/eta_r propagated to it."""
    out = {}
    for key in ("eta_r", "z_mu", "strain"):
        v = np.array([float(getattr(g, key).item()) for g in graphs if hasattr(g, key)])
        v = v[np.isfinite(v)]
        if key == "eta_r" and v.size:
            out["frames_eta_r"] = [float(x) for x in v]
            fluidity = 1.0 / v
            m = fluidity.mean()
            out[key] = float(1.0 / m) if m > 0 else None
            out[f"{key}_std"] = float(fluidity.std() / m**2) if m > 0 else None
            continue
        out[key] = float(v.mean()) if v.size else None
        out[f"{key}_std"] = float(v.std()) if v.size else None
    return out


def rheology_by_start(graphs) -> dict:
    """eta_r (sigma/<shear rate> of a start's frames), Z and Z_mu (frame means) per independent
    start, then their mean and standard error over starts: ``{"eta_r": m, "eta_r_err": e,
    "Z": ..., "Z_mu": ..., "n_starts": k}`` (None where undefined)."""
    starts: dict = {}
    for g in graphs:
        key = (int(g.seed.item()), int(g.packing_seed.item()))  # as start_groups
        n = int(g.num_nodes)
        z = 2.0 * int(np.asarray(g.fcn_states).reshape(-1).size) / max(n, 1)
        starts.setdefault(key, []).append((float(g.eta_r.item()), z, float(g.z_mu.item())))
    per = {"eta_r": [], "Z": [], "Z_mu": []}
    for rows in starts.values():
        eta = np.array([r[0] for r in rows])
        eta = eta[np.isfinite(eta) & (eta != 0)]
        fl = float(np.mean(1.0 / eta)) if eta.size else float("nan")
        if fl > 0:
            per["eta_r"].append(1.0 / fl)
        per["Z"].append(float(np.mean([r[1] for r in rows])))
        per["Z_mu"].append(float(np.mean([r[2] for r in rows])))
    out = {"n_starts": len(starts)}
    for k, v in per.items():
        v = np.asarray(v)
        out[k] = float(v.mean()) if v.size else None
        out[f"{k}_err"] = float(v.std(ddof=1) / np.sqrt(v.size)) if v.size > 1 else None
    return out


def evaluate(model, conditions, baselines: dict, device, batch_size: int = 64) -> dict:
    """Score ``model`` (None: baselines only) and ``baselines`` on every condition.

    ``conditions``: list of ``(name, param, value, graphs)``.  Returns ``{"conditions": {name:
    {"param", "value", "models": {model: metrics}, "rheology"}}, "predictions": {name: {model:
    [bool arrays]}}, "inference_graphs_per_s"}``.
    """
    out, predictions = {}, {}
    t_inf, n_inf = 0.0, 0
    for name, param, value, graphs in conditions:
        entry = {"param": param, "value": value, "models": {}}
        predictions[name] = {}
        if model is not None:
            t = time.perf_counter()
            preds = predict_graphs(model, graphs, device, batch_size)
            t_inf += time.perf_counter() - t
            n_inf += len(graphs)
            entry["models"]["deepgcn"] = evaluate_model(preds, graphs)
            predictions[name]["deepgcn"] = preds
        for bname, b in baselines.items():
            bp = [b.predict(g) for g in graphs]
            entry["models"][bname] = evaluate_model(bp, graphs)
            predictions[name][bname] = bp
        entry["rheology"] = rheology_summary(graphs)
        out[name] = entry
    return {"conditions": out, "predictions": predictions,
            "inference_graphs_per_s": n_inf / t_inf if t_inf > 0 else None}
