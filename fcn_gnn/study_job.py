"""One job of a paper study (:mod:`fcn_gnn.study`): train (or resume, or reload) the DeepGCN
of one training condition x input set, fit the baselines, score every test condition of its
group, and write the job's rows file ``rows/<train>__<inputs>.json`` (written last: it marks
the job finished, :func:`fcn_gnn.jobs.job_done`).

The job dictionary (made by :func:`fcn_gnn.study.run_study`) holds ``study``, ``inputs``,
``train`` and ``tests`` (:class:`~fcn_gnn.conditions.Condition`), ``cfg`` (the trainer config as a
plain dict), ``model_dir``, ``run_dir``, ``rows_path``, ``cache_dir``, ``threads``,
``log_file``, ``key``, ``no_train`` and ``model_config``.
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import OmegaConf

from fcn_common.fileio import sha256_file
from fcn_gnn.baselines import make_baselines
from fcn_gnn.dataset import graph_kwargs
from fcn_gnn.evaluate import evaluate, rheology_by_start, start_groups
from fcn_gnn.fit import pick_device, predict_graphs
from fcn_gnn.jobs import (
    RULE_VERSION,
    StudyError,
    arrest_counts,
    arrest_entry,
    atomic_json,
    condition_graphs,
    condition_jammed,
    condition_paths,
    config_hashes,
    data_keys,
    earlier_training,
    model_complete,
    rel_path,
    stamp_stale,
    summary_row,
    trained_on,
    write_stamp,
)
from fcn_gnn.model_folder import save_model
from fcn_gnn.predictor import FCNPredictor
from fcn_gnn.runner import setup_logging
from fcn_gnn.schema import validate
from fcn_gnn.studies import STUDIES
from fcn_gnn.trainer import train_model, training_split

log = logging.getLogger("fcn_gnn.study")

__all__ = ["run_job"]


def run_job(job: dict) -> dict:
    """Train (or resume, or reload) one model and evaluate it; writes the rows file and
    returns the job's cost, or ``{"untrainable": ...}`` when every start of its training
    condition shear-jammed (no model; a result to report, not an error)."""
    setup_logging(job["log_file"], console=False)
    torch.set_num_threads(int(job["threads"]))
    cfg = validate(OmegaConf.create(job["cfg"]))
    c0, w0 = time.process_time(), time.perf_counter()
    data = _job_data(job, cfg)
    if "untrainable" in data:
        return data
    cost = {"graphs": {"cpu_s": time.process_time() - c0, "wall_s": time.perf_counter() - w0}}
    c1, w1 = time.process_time(), time.perf_counter()
    device = pick_device(str(cfg.trainer.device))
    model, fit_info, chash, earlier = _job_model(job, cfg, data["train"], data["val"], device)
    # a model reloaded from an earlier sitting keeps the training seconds of that sitting
    cost["training"] = earlier or {"cpu_s": time.process_time() - c1,
                                   "wall_s": time.perf_counter() - w1}
    c2, w2 = time.process_time(), time.perf_counter()
    rows, rheo = _job_rows(job, cfg, data, model, device)
    cost["evaluation"] = {"cpu_s": time.process_time() - c2, "wall_s": time.perf_counter() - w2}
    cost["threads"] = int(job["threads"])
    train_c, tests, model_dir = job["train"], job["tests"], Path(job["model_dir"])
    rec = {"study": job["study"], "train": train_c.name, "inputs": job["inputs"],
           "model_config": job["model_config"],
           "tests": [c.name for c in tests], "rows": rows, "rheology": rheo,
           "n_particles": int(train_c.sim["n_particles"]), "fit": fit_info, "cost": cost,
           "model_json_sha256": sha256_file(model_dir / "model.json"), "config_hash": chash,
           "data_keys": data_keys([train_c, *tests]), "rule_version": RULE_VERSION}
    atomic_json(Path(job["rows_path"]), rec)  # written last: marks the job finished
    log.info("%s/%s done: training %.0f CPU-s / %.0f s, evaluation %.0f CPU-s", job["study"],
             job["key"], cost["training"]["cpu_s"], cost["training"]["wall_s"],
             cost["evaluation"]["cpu_s"])
    return cost


def _job_data(job: dict, cfg) -> dict:
    """The job's graphs: ``train``/``val`` (:func:`fcn_gnn.trainer.training_split`), the
    training condition's ``graphs`` and ``paths``, and ``tests``: per test condition
    ``(condition, graphs, jammed, arrested starts, starts, arrest record)``."""
    study, key, train_c = job["study"], job["key"], job["train"]
    load_kw = dict(graph_kwargs(cfg), noise_seed=int(cfg.data.noise_seed))
    train_paths = condition_paths(train_c, job["cache_dir"], True, cfg.data.on_corrupt)
    graphs = condition_graphs(train_c, train_paths, load_kw)
    with_frames = len(set(start_groups(graphs) or range(len(graphs))))
    if len(graphs) < 2 or with_frames < 2:  # the run files' arrest records read only then
        _, t_nj, t_n = condition_jammed(train_paths)
        # every start shear-jammed, with frames (taken while it flowed) from fewer than 2
        # starts (the fewest a split by start needs): a result to report, not an error
        if t_n and t_nj == t_n:
            log.warning("%s/%s: all %d starts of training condition %s shear-jammed (%d "
                        "frames from %d of them): no model", study, key, t_n, train_c.name,
                        len(graphs), with_frames)
            # a model and rows of an earlier sampling of this condition are stale now
            Path(job["rows_path"]).unlink(missing_ok=True)
            shutil.rmtree(job["model_dir"], ignore_errors=True)
            return {"untrainable": {"train": train_c.name, "inputs": job["inputs"],
                                    "jammed_starts": t_nj, "starts": t_n,
                                    "frames": len(graphs)}}
    if len(graphs) < 2:
        raise StudyError(f"{study}: training condition {train_c.name} has {len(graphs)} frames "
                         f"(its runs shear-jammed?): cannot train")
    tr, va = training_split(cfg, graphs)
    tests = []
    for c in job["tests"]:
        paths = condition_paths(c, job["cache_dir"], True, cfg.data.on_corrupt)
        jammed, n_j, n = condition_jammed(paths)
        g = condition_graphs(c, paths, load_kw)
        if not g and not jammed and not c.arrested:  # arrested: every start flowed, no frame
            raise StudyError(f"{study}: test condition {c.name} has no frames in {paths[0].parent} "
                             f"although {n - n_j} of its {n} starts flow")
        arrest = {**arrest_counts(paths), "state": "arrested" if c.arrested else "flowing"}
        tests.append((c, g, jammed, n_j, n, arrest))
    return {"train": tr, "val": va, "graphs": graphs, "paths": train_paths, "tests": tests}


def _drop_stale(job: dict, chash: str, legacy: str, train_key: str, n_train: int) -> None:
    """Drop the checkpoints and the model folder of a job whose trainer config or training
    data changed since they were made (never resume or reuse across them), or whose model
    was trained on another number of graphs than the training condition's ``n_train`` now
    (the same cache key, but frames an older jammed rule dropped: rule 1 cut a start at its
    first slow episode); stamp the run folder with the config and data it trains with now."""
    run_dir, model_dir = Path(job["run_dir"]), Path(job["model_dir"])
    try:  # a model from an earlier sitting (perhaps committed) records its training data
        old_key = json.loads(Path(job["rows_path"]).read_text()).get("data_keys", {}).get(
            job["train"].name)
    except (OSError, ValueError, AttributeError):
        old_key = None
    stale = stamp_stale(run_dir, (chash, legacy), train_key)
    n_old = trained_on(model_dir) if model_complete(model_dir) else None
    if stale or (old_key is not None and old_key != train_key):
        refused = ("the trainer config or the training data changed since the model was "
                   "made")
        why = (f"the trainer config or the training data changed since the last sitting ("
               f"{(run_dir / 'config_hash').read_text().strip() if stale else old_key} -> "
               f"{chash} {train_key})")
    elif n_old is not None and n_old != n_train:
        refused = why = (f"the model was trained on {n_old} graphs and the training condition "
                         f"now gives {n_train}")
    else:
        write_stamp(run_dir, chash, train_key)
        return
    if job.get("no_train"):
        raise StudyError(f"{job['study']}/{job['key']}: --no-train, but {refused}: it would "
                         "be trained afresh")
    log.warning("%s/%s: %s: training afresh", job["study"], job["key"], why)
    shutil.rmtree(run_dir / "checkpoints", ignore_errors=True)
    shutil.rmtree(model_dir, ignore_errors=True)
    write_stamp(run_dir, chash, train_key)


def _job_model(job: dict, cfg, tr: list, va: list, device) -> tuple:
    """``(model, fit info, config hash, earlier training cost)``: the model of a complete
    folder (trained in an earlier sitting; its fit info and training cost as the job's rows
    file recorded them for this model, :func:`fcn_gnn.jobs.earlier_training`, the cost None if
    not recorded), else one trained (or resumed) by :func:`fcn_gnn.trainer.train_model` and
    saved as the job's model folder (cost None: the caller measures it)."""
    study, key, train_c = job["study"], job["key"], job["train"]
    model_dir = Path(job["model_dir"])
    chash, legacy = config_hashes(job["cfg"])
    # the stamp covers the trainer config and the training data's cache key: a change of
    # either drops the checkpoints and the model
    _drop_stale(job, chash, legacy, data_keys([train_c])[train_c.name], len(tr))
    if job.get("no_train") and not model_complete(model_dir):
        raise StudyError(f"{study}/{key}: --no-train, but the model folder {model_dir} is not "
                         "complete")
    if model_complete(model_dir):  # trained in an earlier sitting: evaluate only
        log.info("%s/%s: model folder complete, evaluating without retraining", study, key)
        fit, cost = earlier_training(job["rows_path"], model_dir)
        trained = cost.get("training")
        return (FCNPredictor.load(model_dir).model.to(device), fit, chash,
                trained if isinstance(trained, dict) else None)
    model, fit_info = train_model(cfg, tr, va, job["run_dir"], device, resume="auto")
    fit_info = {k: v for k, v in fit_info.items() if k != "history"}
    if fit_info["resumed_from_epoch"]:
        log.info("%s/%s: resumed training at epoch %d", study, key,
                 fit_info["resumed_from_epoch"])
    val_acc = float(np.mean([np.mean(p == (g.y.numpy() > 0.5)) for p, g in zip(
        predict_graphs(model, va, device), va, strict=True)]))
    save_model(model_dir, model.cpu(), graph_kwargs=graph_kwargs(cfg), meta={
        "study": study, "train_condition": train_c.name,
        "train": train_c.params(STUDIES[study].param), "sim": train_c.sim,
        "sampling": train_c.sampling, "inputs": job["inputs"],
        "model_config": job["model_config"], "n_train_graphs": len(tr),
        "n_val_graphs": len(va), "val_accuracy": val_acc,
        "best_epoch": fit_info["best_epoch"], "epochs_run": fit_info["epochs_run"]})
    return model.to(device), fit_info, chash, None


