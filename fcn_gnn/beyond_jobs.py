"""What each job of the studies beyond the paper does (:mod:`fcn_gnn.beyond` lists the jobs
and runs them): read its conditions from the sample cache (with position noise where the study
asks), train its DeepGCN with the one trainer (:mod:`fcn_gnn.trainer`) or load the model it
evaluates, fit the baselines (:mod:`fcn_gnn.baselines`, :mod:`fcn_gnn.edge_models`,
:class:`fcn_gnn.features.FeatureMLP`), score every model on every test condition
(:func:`node_scores`, :func:`fcn_gnn.edge_models.pair_scores`: intervals over independent
starts) and return the job's rows, fit and cost; :func:`run_job` writes them as the job's
record ``rows/<key>.json``.

The job dictionary (made by :func:`fcn_gnn.beyond.study_jobs`) holds ``study``, ``key``,
``cfg`` (the trainer config as a plain dict), ``hash`` / ``legacy_hash``, ``cache_dir``,
``model_dir``, ``run_dir``, ``rows_path``, ``log_file``, ``overrides`` and the study's own
entries (``spec``, ``level``, ``node_model``, ``target``, ``train``, ``tests``, ``k``,
``delta_strain``, ``train_model``).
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
from fcn_common.values import is_real
from fcn_gnn.baselines import Persistence, as_numpy, make_baselines
from fcn_gnn.beyond_report import model_meta
from fcn_gnn.dataset import graph_kwargs, split_train_val
from fcn_gnn.edge_models import EdgeFitted, EdgeMajority, EdgeRule, pair_scores
from fcn_gnn.evaluate import start_groups
from fcn_gnn.features import FeatureMLP
from fcn_gnn.io import read_run
from fcn_gnn.jobs import (
    RULE_VERSION,
    atomic_json,
    condition_graphs,
    condition_jammed,
    condition_paths,
    config_hashes,
    earlier_training,
    hash_in,
    model_complete,
    rel_path,
    stamp_stale,
    summary_row,
    trained_on,
    write_stamp,
)
from fcn_gnn.metrics import binary_metrics
from fcn_gnn.predict import FCNPredictor, save_model
from fcn_gnn.runner import setup_logging
from fcn_gnn.schema import validate
from fcn_gnn.trainer import train_model, training_split

log = logging.getLogger("fcn_gnn.study.beyond")

__all__ = ["JOBS", "TEST_NOISE_SEED", "future_pairs", "load_condition", "node_scores",
           "noise_data_key", "run_job"]

#: noise draw of every test graph (training graphs: draw d of d = 0 ... draws - 1)
TEST_NOISE_SEED = 10_000


# ---------------------------------------------------------------------------- helpers
def load_condition(cond, cache_dir, noise_sigma=0.0, noise_seed=0, gkw=None):
    """``(graphs, jammed)`` of a condition (sampled into the cache if missing) with Gaussian
    position noise of std ``noise_sigma`` (units of a; draw ``noise_seed``); ``gkw``: graph
    settings (default: the paper's inputs); jammed: no start flows
    (:func:`fcn_gnn.jobs.condition_jammed`)."""
    paths = condition_paths(cond, cache_dir, True)
    gkw = dict(gkw or {"node_features": "radius", "edge_features": "paper"})
    graphs = condition_graphs(cond, paths, {**gkw, "noise_sigma": noise_sigma,
                                            "noise_seed": noise_seed})
    return graphs, condition_jammed(paths)[0]


def _params(cond, **extra) -> dict:
    """A row's ``train`` / ``test`` entry: the condition's phi, stress, mu_s, mu_r and
    ``extra``."""
    out = {k: float(cond.sim[k]) for k in ("phi", "stress", "mu_s", "mu_r")}
    out.update(extra)
    return out


def _beyond_row(train_p, test_p, model, m, n_particles, n_train, jammed, model_dir, level,
                inputs="paper"):
    """A summary row of the paper studies' keys plus ``level`` and ``mcc_ci``."""
    r = summary_row(train_p, test_p, inputs, model, m, n_particles, n_train, jammed, model_dir)
    r["level"] = level
    r["mcc_ci"] = None if m is None else m["mcc_ci"]
    return r


def node_scores(preds, graphs) -> dict:
    """Metrics of node predictions against the graphs' labels, with ``mcc_ci``; both
    intervals resample the graphs' independent starts (:func:`fcn_gnn.metrics.binary_metrics`)."""
    return binary_metrics([as_numpy(g.y) > 0.5 for g in graphs], preds,
                          groups=start_groups(graphs), mcc_ci=True)


def _reusable(model_dir: Path, chash, data_key: str) -> bool:
    """A complete model folder trained with config hash ``chash`` (a str or the tuple of
    :func:`fcn_gnn.jobs.config_hashes`) on data of cache key ``data_key`` (both recorded in
    its meta; a folder without them predates the record)."""
    meta = model_meta(model_dir)
    return (model_complete(model_dir) and hash_in(meta.get("config_hash"), chash)
            and meta.get("data_key") == data_key)


def _train(cfg_plain, graphs, run_dir, model_dir, meta, data_key: str, rows_path=None):
    """Train (resume, or reload a complete folder made with this config from data of cache key
    ``data_key``) a DeepGCN on ``graphs`` with the one trainer (:mod:`fcn_gnn.trainer`);
    returns ``(model, fit info, n_train, cpu_s, wall_s)``.  A folder or checkpoints of another
    config or other data are discarded, so a resampled condition is trained again.  A reloaded
    model keeps the fit info and training seconds that the job's rows file ``rows_path``
    recorded for it (:func:`fcn_gnn.jobs.earlier_training`), else its reload time."""
    cfg = validate(OmegaConf.create(cfg_plain))
    c0, w0 = time.process_time(), time.perf_counter()
    tr, va = training_split(cfg, graphs)
    run_dir, model_dir = Path(run_dir), Path(model_dir)
    hashes = config_hashes(cfg_plain)
    # a model trained on another number of graphs than the split gives now: the cache holds
    # other frames under that key (a condition sampled again, whose chaotic trajectories
    # differ), and the job's rows would name a training set the model never saw
    # (fcn_gnn.jobs.job_done refuses such a record): drop it and its checkpoints
    n_old = trained_on(model_dir) if model_complete(model_dir) else None
    other_set = n_old not in (None, len(tr))
    if not other_set and _reusable(model_dir, hashes, data_key):
        fit, c = earlier_training(rows_path, model_dir) if rows_path else ({"reloaded": True}, {})
        cpu, wall = c.get("training_cpu_s"), c.get("training_wall_s")
        if not (is_real(cpu) and is_real(wall)):
            cpu, wall = time.process_time() - c0, time.perf_counter() - w0
        return FCNPredictor.load(model_dir).model, fit, len(tr), float(cpu), float(wall)
    shutil.rmtree(model_dir, ignore_errors=True)  # of another config, data or training set
    if other_set:
        log.warning("%s: the model was trained on %d graphs and the training data now give "
                    "%d: training afresh", model_dir.name, n_old, len(tr))
    if other_set or stamp_stale(run_dir, hashes, data_key):
        shutil.rmtree(run_dir / "checkpoints", ignore_errors=True)
    write_stamp(run_dir, hashes[0], data_key)
    model, info = train_model(cfg, tr, va, run_dir, torch.device("cpu"), resume="auto",
                              config_json=json.dumps(cfg_plain))
    info = {k: v for k, v in info.items() if k != "history"}
    save_model(model_dir, model, graph_kwargs=graph_kwargs(cfg),
               meta={**meta, "config_hash": hashes[0], "data_key": data_key,
                     "n_train_graphs": len(tr), "n_val_graphs": len(va),
                     "best_epoch": info["best_epoch"], "epochs_run": info["epochs_run"]})
    return model, info, len(tr), time.process_time() - c0, time.perf_counter() - w0


def _predict(model, graphs):
    """Node predictions of a model (or predictor) on graphs."""
    pred = model if isinstance(model, FCNPredictor) else FCNPredictor(model, {})
    return pred.predict_graphs(graphs)


# ---------------------------------------------------------------------------- jobs
def noise_data_key(sp) -> str:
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
        graphs += load_condition(sp["train"], cache, sig, d)[0]
    data_cpu = time.process_time() - c0
    train_sigma = levels if level == "mix" else float(level)
    # trained before the test data are read: a test condition still being sampled (by another
    # process: the cache's locks serialise) does not hold the training up
    model, info, n_tr, t_cpu, t_wall = _train(
        job["cfg"], graphs, job["run_dir"], job["model_dir"],
        {"study": "noise", "train_condition": sp["train"].name,
         "train": _params(sp["train"], noise_sigma=train_sigma), "noise_draws": sp["draws"]},
        noise_data_key(sp), job["rows_path"])
    c1 = time.process_time()
    tests = {}
    for lev in (levels if level == "mix" else [level]):
        for c in sp["tests"]:
            tests[(c.name, lev)] = (c, *load_condition(c, cache, lev, TEST_NOISE_SEED))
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
                                    rel_path(job["model_dir"]), "node"))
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
    graphs = load_condition(sp["train"], cache, level, 0)[0]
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
        g, jammed = load_condition(c, cache, level, TEST_NOISE_SEED)
        for m, b in models.items():
            met = (None if (jammed or not g)
                   else pair_scores([b.predict(x) for x in g], g, target))
            rows.append(_beyond_row(tp, _params(c, noise_sigma=level), m, met, c.sim["n_particles"],
                                    len(tr), jammed or not g, rel_path(job["node_model"]), "edge"))
            if target != "frictional":
                rows[-1]["edge_target"] = target
        cache_logits.clear()
    cost = {"fit_cpu_s": fit_cpu, "evaluation_cpu_s": time.process_time() - c2,
            "wall_s": time.perf_counter() - w0}
    return {"rows": rows, "cost": cost,
            "fit": {k: models[k].info for k in ("features_mlp", "deepgcn")}}


