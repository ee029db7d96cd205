"""The one trainer: from a validated config and graphs to a trained DeepGCN.

Every path that trains a network goes through here: ``python -m fcn_gnn.train``
(:func:`fcn_gnn.train.train`), the paper studies (:mod:`fcn_gnn.study`) and the beyond
studies (:mod:`fcn_gnn.beyond`).  So one config trains one way wherever it is run:

- :func:`training_split`: the graphs of a training condition split by independent start
  (``data.val_fraction``, ``data.split_seed``, ``data.split_by``), the training part doubled
  by its half-turns when ``data.half_turn_augment`` (the same split and augmentation
  :func:`fcn_gnn.datamodule.load_run_data` gives :func:`fcn_gnn.train.train`);
- :func:`build_model`: seeds every generator with ``cfg.seed``, instantiates ``cfg.model``
  (``_target_``) with the input widths of the data and fits its input scaler on the training
  graphs when ``model.standardize``;
- :func:`train_model`: :func:`build_model`, then the loop :func:`fcn_gnn.fit.fit` (early
  stopping, checkpoints in ``run_dir``, resume); the best weights are left in the model.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import OmegaConf

from fcn_gnn.datamodule import augment_half_turn
from fcn_gnn.dataset import graph_kwargs, split_train_val
from fcn_gnn.fit import fit, seed_everything

__all__ = ["training_split", "build_model", "train_model"]


def training_split(cfg, graphs) -> tuple[list, list]:
    """``(train, val)`` graphs of one training condition (module docstring); ``cfg`` is a
    validated :class:`fcn_gnn.schema.TrainConfig`."""
    d = cfg.data
    train, val = split_train_val(graphs, d.val_fraction, d.split_seed, d.split_by)
    if d.half_turn_augment:
        train = augment_half_turn(train, graph_kwargs(cfg))
    return train, val


def build_model(cfg, train_graphs, device) -> torch.nn.Module:
    """``cfg.model`` instantiated on ``device`` after seeding with ``cfg.seed``
    (``trainer.deterministic``), its scaler fitted on ``train_graphs`` if it standardises."""
    seed_everything(int(cfg.seed), bool(cfg.trainer.deterministic))
    g0 = train_graphs[0]
    model = instantiate(cfg.model, node_dim=int(g0.x.shape[1]),
                        edge_dim=int(g0.edge_attr.shape[1])).to(device)
    if getattr(model, "standardize", False):
        model.fit_scaler(train_graphs)
        model.to(device)
    return model


def train_model(cfg, train_graphs, val_graphs, run_dir: Path, device, resume=None,
                config_json: str | None = None) -> tuple[torch.nn.Module, dict]:
    """Build (:func:`build_model`) and fit (:func:`fcn_gnn.fit.fit`) a model on
    ``train_graphs`` with early stopping on ``val_graphs``; returns ``(model, fit info)``.

    ``resume`` (``"auto"`` or a checkpoint path) replaces ``trainer.resume`` when given;
    ``config_json`` is stored in the checkpoints (default: ``cfg`` as JSON, after ``resume``).
    """
    if resume is not None:
        OmegaConf.set_struct(cfg, False)
        cfg.trainer.resume = resume
    if config_json is None:
        config_json = json.dumps(OmegaConf.to_container(cfg, resolve=True))
    model = build_model(cfg, train_graphs, device)
    info = fit(model, train_graphs, val_graphs, cfg.trainer, Path(run_dir), int(cfg.seed),
               device, config_json)
    return model, info