def _job_rows(job: dict, cfg, data: dict, model, device) -> tuple[list, dict]:
    """The job's summary rows (the DeepGCN and every baseline on every test condition) and
    its ``rheology.json`` entries (the test conditions and the training condition)."""
    train_c, tr = job["train"], data["train"]
    baselines = make_baselines(list(cfg.baselines), tr)
    # a flowing condition none of whose starts flows has no FCN rows (its arrested condition
    # has them); an arrested condition scores its frames at arrest
    scored = [(c.name, None, None, g) for c, g, jammed, _, _, _ in data["tests"]
              if g and (c.arrested or not jammed)]
    ev = evaluate(model, scored, baselines, device, int(cfg.trainer.eval_batch_size))
    param = STUDIES[job["study"]].param
    tp = train_c.params(param)
    rows, rheo = [], {}
    rel_model = rel_path(job["model_dir"])
    for c, g, jammed, n_j, n, arrest in data["tests"]:
        scores = bool(g) and (c.arrested or not jammed)
        for m in ["deepgcn", *cfg.baselines]:
            met = ev["conditions"][c.name]["models"][m] if scores else None
            # an arrested condition without frames: every start flowed (not jammed)
            r = summary_row(tp, c.params(param), job["inputs"], m, met, c.sim["n_particles"],
                            len(tr), jammed if c.arrested else (jammed or not g), rel_model,
                            arrest)
            if met is None:
                r["n_graphs"] = len(g)
            rows.append(r)
        rheo[c.name] = {"role": "test", "params": c.params(param),
                        "n_particles": int(c.sim["n_particles"]), "jammed": bool(jammed),
                        "jammed_starts": n_j, "starts": n, **rheology_by_start(g),
                        **arrest_entry(arrest)}
    # a training condition trains on the frames of its flowing starts and those its arrested
    # starts wrote before they arrested (or, arrested, on its frames at arrest)
    paths = data["paths"]
    t_jam, t_nj, t_n = condition_jammed(paths)
    rheo[train_c.name] = {"role": "train", "params": tp,
                          "n_particles": int(train_c.sim["n_particles"]), "jammed": bool(t_jam),
                          "jammed_starts": t_nj, "starts": t_n,
                          **rheology_by_start(data["graphs"]),
                          **arrest_entry({**arrest_counts(paths), "state": "arrested"
                                          if train_c.arrested else "flowing"})}
    return rows, rheo
