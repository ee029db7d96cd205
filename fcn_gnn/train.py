"""Train the DeepGCN FCN classifier and evaluate it with baselines across conditions.

Command line (Hydra)::

    python -m fcn_gnn.train +exp=quickstart [overrides]
    python -m fcn_gnn.train -m +exp=quickstart model.hidden=32,64          # sweep
    python -m fcn_gnn.train -m hydra/launcher=joblib +exp=quickstart ...     # local parallel
    python -m fcn_gnn.train -m hydra/launcher=slurm +exp=... ...              # Slurm (submitit)

:func:`train` only instantiates and orchestrates: the config schema is
:mod:`fcn_gnn.schema`, the data :mod:`fcn_gnn.datamodule`, the loop :mod:`fcn_gnn.fit`, the
scoring :mod:`fcn_gnn.evaluate` and the outputs :mod:`fcn_gnn.report`.

Outputs in the run directory (``cfg.output_dir``, Hydra's run dir by default):
``metrics.json``, ``metrics.csv``, ``metrics.md``, ``history.csv``, ``tensorboard/``,
``checkpoints/{last,best}.pt`` (+ ``.sha256``), ``baselines.json``, ``plots/*.png`` and
``model/`` (a predictor folder: ``FCNPredictor.load(run_dir / "model")``).
"""

from __future__ import annotations

import json
import logging
from pathlib import Path

import torch
from omegaconf import DictConfig, OmegaConf

from fcn_gnn import CONF_DIR, report, schema
from fcn_gnn.baselines import make_baselines
from fcn_gnn.datamodule import load_run_data
from fcn_gnn.dataset import graph_kwargs
from fcn_gnn.evaluate import evaluate
from fcn_gnn.fit import check_trainer, pick_device, seed_everything
from fcn_gnn.model_folder import save_model
from fcn_gnn.schema import TrainConfigError
from fcn_gnn.trainer import train_model

log = logging.getLogger(__name__)

__all__ = ["train", "main", "TrainConfigError"]

schema.register()


def train(cfg: DictConfig) -> dict:
    """Sample (if needed), train, evaluate and write outputs; returns the metrics dict.

    A run whose loss or weights become non-finite raises
    :class:`fcn_gnn.fit.TrainingDivergedError` (naming the epoch and the likely cause) and
    writes no metrics and no model folder."""
    cfg = schema.validate(cfg)
    check_trainer(cfg.trainer)  # before any sampling
    if cfg.output_dir is None:
        raise TrainConfigError("output_dir is null (set it, or run through the Hydra entry point)")
    out_dir = Path(cfg.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tcfg = cfg.trainer
    if tcfg.num_threads:
        torch.set_num_threads(int(tcfg.num_threads))
    seed_everything(int(cfg.seed), bool(tcfg.deterministic))
    device = pick_device(str(tcfg.device))
    data = load_run_data(cfg)
    # the trainer seeds again: the weights do not depend on the data loading
    model, fit_info = train_model(cfg, data.train, data.val, out_dir, device)
    baselines = make_baselines(list(cfg.baselines), data.train)
    ts = data.train_spec
    conds = [("val", ts.param, ts.value, data.val)] + [
        (s.name, s.param, s.value, g) for s, g in data.tests]
    ev = evaluate(model, conds, baselines, device, tcfg.eval_batch_size)
    metrics = {"conditions": ev["conditions"], "skipped": data.skipped}
    metrics["training"] = {k: v for k, v in fit_info.items() if k != "history"}
    metrics["training"].update(
        n_train=len(data.train), n_val=len(data.val), data_time_s=data.time_s,
        inference_graphs_per_s=ev["inference_graphs_per_s"], device=str(device),
        n_parameters=int(sum(p.numel() for p in model.parameters())))
    report.write_metrics(metrics, out_dir)
    report.atomic_text(out_dir / "baselines.json", json.dumps(
        {n: b.describe() for n, b in baselines.items() if hasattr(b, "describe")}, indent=2))
    if cfg.save_model:
        save_model(out_dir / "model", model.cpu(), graph_kwargs=graph_kwargs(cfg),
                   meta={"exp_name": cfg.exp_name, "train": ts.name, "sim": dict(ts.sim),
                         "val_accuracy": metrics["conditions"]["val"]["models"]["deepgcn"][
                             "accuracy"]})
        model.to(device)
    if cfg.plots:
        report.write_plots(out_dir / "plots", fit_info["history"], metrics,
                           {c[0]: c[3] for c in conds}, ev["predictions"])
    log.info("accuracy per condition and model: %s", json.dumps(
        {c: {m: round(v["accuracy"], 4) for m, v in e["models"].items()}
         for c, e in metrics["conditions"].items()}))
    return {"metrics": metrics, "output_dir": str(out_dir), **metrics["training"]}


def _task(cfg: DictConfig):
    """The Hydra task: fills ``output_dir`` from Hydra's run dir and calls :func:`train`."""
    from hydra.core.hydra_config import HydraConfig

    if cfg.output_dir is None:
        OmegaConf.set_struct(cfg, False)
        cfg.output_dir = HydraConfig.get().runtime.output_dir
        OmegaConf.set_struct(cfg, True)
    return train(cfg)["best_val_loss"]


def main():
    """Console entry point (``python -m fcn_gnn.train``)."""
    import hydra

    conf = str(CONF_DIR)
    return hydra.main(version_base="1.3", config_path=conf, config_name="train")(_task)()


if __name__ == "__main__":
    # run the functions of the importable module, not of ``__main__``: launchers that pickle
    # the task (joblib, submitit) can then refer to it by name
    from fcn_gnn import train as _module

    _module.main()
