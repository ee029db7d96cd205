"""Pair-level baselines of the edge and sliding studies (:mod:`fcn_gnn.beyond`), and their
scores.

The pairs are those of :func:`fcn_gnn.features.pair_index` (every undirected pair within the
lubrication range once); what a pair is labelled is the pair target
(:func:`fcn_gnn.features.pair_target`): ``"frictional"`` (in frictional contact, sticking or
sliding) or ``"sliding"`` (of the frictional contacts of the clean simulation: sliding rather
than sticking).  Every model has ``fit(graphs)`` and ``predict(graph) -> (P,) bool``, like the
node baselines of :mod:`fcn_gnn.baselines`, whose graph attributes they read.

``gap_exact`` (:class:`EdgeRule`)
    The pair rule ``F_N > F0`` on the pair's (noisy) overlap with the data's contact law.
``gap_fitted`` (:class:`EdgeFitted`)
    One overlap threshold per size-pair class fitted by pair MCC.
``majority`` (:class:`EdgeMajority`)
    The training pairs' majority class.
"""

from __future__ import annotations

import numpy as np

from fcn_gnn.baselines import GapFitted, as_numpy, graph_scalar
from fcn_gnn.evaluate import start_groups
from fcn_gnn.features import pair_index, pair_target
from fcn_gnn.metrics import binary_metrics, mcc_from_counts

__all__ = ["EdgeFitted", "EdgeMajority", "EdgeRule", "pair_scores"]


class EdgeRule:
    """The pair rule: a pair is frictional iff ``F_N > F0`` on its (noisy) overlap with the
    data's contact law (``gap_exact`` at the edge level; ``F_N = kn * abar * overlap`` for the
    "lfdem" law, ``kn * overlap`` otherwise)."""

    name = "gap_exact"

    def fit(self, graphs):
        return self

    def predict(self, g) -> np.ndarray:
        p = pair_index(g)
        if not graph_scalar(g, "frictional"):
            return np.zeros(len(p), dtype=bool)
        ov = as_numpy(g.overlap).astype(np.float64)[p]
        ei = as_numpy(g.edge_index)[:, p]
        k = np.full(ov.shape, graph_scalar(g, "kn"))
        if graph_scalar(g, "lfdem"):
            rad = as_numpy(g.radius).astype(np.float64)
            k *= 0.5 * (rad[ei[0]] + rad[ei[1]])
        return (ov > 0.0) & (k * ov > graph_scalar(g, "F0"))


class EdgeMajority:
    """The training pairs' majority class for every pair (of the pair ``target``,
    :func:`fcn_gnn.features.pair_target`)."""

    name = "majority"

    def __init__(self, target: str = "frictional"):
        self.target = target

    def fit(self, graphs):
        y = np.concatenate([pair_target(g, self.target)[1] for g in graphs])
        self.label = bool(2 * int(y.sum()) > y.size)
        return self

    def predict(self, g) -> np.ndarray:
        return np.full(len(pair_target(g, self.target)[0]), self.label, dtype=bool)


class EdgeFitted:
    """One overlap threshold per size-pair class, fitted on the training pairs by pair MCC
    (coordinate descent over the classes, exact over every candidate cut); per noise level.
    ``target="frictional"``: a pair is frictional above its threshold; ``"sliding"`` (the
    frictional contacts only): a contact slides below it (a weaker normal force caps the
    tangential one lower).  Overlaps in units of a; the size-pair classes are those of
    :meth:`fcn_gnn.baselines.GapFitted.edge_class`."""

    name = "gap_fitted"

    def __init__(self, target: str = "frictional"):
        self.target = target
        self._sign = 1.0 if target == "frictional" else -1.0

    def _pairs(self, g):
        """``(signed overlap, size-pair class, label)`` of the target's pairs (one
        :func:`~fcn_gnn.features.pair_target` lookup)."""
        rows, y = pair_target(g, self.target)
        p = pair_index(g)[rows]
        return (self._sign * as_numpy(g.overlap)[p], self._gf.edge_class(g)[p], y)

    def fit(self, graphs):
        graphs = list(graphs)
        self._gf = GapFitted()
        radii = np.unique(np.round(np.concatenate([as_numpy(g.radius) for g in graphs]), 6))
        self._gf.radii = radii if len(radii) <= self._gf.max_radii else None
        self.thresholds = {}
        for s in sorted({graph_scalar(g, "noise_sigma") for g in graphs}):
            sub = [g for g in graphs if graph_scalar(g, "noise_sigma") == s]
            ov, cl, y = (np.concatenate(a) for a in zip(*(self._pairs(g) for g in sub),
                                                         strict=True))
            self.thresholds[s] = _fit_thresholds(ov, cl, y, self._gf.n_classes)
        return self

    def predict(self, g) -> np.ndarray:
        s = graph_scalar(g, "noise_sigma")
        thr = self.thresholds[min(self.thresholds, key=lambda x: abs(x - s))]
        ov, cl, _ = self._pairs(g)
        return ov > thr[cl]


def _best_cut(v, yy, counts0) -> tuple:
    """``(best pair MCC, q)``: predicting the ``q`` largest of the overlaps ``v`` (sorted
    descending, labels ``yy``) positive, with the other classes' counts ``counts0 = (tp, fp,
    fn, tn)`` added; exact over every cut between distinct overlaps."""
    tp0, fp0, fn0, tn0 = counts0
    tp = np.concatenate([[0], np.cumsum(yy)])
    fp = np.concatenate([[0], np.cumsum(~yy)])
    pos, neg = int(yy.sum()), int((~yy).sum())
    best, best_q = -2.0, 0
    for q in np.unique(np.concatenate([[0, len(v)], np.flatnonzero(np.diff(v) != 0) + 1])):
        # Python ints: the product of four numpy int64 counts overflows
        s = mcc_from_counts(int(tp0 + tp[q]), int(fp0 + fp[q]), int(tn0 + neg - fp[q]),
                            int(fn0 + pos - tp[q]))
        if s > best + 1e-12:
            best, best_q = s, q
    return best, best_q


def _fit_thresholds(ov, cl, y, k) -> np.ndarray:
    """(k,) overlap thresholds of the size-pair classes ``cl`` (coordinate descent, 3 sweeps;
    inf: the class is never positive)."""
    thr = np.zeros(k)
    for _ in range(3):
        for c in range(k):
            m = cl == c
            if not m.any():
                thr[c] = np.inf
                continue
            o = ~m
            po = ov[o] > thr[cl[o]]
            counts0 = (int(np.sum(po & y[o])), int(np.sum(po & ~y[o])),
                       int(np.sum(~po & y[o])), int(np.sum(~po & ~y[o])))
            v, yy = ov[m], y[m]
            order = np.argsort(-v)
            v, yy = v[order], yy[order]
            # cut after the first q pairs (the q largest overlaps predicted frictional)
            _, best_q = _best_cut(v, yy, counts0)
            thr[c] = np.inf if best_q == 0 else (
                v[best_q - 1] - 1e-12 if best_q == len(v)
                else 0.5 * (v[best_q - 1] + v[best_q]))
    return thr


def pair_scores(preds, graphs, target: str = "frictional") -> dict:
    """Metrics of pair predictions (one (P,) bool array per graph) against the pair target,
    with ``mcc_ci``; both intervals resample the graphs' independent starts
    (:func:`fcn_gnn.metrics.binary_metrics`)."""
    return binary_metrics([pair_target(g, target)[1] for g in graphs], preds,
                          groups=start_groups(graphs), mcc_ci=True)
