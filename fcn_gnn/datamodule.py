"""The data of one training run: the training condition split by independent start, and the
test conditions, read from (or sampled into) the HDF5 cache."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path

from fcn_gnn.conditions import DatasetConfigError, build_conditions
from fcn_gnn.dataset import FCNDataset, graph_kwargs, half_turn_data, split_train_val

log = logging.getLogger(__name__)

__all__ = ["RunData", "augment_half_turn", "load_run_data"]


def augment_half_turn(train, gkw: dict) -> list:
    """``train`` followed by the half-turn of each of its graphs (``data.half_turn_augment``)."""
    train = list(train)
    return train + [half_turn_data(g, **gkw) for g in train]


@dataclass
class RunData:
    train_spec: object
    train: list
    val: list
    #: [(Condition, graphs)] of the test conditions that have frames
    tests: list = field(default_factory=list)
    #: test conditions without frames (their runs shear-jammed before the first) and why
    skipped: dict = field(default_factory=dict)
    time_s: float = 0.0


def load_run_data(cfg) -> RunData:
    """Sample what is missing, read the graphs, split the training condition (``cfg`` is a
    validated :class:`fcn_gnn.schema.TrainConfig`)."""
    d = cfg.data
    train_spec, test_specs = build_conditions(cfg)
    gkw = dict(graph_kwargs(cfg), noise_seed=int(d.noise_seed), progress=bool(cfg.trainer.progress),
               on_corrupt=str(d.on_corrupt))
    cache = Path(d.cache_dir)
    t0 = time.perf_counter()
    try:
        full = FCNDataset.from_spec(train_spec, cache, **gkw)
        train, val = split_train_val(full, d.val_fraction, d.split_seed, d.split_by)
        if d.half_turn_augment:
            train = augment_half_turn(train, graph_kwargs(cfg))
        out = RunData(train_spec, train, val)
        for s in test_specs:
            ds = FCNDataset.from_spec(s, cache, allow_empty=True, **gkw)
            if len(ds) == 0:  # e.g. every run of the condition shear-jammed before a frame
                out.skipped[s.name] = "no frames (the runs shear-jammed before the first frame)"
                log.warning("test condition %r skipped: %s", s.name, out.skipped[s.name])
            else:
                out.tests.append((s, ds.graphs))
    except (ValueError, KeyError) as e:  # DatasetConfigError, ConfigError, sampler errors
        if isinstance(e, DatasetConfigError):
            raise
        raise DatasetConfigError(f"building the datasets failed: {e}") from e
    out.time_s = time.perf_counter() - t0
    log.info("data: %d train / %d val graphs, %d test sets (%.1f s)", len(out.train),
             len(out.val), len(out.tests), out.time_s)
    return out
