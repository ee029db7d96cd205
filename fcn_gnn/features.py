"""Hand-made neighbourhood features and a non-graph learner on them (the noise, edge and
future studies of :mod:`fcn_gnn.beyond`).

The learner sees, per particle, what a careful person would compute from the positions of its
neighbourhood, but no message passing: whatever it gets right, "uses the neighbourhood" gets
right, so the DeepGCN has to beat it to show what message passing adds.

Per particle (:func:`node_features`, :data:`N_NODE_FEATURES` columns): its radius; for each of
its :data:`K` nearest neighbours by surface gap ``h = r_ij - a_i - a_j`` (ascending; missing
ones padded with ``h = max_gap``): ``asinh(h / 1e-4) / 5``, ``h / 0.05``, the neighbour's
radius, ``sin 2θ`` and ``cos 2θ`` of the pair's direction (the shear's compressive axis is
at θ = 135°, so ``sin 2θ < 0`` marks a pair along it); the number of neighbours with ``h``
below each of :data:`COUNT_THRESHOLDS`; the summed overlap ``Σ max(-h, 0)`` (in 1e-3 a).

Per undirected pair ``i < j`` (:func:`edge_features`): ``asinh(h / 1e-4) / 5``, ``h / 0.05``,
``a_i + a_j``, ``|a_i - a_j|``, ``sin 2θ``, ``cos 2θ``, then the sum and the absolute difference
of the two endpoints' node features (symmetric in ``i, j``), then optional per-node extras of
the two endpoints (sum, absolute difference, min, max; the edge study passes the node logits
of a DeepGCN there).

Pair targets (:data:`EDGE_TARGETS`, :func:`pair_target`): ``"frictional"`` labels every pair
(in frictional contact, sticking or sliding, or not); ``"sliding"`` labels only the pairs in
frictional contact in the clean simulation (sliding = 1, sticking = 0): given the FCN, which of
its contacts slide.

:class:`FeatureMLP` is a multilayer perceptron on either set (``level="node"`` or ``"edge"``),
inputs standardised with the training set's statistics, BCE loss, Adam, early stopping on a
validation split by independent start (like the DeepGCN's), seeded.
"""

from __future__ import annotations

import time

import numpy as np
import torch

from fcn_common.values import as_int
from fcn_env.graph import edge_contact_states
from fcn_gnn.dataset import split_train_val

__all__ = ["K", "COUNT_THRESHOLDS", "EDGE_TARGETS", "N_NODE_FEATURES", "FeatureMLP",
           "edge_features", "node_features", "pair_index", "pair_states_of", "pair_target"]

#: nearest neighbours per particle in the node features
K = 8
#: gap thresholds (units of a) of the neighbour counts
COUNT_THRESHOLDS = (-1e-2, -3e-3, -1e-3, -3e-4, -1e-4, 0.0, 1e-3, 1e-2)
_PER_NEIGHBOUR = 5
N_NODE_FEATURES = 1 + K * _PER_NEIGHBOUR + len(COUNT_THRESHOLDS) + 1
_PAD_GAP = 0.5
#: what a pair-level learner predicts (module docstring)
EDGE_TARGETS = ("frictional", "sliding")


def _np(t):
    return t.detach().cpu().numpy() if hasattr(t, "detach") else np.asarray(t)


def _geometry(g):
    """(src, dst, h, sin 2θ, cos 2θ, radii) of every directed edge of a graph built with the
    ``paper`` edge features ``[r, dx, dy, sin θ, cos θ]``."""
    ei = _np(g.edge_index)
    ea = _np(g.edge_attr)
    if ea.shape[1] < 5:
        raise ValueError(f"fcn_gnn.features: edge_attr has {ea.shape[1]} columns; the features "
                         "need the 'paper' edge features [r, dx, dy, sin, cos] first")
    h = -_np(g.overlap).astype(np.float64)
    s, c = ea[:, 3].astype(np.float64), ea[:, 4].astype(np.float64)
    return ei[0], ei[1], h, 2.0 * s * c, c * c - s * s, _np(g.radius).astype(np.float64)


def node_features(g) -> np.ndarray:
    """(N, :data:`N_NODE_FEATURES`) float32 per-particle features (module docstring)."""
    src, dst, h, s2, c2, rad = _geometry(g)
    n = int(g.num_nodes)
    order = np.lexsort((h, src))  # by particle, then by gap
    src_o = src[order]
    start = np.searchsorted(src_o, np.arange(n))
    rank = np.arange(len(order)) - start[src_o]
    keep = rank < K
    nb = np.zeros((n, K, _PER_NEIGHBOUR))
    nb[:, :, 0] = np.arcsinh(_PAD_GAP / 1e-4) / 5.0
    nb[:, :, 1] = _PAD_GAP / 0.05
    sel = order[keep]
    i, k = src_o[keep], rank[keep]
    hk = h[sel]
    nb[i, k, 0] = np.arcsinh(hk / 1e-4) / 5.0
    nb[i, k, 1] = hk / 0.05
    nb[i, k, 2] = rad[dst[sel]]
    nb[i, k, 3] = s2[sel]
    nb[i, k, 4] = c2[sel]
    counts = np.stack([np.bincount(src, weights=(h < t).astype(np.float64), minlength=n)
                       for t in COUNT_THRESHOLDS], 1)
    ov = np.bincount(src, weights=np.maximum(-h, 0.0), minlength=n)[:, None] / 1e-3
    return np.concatenate([rad[:, None], nb.reshape(n, -1), counts, ov], 1).astype(np.float32)