def future_pairs(graphs, k):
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
    """A DeepGCN (and the baselines) predicting the labels ``k`` frames (``delta_strain``)
    later; persistence alone when no training start has two frames ``k`` apart."""
    train_c, tests, k = job["train"], job["tests"], int(job["k"])
    dg = float(job["delta_strain"])
    c0, w0 = time.process_time(), time.perf_counter()
    graphs = future_pairs(load_condition(train_c, job["cache_dir"])[0], k)
    graphs_cpu = time.process_time() - c0  # not c2 - c0 - t_cpu: t_cpu may be carried over
    tp = _params(train_c, delta_strain=dg)
    base = {"persistence": Persistence()}  # needs no training
    if graphs:
        model, info, n_tr, t_cpu, t_wall = _train(
            job["cfg"], graphs, job["run_dir"], job["model_dir"],
            {"study": "future", "train_condition": train_c.name, "delta_strain": dg,
             "train": tp}, train_c.data_key(), job["rows_path"])
        c2 = time.process_time()
        cfg = OmegaConf.create(job["cfg"])
        tr, _ = split_train_val(graphs, cfg.data.val_fraction, cfg.data.split_seed,
                                cfg.data.split_by)
        base.update({"rule_now": make_baselines(["gap_exact"], tr)["gap_exact"],
                     "majority": make_baselines(["majority"], tr)["majority"],
                     "features_mlp": FeatureMLP("node").fit(graphs)})
        mdir = rel_path(job["model_dir"])
    else:  # every training start shear-jammed before two frames k apart
        shutil.rmtree(job["model_dir"], ignore_errors=True)  # a model of earlier data
        model, info, n_tr, mdir = None, {"untrainable": True}, 0, None
        log.warning("future/%s: no training pairs (every start of %s shear-jammed): "
                    "untrainable, only persistence is evaluated", job["key"], train_c.name)
    rows = []
    for c in tests:
        raw, jammed = load_condition(c, job["cache_dir"])
        g = future_pairs(raw, k)
        preds = {} if model is None else {"deepgcn": _predict(model, g) if g else None}
        preds.update({n: [b.predict(x) for x in g] for n, b in base.items()})
        for m, p in preds.items():
            met = None if (jammed or not g) else node_scores(p, g)
            rows.append(_beyond_row(tp, _params(c, delta_strain=dg), m, met, c.sim["n_particles"],
                                    n_tr, jammed or not g, mdir, "node"))
    if model is None:
        return {"rows": rows, "fit": info, "cost": {"wall_s": time.perf_counter() - w0}}
    cost = {"training_cpu_s": t_cpu, "training_wall_s": t_wall,
            "graphs_cpu_s": graphs_cpu, "evaluation_cpu_s": time.process_time() - c2,
            "wall_s": time.perf_counter() - w0}
    return {"rows": rows, "fit": info, "cost": cost}


