"""Studies beyond the paper: ``python -m fcn_gnn.beyond {noise,edges,sliding,future,size}
[options]``.

Each study writes ``results/<study>/`` like the paper studies (:mod:`fcn_gnn.study`):
``summary.json`` / ``.csv`` / ``.md`` (rows with the paper studies' keys plus ``level``),
a figure, ``cost.json``, ``study.log``, ``rows/<job>.json`` (a finished job) and
``models/<job>/`` (loadable by :meth:`fcn_gnn.predict.FCNPredictor.load`); ``runs/`` holds
checkpoints (not for git).  A job whose rows file exists, made with the same config, and whose
model folder verifies is skipped on the next run; an interrupted training resumes from its
last checkpoint; one process at a time per results folder (the lock of
:func:`fcn_gnn.study.results_lock`).  Data come from the sample cache (``--cache-dir``, ``$FCN_CACHE``); what is
missing is sampled (:mod:`fcn_gnn.beyond_specs` says which conditions each study reads).

``noise``
    Gaussian noise sigma_x (:data:`~fcn_gnn.beyond_specs.NOISE_LEVELS`, units of a) on the
    positions, labels of the clean simulation.  Training: the 400 frames of ``phi_sigma``'s
    phi = 0.80, sigma/sigma0 = 10 condition, ``draws`` (8) noise draws each (2720 graphs from
    the 340 frames that flow), split 80/20 by start; one DeepGCN (paper inputs, ``conf/model/deepgcn_gap``) per level and
    one on the mixture (a frame's level rotates over the draws).  Test: the phi = 0.70 ... 0.80
    test starts (seeds 1000-1003, disjoint from training), one draw each, at the model's level
    (the mixture model at every level).  Models: ``deepgcn``, ``gap_exact`` (the simulator's
    rule on the noisy positions), ``gap_fitted`` (overlap thresholds per size pair fitted on the
    level's training graphs), ``majority`` and ``features_mlp`` (:class:`FeatureMLP` on
    hand-made per-particle neighbourhood features: no message passing).
``edges``
    Edge level: every pair in the lubrication range (each undirected pair once), label = the
    pair is in frictional contact (sticking or sliding).  Clean and at every noise level, on the
    noise study's training (one draw) and test graphs.  Models: ``gap_exact`` (the pair rule
    F_N > F0 on the noisy overlap), ``gap_fitted`` (one overlap threshold per size pair fitted
    by pair MCC), ``majority``, ``features_mlp`` (MLP on hand-made pair features) and
    ``deepgcn``: the same pair MLP given also the node logits of both endpoints from the noise
    study's mixture DeepGCN (clean: ``phi_sigma``'s phi = 0.80 paper model); its
    ``model_dir`` is that DeepGCN's folder; the pair head itself is not saved.
``sliding``
    Of the pairs in frictional contact in the clean simulation (that are edges of the noisy
    graph), label = the contact slides (state 3) rather than sticks (2); rows carry
    ``edge_target = "sliding"``.  No geometric rule decides this, even on clean positions.
    Same data, levels and node models as ``edges``; models ``gap_fitted`` (a contact slides
    below its size pair's overlap threshold), ``majority``, ``features_mlp``, ``deepgcn``.
``future``
    From the configuration at strain gamma predict the node labels at gamma + delta_strain:
    delta_strain = 0.05 and 0.2 from the cached steady runs (a frame every 0.05), 0.01 from a
    condition sampled with a frame every 0.01 (4 training starts x 30 frames, 2 test starts);
    train at phi = 0.80, test at phi = 0.76 and 0.80, sigma/sigma0 = 10 and 100.  Models:
    ``deepgcn`` (paper inputs), ``persistence`` (the labels at gamma), ``rule_now``
    (``gap_exact`` on the positions at gamma), ``majority``, ``features_mlp``.
``size``
    The N = 400 models of ``phi_sigma`` (phi = 0.70, sigma/sigma0 = 10, paper and engineered
    inputs) and the baselines fitted on their training split, tested at N = 400, 1600 and 6400
    (same phi, stress, friction); ``cost.json`` and ``summary.md`` give the simulator's CPU
    seconds per configuration and the predictor's wall seconds per configuration at each size.

``--scale smoke`` runs the same code on a tiny grid (N = 40, a few frames, 2 epochs) for tests.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import re
import shutil
import sys
import time
from pathlib import Path

import numpy as np
import torch
from hydra.utils import instantiate
from joblib import Parallel, delayed
from omegaconf import OmegaConf

from fcn_env.fileio import sha256_file
from fcn_gnn import beyond_specs as specs
from fcn_gnn.baselines import Persistence, as_numpy, make_baselines
from fcn_gnn.beyond_report import read_records, write_doc, write_study_outputs
from fcn_gnn.beyond_specs import PAIR_STUDIES, STUDY_NAMES, data_study
from fcn_gnn.datamodule import augment_half_turn
from fcn_gnn.dataset import FCNDataset, split_train_val
from fcn_gnn.edge_models import EdgeFitted, EdgeMajority, EdgeRule, pair_scores
from fcn_gnn.evaluate import start_groups
from fcn_gnn.features import FeatureMLP
from fcn_gnn.fit import fit, seed_everything
from fcn_gnn.io import read_run
from fcn_gnn.metrics import binary_metrics
from fcn_gnn.predict import FCNPredictor, save_model
from fcn_gnn.schema import graph_kwargs, validate
from fcn_gnn.studies import Condition, check_disjoint
from fcn_gnn.study import (
    StudyError,
    _atomic_json,
    _hash_in,
    _jammed,
    _model_complete,
    _paths,
    _rel,
    _row,
    _setup_logging,
    compose_train_cfg,
    config_hash,
    config_hashes,
    job_done,
    results_lock,
)

log = logging.getLogger("fcn_gnn.study.beyond")

__all__ = ["STUDY_NAMES", "TEST_NOISE_SEED", "condition_graphs", "main", "node_scores", "run",
           "study_jobs"]

ROOT = Path(__file__).resolve().parents[1]
#: trainer overrides of the DeepGCNs trained here (the noise study's 2000 graphs per model
#: make an epoch 5x longer than a paper study's; the cap is part of the job's config hash)
TRAIN_OVERRIDES = {"full": ["trainer.max_epochs=40", "trainer.patience=8"],
                   "smoke": ["trainer.max_epochs=2", "trainer.checkpoint_every=1"]}
#: the noise study's other levels (not the goal level 1e-2 nor the mixture): a shorter cap
#: so that every level gets a model on two shared cores (docs/beyond.md says so)
SHORT_TRAINING = ("trainer.max_epochs=15", "trainer.patience=5")
TEST_NOISE_SEED = 10_000


# ---------------------------------------------------------------------------- helpers
def _relp(p) -> str:
    """``p`` relative to the repository (as recorded in rows and job hashes)."""
    return _rel(Path(p))


def condition_graphs(cond, cache_dir, noise_sigma=0.0, noise_seed=0, gkw=None):
    """``(graphs, jammed)`` of a condition (sampled into the cache if missing) with Gaussian
    position noise of std ``noise_sigma`` (units of a; draw ``noise_seed``); ``gkw``: graph
    settings (default: the paper's inputs)."""
    paths = _paths(cond, cache_dir, True)
    jammed = _jammed(paths)[0]
    gkw = dict(gkw or {"node_features": "radius", "edge_features": "paper"})
    ds = FCNDataset.from_runs(paths, name=cond.name, allow_empty=True, noise_sigma=noise_sigma,
                              noise_seed=noise_seed, **gkw)
    return ds.graphs, jammed


def _params(cond, **extra) -> dict:
    out = {k: float(cond.sim[k]) for k in ("phi", "stress", "mu_s", "mu_r")}
    out.update(extra)
    return out


def _beyond_row(train_p, test_p, model, m, n_particles, n_train, jammed, model_dir, level,
                inputs="paper"):
    """A summary row of the paper studies' keys plus ``level`` and ``mcc_ci``."""
    r = _row(train_p, test_p, inputs, model, m, n_particles, n_train, jammed, model_dir)
    r["level"] = level
    r["mcc_ci"] = None if m is None else m["mcc_ci"]
    return r


def node_scores(preds, graphs) -> dict:
    """Metrics of node predictions against the graphs' labels, with ``mcc_ci``; both
    intervals resample the graphs' independent starts (:func:`fcn_gnn.metrics.binary_metrics`)."""
    return binary_metrics([as_numpy(g.y) > 0.5 for g in graphs], preds,
                          groups=start_groups(graphs), mcc_ci=True)


def _cfg(scale, extra=()):
    cfg = compose_train_cfg("paper", ["trainer.tensorboard=false", "trainer.progress=false",
                                      *TRAIN_OVERRIDES[scale], *extra])
    return OmegaConf.to_container(cfg, resolve=True)


def _model_meta(model_dir: Path) -> dict:
    """The ``meta`` of a model folder's ``model.json`` ({} if unreadable)."""
    try:
        return json.loads((Path(model_dir) / "model.json").read_text()).get("meta", {})
    except (OSError, ValueError, AttributeError):
        return {}


def _reusable(model_dir: Path, chash, data_key: str) -> bool:
    """A complete model folder trained with config hash ``chash`` (a str or the tuple of
    :func:`fcn_gnn.study.config_hashes`) on data of cache key ``data_key`` (both recorded in
    its meta; a folder without them predates the record)."""
    meta = _model_meta(model_dir)
    return (_model_complete(model_dir) and _hash_in(meta.get("config_hash"), chash)
            and meta.get("data_key") == data_key)


def _train(cfg_plain, graphs, run_dir, model_dir, meta, data_key: str):
    """Train (resume, or reload a complete folder made with this config from data of cache key
    ``data_key``) a DeepGCN on ``graphs``; returns ``(model, fit info, n_train, cpu_s,
    wall_s)``.  A folder or checkpoints of another config or other data are discarded, so a
    resampled condition is trained again."""
    cfg = validate(OmegaConf.create(cfg_plain))
    c0, w0 = time.process_time(), time.perf_counter()
    tr, va = split_train_val(graphs, cfg.data.val_fraction, cfg.data.split_seed,
                             cfg.data.split_by)
    if cfg.data.half_turn_augment:

        tr = augment_half_turn(tr, graph_kwargs(cfg))
    run_dir, model_dir = Path(run_dir), Path(model_dir)
    chash, legacy = config_hashes(cfg_plain)
    stamp, stamp_val = run_dir / "config_hash", f"{chash} {data_key}"
    if _reusable(model_dir, (chash, legacy), data_key):
        return (FCNPredictor.load(model_dir).model, {"reloaded": True}, len(tr),
                time.process_time() - c0, time.perf_counter() - w0)

    shutil.rmtree(model_dir, ignore_errors=True)  # of another config or other data
    if stamp.is_file() and stamp.read_text().strip() not in (stamp_val, f"{legacy} {data_key}"):
        shutil.rmtree(run_dir / "checkpoints", ignore_errors=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    stamp.write_text(stamp_val + "\n")
    seed_everything(int(cfg.seed), bool(cfg.trainer.deterministic))
    model = instantiate(cfg.model, node_dim=int(tr[0].x.shape[1]),
                        edge_dim=int(tr[0].edge_attr.shape[1]))
    if getattr(model, "standardize", False):
        model.fit_scaler(tr)
    OmegaConf.set_struct(cfg, False)
    cfg.trainer.resume = "auto"
    info = fit(model, tr, va, cfg.trainer, run_dir, int(cfg.seed), torch.device("cpu"),
               json.dumps(cfg_plain))
    info = {k: v for k, v in info.items() if k != "history"}
    save_model(model_dir, model, graph_kwargs=graph_kwargs(cfg),
               meta={**meta, "config_hash": chash, "data_key": data_key,
                     "n_train_graphs": len(tr), "n_val_graphs": len(va),
                     "best_epoch": info["best_epoch"], "epochs_run": info["epochs_run"]})
    return model, info, len(tr), time.process_time() - c0, time.perf_counter() - w0


def _predict(model, graphs):
    pred = model if isinstance(model, FCNPredictor) else FCNPredictor(model, {})
    return pred.predict_graphs(graphs)


def _level_key(level) -> str:
    return "mix" if level == "mix" or isinstance(level, (list, tuple)) else f"{level:g}"


# ---------------------------------------------------------------------------- jobs
def _noise_data_key(sp) -> str:
    """Identity of a noise model's training data: the frames' cache key and the draws made of
    them (another number of draws, or other levels for the mixture, is other data)."""
    levels = ",".join(f"{x:g}" for x in sp["levels"])
    return f"{sp['train'].data_key()}|draws={sp['draws']}|levels={levels}"


def _job_noise(job) -> dict:
    """One DeepGCN (and the baselines) trained at one noise level (or the mixture)."""
    sp, cache, level = job["spec"], job["cache_dir"], job["level"]
    levels = list(sp["levels"])
    c0, w0 = time.process_time(), time.perf_counter()
    graphs = []
    for d in range(sp["draws"]):
        sig = levels[d % len(levels):] + levels[:d % len(levels)] if level == "mix" else level
        graphs += condition_graphs(sp["train"], cache, sig, d)[0]
    data_cpu = time.process_time() - c0
    train_sigma = levels if level == "mix" else float(level)
    # trained before the test data are read: a test condition still being sampled (by another
    # process: the cache's locks serialise) does not hold the training up
    model, info, n_tr, t_cpu, t_wall = _train(
        job["cfg"], graphs, job["run_dir"], job["model_dir"],
        {"study": "noise", "train_condition": sp["train"].name,
         "train": _params(sp["train"], noise_sigma=train_sigma), "noise_draws": sp["draws"]},
        _noise_data_key(sp))
    c1 = time.process_time()
    tests = {}
    for lev in (levels if level == "mix" else [level]):
        for c in sp["tests"]:
            tests[(c.name, lev)] = (c, *condition_graphs(c, cache, lev, TEST_NOISE_SEED))
    data_cpu += time.process_time() - c1
    c2 = time.process_time()
    cfg = OmegaConf.create(job["cfg"])
    tr, _ = split_train_val(graphs, cfg.data.val_fraction, cfg.data.split_seed,
                            cfg.data.split_by)
    base = make_baselines(["gap_exact", "gap_fitted", "majority"], tr)
    base["features_mlp"] = FeatureMLP("node").fit(graphs)
    rows = []
    tp = _params(sp["train"], noise_sigma=train_sigma)
    for (_, lev), (c, g, jammed) in tests.items():
        preds = {"deepgcn": _predict(model, g) if g else None}
        preds.update({k: [b.predict(x) for x in g] for k, b in base.items()})
        for m, p in preds.items():
            met = None if (jammed or not g) else node_scores(p, g)
            rows.append(_beyond_row(tp, _params(c, noise_sigma=float(lev)), m, met,
                                    c.sim["n_particles"], n_tr, jammed or not g,
                                    _relp(job["model_dir"]), "node"))
    cost = {"graphs_cpu_s": data_cpu, "training_cpu_s": t_cpu, "training_wall_s": t_wall,
            "evaluation_cpu_s": time.process_time() - c2,
            "features_mlp_fit_cpu_s": base["features_mlp"].info["fit_cpu_s"],
            "wall_s": time.perf_counter() - w0}
    return {"rows": rows, "fit": info, "cost": cost, "n_graphs_built": len(graphs)}


def _job_edges(job) -> dict:
    """Pair-level models at one noise level (0 = clean) of the pair target ``job["target"]``
    (the edges study: frictional or not; the sliding study: sliding or sticking, of the
    frictional contacts)."""
    sp, cache, level = job["spec"], job["cache_dir"], float(job["level"])
    target = job.get("target", "frictional")
    c0, w0 = time.process_time(), time.perf_counter()
    node = FCNPredictor.load(job["node_model"])
    graphs = condition_graphs(sp["train"], cache, level, 0)[0]
    cfg = OmegaConf.create(job["cfg"])
    tr, _ = split_train_val(graphs, cfg.data.val_fraction, cfg.data.split_seed,
                            cfg.data.split_by)
    cache_logits = {}

    def node_logits(g):
        key = id(g)
        if key not in cache_logits:
            cache_logits[key] = node.logits_graphs([g])[0]
        return cache_logits[key]

    models = {"gap_exact": EdgeRule()} if target == "frictional" else {}
    models.update({"gap_fitted": EdgeFitted(target), "majority": EdgeMajority(target),
                   "features_mlp": FeatureMLP("edge", target=target),
                   "deepgcn": FeatureMLP("edge", node_extra=node_logits, target=target)})
    for k, m in models.items():  # the MLPs split off their own validation starts
        m.fit(graphs if k in ("features_mlp", "deepgcn") else tr)
    fit_cpu = time.process_time() - c0
    c2 = time.process_time()
    rows = []
    tp = _params(sp["train"], noise_sigma=level)
    for c in sp["tests"]:
        g, jammed = condition_graphs(c, cache, level, TEST_NOISE_SEED)
        for m, b in models.items():
            met = (None if (jammed or not g)
                   else pair_scores([b.predict(x) for x in g], g, target))
            rows.append(_beyond_row(tp, _params(c, noise_sigma=level), m, met, c.sim["n_particles"],
                                    len(tr), jammed or not g, _relp(job["node_model"]), "edge"))
            if target != "frictional":
                rows[-1]["edge_target"] = target
        cache_logits.clear()
    cost = {"fit_cpu_s": fit_cpu, "evaluation_cpu_s": time.process_time() - c2,
            "wall_s": time.perf_counter() - w0}
    return {"rows": rows, "cost": cost,
            "fit": {k: models[k].info for k in ("features_mlp", "deepgcn")}}


def _future_pairs(graphs, k):
    """Graphs at frame f with the node labels of frame f + k of the same run (``y``) and their
    own labels (``y_now``)."""
    by_run = {}
    for g in graphs:
        by_run.setdefault(int(g.seed.item()), {})[int(g.frame.item())] = g
    out = []
    for frames in by_run.values():
        for f, g in sorted(frames.items()):
            if f + k in frames:
                h = g.clone()
                h.y_now = g.y.clone()
                h.y = frames[f + k].y.clone()
                out.append(h)
    return out


def _job_future(job) -> dict:


    train_c, tests, k = job["train"], job["tests"], int(job["k"])
    dg = float(job["delta_strain"])
    c0, w0 = time.process_time(), time.perf_counter()
    graphs = _future_pairs(condition_graphs(train_c, job["cache_dir"])[0], k)
    tp = _params(train_c, delta_strain=dg)
    base = {"persistence": Persistence()}  # needs no training
    if graphs:
        model, info, n_tr, t_cpu, t_wall = _train(
            job["cfg"], graphs, job["run_dir"], job["model_dir"],
            {"study": "future", "train_condition": train_c.name, "delta_strain": dg,
             "train": tp}, train_c.data_key())
        c2 = time.process_time()
        cfg = OmegaConf.create(job["cfg"])
        tr, _ = split_train_val(graphs, cfg.data.val_fraction, cfg.data.split_seed,
                                cfg.data.split_by)
        base.update({"rule_now": make_baselines(["gap_exact"], tr)["gap_exact"],
                     "majority": make_baselines(["majority"], tr)["majority"],
                     "features_mlp": FeatureMLP("node").fit(graphs)})
        mdir = _relp(job["model_dir"])
    else:  # every training start shear-jammed before two frames k apart

        shutil.rmtree(job["model_dir"], ignore_errors=True)  # a model of earlier data
        model, info, n_tr, mdir = None, {"untrainable": True}, 0, None
        log.warning("future/%s: no training pairs (every start of %s shear-jammed): "
                    "untrainable, only persistence is evaluated", job["key"], train_c.name)
    rows = []
    for c in tests:
        raw, jammed = condition_graphs(c, job["cache_dir"])
        g = _future_pairs(raw, k)
        preds = {} if model is None else {"deepgcn": _predict(model, g) if g else None}
        preds.update({n: [b.predict(x) for x in g] for n, b in base.items()})
        for m, p in preds.items():
            met = None if (jammed or not g) else node_scores(p, g)
            rows.append(_beyond_row(tp, _params(c, delta_strain=dg), m, met, c.sim["n_particles"],
                                    n_tr, jammed or not g, mdir, "node"))
    if model is None:
        return {"rows": rows, "fit": info, "cost": {"wall_s": time.perf_counter() - w0}}
    cost = {"training_cpu_s": t_cpu, "training_wall_s": t_wall,
            "graphs_cpu_s": c2 - c0 - t_cpu, "evaluation_cpu_s": time.process_time() - c2,
            "wall_s": time.perf_counter() - w0}
    return {"rows": rows, "fit": info, "cost": cost}


def _run_cost(cond, cache_dir) -> dict:
    """Simulator CPU seconds of a condition's runs per configuration (frame) and per unit
    strain (warm-up included), from the run files' metadata."""
    cpu = frames = strain = 0.0
    for p in _paths(cond, cache_dir, True):
        meta = read_run(p, frames=False).attrs.get("meta", {})
        cpu += float(meta.get("cpu_time", 0.0))
        s = cond.sampling
        frames += s["n_frames"]
        strain += s["warmup_strain"] + s["n_frames"] * s["frame_interval"]
    return {"runs": len(cond.seeds), "sim_cpu_s": cpu, "sim_cpu_s_per_frame": cpu / frames,
            "sim_cpu_s_per_strain": cpu / strain}


def _job_size(job) -> dict:


    sp, cache = job["spec"], job["cache_dir"]
    w0 = time.perf_counter()
    if job.get("train_model"):  # smoke scale: a tiny model of our own
        graphs = condition_graphs(sp["train"], cache)[0]
        _train(job["cfg"], graphs, job["run_dir"], job["model_dir"],
               {"study": "size", "train_condition": sp["train"].name}, sp["train"].data_key())
    pred = FCNPredictor.load(job["model_dir"])
    gkw = dict(pred.graph_kwargs)
    inputs = pred.meta.get("inputs", "paper")
    train_graphs = condition_graphs(sp["train"], cache, gkw=gkw)[0]
    cfg = OmegaConf.create(job["cfg"])
    tr, _ = split_train_val(train_graphs, cfg.data.val_fraction, cfg.data.split_seed,
                            cfg.data.split_by)
    base = make_baselines(["gap_exact", "gap_fitted", "majority"], tr)
    rows, per_size = [], {}
    tp = _params(sp["train"])
    for c in sp["tests"]:
        g, jammed = condition_graphs(c, cache, gkw=gkw)
        preds = {"deepgcn": pred.predict_graphs(g, batch_size=1) if g else None}
        preds.update({n: [b.predict(x) for x in g] for n, b in base.items()})
        n = int(c.sim["n_particles"])
        for m, p in preds.items():
            met = None if (jammed or not g) else node_scores(p, g)
            r = _beyond_row(tp, _params(c, n_particles=n), m, met, n, len(tr), jammed or not g,
                            _relp(job["model_dir"]), "node", inputs=inputs)
            rows.append(r)
        # predictor cost per configuration: positions -> labels (graph building included)
        times = []
        for p in _paths(c, cache, True)[:2]:
            for fr in read_run(p).frames[:3]:
                t = time.perf_counter()
                pred.predict(fr.positions, fr.radii, fr.box, fr.shift)
                times.append(time.perf_counter() - t)
        per_size[str(n)] = {**_run_cost(c, cache), "predict_wall_s_per_config":
                            float(np.median(times)), "predict_calls": len(times)}
    return {"rows": rows, "cost": {"wall_s": time.perf_counter() - w0, "per_size": per_size}}


_JOBS = {"noise": _job_noise, "edges": _job_edges, "sliding": _job_edges,
         "future": _job_future, "size": _job_size}


def _run_job(job) -> dict:


    _setup_logging(job["log_file"], console=False)
    torch.set_num_threads(1)
    log.info("%s/%s: started", job["study"], job["key"])
    rec = _JOBS[job["study"]](job)
    rec.update({"study": job["study"], "key": job["key"], "config_hash": job["hash"],
                "overrides": list(job.get("overrides", []))})
    mj = Path(job["model_dir"]) / "model.json" if job.get("model_dir") else None
    if mj is not None and mj.is_file():

        rec["model_json_sha256"] = sha256_file(mj)

    _atomic_json(Path(job["rows_path"]), rec)
    log.info("%s/%s: done (%d rows)", job["study"], job["key"], len(rec["rows"]))
    return rec


def _done(job) -> bool:
    try:
        rec = json.loads(Path(job["rows_path"]).read_text())
    except (OSError, ValueError):
        return False
    if rec.get("config_hash") not in (job["hash"], job["legacy_hash"]):
        return False
    if job.get("own_model"):

        if rec.get("fit", {}).get("untrainable"):  # no model to check: its rows say why
            return True
        return job_done(job["rows_path"], job["model_dir"], [],
                        (job["hash"], job["legacy_hash"]))
    if job.get("model_dir"):  # another study's model: done only with that very model

        mj = Path(job["model_dir"]) / "model.json"
        return mj.is_file() and rec.get("model_json_sha256") == sha256_file(mj)
    return True


# ---------------------------------------------------------------------------- the studies
def _data_keys(obj) -> list:
    """Sorted ``condition name=cache key`` of every :class:`~fcn_gnn.studies.Condition` in a
    job's arguments (nested dicts, lists, tuples): part of the job's hash, so a job whose data
    would now be sampled differently (another time-step rule, another protocol) runs again."""
    found = set()

    def walk(o):
        if isinstance(o, Condition):
            found.add(f"{o.name}={o.data_key()}")
        elif isinstance(o, dict):
            for v in o.values():
                walk(v)
        elif isinstance(o, (list, tuple)):
            for v in o:
                walk(v)

    walk(obj)
    return sorted(found)


def study_jobs(study, scale, out, cache_dir, overrides=()) -> list:
    extra = list(overrides)
    cfg = _cfg(scale, extra)
    if cfg["data"]["on_corrupt"] != "raise":  # this runner's sampling does not take it

        raise StudyError(
            f"data.on_corrupt={cfg['data']['on_corrupt']!r} is not taken by python -m "
            "fcn_gnn.beyond (a corrupt cached file stops it, naming the file): delete that "
            "file, or sample it again with python -m fcn_gnn.study NAME "
            "data.on_corrupt=regenerate or python -m fcn_gnn.sample ... on_corrupt=regenerate")
    base = {"study": study, "cache_dir": str(cache_dir), "log_file": str(out / "study.log"),
            "cfg": cfg, "overrides": list(overrides)}
    jobs = []

    def add(key, own_model=True, model_dir=None, cfg_extra=(), **kw):
        # the hash covers kw (but the spec, which is large) and the cache keys of every
        # condition in kw: a spec parameter a job depends on (e.g. the noise draws) goes in
        # kw by name; a Path in kw enters relative to the repository (the same job in another
        # checkout has the same hash)
        c = _cfg(scale, [*extra, *cfg_extra]) if cfg_extra else cfg
        hashed = {**c, "_job": {k: _relp(v) if isinstance(v, Path) else str(v)
                                for k, v in kw.items() if k != "spec"}, "_data": _data_keys(kw)}
        jobs.append({**base, **kw, "cfg": c, "key": key, "own_model": own_model,
                     "model_dir": str(model_dir or out / "models" / key),
                     "run_dir": str(out / "runs" / key),
                     "rows_path": str(out / "rows" / f"{key}.json"),
                     "hash": config_hash(hashed),
                     "legacy_hash": config_hash(hashed, legacy=True)})

    if study in ("noise", *PAIR_STUDIES):
        sp = specs.spec("noise", scale)
        lv = list(sp["levels"])
        if study == "noise":
            # the goal level first, then the mixture, then outwards
            order = sorted(lv, key=lambda s: abs(np.log10(s) - np.log10(1e-2)))
            for lev in [order[0], "mix", *order[1:]]:
                short = scale == "full" and lev not in ("mix", order[0])
                add(f"train_phi{sp['train'].sim['phi']:g}_noise{_level_key(lev)}", spec=sp,
                    level=lev, cfg_extra=SHORT_TRAINING if short else (), draws=sp["draws"],
                    levels=tuple(lv))
        else:
            nmodels = out.parent / "noise" / "models"
            clean = (ROOT / "results/phi_sigma/models/train_phi0.8_stress10__paper"
                     if scale == "full" else nmodels / f"train_phi{sp['train'].sim['phi']:g}"
                                                       f"_noise{sp['levels'][0]:g}")
            mix = nmodels / f"train_phi{sp['train'].sim['phi']:g}_noisemix"
            # clean, then the goal level 1e-2, then outwards (as the noise study)
            for lev in [0.0, *sorted(lv, key=lambda s: abs(np.log10(s) + 2.0))]:
                node = clean if lev == 0.0 else mix
                kw = {} if study == "edges" else {"target": "sliding"}
                add(f"{study}_noise{lev:g}", own_model=False, model_dir=node, spec=sp,
                    level=lev, node_model=Path(node), draws=sp["draws"], levels=tuple(lv),
                    **kw)
    elif study == "future":
        for stress, by_d in specs.spec("future", scale)["by_stress"].items():
            for dg, (tr, te, k) in sorted(by_d.items()):
                add(f"train_phi{tr.sim['phi']:g}_stress{stress:g}_dgamma{dg:g}", train=tr,
                    tests=te, k=k, delta_strain=dg)
    else:
        sp = specs.spec("size", scale)
        if sp["models"] is None:
            add("smoke_paper", spec=sp, train_model=True)
        else:
            for m in sp["models"]:
                add(Path(m).name, own_model=False, model_dir=ROOT / m, spec=sp)
    return jobs


# transitional: remove when scripts/maintenance/rehash_records.py calls study_jobs
_jobs = study_jobs


def run(study: str, scale: str = "full", results_dir="results", cache_dir=None,
        jobs: int = 2, only=None, overrides=(), console: bool = True) -> dict:
    """Run (or complete) one study; returns ``{"rows", "ran", "skipped", "missing"}``.
    ``overrides``: trainer-config overrides (Hydra syntax) of the DeepGCNs trained, e.g.
    ``["model.gap_scale=0.01"]`` (they enter the jobs' config hash: give a variant its own
    ``results_dir``).  The results folder ``results_dir/study`` is locked for the whole run
    (:func:`fcn_gnn.study.results_lock`): a second process on it stops at once with a
    ``StudyError`` naming the folder and the holder's PID."""
    if study not in STUDY_NAMES:
        raise StudyError(f"study {study!r} is unknown: allowed {list(STUDY_NAMES)}")
    if scale not in specs.SCALES:
        raise StudyError(f"--scale {scale!r} is invalid: allowed {list(specs.SCALES)}")
    if isinstance(jobs, bool) or not isinstance(jobs, int) or jobs < 1:
        raise StudyError(f"jobs={jobs!r} is invalid: must be an integer >= 1")
    with results_lock(Path(results_dir) / study):
        return _run(study, scale, results_dir, cache_dir, jobs, only, overrides, console)


def _run(study, scale, results_dir, cache_dir, jobs, only, overrides, console) -> dict:
    """:func:`run` under the results folder's lock (arguments checked there)."""
    cache_dir = Path(cache_dir or os.environ.get("FCN_CACHE", "data/cache"))
    out = Path(results_dir) / study
    (out / "runs").mkdir(parents=True, exist_ok=True)
    (out / "runs" / ".gitignore").write_text("*\n")
    _setup_logging(out / "study.log", console=console)
    t0, c0 = time.perf_counter(), time.process_time()

    check_disjoint(specs.sampled_conditions(data_study(study), scale))
    todo, skipped, missing = [], [], []
    for j in study_jobs(study, scale, out, cache_dir, overrides):
        if only is not None and not re.search(only, j["key"]):
            continue
        if _done(j):
            skipped.append(j["key"])
            continue
        if study in PAIR_STUDIES and not (Path(j["node_model"]) / "model.json").is_file():
            log.warning("%s/%s: node model %s not trained yet (run the noise study): "
                        "skipped", study, j["key"], j["node_model"])
            missing.append(j["key"])
            continue
        todo.append(j)
    log.info("beyond %s (%s): %d jobs to run, %d finished earlier, %d waiting for models",
             study, scale, len(todo), len(skipped), len(missing))
    if todo:
        if jobs == 1 or len(todo) == 1:
            for j in todo:
                _run_job(j)
        else:

            Parallel(n_jobs=min(jobs, len(todo)))(delayed(_run_job)(j) for j in todo)
    rows = write_study_outputs(study, out)
    _write_cost(study, out, {"finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                             "wall_s": time.perf_counter() - t0,
                             "runner_cpu_s": time.process_time() - c0,
                             "jobs_run": [j["key"] for j in todo], "jobs_skipped": skipped},
                cache_dir, scale)
    return {"rows": rows, "ran": [j["key"] for j in todo], "skipped": skipped,
            "missing": missing}


def _records(out: Path) -> list:
    return [json.loads(p.read_text()) for p in sorted((out / "rows").glob("*.json"))]


def _write_cost(study, out, sitting, cache_dir, scale) -> dict:
    path = out / "cost.json"
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        old = {}
    recs = read_records(out)
    jobs = {r["key"]: r["cost"] for r in recs}
    tot = {}
    for k in ("training_cpu_s", "training_wall_s", "evaluation_cpu_s", "graphs_cpu_s",
              "fit_cpu_s", "features_mlp_fit_cpu_s", "wall_s"):
        v = [c[k] for c in jobs.values() if k in c]
        if v:
            tot[k] = float(sum(v))
    data_cpu, seen = 0.0, set()

    for c in specs.sampled_conditions(data_study(study), scale):
        # a condition counts once all its runs are in the cache (nothing is sampled here)
        for p in set(_paths(c, cache_dir, False) or ()) - seen:
            seen.add(p)
            data_cpu += float(read_run(p, frames=False).attrs["meta"].get("cpu_time", 0.0))
    cost = {"study": study, "scale": scale, "totals": tot, "data_cpu_s": data_cpu,
            "data_files": len(seen), "jobs": jobs,
            "sittings": [*old.get("sittings", []), sitting],
            "note": "per job: CPU seconds of the job's process (training includes the graphs "
                    "of its split, evaluation the baselines' fits and all predictions); "
                    "data_cpu_s: simulation CPU recorded in the run files the study reads "
                    "(whoever sampled them; the noise/edges/future studies share phi_sigma's)"}
    _atomic_json(path, cost)
    return cost


# ---------------------------------------------------------------------------- CLI
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m fcn_gnn.beyond",
                                 description="Studies beyond the paper (fcn_gnn/beyond.py).")
    ap.add_argument("study", choices=[*STUDY_NAMES, "docs"],
                    help="a study, or docs: regenerate docs/beyond.md from results/")
    ap.add_argument("--scale", choices=specs.SCALES, default="full")
    ap.add_argument("--results", default="results")
    ap.add_argument("--cache-dir", default=None)
    ap.add_argument("--jobs", type=int, default=2, help="jobs at once (1 torch thread each)")
    ap.add_argument("--only", default=None, help="regular expression on job names")
    ap.add_argument("overrides", nargs="*",
                    help="trainer config overrides of the DeepGCNs trained (Hydra syntax), "
                         "e.g. model.gap_scale=0.01; use another --results for a variant")
    a = ap.parse_intermixed_args(argv)
    if a.study == "docs":
        print(write_doc(a.results))
        return 0
    try:
        res = run(a.study, a.scale, a.results, a.cache_dir, a.jobs, a.only, a.overrides)
    except (StudyError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{len(res['rows'])} rows -> {Path(a.results) / a.study / 'summary.json'} "
          f"(ran {len(res['ran'])}, skipped {len(res['skipped'])}, waiting "
          f"{len(res['missing'])})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
