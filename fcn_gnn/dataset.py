"""PyG datasets of frictional-contact-network graphs, read from the sampler's HDF5 cache.

One :class:`torch_geometric.data.Data` per saved frame, built with the one graph builder
:func:`fcn_env.graph.build_graph` (the same one the env and sampler use):

``x`` (N, F) node features, ``edge_index`` (2, 2m), ``edge_attr`` (2m, E), ``y`` (N,) node
labels (float 0/1), ``edge_y`` (2m,) edge labels, plus what baselines, metrics and plots
need (``edge_attr`` may append the ``extra_edge_features`` of :data:`fcn_gnn.graphs.EXTRA_EDGE_FEATURES`):
``pos`` (N, 2) float64 (the positions the graph was built from, noise included),
``radius`` (N,), ``overlap`` (2m,) float64 ``a_i + a_j - r_ij`` of the input positions,
``fcn_pairs`` (M, 2) / ``fcn_states`` (M,) (the simulator's contacts, for snapshots) and
graph attributes of the condition: ``phi``, ``stress``, ``mu_s``, ``mu_r``, ``F0``, ``kn``, ``lfdem``,
``strain``, ``frictional``, ``noise_sigma``, ``eta_r`` (the frame's relative viscosity),
``z_mu`` (frictional contacts per particle, 2 M_mu / N), ``box``, ``shift``, ``seed`` (run seed),
``packing_seed`` (the independent start a frame was sheared from, -1 if unknown), ``frame``.

Positional noise (microscopy-like inputs): Gaussian noise of standard deviation
``noise_sigma`` (units of the small radius a) is added to the positions *before* the graph
is built; labels stay those of the clean simulation.  The noise is reproducible: it is
drawn from a generator seeded by ``(noise_seed, run seed, frame index)``.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import torch
from torch_geometric.data import Data

from fcn_env.geometry import half_turn
from fcn_env.graph import edge_labels, noisy_positions
from fcn_gnn.conditions import Condition, DatasetConfigError
from fcn_gnn.graphs import EXTRA_EDGE_FEATURES, build_features, to_pyg
from fcn_gnn.io import read_run
from fcn_gnn.sample import ensure_dataset

log = logging.getLogger(__name__)

__all__ = [
    "ON_CORRUPT",
    "FCNDataset",
    "check_on_corrupt",
    "frame_to_data",
    "graph_kwargs",
    "half_turn_data",
    "no_graphs_message",
    "half_turned_configuration",
    "split_train_val",
]

#: what ``data.on_corrupt`` allows (:func:`fcn_gnn.sample.ensure_dataset`'s ``on_corrupt``)
ON_CORRUPT = ("raise", "regenerate")

def check_on_corrupt(value) -> str:
    """``value`` if ``data.on_corrupt`` allows it, else :class:`DatasetConfigError`."""
    if value not in ON_CORRUPT:
        raise DatasetConfigError(
            f"data.on_corrupt={value!r} is invalid: allowed {list(ON_CORRUPT)}")
    return str(value)


def frame_to_data(frame, config, *, noise_sigma: float = 0.0, rng=None,
                  node_features: str = "radius", edge_features: str = "paper",
                  max_gap: float = 0.5, seed: int = -1, frame_index: int = -1,
                  packing_seed: int | None = None, extra_edge_features=(),
                  overlap_scale: float = 1e-3) -> Data:
    """Build the PyG graph of one saved frame (see module docstring for its attributes).

    Noise, features and the ``Data`` come from :mod:`fcn_env.graph` (:func:`noisy_positions`,
    :func:`build_features`, :func:`to_pyg`), the builder the env and the predictor use."""
    sigma = float(noise_sigma)
    if sigma < 0 or not np.isfinite(sigma):
        raise DatasetConfigError(f"data.noise_sigma={noise_sigma!r} is invalid: must be >= 0")
    for name in extra_edge_features:
        if name not in EXTRA_EDGE_FEATURES:
            raise DatasetConfigError(f"data.extra_edge_features entry {name!r} is invalid: "
                                     f"allowed {list(EXTRA_EDGE_FEATURES)}")
    box = np.asarray(frame.box, dtype=np.float64)
    shift = float(frame.shift)
    if sigma > 0 and rng is None:
        raise ValueError("frame_to_data: noise_sigma > 0 needs an rng")
    pos = noisy_positions(frame.positions, box, shift, sigma, rng)
    radii = np.asarray(frame.radii, dtype=np.float64)
    g, overlap = build_features(
        pos, radii, box, shift, max_gap=max_gap, node_features=node_features,
        edge_features=edge_features, extra_edge_features=extra_edge_features,
        overlap_scale=overlap_scale)
    pairs = np.asarray(frame.contact_pairs, dtype=np.int64).reshape(-1, 2)
    states = np.asarray(frame.contact_states, dtype=np.int8).reshape(-1)
    # with noisy inputs a contact may fall outside the cutoff: its label cannot be an edge label
    ey = np.asarray(edge_labels(g.edge_links, pairs, states,
                                       missing="ignore" if sigma > 0 else "raise"))
    friction = float(config.mu_s > 0 or config.mu_r > 0)
    scal = lambda v: torch.tensor([float(v)], dtype=torch.float64)  # noqa: E731
    return to_pyg(
        g,
        y=np.asarray(frame.node_labels).astype(np.float32),
        edge_y=ey.astype(np.float32),
        pos=pos,
        radius=radii,
        overlap=overlap,
        fcn_pairs=pairs,
        fcn_states=states,
        phi=scal(config.phi), stress=scal(config.stress), mu_s=scal(config.mu_s),
        mu_r=scal(config.mu_r), F0=scal(config.critical_load), kn=scal(config.kn_value),
        lfdem=scal(config.contact_law == "lfdem"),
        strain=scal(frame.strain), frictional=scal(friction), noise_sigma=scal(sigma),
        eta_r=scal(getattr(frame, "eta_r", float("nan"))),
        z_mu=scal(2.0 * np.count_nonzero(states >= 2) / max(len(radii), 1)),
        box=torch.as_tensor(box).view(1, 2), shift=scal(shift),
        seed=torch.tensor([int(seed)]), frame=torch.tensor([int(frame_index)]),
        packing_seed=torch.tensor([int(getattr(frame, "packing_seed", -1)
                                       if packing_seed is None else packing_seed)]),
    )


class FCNDataset(torch.utils.data.Dataset):
    """A list of FCN graphs (``Data``) with the runs they came from."""

    def __init__(self, graphs: Sequence[Data], name: str = "", spec: Condition | None = None,
                 paths: Sequence[Path] = ()):
        self.graphs = list(graphs)
        self.name = name
        self.spec = spec
        self.paths = [Path(p) for p in paths]

    def __len__(self):
        return len(self.graphs)

    def __getitem__(self, i):
        return self.graphs[i]

    def __iter__(self):
        return iter(self.graphs)

    @classmethod
    def from_runs(cls, paths, *, name="", spec=None, noise_sigma=0.0, noise_seed=0,
                  node_features="radius", edge_features="paper", max_gap=0.5,
                  max_frames=None, extra_edge_features=(), overlap_scale=1e-3,
                  allow_empty=False) -> FCNDataset:
        """Read sampler HDF5 runs (``fcn_gnn.io.read_run``) into graphs."""
        sigmas = list(noise_sigma) if isinstance(noise_sigma, (list, tuple)) else [noise_sigma]
        graphs = []
        k = 0
        for path in paths:
            run = read_run(path)
            seed = int(run.config.seed)
            frames = run.frames if max_frames is None else run.frames[:max_frames]
            for fi, frame in enumerate(frames):
                sigma = float(sigmas[k % len(sigmas)])
                k += 1
                rng = np.random.default_rng([int(noise_seed), seed, fi, 7919])
                graphs.append(frame_to_data(
                    frame, run.config, noise_sigma=sigma, rng=rng, node_features=node_features,
                    edge_features=edge_features, max_gap=max_gap, seed=seed, frame_index=fi,
                    extra_edge_features=tuple(extra_edge_features), overlap_scale=overlap_scale))
        if not graphs and not allow_empty:
            raise DatasetConfigError(f"condition {name!r}: the runs {list(paths)} hold no frames")
        return cls(graphs, name=name, spec=spec, paths=paths)

    @classmethod
    def from_spec(cls, spec: Condition, cache_dir, *, noise_seed=0, node_features="radius",
                  edge_features="paper", max_gap=0.5, progress=True, extra_edge_features=(),
                  overlap_scale=1e-3, allow_empty=False, on_corrupt="raise") -> FCNDataset:
        """Graphs of a condition, running the sampler for runs not in the cache.

        A run that shear-jams stops early and may hold fewer frames (or none); with
        ``allow_empty`` a condition without any frame gives an empty dataset.  ``on_corrupt``
        (``data.on_corrupt``): what to do with a cached file that fails its checks (raise, or
        regenerate it: :func:`fcn_gnn.sample.ensure_dataset`).
        """
        cfg = spec.sim_config()
        log.info("condition %r: %s runs x %d frames (%s), sampling what is not cached in %s",
                 spec.name, len(spec.seeds), spec.n_frames, spec.mode, cache_dir)
        paths = ensure_dataset(cfg, spec.mode, spec.n_frames, list(spec.seeds),
                               Path(cache_dir), progress=progress,
                               on_corrupt=check_on_corrupt(on_corrupt), **dict(spec.mode_kwargs))
        return cls.from_runs(paths, name=spec.name, spec=spec, noise_sigma=spec.sigmas,
                             noise_seed=noise_seed, node_features=node_features,
                             edge_features=edge_features, max_gap=max_gap,
                             max_frames=spec.n_frames, extra_edge_features=extra_edge_features,
                             overlap_scale=overlap_scale, allow_empty=allow_empty)


#: attributes of a frame's graph that the half-turn rebuilds; every other one is copied
_TURNED = ("x", "edge_index", "edge_attr", "edge_y", "pos", "overlap")


def half_turned_configuration(g, where: str = "the graph", extra=()) -> tuple:
    """``(positions, radii, box, shift)`` of graph ``g``'s configuration after the half-turn
    (:func:`fcn_env.geometry.half_turn`); ``g`` must carry ``pos``, ``radius``, ``box``,
    ``shift`` and the attributes ``extra``, else a ValueError says ``where`` lacks which."""
    missing = [a for a in ("pos", "radius", "box", "shift", *extra)
               if getattr(g, a, None) is None]
    if missing:
        raise ValueError(f"{where} has no {missing} (needed to build its half-turned graph)")
    box = np.asarray(g.box, dtype=np.float64).reshape(2)
    shift = float(np.asarray(g.shift, dtype=np.float64).reshape(-1)[0])
    pos = half_turn(np.asarray(g.pos, dtype=np.float64), box, shift)
    return pos, np.asarray(g.radius, dtype=np.float64), box, shift


def half_turn_data(g: Data, *, node_features: str = "radius", edge_features: str = "paper",
                   max_gap: float = 0.5, extra_edge_features=(),
                   overlap_scale: float = 1e-3) -> Data:
    """The graph of ``g``'s configuration turned by 180 degrees
    (:func:`fcn_env.geometry.half_turn`), built with the same graph settings.

    Simple shear is invariant under the half-turn, so the labels carry over particle by
    particle (``y`` and the contact list ``fcn_pairs``/``fcn_states`` are kept; ``edge_y`` is
    looked up again for the new links).  ``g`` must carry ``pos``, ``radius``, ``box`` and
    ``shift`` (every graph of :func:`frame_to_data` does); its positions are used as they are
    (noisy ones included), and all other attributes are copied.  Used by
    ``data.half_turn_augment`` to double the training split for free."""
    pos, radii, box, shift = half_turned_configuration(
        g, "half_turn_data: the graph", extra=("fcn_pairs", "fcn_states"))
    obs, overlap = build_features(
        pos, radii, box, shift, max_gap=max_gap, node_features=node_features,
        edge_features=edge_features, extra_edge_features=tuple(extra_edge_features),
        overlap_scale=overlap_scale)
    noisy = float(np.asarray(getattr(g, "noise_sigma", 0.0)).reshape(-1)[0]) > 0
    ey = np.asarray(edge_labels(obs.edge_links, np.asarray(g.fcn_pairs).reshape(-1, 2),
                                       np.asarray(g.fcn_states).reshape(-1),
                                       missing="ignore" if noisy else "raise"))
    keep = {k: v for k, v in g.to_dict().items() if k not in _TURNED}
    return to_pyg(obs, edge_y=ey.astype(np.float32), pos=pos, overlap=overlap, **keep)


#: how the runs of a condition are sampled, by what the condition belongs to
_SAMPLE_COMMANDS = ("python -m fcn_gnn.studies sample STUDY --only '^NAME$' [--cache-dir DIR] "
                    "(a study's condition NAME), python -m fcn_gnn.sample sim.phi=... seeds=... "
                    "(any config); python -m fcn_gnn.train samples its conditions itself")


def no_graphs_message(name: str, sample_command: str | None = None) -> str:
    """The error for condition ``name`` without a single graph: its runs are missing from the
    cache (or all shear-jammed), and ``sample_command`` (default: the ways to sample) makes
    them."""
    return (f"condition {name or '(unnamed)'!r} has no graphs: its run files are not in the "
            "cache (or every run shear-jammed before its first frame); sample them with "
            f"{sample_command or _SAMPLE_COMMANDS}")


def split_train_val(dataset: FCNDataset, val_fraction: float = 0.2, seed: int = 0,
                    by: str = "run", *, sample_command: str | None = None):
    """Seeded train/validation split; ``by="run"`` keeps the frames of one start together.

    A start is a (run seed, packing seed) pair: in steady mode all frames of a run share it;
    in transient mode every frame may come from its own independent packing.

    Returns two lists of graphs.  ``val_fraction`` of the runs (or frames) go to validation,
    at least one, and at least one stays in training.  Without any graph the error names the
    condition (``dataset.name``) and how to sample its runs (``sample_command``, or the
    general ways: :func:`no_graphs_message`).
    """
    if not 0.0 < float(val_fraction) < 1.0:
        raise DatasetConfigError(
            f"data.val_fraction={val_fraction!r} is invalid: must lie in (0, 1)")
    if by not in ("run", "frame"):
        raise DatasetConfigError(f"data.split_by={by!r} is invalid: allowed ['run', 'frame']")
    graphs = list(dataset)
    name = getattr(dataset, "name", "")
    if not graphs:
        raise DatasetConfigError(no_graphs_message(name, sample_command) + " (nothing to "
                                 f"split by data.split_by={by!r})")
    if by == "run":  # an independent start = (run seed, packing seed)
        keys = [(int(g.seed.item()), int(g.packing_seed.item())) for g in graphs]
    else:
        keys = list(range(len(graphs)))
    groups = sorted(set(keys))
    if len(groups) < 2:
        raise DatasetConfigError(
            f"data.split_by={by!r} needs at least 2 {by}s to split, got {len(groups)} "
            f"({len(graphs)} graphs{f' of condition {name!r}' if name else ''}; add seeds or "
            "use data.split_by=frame)")
    rng = np.random.default_rng(int(seed))
    perm = rng.permutation(len(groups))
    n_val = min(max(1, int(round(val_fraction * len(groups)))), len(groups) - 1)
    val_groups = {groups[i] for i in perm[:n_val]}
    train = [g for g, k in zip(graphs, keys, strict=True) if k not in val_groups]
    val = [g for g, k in zip(graphs, keys, strict=True) if k in val_groups]
    return train, val


def graph_kwargs(cfg) -> dict:
    """Graph-builder arguments of a training config's ``data`` node (as
    :meth:`FCNDataset.from_spec` takes them, without ``progress``); a saved model carries them
    so a predictor builds the same graphs."""
    d = cfg.data
    return dict(node_features=str(d.node_features), edge_features=str(d.edge_features),
                max_gap=float(d.max_gap), extra_edge_features=[str(x) for x in
                                                               d.extra_edge_features],
                overlap_scale=float(d.overlap_scale))
