"""Non-learned baselines the DeepGCN has to beat.

All baselines read the same (possibly noisy) geometry the network sees, from attributes
that :mod:`fcn_gnn.dataset` puts on every graph:

* ``edge_index`` (2, 2m): directed edges (both directions of every pair);
* ``overlap`` (2m,) float64: ``a_i + a_j - r_ij`` of each edge (positive = overlap);
* ``radius`` (N,): particle radii;
* graph attributes ``kn`` (spring constant used), ``lfdem`` (1 when the data were made with the
  "lfdem" contact law, whose springs scale with ``abar = (a_i + a_j)/2``), ``F0`` (critical
  load), ``frictional``
  (1 if the condition has sliding or rolling friction) and ``noise_sigma``;
* ``y`` (N,): node labels (only used for fitting).

Models:

``gap_exact``
    The Critical Load Model's rule with the contact law the data were made with: a contact is
    frictional iff ``F_N > F0`` with ``F_N = kn * abar * overlap`` ("lfdem") or
    ``kn * overlap`` ("unscaled") (with ``F0 = 0``: any overlap) and the condition
    has friction; a particle is frictional iff it has at least one frictional contact.
    On clean positions this reproduces the labels of the simulator.
``gap_fitted``
    The same rule with one overlap threshold per size-pair class (small-small,
    small-large, large-large, ...) fitted on the training split only by maximising the
    node-level MCC (for unknown ``kn`` and ``F0``, as with experimental data).  When the
    training set holds several noise levels, thresholds are fitted per level and a test
    graph uses those of the nearest level.
``majority``
    The training split's majority class for every particle.
``persistence``
    (:class:`Persistence`, the future-strain study of :mod:`fcn_gnn.beyond`) the labels the
    graph carries for its own strain (``y_now``) as the prediction for a later one.

Pair-level baselines (which pairs are frictional, which contacts slide) are in
:mod:`fcn_gnn.edge_models`.
"""

from __future__ import annotations

import numpy as np

from fcn_gnn.metrics import mcc_from_counts

__all__ = ["BASELINES", "GapExact", "GapFitted", "Majority", "Persistence", "as_numpy",
           "graph_scalar", "make_baselines"]


def as_numpy(t) -> np.ndarray:
    """A torch tensor (detached, on the CPU) or an array-like as a numpy array."""
    return t.detach().cpu().numpy() if hasattr(t, "detach") else np.asarray(t)


def graph_scalar(data, name: str) -> float:
    """The graph attribute ``name`` (a one-element tensor or array, e.g. ``kn``, ``F0``,
    ``noise_sigma``) as a float; KeyError naming it when the graph lacks it."""
    if not hasattr(data, name) or getattr(data, name) is None:
        raise KeyError(f"graph has no attribute {name!r} (built by fcn_gnn.dataset?)")
    v = as_numpy(getattr(data, name)).ravel()
    return float(v[0])


def _node_any(n_nodes, src, edge_pos):
    out = np.zeros(n_nodes, dtype=bool)
    out[src[edge_pos]] = True
    return out


class Baseline:
    name = "baseline"

    def fit(self, graphs) -> Baseline:
        return self

    def predict(self, data) -> np.ndarray:  # pragma: no cover - interface
        raise NotImplementedError


class GapExact(Baseline):
    """``F_N > F0`` per contact, using each graph's own ``kn``, contact law and ``F0``."""

    name = "gap_exact"

    def predict(self, data) -> np.ndarray:
        n = int(data.num_nodes)
        if not graph_scalar(data, "frictional"):
            return np.zeros(n, dtype=bool)
        kn, f0 = graph_scalar(data, "kn"), graph_scalar(data, "F0")
        ov = as_numpy(data.overlap).astype(np.float64)
        src, dst = as_numpy(data.edge_index)
        k = np.full(ov.shape, kn)
        if graph_scalar(data, "lfdem"):
            rad = as_numpy(data.radius).astype(np.float64)
            k *= 0.5 * (rad[src] + rad[dst])
        return _node_any(n, src, (ov > 0.0) & (k * ov > f0))


class Majority(Baseline):
    name = "majority"

    def __init__(self):
        self.label = None

    def fit(self, graphs) -> Majority:
        pos = tot = 0
        for g in graphs:
            y = as_numpy(g.y)
            pos += int(np.sum(y > 0.5))
            tot += y.size
        if tot == 0:
            raise ValueError("Majority.fit needs at least one labelled node")
        self.label = bool(pos * 2 > tot)
        return self

    def predict(self, data) -> np.ndarray:
        if self.label is None:
            raise RuntimeError("Majority.predict called before fit")
        return np.full(int(data.num_nodes), self.label, dtype=bool)


