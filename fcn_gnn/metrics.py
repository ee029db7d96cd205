"""Binary node-classification metrics for frictional-contact-network predictions.

``accuracy`` follows the paper: for every graph, the fraction of correctly classified
particles, averaged over graphs (not over all particles pooled); ``accuracy_ci_low`` /
``accuracy_ci_high`` are its 95 % percentile-bootstrap interval over graphs (2000 resamples of
the graphs with replacement, seeded: the same predictions give the same interval).  The other metrics are
pooled over all particles of the test set: precision, recall, F1, balanced accuracy,
Matthews correlation coefficient (MCC) and the prevalence of the positive (frictional)
class.  Degenerate ratios (0/0) are reported as ``0.0`` except MCC, which is ``0.0`` by
the usual convention when a row or column of the confusion matrix is empty.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

__all__ = ["METRIC_NAMES", "binary_metrics", "bootstrap_ci", "confusion", "mcc_from_counts",
           "per_graph_accuracy"]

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


def bootstrap_ci(values, n_boot: int = 2000, level: float = 0.95, seed: int = 0) -> tuple:
    """Percentile-bootstrap interval of the mean of ``values`` (resampled with replacement)."""
    v = np.asarray(values, dtype=np.float64).ravel()
    if v.size == 0:
        raise ValueError("bootstrap_ci needs at least one value")
    if not 0.0 < level < 1.0:
        raise ValueError(f"bootstrap_ci level={level!r} is invalid: must lie in (0, 1)")
    rng = np.random.default_rng(seed)
    means = v[rng.integers(0, v.size, size=(int(n_boot), v.size))].mean(1)
    a = (1.0 - level) / 2.0
    return float(np.quantile(means, a)), float(np.quantile(means, 1.0 - a))


def binary_metrics(y_true: Sequence, y_pred: Sequence) -> dict:
    """Metrics of per-graph predictions.

    ``y_true`` and ``y_pred`` are sequences (one entry per graph) of binary arrays of the
    same length; a single pair of arrays is treated as one graph.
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
    lo, hi = bootstrap_ci(per_graph)
    return {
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
    }