def pair_index(g) -> np.ndarray:
    """Positions in ``edge_index`` of the undirected pairs (the edges with src < dst)."""
    ei = _np(g.edge_index)
    return np.flatnonzero(ei[0] < ei[1])


def edge_features(g, node_extra=None) -> np.ndarray:
    """(pairs, F) float32 features of the undirected pairs ``i < j`` in :func:`pair_index`
    order (module docstring); ``node_extra`` (N,) or (N, E) per-node extras or None."""
    src, dst, h, s2, c2, rad = _geometry(g)
    p = pair_index(g)
    i, j = src[p], dst[p]
    nf = node_features(g).astype(np.float64)
    cols = [np.stack([np.arcsinh(h[p] / 1e-4) / 5.0, h[p] / 0.05, rad[i] + rad[j],
                      np.abs(rad[i] - rad[j]), s2[p], c2[p]], 1),
            nf[i] + nf[j], np.abs(nf[i] - nf[j])]
    if node_extra is not None:
        e = np.asarray(node_extra, dtype=np.float64)
        e = e[:, None] if e.ndim == 1 else e
        cols += [e[i] + e[j], np.abs(e[i] - e[j]), np.minimum(e[i], e[j]),
                 np.maximum(e[i], e[j])]
    return np.concatenate(cols, 1).astype(np.float32)


def edge_labels_of(g) -> np.ndarray:
    """(pairs,) bool: the pair is in frictional contact (``edge_y`` of the pairs i < j)."""
    return _np(g.edge_y)[pair_index(g)] > 0.5


def pair_states_of(g) -> np.ndarray:
    """(pairs,) int8 contact state of the undirected pairs in :func:`pair_index` order, from the
    clean simulation's ``fcn_pairs`` / ``fcn_states`` (0 none, 1 frictionless, 2 sticking,
    3 sliding; a contact whose pair is not an edge of a noisy graph is dropped)."""
    links = _np(g.edge_index).T
    st = edge_contact_states(links, _np(g.fcn_pairs).reshape(-1, 2),
                             _np(g.fcn_states).reshape(-1), missing="ignore")
    return np.asarray(st)[pair_index(g)]


def pair_target(g, target: str = "frictional"):
    """``(rows, labels)`` of a pair target: ``rows`` = positions in :func:`pair_index` order of
    the pairs the target is defined on (all of them, or the frictional contacts for
    ``"sliding"``), ``labels`` bool of those rows."""
    if target == "frictional":
        y = edge_labels_of(g)
        return np.arange(len(y)), y
    if target == "sliding":
        st = pair_states_of(g)
        rows = np.flatnonzero(st >= 2)
        return rows, st[rows] == 3
    raise ValueError(f"pair target={target!r} is invalid: allowed {list(EDGE_TARGETS)}")