class GapFitted(Baseline):
    """Per size-pair-class overlap thresholds fitted by node-level MCC on training graphs.

    Args:
        n_candidates: quantiles of the per-class overlaps tried as thresholds.
        sweeps: coordinate-descent sweeps over the classes.
        max_radii: more distinct radii than this (polydisperse) -> a single class.
    """

    name = "gap_fitted"

    def __init__(self, n_candidates: int = 256, sweeps: int = 3, max_radii: int = 4):
        self.n_candidates = int(n_candidates)
        self.sweeps = int(sweeps)
        self.max_radii = int(max_radii)
        self.radii = None  # distinct training radii
        self.thresholds = {}  # noise level -> (n_classes,) thresholds

    # classes ------------------------------------------------------------------
    def _radius_index(self, r):
        if self.radii is None or len(self.radii) == 1:
            return np.zeros(len(r), dtype=np.int64)
        return np.abs(np.asarray(r)[:, None] - self.radii[None, :]).argmin(1)

    @property
    def n_classes(self):
        k = 1 if self.radii is None else len(self.radii)
        return k * (k + 1) // 2

    def edge_class(self, data) -> np.ndarray:
        """(2m,) size-pair class of every edge (index of the unordered pair of radius
        classes)."""
        ei = as_numpy(data.edge_index)
        ri = self._radius_index(as_numpy(data.radius))
        a, b = ri[ei[0]], ri[ei[1]]
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        k = 1 if self.radii is None else len(self.radii)
        # index of the unordered pair (lo <= hi) in row-major upper-triangle order
        return lo * k - lo * (lo - 1) // 2 + (hi - lo)

    def _node_class_max(self, data):
        """(N, n_classes) largest overlap over each node's edges of each class (-inf: none)."""
        n = int(data.num_nodes)
        m = np.full((n, self.n_classes), -np.inf)
        ov = as_numpy(data.overlap).astype(np.float64)
        if ov.size:
            src = as_numpy(data.edge_index)[0]
            np.maximum.at(m, (src, self.edge_class(data)), ov)
        return m

    # fit ----------------------------------------------------------------------
    def fit(self, graphs) -> GapFitted:
        graphs = list(graphs)
        if not graphs:
            raise ValueError("GapFitted.fit needs at least one training graph")
        radii = np.unique(np.round(np.concatenate([as_numpy(g.radius) for g in graphs]), 6))
        self.radii = radii if len(radii) <= self.max_radii else None
        levels = sorted({graph_scalar(g, "noise_sigma") for g in graphs})
        self.thresholds = {}
        for s in levels:
            sub = [g for g in graphs if graph_scalar(g, "noise_sigma") == s]
            m = np.concatenate([self._node_class_max(g) for g in sub])
            y = np.concatenate([as_numpy(g.y) > 0.5 for g in sub])
            self.thresholds[s] = self._fit_thresholds(m, y)
        return self

    def _fit_thresholds(self, m, y):
        k = m.shape[1]
        thr = np.full(k, np.inf)
        cands = []
        for c in range(k):
            v = m[:, c][np.isfinite(m[:, c])]
            if v.size == 0:
                cands.append(np.array([np.inf]))
                continue
            q = np.unique(np.quantile(v, np.linspace(0.0, 1.0, self.n_candidates)))
            mids = np.concatenate([[q[0] - 1e-12], 0.5 * (q[1:] + q[:-1]), [np.inf]])
            cands.append(mids)
        # initial guess: 0 overlap (any contact) for every class, then coordinate descent
        thr[:] = [0.0 if np.isfinite(c[0]) else np.inf for c in cands]
        for _ in range(self.sweeps):
            changed = False
            for c in range(k):
                others = np.zeros(len(y), dtype=bool)
                for d in range(k):
                    if d != c:
                        others |= m[:, d] > thr[d]
                best, best_t = -2.0, thr[c]
                for t in cands[c]:
                    p = others | (m[:, c] > t)
                    tp = int(np.sum(p & y))
                    fp = int(np.sum(p & ~y))
                    fn = int(np.sum(~p & y))
                    tn = len(y) - tp - fp - fn
                    s = mcc_from_counts(tp, fp, tn, fn)
                    if s > best + 1e-12:
                        best, best_t = s, t
                if best_t != thr[c]:
                    thr[c], changed = best_t, True
            if not changed:
                break
        return thr

    # predict ------------------------------------------------------------------
    def predict(self, data) -> np.ndarray:
        if not self.thresholds:
            raise RuntimeError("GapFitted.predict called before fit")
        s = graph_scalar(data, "noise_sigma")
        level = min(self.thresholds, key=lambda x: abs(x - s))
        thr = self.thresholds[level]
        return (self._node_class_max(data) > thr[None, :]).any(1)

    def describe(self) -> dict:
        return {"radii": None if self.radii is None else self.radii.tolist(),
                "thresholds": {str(k): v.tolist() for k, v in self.thresholds.items()}}


class Persistence(Baseline):
    """The labels of the graph's own strain (``y_now``, set by the future-strain study on a
    graph whose ``y`` are the labels a strain later) as the prediction: knowing the FCN now."""

    name = "persistence"

    def predict(self, data) -> np.ndarray:
        return as_numpy(data.y_now) > 0.5


BASELINES = {"gap_exact": GapExact, "gap_fitted": GapFitted, "majority": Majority}


def make_baselines(names, train_graphs) -> dict:
    """Instantiate and fit the named baselines on the training graphs."""
    out = {}
    for n in names:
        if n not in BASELINES:
            raise ValueError(f"unknown baseline {n!r}; allowed: {sorted(BASELINES)}")
        out[n] = BASELINES[n]().fit(train_graphs)
    return out
