"""The one graph builder: particles -> nodes, lubrication-range pairs -> directed edges.

Used by the Gymnasium env (observations), the sampler's readers and the trainer, so every
consumer sees the same graph for the same configuration.

Layout of a :class:`GraphObs` with ``m`` undirected pairs
---------------------------------------------------------
* ``edge_links`` (2m, 2) int64: rows ``0..m-1`` are the pairs ``(i, j)`` with ``i < j`` sorted
  lexicographically; rows ``m..2m-1`` are the same pairs reversed, ``(j, i)``, in the same
  order (so link ``k`` and link ``k + m`` are each other's reverse).  Column 0 is the
  *source*, column 1 the *target*; ``to_pyg`` uses ``edge_index = edge_links.T`` (PyG's
  source-to-target convention).
* ``edges`` (2m, E) float32, features of link ``(src, dst)``:

  ``"paper"`` -> ``[r, dx, dy, sin(theta), cos(theta)]`` with ``(dx, dy) = r_dst - r_src``
  (Lees-Edwards minimum image), ``r = |(dx, dy)|`` and ``theta = atan2(dy, dx)`` the angle of
  the separation to the flow (x) direction, so ``sin = dy/r``, ``cos = dx/r``.  The reverse
  link carries ``(-dx, -dy)``.
  ``"paper+gap"`` appends the surface gap ``h = r - a_src - a_dst`` (negative = overlap).
  ``"paper+xi"`` appends the reduced gap ``xi = 2h/(a_src + a_dst)``.
  Gaps are computed in float64 before the cast, so an overlap of 1e-3 a keeps its digits.
* ``nodes`` (N, F) float32: ``"radius"`` -> ``[a]``; ``"radius+coordination"`` ->
  ``[a, z]`` with ``z`` the number of geometric contacts (pairs with ``h < 0``) of the
  particle.

Edges: every pair with reduced gap ``xi = 2h/(a_i + a_j) < max_gap`` (``h = r - a_i - a_j``),
found with :func:`fcn_env.neighbors.pairs_within`.

Lees-Edwards convention: box ``(Lx, Ly)``; the image above the box (``y + Ly``) is displaced by
``+shift`` in x.  Minimum image of ``d = r_i - r_j`` as :func:`fcn_env.geometry.min_image`
(``k = floor(dy/Ly + 1/2)``; ``dy -= k Ly``; ``dx -= k shift``; then x likewise).  The box
must be at least twice the cut-off ``2 a_max (1 + max_gap/2)`` in x and y (checked:
:func:`fcn_env.neighbors.check_cutoff`).  Positions may lie in any periodic image (box-centred
coordinates, unwrapped trajectories): every public builder here wraps them into
``[0, Lx) x [0, Ly)`` under Lees-Edwards first (:func:`fcn_env.geometry.wrapped_positions`), so
a graph is that of the wrapped configuration; NaN/inf positions or shift raise ValueError.

Learning inputs (the trainer's dataset and the predictor build their graphs here too)
------------------------------------------------------------------------------------
* :func:`noisy_positions`: microscopy-like Gaussian noise on the positions (std ``sigma`` in
  units of the small radius a, per coordinate), wrapped back into the box; the graph is then
  built from the noisy positions while labels stay those of the clean simulation.
* :func:`edge_overlap`: ``a_src + a_dst - r`` of every link in float64 (positive = overlap).
* :data:`EXTRA_EDGE_FEATURES`: columns appended after a feature set's own,
  ``"overlap"`` = ``max(a_src + a_dst - r, 0) / overlap_scale`` (overlap in units of
  ``overlap_scale``, 0 for a gap).
* :func:`build_features`: :func:`build_graph` plus those extra columns, and the overlap.
* :func:`to_pyg`: a :class:`GraphObs` as a ``torch_geometric.data.Data``.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from fcn_env.geometry import check_box_shift, check_disks, min_image_array, wrapped_positions

__all__ = [
    "EDGE_FEATURES",
    "EXTRA_EDGE_FEATURES",
    "NODE_FEATURES",
    "GraphObs",
    "build_features",
    "build_graph",
    "edge_contact_states",
    "edge_labels",
    "edge_overlap",
    "feature_names",
    "noisy_positions",
    "pairs_reference",
    "to_pyg",
]

#: edge feature sets and the names of their columns
EDGE_FEATURES: dict[str, tuple[str, ...]] = {
    "paper": ("r", "dx", "dy", "sin_theta", "cos_theta"),
    "paper+gap": ("r", "dx", "dy", "sin_theta", "cos_theta", "gap"),
    "paper+xi": ("r", "dx", "dy", "sin_theta", "cos_theta", "xi"),
}
#: node feature sets and the names of their columns
NODE_FEATURES: dict[str, tuple[str, ...]] = {
    "radius": ("radius",),
    "radius+coordination": ("radius", "coordination"),
}
#: edge columns :func:`build_features` can append (computed from float64 positions):
#: ``"overlap"`` = max(a_i + a_j - r_ij, 0) / overlap_scale (DESIGN §5: "the overlap scaled")
EXTRA_EDGE_FEATURES: tuple[str, ...] = ("overlap",)


class GraphObs(NamedTuple):
    """A graph observation; field order matches :class:`gymnasium.spaces.GraphInstance`."""

    nodes: np.ndarray  #: (N, F) float32
    edges: np.ndarray  #: (2m, E) float32
    edge_links: np.ndarray  #: (2m, 2) int64, (source, target)


def _check_option(name: str, value: str, table: dict) -> None:
    if value not in table:
        raise ValueError(f"{name}={value!r} is not supported; allowed: {sorted(table)}")


def feature_names(node_features: str = "radius", edge_features: str = "paper"):
    """``(node column names, edge column names)`` of a feature choice."""
    _check_option("node_features", node_features, NODE_FEATURES)
    _check_option("edge_features", edge_features, EDGE_FEATURES)
    return NODE_FEATURES[node_features], EDGE_FEATURES[edge_features]


def _check_inputs(positions, radii, box, shift, max_gap):
    """Validated ``(positions, radii, box, shift)``: finite (N, 2) positions (not wrapped),
    radii > 0, a finite box and shift, ``max_gap`` > 0 and a box at least twice the cut-off
    (:func:`fcn_env.neighbors.check_cutoff`); ValueError naming the value otherwise."""
    from fcn_env.neighbors import check_cutoff

    positions, radii, box = check_disks(positions, radii, box)
    lx, ly, shift = check_box_shift(box, shift)
    check_cutoff(radii, box, max_gap)
    return positions, radii, (lx, ly), shift


def build_graph(positions, radii, box, shift, max_gap: float = 0.5,
                node_features: str = "radius", edge_features: str = "paper") -> GraphObs:
    """Build the graph of one configuration (layout in the module docstring).

    Args:
        positions: (N, 2) particle centres in any periodic image (box-centred coordinates
            included): they are wrapped into the box under Lees-Edwards first, so the graph
            is that of the wrapped configuration.  NaN/inf raise ValueError.
        radii: (N,) radii.
        box: (Lx, Ly).
        shift: Lees-Edwards offset of the image above the box.
        max_gap: edges join pairs with reduced gap ``xi < max_gap`` (the lubrication range).
        node_features: a key of :data:`NODE_FEATURES`.
        edge_features: a key of :data:`EDGE_FEATURES`.
    """
    _check_option("node_features", node_features, NODE_FEATURES)
    _check_option("edge_features", edge_features, EDGE_FEATURES)
    positions, radii, box, shift = _check_inputs(positions, radii, box, shift, max_gap)
    from fcn_env.neighbors import pairs_within

    pairs, dx, dy, r = pairs_within(positions, radii, box, shift, float(max_gap))
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    dx = np.asarray(dx, dtype=np.float64)
    dy = np.asarray(dy, dtype=np.float64)
    r = np.asarray(r, dtype=np.float64)
    return _assemble(pairs, dx, dy, r, radii, node_features, edge_features)


def _assemble(pairs, dx, dy, r, radii, node_features, edge_features) -> GraphObs:
    n = radii.shape[0]
    if len(pairs) and np.any(pairs[:, 0] >= pairs[:, 1]):
        raise ValueError("pairs_within must return pairs with i < j")
    order = np.lexsort((pairs[:, 1], pairs[:, 0]))  # canonical order, sorted by (i, j)
    pairs, dx, dy, r = pairs[order], dx[order], dy[order], r[order]
    i, j = pairs[:, 0], pairs[:, 1]
    # pairs_within gives d = r_i - r_j; the link (i -> j) carries r_j - r_i = -d
    ex = np.concatenate([-dx, dx])
    ey = np.concatenate([-dy, dy])
    rr = np.concatenate([r, r])
    with np.errstate(invalid="ignore", divide="ignore"):
        sin_t = np.where(rr > 0, ey / rr, 0.0)
        cos_t = np.where(rr > 0, ex / rr, 1.0)
    cols = [rr, ex, ey, sin_t, cos_t]
    gap = r - radii[i] - radii[j]
    if edge_features == "paper+gap":
        cols.append(np.concatenate([gap, gap]))
    elif edge_features == "paper+xi":
        xi = 2.0 * gap / (radii[i] + radii[j])
        cols.append(np.concatenate([xi, xi]))
    edges = np.stack(cols, axis=1).astype(np.float32) if len(rr) else np.zeros(
        (0, len(cols)), dtype=np.float32)
    links = np.concatenate([pairs, pairs[:, ::-1]], axis=0).astype(np.int64)
    if node_features == "radius":
        nodes = radii[:, None].astype(np.float32)
    else:  # radius+coordination
        touching = gap < 0
        z = np.bincount(i[touching], minlength=n) + np.bincount(j[touching], minlength=n)
        nodes = np.stack([radii, z.astype(np.float64)], axis=1).astype(np.float32)
    return GraphObs(nodes=nodes, edges=edges, edge_links=np.ascontiguousarray(links))


def noisy_positions(positions, box, shift, sigma: float, rng) -> np.ndarray:
    """``positions`` plus Gaussian noise of standard deviation ``sigma`` (units of the small
    radius a, each coordinate independently), drawn from ``rng`` (a
    :class:`numpy.random.Generator`), wrapped into ``[0, Lx) x [0, Ly)`` under Lees-Edwards (a
    point pushed above the box re-enters at ``y - Ly`` with ``x - shift``).  A new float64
    array; ``sigma = 0`` returns a copy without drawing."""
    sigma = float(sigma)
    if not (np.isfinite(sigma) and sigma >= 0):
        raise ValueError(f"noise sigma={sigma!r} is invalid: must be a finite number >= 0")
    pos = np.array(positions, dtype=np.float64, copy=True)
    if sigma == 0:
        return pos
    if rng is None:
        raise ValueError("noisy_positions: sigma > 0 needs an rng (numpy.random.Generator)")
    lx, ly = float(box[0]), float(box[1])
    shift = float(shift)
    pos = pos + rng.normal(0.0, sigma, size=pos.shape)
    return wrapped_positions(pos, (lx, ly), shift)


def edge_overlap(positions, radii, edge_links, box, shift) -> np.ndarray:
    """(2m,) float64 ``a_src + a_dst - r`` of every link (positive = overlap, negative = the
    surface gap), with the Lees-Edwards minimum image of
    :func:`fcn_env.geometry.min_image_array`; float64 throughout, so an overlap of 1e-4 a keeps
    its digits.  Positions in any periodic image are wrapped into the box first."""
    pos = wrapped_positions(positions, box, shift)
    rad = np.asarray(radii, dtype=np.float64)
    links = np.asarray(edge_links, dtype=np.int64).reshape(-1, 2)
    d = min_image_array(pos[links[:, 0]] - pos[links[:, 1]], box, float(shift))
    return rad[links[:, 0]] + rad[links[:, 1]] - np.hypot(d[:, 0], d[:, 1])


def build_features(positions, radii, box, shift, max_gap: float = 0.5,
                   node_features: str = "radius", edge_features: str = "paper",
                   extra_edge_features=(), overlap_scale: float = 1e-3):
    """The learning input of one configuration: ``(graph, overlap)``.

    ``graph`` is :func:`build_graph`'s :class:`GraphObs` with the columns of
    ``extra_edge_features`` (names from :data:`EXTRA_EDGE_FEATURES`, in the order given)
    appended to ``edges`` (float32); ``overlap`` is :func:`edge_overlap` of its links (float64).
    ``overlap_scale`` (units of a, > 0) is the unit of the ``"overlap"`` column.
    """
    extra_edge_features = tuple(extra_edge_features)
    for name in extra_edge_features:
        if name not in EXTRA_EDGE_FEATURES:
            raise ValueError(f"extra_edge_features entry {name!r} is not supported; allowed: "
                             f"{list(EXTRA_EDGE_FEATURES)}")
    scale = float(overlap_scale)
    if "overlap" in extra_edge_features and not (np.isfinite(scale) and scale > 0):
        raise ValueError(f"overlap_scale={overlap_scale!r} is invalid: must be a finite "
                         "number > 0 (units of a)")
    positions = wrapped_positions(positions, box, shift)  # once, for the graph and overlaps
    g = build_graph(positions, radii, box, shift, max_gap=max_gap, node_features=node_features,
                    edge_features=edge_features)
    overlap = edge_overlap(positions, radii, g.edge_links, box, shift)
    extra = [np.maximum(overlap, 0.0) / scale for name in extra_edge_features
             if name == "overlap"]
    if extra:
        edges = np.concatenate([g.edges, np.stack(extra, 1).astype(np.float32)], 1)
        g = g._replace(edges=edges)
    return g, overlap


def pairs_reference(positions, radii, box, shift, max_gap):
    """Brute-force O(N^2 * images) reference for ``pairs_within`` (tests, small N).

    Tries, for every pair, every periodic image (kx, ky) of j under Lees-Edwards that can be
    the nearest (a range wide enough for the raw separations, so positions may lie in any
    periodic image, not only in the box) and keeps the nearest, independently of the
    minimum-image formula and of wrapping.  Returns ``(pairs (m,2) i<j, dx, dy, r)`` with
    ``(dx, dy) = r_i - r_j``, sorted by (i, j).
    """
    positions, radii, (lx, ly), shift = _check_inputs(positions, radii, box, shift, max_gap)
    n = len(radii)
    i, j = np.triu_indices(n, 1)
    d0 = positions[i] - positions[j]
    best, bd = np.full(len(i), np.inf), np.zeros((len(i), 2))
    ky_max = int(np.ceil(np.abs(d0[:, 1]).max(initial=0.0) / ly)) + 1
    for ky in range(-ky_max, ky_max + 1):
        dxk = d0[:, 0] - ky * shift
        kx_max = int(np.ceil(np.abs(dxk).max(initial=0.0) / lx)) + 1
        for kx in range(-kx_max, kx_max + 1):
            # image of j at r_j + (kx Lx + ky shift, ky Ly): d = r_i - that image
            d = np.stack([dxk - kx * lx, d0[:, 1] - ky * ly], axis=1)
            rr = np.hypot(d[:, 0], d[:, 1])
            better = rr < best
            best = np.where(better, rr, best)
            bd = np.where(better[:, None], d, bd)
    s = radii[i] + radii[j]
    keep = 2.0 * (best - s) / s < max_gap
    pairs = np.stack([i[keep], j[keep]], axis=1).astype(np.int64)
    return pairs, bd[keep, 0], bd[keep, 1], best[keep]


def _pair_keys(a, b, n):
    lo = np.minimum(a, b).astype(np.int64)
    hi = np.maximum(a, b).astype(np.int64)
    return lo * n + hi


def edge_contact_states(edge_links, contact_pairs, contact_states, missing: str = "raise"):
    """Contact state of every link (0 = no contact), aligned with ``edge_links``: (2m,) int8.

    ``missing="raise"`` (default) raises if a contact pair has no link in the graph (its
    label would be lost); ``"ignore"`` drops such contacts (e.g. graphs built from noisy
    positions).
    """
    if missing not in ("raise", "ignore"):
        raise ValueError(f"missing={missing!r} is not supported; allowed: ['ignore', 'raise']")
    links = np.asarray(edge_links, dtype=np.int64).reshape(-1, 2)
    cp = np.asarray(contact_pairs, dtype=np.int64).reshape(-1, 2)
    cs = np.asarray(contact_states).reshape(-1).astype(np.int8)
    if len(cs) != len(cp):
        raise ValueError(f"contact_states has {len(cs)} entries for {len(cp)} contact pairs")
    out = np.zeros(len(links), dtype=np.int8)
    if len(cp) == 0:
        return out
    n = int(max(links.max(initial=-1), cp.max(initial=-1))) + 1
    ckeys = _pair_keys(cp[:, 0], cp[:, 1], n)
    order = np.argsort(ckeys, kind="stable")
    ckeys, cs = ckeys[order], cs[order]
    if len(links):
        lkeys = _pair_keys(links[:, 0], links[:, 1], n)
        pos = np.searchsorted(ckeys, lkeys)
        pos_c = np.minimum(pos, len(ckeys) - 1)
        hit = ckeys[pos_c] == lkeys
        out[hit] = cs[pos_c[hit]]
        found = np.isin(ckeys, lkeys)
    else:
        found = np.zeros(len(ckeys), dtype=bool)
    if missing == "raise" and not np.all(found[cs > 0]):
        lost = (ckeys[~found & (cs > 0)][:5])
        raise ValueError(
            f"{int(np.sum(~found & (cs > 0)))} contact pair(s) are not edges of the graph "
            f"(first: {[(int(k // n), int(k % n)) for k in lost]}); was the graph built with "
            "a cutoff max_gap <= 0 or from other positions? pass missing='ignore' to drop them")
    return out


def edge_labels(edge_links, contact_pairs, contact_states, missing: str = "raise"):
    """(2m,) int8: 1 where the undirected pair of the link is in frictional contact (state >= 2)."""
    states = edge_contact_states(edge_links, contact_pairs, contact_states, missing=missing)
    return (states >= 2).astype(np.int8)


def to_pyg(graph_obs: GraphObs, **extra):
    """A ``torch_geometric.data.Data`` with ``x``, ``edge_index = edge_links.T``, ``edge_attr``.

    Extra keyword arguments become attributes; numpy arrays are converted to tensors
    (e.g. ``y=node_labels``, ``edge_y=edge_labels``).
    """
    import torch
    from torch_geometric.data import Data

    def tensor(v):
        if isinstance(v, np.ndarray):
            return torch.from_numpy(np.ascontiguousarray(v))
        return v

    nodes, edges, links = graph_obs
    data = Data(
        x=torch.from_numpy(np.ascontiguousarray(nodes, dtype=np.float32)),
        edge_index=torch.from_numpy(np.ascontiguousarray(np.asarray(links, dtype=np.int64).T)),
        edge_attr=torch.from_numpy(np.ascontiguousarray(edges, dtype=np.float32)),
        **{k: tensor(v) for k, v in extra.items()},
    )
    return data  # num_nodes is x's row count