def _run_cost(cond, cache_dir) -> dict:
    """Simulator CPU seconds of a condition's runs per configuration (frame) and per unit
    strain (warm-up included), from the run files' metadata."""
    cpu = frames = strain = 0.0
    for p in condition_paths(cond, cache_dir, True):
        meta = read_run(p, frames=False).attrs.get("meta", {})
        cpu += float(meta.get("cpu_time", 0.0))
        s = cond.sampling
        frames += s["n_frames"]
        strain += s["warmup_strain"] + s["n_frames"] * s["frame_interval"]
    return {"runs": len(cond.seeds), "sim_cpu_s": cpu, "sim_cpu_s_per_frame": cpu / frames,
            "sim_cpu_s_per_strain": cpu / strain}


def _job_size(job) -> dict:
    """phi_sigma's N = 400 model (smoke: one trained here) and the baselines at every N, with
    the simulator's and the predictor's cost per configuration."""
    sp, cache = job["spec"], job["cache_dir"]
    w0 = time.perf_counter()
    if job.get("train_model"):  # smoke scale: a tiny model of our own
        graphs = load_condition(sp["train"], cache)[0]
        _train(job["cfg"], graphs, job["run_dir"], job["model_dir"],
               {"study": "size", "train_condition": sp["train"].name}, sp["train"].data_key())
    pred = FCNPredictor.load(job["model_dir"])
    gkw = dict(pred.graph_kwargs)
    inputs = pred.meta.get("inputs", "paper")
    train_graphs = load_condition(sp["train"], cache, gkw=gkw)[0]
    cfg = OmegaConf.create(job["cfg"])
    tr, _ = split_train_val(train_graphs, cfg.data.val_fraction, cfg.data.split_seed,
                            cfg.data.split_by)
    base = make_baselines(["gap_exact", "gap_fitted", "majority"], tr)
    rows, per_size = [], {}
    tp = _params(sp["train"])
    for c in sp["tests"]:
        g, jammed = load_condition(c, cache, gkw=gkw)
        preds = {"deepgcn": pred.predict_graphs(g, batch_size=1) if g else None}
        preds.update({n: [b.predict(x) for x in g] for n, b in base.items()})
        n = int(c.sim["n_particles"])
        for m, p in preds.items():
            met = None if (jammed or not g) else node_scores(p, g)
            r = _beyond_row(tp, _params(c, n_particles=n), m, met, n, len(tr), jammed or not g,
                            rel_path(job["model_dir"]), "node", inputs=inputs)
            rows.append(r)
        # predictor cost per configuration: positions -> labels (graph building included)
        times = []
        for p in condition_paths(c, cache, True)[:2]:
            for fr in read_run(p).frames[:3]:
                t = time.perf_counter()
                pred.predict(fr.positions, fr.radii, fr.box, fr.shift)
                times.append(time.perf_counter() - t)
        per_size[str(n)] = {**_run_cost(c, cache), "predict_wall_s_per_config":
                            float(np.median(times)), "predict_calls": len(times)}
    return {"rows": rows, "cost": {"wall_s": time.perf_counter() - w0, "per_size": per_size}}


