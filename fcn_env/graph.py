"""The one graph builder: particles -> nodes, lubrication-range pairs -> directed edges.

Used by the Gymnasium env (observations), the sampler's readers and the trainer, so every
consumer sees the same graph for the same configuration.

Layout of a :class:`GraphObs` with ``m`` undirected pairs
---------------------------------------------------------
* ``edge_links`` (2m, 2) int64: rows ``0..m-1`` are the pairs ``(i, j)`` with ``i < j`` sorted
  lexicographically; rows ``m..2m-1`` are the same pairs reversed, ``(j, i)``, in the same
  order (so link ``k`` and link ``k + m`` are each other's reverse).  Column 0 is the
  *source*, column 1 the *target*; ``fcn_gnn.graphs.to_pyg`` uses ``edge_index = edge_links.T`` (PyG's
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

Graph settings and observation noise
------------------------------------
* :class:`GraphSpec`: the one value of graph settings (node and edge feature sets, the cut-off
  ``max_gap``, the positional noise ``noise``), checked once when it is made; the env builds
  its observations with one, and :class:`fcn_gnn.graphs.InputSpec` (the learning inputs: the
  extra edge columns, stored in model folders) holds one.
* :func:`noisy_positions`: microscopy-like Gaussian noise on the positions (std ``sigma`` in
  units of the small radius a, per coordinate), wrapped back into the box; the graph is then
  built from the noisy positions while labels stay those of the clean simulation.  It stays
  here because the env's ``obs_noise`` observation applies it; the trainer's dataset draws
  its input noise with the same function.

The learning inputs built on these graphs (the ``"overlap"`` edge column, ``to_pyg``) live in
:mod:`fcn_gnn.graphs`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from fcn_env.geometry import check_box_shift, check_disks, wrapped_positions
from fcn_env.neighbors import check_cutoff, pairs_within

__all__ = [
    "EDGE_FEATURES",
    "NODE_FEATURES",
    "GraphObs",
    "GraphSpec",
    "build_graph",
    "check_noise",
    "edge_contact_states",
    "edge_labels",
    "feature_names",
    "noisy_positions",
    "pairs_reference",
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


class GraphObs(NamedTuple):
    """A graph observation; field order matches :class:`gymnasium.spaces.GraphInstance`."""

    nodes: np.ndarray  #: (N, F) float32
    edges: np.ndarray  #: (2m, E) float32
    edge_links: np.ndarray  #: (2m, 2) int64, (source, target)


def check_noise(sigma, label: str = "noise") -> float:
    """``sigma`` (positional noise, units of a) as a float if it is a finite number >= 0, else
    ValueError naming ``label`` and the value."""
    try:
        value = float(sigma)
    except (TypeError, ValueError):
        value = float("nan")
    if not (np.isfinite(value) and value >= 0):
        raise ValueError(f"{label}={sigma!r} is invalid: must be a finite number >= 0")
    return value


@dataclass(frozen=True)
class GraphSpec:
    """How a configuration becomes a graph: the one value of graph settings, checked once here.

    Attributes:
        node_features: a key of :data:`NODE_FEATURES`.
        edge_features: a key of :data:`EDGE_FEATURES`.
        max_gap: edges join pairs with reduced gap ``xi = 2h/(a_i + a_j) < max_gap`` (the
            lubrication range; a finite number > 0, stored as a float).
        noise: standard deviation of the Gaussian noise on the positions (units of a,
            :func:`noisy_positions`) before the graph is built; 0 = clean positions.

    ValueError names the setting, its value and what is allowed (``key=value is invalid:
    ...``, so a caller may prefix where the value came from).
    """

    node_features: str = "radius"
    edge_features: str = "paper"
    max_gap: float = 0.5
    noise: float = 0.0

    def __post_init__(self):
        for name, table in (("node_features", NODE_FEATURES), ("edge_features", EDGE_FEATURES)):
            value = getattr(self, name)
            if not isinstance(value, str) or value not in table:
                raise ValueError(f"{name}={value!r} is invalid: allowed {sorted(table)}")
        try:
            gap = float(self.max_gap)
        except (TypeError, ValueError):
            gap = float("nan")
        if not (np.isfinite(gap) and gap > 0):
            raise ValueError(f"max_gap={self.max_gap!r} is invalid: must be a finite number > 0")
        object.__setattr__(self, "max_gap", gap)
        object.__setattr__(self, "noise", check_noise(self.noise))

    def names(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """``(node column names, edge column names)`` of the graphs this spec builds."""
        return NODE_FEATURES[self.node_features], EDGE_FEATURES[self.edge_features]

    def build(self, positions, radii, box, shift) -> GraphObs:
        """The graph of one configuration (:func:`build_graph` with these settings; the
        positions as given: apply :meth:`observed` first for noisy inputs)."""
        positions, radii, box, shift = _check_inputs(positions, radii, box, shift, self.max_gap)
        pairs, dx, dy, r = pairs_within(positions, radii, box, shift, self.max_gap)
        pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
        dx = np.asarray(dx, dtype=np.float64)
        dy = np.asarray(dy, dtype=np.float64)
        r = np.asarray(r, dtype=np.float64)
        return _assemble(pairs, dx, dy, r, radii, self.node_features, self.edge_features)

    def observed(self, positions, box, shift, rng) -> np.ndarray:
        """The positions a graph of this spec is built from: :func:`noisy_positions` with
        ``noise`` drawn from ``rng`` (a copy of ``positions``, no draw, when ``noise`` is 0)."""
        return noisy_positions(positions, box, shift, self.noise, rng)


def feature_names(node_features: str = "radius", edge_features: str = "paper"):
    """``(node column names, edge column names)`` of a feature choice."""
    return GraphSpec(node_features, edge_features).names()


def _check_inputs(positions, radii, box, shift, max_gap):
    """Validated ``(positions, radii, box, shift)``: finite (N, 2) positions (not wrapped),
    radii > 0, a finite box and shift, ``max_gap`` > 0 and a box at least twice the cut-off
    (:func:`fcn_env.neighbors.check_cutoff`); ValueError naming the value otherwise."""
    positions, radii, box = check_disks(positions, radii, box)
    lx, ly, shift = check_box_shift(box, shift)
    check_cutoff(radii, box, max_gap)
    return positions, radii, (lx, ly), shift


def build_graph(positions, radii, box, shift, max_gap: float = 0.5,
                node_features: str = "radius", edge_features: str = "paper") -> GraphObs:
    """Build the graph of one configuration (layout in the module docstring):
    ``GraphSpec(node_features, edge_features, max_gap).build(...)``.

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
    spec = GraphSpec(node_features=node_features, edge_features=edge_features, max_gap=max_gap)
    return spec.build(positions, radii, box, shift)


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
    sigma = check_noise(sigma, "noise sigma")
    pos = np.array(positions, dtype=np.float64, copy=True)
    if sigma == 0:
        return pos
    if rng is None:
        raise ValueError("noisy_positions: sigma > 0 needs an rng (numpy.random.Generator)")
    lx, ly = float(box[0]), float(box[1])
    shift = float(shift)
    pos = pos + rng.normal(0.0, sigma, size=pos.shape)
    return wrapped_positions(pos, (lx, ly), shift)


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
