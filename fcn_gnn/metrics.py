"""Binary node-classification metrics for frictional-contact-network predictions.

``accuracy`` follows the paper: for every graph, the fraction of correctly classified
particles, averaged over graphs (not over all particles pooled); ``accuracy_ci_low`` /
``accuracy_ci_high`` are its 95 % percentile-bootstrap interval (2000 resamples, seeded: the
same predictions give the same interval).  The frames of one start (one packing sheared on)
are correlated, so when the graphs' starts are given (``groups``) the bootstrap resamples
*starts* with replacement and keeps each start's frames together (a cluster bootstrap;
``ci_over = "starts"``, ``n_starts``); without them it resamples graphs (``ci_over =
"graphs"``).  With fewer than two starts there is no interval over starts (None).  ``mcc_ci``
of :func:`mcc_interval` resamples the same way.  The other metrics are
pooled over all particles of the test set: precision, recall, F1, balanced accuracy,
Matthews correlation coefficient (MCC) and the prevalence of the positive (frictional)
class.  Degenerate ratios (0/0) are reported as ``0.0`` except MCC, which is ``0.0`` by
the usual convention when a row or column of the confusion matrix is empty.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["METRIC_NAMES", "binary_metrics", "bootstrap_ci", "cluster_resample_sums",
           "confusion", "confusion_by_graph", "mcc_from_counts", "mcc_interval",
           "paired_mcc", "per_graph_accuracy", "pooled_mcc"]

#: keys of the dict returned by :func:`binary_metrics`, in table order
METRIC_NAMES = (
    "accuracy",
    "accuracy_ci_low",
    "accuracy_ci_high",
    "accuracy_pooled",
    "precision",
    "recall",
    "f1",
    "balanced_accuracy",
    "mcc",
    "prevalence",
    "predicted_prevalence",
    "n_graphs",
    "n_nodes",
    "n_starts",
    "ci_over",
)


def _as_bool(a, name):
    a = np.asarray(a)
    if a.dtype == bool:
        return a
    if a.size and not np.isin(np.unique(a), (0, 1)).all():
        raise ValueError(f"{name} must be binary (0/1 or bool); got values {np.unique(a)[:5]}")
    return a.astype(bool)


def confusion(y_true, y_pred) -> tuple[int, int, int, int]:
    """``(tp, fp, tn, fn)`` of two binary arrays."""
    t = _as_bool(y_true, "y_true").ravel()
    p = _as_bool(y_pred, "y_pred").ravel()
    if t.shape != p.shape:
        raise ValueError(f"y_true has {t.size} entries but y_pred has {p.size}")
    tp = int(np.sum(t & p))
    fp = int(np.sum(~t & p))
    tn = int(np.sum(~t & ~p))
    fn = int(np.sum(t & ~p))
    return tp, fp, tn, fn


def mcc_from_counts(tp: int, fp: int, tn: int, fn: int) -> float:
    """Matthews correlation coefficient of confusion counts (0 where a row or column of the
    confusion matrix is empty); pass Python ints (numpy int64 products overflow)."""
    den = (tp + fp) * (tp + fn) * (tn + fp) * (tn + fn)
    if den == 0:
        return 0.0
    return float((tp * tn - fp * fn) / math.sqrt(den))


def _ratio(a, b):
    return float(a / b) if b else 0.0


def per_graph_accuracy(y_true: Sequence, y_pred: Sequence) -> np.ndarray:
    """(G,) fraction of correctly classified particles of every graph."""
    return np.array([np.mean(_as_bool(t, "y_true").ravel() == _as_bool(p, "y_pred").ravel())
                     for t, p in zip(y_true, y_pred, strict=True)])


def cluster_resample_sums(values, groups=None, n_boot: int = 2000, seed: int = 0):
    """Bootstrap resamples of the sums of ``values`` (G, ...) over units drawn with replacement:
    the graphs themselves (``groups`` None) or the clusters named by ``groups`` (G hashable
    labels, e.g. a graph's start), each cluster's rows kept together.  Returns ``(sums, counts,
    n_units)``: (n_boot, ...) summed values, (n_boot,) rows per resample, and the number of
    units resampled."""
    v = np.asarray(values, dtype=np.float64)
    if v.shape[0] == 0:
        raise ValueError("a bootstrap needs at least one value")
    if groups is None:
        cl = v
        sizes = np.ones(v.shape[0])
    else:
        groups = list(groups)
        if len(groups) != v.shape[0]:
            raise ValueError(f"{len(groups)} group labels for {v.shape[0]} values")
        labels = {g: k for k, g in enumerate(dict.fromkeys(groups))}
        idx = np.array([labels[g] for g in groups])
        cl = np.zeros((len(labels), *v.shape[1:]))
        np.add.at(cl, idx, v)
        sizes = np.bincount(idx, minlength=len(labels)).astype(np.float64)
    rng = np.random.default_rng(seed)
    draw = rng.integers(0, len(cl), size=(int(n_boot), len(cl)))
    return cl[draw].sum(1), sizes[draw].sum(1), len(cl)


def bootstrap_ci(values, n_boot: int = 2000, level: float = 0.95, seed: int = 0,
                 groups=None) -> tuple:
    """Percentile-bootstrap interval of the mean of ``values``: the values resampled with
    replacement, or with ``groups`` (one label per value) the groups, each group's values kept
    together (the mean of a resample is over all its values).  ``(None, None)`` when
    ``groups`` holds fewer than two groups (nothing to resample)."""
    if not 0.0 < level < 1.0:
        raise ValueError(f"bootstrap_ci level={level!r} is invalid: must lie in (0, 1)")
    v = np.asarray(values, dtype=np.float64).ravel()
    sums, counts, units = cluster_resample_sums(v, groups, n_boot, seed)
    if groups is not None and units < 2:
        return None, None
    means = sums / counts
    a = (1.0 - level) / 2.0
    return float(np.quantile(means, a)), float(np.quantile(means, 1.0 - a))


def confusion_by_graph(labels, preds) -> np.ndarray:
    """(G, 4) float ``(tp, fp, tn, fn)`` of each graph's labels and predictions."""
    return np.array([confusion(t, p) for t, p in zip(labels, preds, strict=True)], dtype=float)


def pooled_mcc(counts) -> np.ndarray:
    """MCC of summed confusion counts ``(..., 4)`` (0 where undefined), vectorised over the
    leading axes (e.g. bootstrap resamples)."""
    tp, fp, tn, fn = (counts[..., k] for k in range(4))
    den = np.sqrt((tp + fp) * (tp + fn) * (tn + fp) * (tn + fn))
    return np.where(den > 0, (tp * tn - fp * fn) / np.where(den > 0, den, 1.0), 0.0)


def mcc_interval(labels, preds, n_boot: int = 2000, seed: int = 0, groups=None) -> list:
    """95 % percentile-bootstrap interval of the pooled MCC: graphs (or, with ``groups``, the
    starts, each start's graphs together) resampled with replacement, their confusion counts
    summed; seeded like the accuracy's.  ``[None, None]`` with fewer than two groups."""
    sums, _, units = cluster_resample_sums(confusion_by_graph(labels, preds), groups, n_boot,
                                           seed)
    if groups is not None and units < 2:
        return [None, None]
    return _interval95(pooled_mcc(sums))


def _interval95(v) -> list:
    """``[2.5 %, 97.5 %]`` quantiles of bootstrap values."""
    return [float(np.quantile(v, 0.025)), float(np.quantile(v, 0.975))]


def paired_mcc(labels, preds_a, preds_b, n_boot: int = 2000, seed: int = 0,
               groups=None) -> dict:
    """Pooled MCCs of two predictions of the same graphs (``a``, ``b``), their 95 %
    percentile-bootstrap intervals and that of the difference ``b - a``, all from one
    resampling (the same graphs, or with ``groups`` the same starts, for both): ``{"mcc_a",
    "mcc_a_ci", "mcc_b", "mcc_b_ci", "delta", "delta_ci"}``; intervals ``[None, None]`` with
    fewer than two groups."""
    a, b = confusion_by_graph(labels, preds_a), confusion_by_graph(labels, preds_b)
    sums, _, units = cluster_resample_sums(np.concatenate([a, b], axis=1), groups, n_boot,
                                           seed)
    ma, mb = pooled_mcc(sums[:, :4]), pooled_mcc(sums[:, 4:])
    pa, pb = float(pooled_mcc(a.sum(0))), float(pooled_mcc(b.sum(0)))
    if groups is not None and units < 2:
        ci_a = ci_b = ci_d = [None, None]
    else:
        ci_a, ci_b, ci_d = _interval95(ma), _interval95(mb), _interval95(mb - ma)
    return {"mcc_a": pa, "mcc_a_ci": ci_a, "mcc_b": pb, "mcc_b_ci": ci_b, "delta": pb - pa,
            "delta_ci": ci_d}


def binary_metrics(y_true: Sequence, y_pred: Sequence, groups: Sequence | None = None,
                   mcc_ci: bool = False) -> dict:
    """Metrics of per-graph predictions.

    ``y_true`` and ``y_pred`` are sequences (one entry per graph) of binary arrays of the
    same length; a single pair of arrays is treated as one graph.  ``groups``: the
    independent start of every graph (any hashable label); the accuracy's interval then
    resamples starts (see the module docstring).  ``mcc_ci``: add the key ``mcc_ci``, the
    MCC's interval (:func:`mcc_interval`, resampled like the accuracy's), after
    :data:`METRIC_NAMES`.
    """
    if isinstance(y_true, np.ndarray) and y_true.dtype != object:
        y_true, y_pred = [y_true], [y_pred]
    if len(y_true) != len(y_pred):
        raise ValueError(f"{len(y_true)} graphs of labels but {len(y_pred)} of predictions")
    if len(y_true) == 0:
        raise ValueError("binary_metrics needs at least one graph")
    per_graph = []
    tot = np.zeros(4, dtype=np.int64)
    for t, p in zip(y_true, y_pred, strict=True):
        c = confusion(t, p)
        n = sum(c)
        if n == 0:
            raise ValueError("a graph with no nodes cannot be scored")
        per_graph.append((c[0] + c[2]) / n)
        tot += c
    tp, fp, tn, fn = (int(x) for x in tot)
    n = tp + fp + tn + fn
    precision = _ratio(tp, tp + fp)
    recall = _ratio(tp, tp + fn)
    specificity = _ratio(tn, tn + fp)
    f1 = _ratio(2 * precision * recall, precision + recall)
    # balanced accuracy over the classes that are present
    present = [r for r, d in ((recall, tp + fn), (specificity, tn + fp)) if d > 0]
    if groups is not None and len(groups) != len(y_true):
        raise ValueError(f"{len(groups)} start labels for {len(y_true)} graphs")
    lo, hi = bootstrap_ci(per_graph, groups=groups)
    out = {
        "accuracy": float(np.mean(per_graph)),
        "accuracy_ci_low": lo,
        "accuracy_ci_high": hi,
        "accuracy_pooled": _ratio(tp + tn, n),
        "precision": precision,
        "recall": recall,
        "f1": f1,
        "balanced_accuracy": float(np.mean(present)),
        "mcc": mcc_from_counts(tp, fp, tn, fn),
        "prevalence": _ratio(tp + fn, n),
        "predicted_prevalence": _ratio(tp + fp, n),
        "n_graphs": len(y_true),
        "n_nodes": n,
        "n_starts": None if groups is None else len(set(groups)),
        "ci_over": "graphs" if groups is None else "starts",
    }
    if mcc_ci:
        out["mcc_ci"] = mcc_interval(y_true, y_pred, groups=groups)
    return out