JOBS = {"noise": _job_noise, "edges": _job_edges, "sliding": _job_edges,
         "future": _job_future, "size": _job_size}


def run_job(job) -> dict:
    """Run one job in this process (1 torch thread) and write its record
    ``rows/<key>.json`` (rows, fit, cost, config hash, the SHA-256 of the model's
    ``model.json``): the record marks the job finished (:func:`fcn_gnn.beyond.job_finished`)."""
    setup_logging(job["log_file"], console=False)
    torch.set_num_threads(1)
    log.info("%s/%s: started", job["study"], job["key"])
    rec = JOBS[job["study"]](job)
    # the jammed rule the rows were classified under: without it a record with a jammed row
    # reads as one of rule 1 (fcn_gnn.jobs._old_rule) and its job would run on every call
    rec.update({"study": job["study"], "key": job["key"], "config_hash": job["hash"],
                "overrides": list(job.get("overrides", [])), "rule_version": RULE_VERSION})
    mj = Path(job["model_dir"]) / "model.json" if job.get("model_dir") else None
    if mj is not None and mj.is_file():
        rec["model_json_sha256"] = sha256_file(mj)
    atomic_json(Path(job["rows_path"]), rec)
    log.info("%s/%s: done (%d rows)", job["study"], job["key"], len(rec["rows"]))
    return rec
