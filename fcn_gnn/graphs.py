"""The learning inputs of a configuration: the graph of :mod:`fcn_env.graph` plus the edge
columns only the models read, and the graph as a ``torch_geometric.data.Data``.

* :class:`InputSpec`: every setting of a model's input graph, checked once when it is made:
  the :class:`fcn_env.graph.GraphSpec` keys (``node_features``, ``edge_features``,
  ``max_gap``) and the extra edge columns (``extra_edge_features``, ``overlap_scale``).  A
  model folder stores it as ``graph_kwargs`` (:meth:`InputSpec.kwargs`, read back by
  :meth:`InputSpec.from_kwargs`; the stored form is unchanged since format version 1).
* :data:`EXTRA_EDGE_FEATURES`: columns appended after a feature set's own,
  ``"overlap"`` = ``max(a_src + a_dst - r, 0) / overlap_scale`` (overlap in units of
  ``overlap_scale``, 0 for a gap).
* :func:`edge_overlap`: ``a_src + a_dst - r`` of every link in float64 (positive = overlap).
* :func:`build_features`: :func:`fcn_env.graph.build_graph` plus those extra columns, and the
  overlap; :func:`build_inputs`: the three tensors a model reads, built the same way.
* :func:`to_pyg`: a :class:`fcn_env.graph.GraphObs` as a ``torch_geometric.data.Data``.

Positional noise is not an input setting: the dataset draws it per condition
(:func:`fcn_env.graph.noisy_positions`) before the graph is built.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch_geometric.data import Data

from fcn_env.geometry import min_image_array, wrapped_positions
from fcn_env.graph import GraphObs, GraphSpec

__all__ = ["EXTRA_EDGE_FEATURES", "GRAPH_DEFAULTS", "TRAINING_ONLY_KEYS", "InputSpec",
           "build_features", "build_inputs", "edge_overlap", "to_pyg"]

#: edge columns :func:`build_features` can append (computed from float64 positions):
#: ``"overlap"`` = max(a_i + a_j - r_ij, 0) / overlap_scale (DESIGN §5: "the overlap scaled")
EXTRA_EDGE_FEATURES: tuple[str, ...] = ("overlap",)
#: the keys of a model folder's ``graph_kwargs`` and their defaults (those of ``InputSpec()``)
GRAPH_DEFAULTS = {"node_features": "radius", "edge_features": "paper", "max_gap": 0.5,
                  "extra_edge_features": [], "overlap_scale": 1e-3}
#: training-time keys of ``fcn_gnn.train.graph_kwargs`` that do not change how the graph of
#: clean positions is built; :meth:`InputSpec.from_kwargs` accepts and drops them
TRAINING_ONLY_KEYS = ("noise_seed", "progress")


@dataclass(frozen=True)
class InputSpec:
    """How a model's input graph is built from positions (module docstring).

    ``node_features``, ``edge_features`` and ``max_gap`` are checked by
    :class:`fcn_env.graph.GraphSpec` (:attr:`graph`); ``extra_edge_features`` are names from
    :data:`EXTRA_EDGE_FEATURES` (a tuple, in the order given); ``overlap_scale`` (units of a,
    a finite number > 0) is the unit of the ``"overlap"`` column.  ValueError names the
    setting (``key=value is invalid: ...`` or ``extra_edge_features entry ...``)."""

    node_features: str = "radius"
    edge_features: str = "paper"
    max_gap: float = 0.5
    extra_edge_features: tuple[str, ...] = ()
    overlap_scale: float = 1e-3

    def __post_init__(self):
        graph = GraphSpec(self.node_features, self.edge_features, self.max_gap)
        object.__setattr__(self, "max_gap", graph.max_gap)
        object.__setattr__(self, "_graph", graph)  # not a field: eq, hash and repr skip it
        extra = tuple(self.extra_edge_features)
        for name in extra:
            if name not in EXTRA_EDGE_FEATURES:
                raise ValueError(f"extra_edge_features entry {name!r} is not supported; "
                                 f"allowed: {list(EXTRA_EDGE_FEATURES)}")
        object.__setattr__(self, "extra_edge_features", tuple(str(s) for s in extra))
        try:
            scale = float(self.overlap_scale)
        except (TypeError, ValueError):
            scale = float("nan")
        if not (np.isfinite(scale) and scale > 0):
            raise ValueError(f"overlap_scale={self.overlap_scale!r} is invalid: must be a "
                             "finite number > 0 (units of a)")
        object.__setattr__(self, "overlap_scale", scale)

    @property
    def graph(self) -> GraphSpec:
        """The :class:`fcn_env.graph.GraphSpec` of these inputs (clean positions)."""
        return self._graph

    @classmethod
    def from_kwargs(cls, graph_kwargs: dict) -> InputSpec:
        """The spec of a ``graph_kwargs`` dict (a model folder's, or the trainer's): missing
        keys take :data:`GRAPH_DEFAULTS`, :data:`TRAINING_ONLY_KEYS` are dropped; TypeError
        for a non-dict, ValueError naming unknown keys or an invalid value
        (``graph_kwargs.<key>=<value> is invalid: ...``)."""
        if not isinstance(graph_kwargs, dict):
            raise TypeError(f"graph_kwargs must be a dict, got {type(graph_kwargs).__name__}")
        unknown = sorted(set(graph_kwargs) - set(GRAPH_DEFAULTS) - set(TRAINING_ONLY_KEYS))
        if unknown:
            raise ValueError(f"unknown graph_kwargs key(s) {unknown}; allowed: "
                             f"{sorted(GRAPH_DEFAULTS)}")
        try:
            return cls(**{k: v for k, v in graph_kwargs.items() if k not in TRAINING_ONLY_KEYS})
        except ValueError as e:  # name the dict the value came from
            raise ValueError(f"graph_kwargs.{e}") from e

    def kwargs(self) -> dict:
        """The ``graph_kwargs`` dict of a model folder: every key of :data:`GRAPH_DEFAULTS`
        in that order, ``extra_edge_features`` as a list (JSON)."""
        return {"node_features": self.node_features, "edge_features": self.edge_features,
                "max_gap": self.max_gap, "extra_edge_features": list(self.extra_edge_features),
                "overlap_scale": self.overlap_scale}

    def dims(self) -> tuple[int, int]:
        """``(node features, edge features)`` of the graphs this spec builds."""
        nodes, edges = self.graph.names()
        return len(nodes), len(edges) + len(self.extra_edge_features)

    def build(self, positions, radii, box, shift) -> tuple[GraphObs, np.ndarray]:
        """``(graph, overlap)`` of one configuration (:func:`build_features`)."""
        positions = wrapped_positions(positions, box, shift)  # once, for graph and overlaps
        g = self.graph.build(positions, radii, box, shift)
        overlap = edge_overlap(positions, radii, g.edge_links, box, shift)
        extra = [np.maximum(overlap, 0.0) / self.overlap_scale
                 for name in self.extra_edge_features if name == "overlap"]
        if extra:
            edges = np.concatenate([g.edges, np.stack(extra, 1).astype(np.float32)], 1)
            g = g._replace(edges=edges)
        return g, overlap

    def tensors(self, positions, radii, box, shift=0.0):
        """``(x, edge_index, edge_attr)`` of one configuration (:func:`build_inputs`)."""
        shape = np.shape(positions)
        if len(shape) == 2 and shape[0] == 0:
            raise ValueError(f"positions hold 0 particles (shape {shape}): a configuration "
                             "needs at least one particle")
        g, _ = self.build(np.asarray(positions, dtype=np.float64),
                          np.asarray(radii, dtype=np.float64),
                          np.asarray(box, dtype=np.float64), float(shift))
        return (torch.as_tensor(np.asarray(g.nodes, dtype=np.float32)),
                torch.as_tensor(np.asarray(g.edge_links, dtype=np.int64).T.copy()),
                torch.as_tensor(np.asarray(g.edges, dtype=np.float32)))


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

    ``graph`` is :func:`fcn_env.graph.build_graph`'s :class:`~fcn_env.graph.GraphObs` with the
    columns of ``extra_edge_features`` (names from :data:`EXTRA_EDGE_FEATURES`, in the order
    given) appended to ``edges`` (float32); ``overlap`` is :func:`edge_overlap` of its links
    (float64).  ``overlap_scale`` (units of a, > 0) is the unit of the ``"overlap"`` column.
    The settings are those of :class:`InputSpec` (``InputSpec(...).build``)."""
    spec = InputSpec(node_features=node_features, edge_features=edge_features, max_gap=max_gap,
                     extra_edge_features=tuple(extra_edge_features), overlap_scale=overlap_scale)
    return spec.build(positions, radii, box, shift)