class FeatureMLP:
    """MLP on hand-made per-particle (``level="node"``) or per-pair (``"edge"``) features.

    Args:
        level: ``"node"`` (labels ``y``) or ``"edge"`` (labels of the pairs, ``edge_y``).
        node_extra: for ``level="edge"``, a callable graph -> (N,) per-node extras appended
            to the pair features (None: none).
        target: for ``level="edge"``, the pair target (:data:`EDGE_TARGETS`); with
            ``"sliding"`` rows and predictions cover only the pairs :func:`pair_target` keeps.
        hidden, layers: width and hidden layers of the MLP.
        max_epochs, patience, lr, batch_size: Adam with early stopping on validation loss.
        max_rows: training rows kept (a seeded random subset beyond it).
        val_fraction, seed: validation split by independent start, and the seed of
            everything random.
    """

    name = "features_mlp"

    def __init__(self, level: str = "node", node_extra=None, hidden: int = 64, layers: int = 2,
                 max_epochs: int = 60, patience: int = 6, lr: float = 3e-3,
                 batch_size: int = 2048, max_rows: int = 600_000, val_fraction: float = 0.2,
                 seed: int = 0, target: str = "frictional"):
        if level not in ("node", "edge"):
            raise ValueError(f"FeatureMLP level={level!r} is invalid: allowed ['node', 'edge']")
        if target not in EDGE_TARGETS or (level == "node" and target != "frictional"):
            raise ValueError(f"FeatureMLP target={target!r} is invalid: allowed "
                             f"{list(EDGE_TARGETS) if level == 'edge' else ['frictional']} "
                             f"at level={level!r}")
        for nm, v in (("hidden", hidden), ("layers", layers), ("max_epochs", max_epochs),
                      ("patience", patience), ("batch_size", batch_size),
                      ("max_rows", max_rows)):
            if as_int(v) is None or v < 1:
                raise ValueError(f"FeatureMLP {nm}={v!r} is invalid: must be an integer >= 1")
        if not 0.0 < float(val_fraction) < 1.0:
            raise ValueError(f"FeatureMLP val_fraction={val_fraction!r} is invalid: must lie "
                             "in (0, 1)")
        self.level, self.node_extra, self.target = level, node_extra, target
        self.hidden, self.layers = int(hidden), int(layers)
        self.max_epochs, self.patience, self.lr = int(max_epochs), int(patience), float(lr)
        self.batch_size, self.max_rows = int(batch_size), int(max_rows)
        self.val_fraction, self.seed = float(val_fraction), int(seed)
        self.net = None
        self.info = {}

    # ------------------------------------------------------------------ data
    def features(self, g) -> np.ndarray:
        if self.level == "node":
            return node_features(g)
        extra = None if self.node_extra is None else self.node_extra(g)
        f = edge_features(g, extra)
        return f if self.target == "frictional" else f[pair_target(g, self.target)[0]]

    def labels(self, g) -> np.ndarray:
        return (_np(g.y) > 0.5) if self.level == "node" else pair_target(g, self.target)[1]

    def _stack(self, graphs):
        xs = [self.features(g) for g in graphs]
        ys = [self.labels(g) for g in graphs]
        return np.concatenate(xs), np.concatenate(ys).astype(np.float32)

    # ------------------------------------------------------------------ fit
    def fit(self, graphs) -> FeatureMLP:
        graphs = list(graphs)
        if len(graphs) < 2:
            raise ValueError(f"FeatureMLP.fit needs at least 2 training graphs, got "
                             f"{len(graphs)}")
        c0 = time.process_time()
        try:
            tr, va = split_train_val(graphs, self.val_fraction, self.seed, "run")
        except ValueError:  # a single start: split frames
            tr, va = split_train_val(graphs, self.val_fraction, self.seed, "frame")
        x, y = self._stack(tr)
        xv, yv = self._stack(va)
        rng = np.random.default_rng(self.seed)
        if len(y) > self.max_rows:
            keep = rng.choice(len(y), self.max_rows, replace=False)
            x, y = x[keep], y[keep]
        mean, std = x.mean(0), x.std(0)
        std[std < 1e-9] = 1.0
        torch.manual_seed(self.seed)
        dims = [x.shape[1]] + [self.hidden] * self.layers
        mods = []
        for a, b in zip(dims[:-1], dims[1:], strict=True):
            mods += [torch.nn.Linear(a, b), torch.nn.ReLU()]
        net = torch.nn.Sequential(*mods, torch.nn.Linear(dims[-1], 1))
        self.mean, self.std = mean.astype(np.float32), std.astype(np.float32)
        xt = torch.as_tensor((x - self.mean) / self.std)
        yt = torch.as_tensor(y)
        xvt = torch.as_tensor((xv - self.mean) / self.std)
        yvt = torch.as_tensor(yv)
        opt = torch.optim.Adam(net.parameters(), lr=self.lr)
        loss_fn = torch.nn.BCEWithLogitsLoss()
        gen = torch.Generator().manual_seed(self.seed)
        best, best_state, bad, epochs = np.inf, None, 0, 0
        for epoch in range(self.max_epochs):
            net.train()
            perm = torch.randperm(len(yt), generator=gen)
            for s in range(0, len(perm), self.batch_size):
                idx = perm[s:s + self.batch_size]
                opt.zero_grad(set_to_none=True)
                loss = loss_fn(net(xt[idx]).squeeze(-1), yt[idx])
                loss.backward()
                opt.step()
            net.eval()
            with torch.no_grad():
                vl = float(loss_fn(net(xvt).squeeze(-1), yvt))
            epochs = epoch + 1
            if vl < best - 1e-6:
                best, bad = vl, 0
                best_state = {k: v.clone() for k, v in net.state_dict().items()}
            else:
                bad += 1
                if bad >= self.patience:
                    break
        net.load_state_dict(best_state)
        net.eval()
        self.net = net
        self.info = {"epochs": epochs, "best_val_loss": best, "train_rows": int(len(y)),
                     "n_features": int(x.shape[1]), "fit_cpu_s": time.process_time() - c0}
        return self

    # ------------------------------------------------------------------ predict
    def logits(self, g) -> np.ndarray:
        if self.net is None:
            raise RuntimeError("FeatureMLP.predict called before fit")
        x = (self.features(g) - self.mean) / self.std
        with torch.no_grad():
            return self.net(torch.as_tensor(x)).squeeze(-1).double().numpy()

    def predict(self, g) -> np.ndarray:
        """(N,) bool node labels, or bool pair labels in :func:`pair_index` order (of the
        pairs :func:`pair_target` keeps)."""
        return self.logits(g) > 0.0