def build_inputs(positions, radii, box, shift=0.0, *, node_features="radius",
                 edge_features="paper", max_gap=0.5, extra_edge_features=(),
                 overlap_scale=1e-3):
    """``(x, edge_index, edge_attr)`` tensors of one configuration, built exactly as
    :func:`fcn_gnn.dataset.frame_to_data` builds the training graphs (without noise).

    ``positions`` (N >= 1, 2) may lie in any periodic image: they are wrapped into the box
    under Lees-Edwards.  ValueError names the problem for 0 particles, NaN/inf positions or
    shift, a box shorter than twice the graph cut-off, and an invalid setting."""
    spec = InputSpec(node_features=node_features, edge_features=edge_features, max_gap=max_gap,
                     extra_edge_features=tuple(extra_edge_features), overlap_scale=overlap_scale)
    return spec.tensors(positions, radii, box, shift)


def to_pyg(graph_obs: GraphObs, **extra) -> Data:
    """A ``torch_geometric.data.Data`` with ``x``, ``edge_index = edge_links.T``, ``edge_attr``.

    Extra keyword arguments become attributes; numpy arrays are converted to tensors
    (e.g. ``y=node_labels``, ``edge_y=edge_labels``).
    """

    def tensor(v):
        if isinstance(v, np.ndarray):
            return torch.from_numpy(np.ascontiguousarray(v))
        return v

    nodes, edges, links = graph_obs
    return Data(  # num_nodes is x's row count
        x=torch.from_numpy(np.ascontiguousarray(nodes, dtype=np.float32)),
        edge_index=torch.from_numpy(np.ascontiguousarray(np.asarray(links, dtype=np.int64).T)),
        edge_attr=torch.from_numpy(np.ascontiguousarray(edges, dtype=np.float32)),
        **{k: tensor(v) for k, v in extra.items()},
    )
