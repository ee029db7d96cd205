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
import sys
import time
from pathlib import Path

import numpy as np

from fcn_gnn import beyond_specs as specs
from fcn_gnn.evaluate import start_groups
from fcn_gnn.features import FeatureMLP, pair_index, pair_target
from fcn_gnn.metrics import (
    binary_metrics,
    mcc_from_counts,
    mcc_interval,
)
from fcn_gnn.report import ci_text

log = logging.getLogger("fcn_gnn.study.beyond")

__all__ = ["STUDY_NAMES", "EdgeRule", "EdgeFitted", "EdgeMajority", "run", "main"]

STUDY_NAMES = ("noise", "edges", "sliding", "future", "size")
#: the studies that read the noise study's conditions and node models
_PAIR_STUDIES = ("edges", "sliding")
ROOT = Path(__file__).resolve().parents[1]
#: trainer overrides of the DeepGCNs trained here (the noise study's 2000 graphs per model
#: make an epoch 5x longer than a paper study's; the cap is part of the job's config hash)
TRAIN_OVERRIDES = {"full": ["trainer.max_epochs=40", "trainer.patience=8"],
                   "smoke": ["trainer.max_epochs=2", "trainer.checkpoint_every=1"]}
#: the noise study's other levels (not the goal level 1e-2 nor the mixture): a shorter cap
#: so that every level gets a model on two shared cores (docs/beyond.md says so)
SHORT_TRAINING = ("trainer.max_epochs=15", "trainer.patience=5")
#: row keys beside the paper studies': ``level`` ("node" / "edge"), ``mcc_ci`` (95 % bootstrap
#: interval of the MCC over graphs)
_EXTRA_KEYS = ("level", "mcc_ci")
TEST_NOISE_SEED = 10_000


# ---------------------------------------------------------------------------- edge baselines
def _np(t):
    return t.detach().cpu().numpy() if hasattr(t, "detach") else np.asarray(t)


class EdgeRule:
    """The pair rule: a pair is frictional iff ``F_N > F0`` on its (noisy) overlap with the
    data's contact law (``gap_exact`` at the edge level)."""

    name = "gap_exact"

    def fit(self, graphs):
        return self

    def predict(self, g) -> np.ndarray:
        from fcn_gnn.baselines import _scalar

        p = pair_index(g)
        if not _scalar(g, "frictional"):
            return np.zeros(len(p), dtype=bool)
        ov = _np(g.overlap).astype(np.float64)[p]
        ei = _np(g.edge_index)[:, p]
        k = np.full(ov.shape, _scalar(g, "kn"))
        if _scalar(g, "lfdem"):
            rad = _np(g.radius).astype(np.float64)
            k *= 0.5 * (rad[ei[0]] + rad[ei[1]])
        return (ov > 0.0) & (k * ov > _scalar(g, "F0"))


class EdgeMajority:
    """The training pairs' majority class for every pair (of the pair ``target``,
    :func:`fcn_gnn.features.pair_target`)."""

    name = "majority"

    def __init__(self, target: str = "frictional"):
        self.target = target

    def fit(self, graphs):
        y = np.concatenate([pair_target(g, self.target)[1] for g in graphs])
        self.label = bool(2 * int(y.sum()) > y.size)
        return self

    def predict(self, g) -> np.ndarray:
        return np.full(len(pair_target(g, self.target)[0]), self.label, dtype=bool)


class EdgeFitted:
    """One overlap threshold per size-pair class, fitted on the training pairs by pair MCC
    (coordinate descent over the classes, exact over every candidate cut); per noise level.
    ``target="frictional"``: a pair is frictional above its threshold; ``"sliding"`` (the
    frictional contacts only): a contact slides below it (a weaker normal force caps the
    tangential one lower)."""

    name = "gap_fitted"

    def __init__(self, target: str = "frictional"):
        self.target = target
        self._sign = 1.0 if target == "frictional" else -1.0

    def _pairs(self, g):
        """``(signed overlap, size-pair class, label)`` of the target's pairs (one
        :func:`~fcn_gnn.features.pair_target` lookup)."""
        from fcn_gnn.baselines import GapFitted

        rows, y = pair_target(g, self.target)
        p = pair_index(g)[rows]
        return (self._sign * _np(g.overlap)[p], GapFitted._edge_class(self._gf, g)[p], y)

    def fit(self, graphs):
        from fcn_gnn.baselines import GapFitted, _scalar

        graphs = list(graphs)
        self._gf = GapFitted()
        radii = np.unique(np.round(np.concatenate([_np(g.radius) for g in graphs]), 6))
        self._gf.radii = radii if len(radii) <= self._gf.max_radii else None
        self.thresholds = {}
        for s in sorted({_scalar(g, "noise_sigma") for g in graphs}):
            sub = [g for g in graphs if _scalar(g, "noise_sigma") == s]
            ov, cl, y = (np.concatenate(a) for a in zip(*(self._pairs(g) for g in sub),
                                                         strict=True))
            self.thresholds[s] = self._fit(ov, cl, y, self._gf.n_classes)
        return self

    @staticmethod
    def _fit(ov, cl, y, k):
        thr = np.zeros(k)
        for _ in range(3):
            for c in range(k):
                m = cl == c
                if not m.any():
                    thr[c] = np.inf
                    continue
                o = ~m
                po = ov[o] > thr[cl[o]]
                tp0, fp0 = int(np.sum(po & y[o])), int(np.sum(po & ~y[o]))
                fn0, tn0 = int(np.sum(~po & y[o])), int(np.sum(~po & ~y[o]))
                v, yy = ov[m], y[m]
                order = np.argsort(-v)
                v, yy = v[order], yy[order]
                # cut after the first q pairs (the q largest overlaps predicted frictional)
                tp = np.concatenate([[0], np.cumsum(yy)])
                fp = np.concatenate([[0], np.cumsum(~yy)])
                pos, neg = int(yy.sum()), int((~yy).sum())
                best, best_q = -2.0, 0
                for q in np.unique(np.concatenate([[0, len(v)], np.flatnonzero(
                        np.diff(v) != 0) + 1])):
                    # Python ints: the product of four numpy int64 counts overflows
                    s = mcc_from_counts(int(tp0 + tp[q]), int(fp0 + fp[q]),
                                        int(tn0 + neg - fp[q]), int(fn0 + pos - tp[q]))
                    if s > best + 1e-12:
                        best, best_q = s, q
                thr[c] = np.inf if best_q == 0 else (
                    v[best_q - 1] - 1e-12 if best_q == len(v)
                    else 0.5 * (v[best_q - 1] + v[best_q]))
        return thr

    def predict(self, g) -> np.ndarray:
        from fcn_gnn.baselines import _scalar

        s = _scalar(g, "noise_sigma")
        thr = self.thresholds[min(self.thresholds, key=lambda x: abs(x - s))]
        ov, cl, _ = self._pairs(g)
        return ov > thr[cl]


class _Persistence:
    name = "persistence"

    def fit(self, graphs):
        return self

    def predict(self, g) -> np.ndarray:
        return _np(g.y_now) > 0.5


# ---------------------------------------------------------------------------- helpers
def _rel(p) -> str:
    from fcn_gnn.study import _rel as rel

    return rel(Path(p))


def _graphs(cond, cache_dir, noise_sigma=0.0, noise_seed=0, gkw=None):
    """(graphs, jammed) of a condition (sampled if missing) with noise ``noise_sigma``."""
    from fcn_gnn.dataset import FCNDataset
    from fcn_gnn.study import _jammed, _paths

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


def _row(train_p, test_p, model, m, n_particles, n_train, jammed, model_dir, level,
         inputs="paper"):
    from fcn_gnn.study import _row as paper_row

    r = paper_row(train_p, test_p, inputs, model, m, n_particles, n_train, jammed, model_dir)
    r["level"] = level
    r["mcc_ci"] = None if m is None else m["mcc_ci"]
    return r


def _metrics(labels, preds, graphs=None):
    """Node or pair metrics with ``mcc_ci``; with ``graphs`` both intervals resample their
    independent starts (fcn_gnn.metrics)."""
    groups = start_groups(graphs) if graphs is not None else None
    m = binary_metrics(labels, preds, groups=groups)
    m["mcc_ci"] = mcc_interval(labels, preds, groups=groups)
    return m


def _metrics_node(preds, graphs):
    return _metrics([_np(g.y) > 0.5 for g in graphs], preds, graphs)


def _metrics_edge(preds, graphs, target="frictional"):
    return _metrics([pair_target(g, target)[1] for g in graphs], preds, graphs)


def _cfg(scale, extra=()):
    from omegaconf import OmegaConf

    from fcn_gnn.study import compose_train_cfg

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
    from fcn_gnn.study import _hash_in, _model_complete

    meta = _model_meta(model_dir)
    return (_model_complete(model_dir) and _hash_in(meta.get("config_hash"), chash)
            and meta.get("data_key") == data_key)


def _train(cfg_plain, graphs, run_dir, model_dir, meta, data_key: str):
    """Train (resume, or reload a complete folder made with this config from data of cache key
    ``data_key``) a DeepGCN on ``graphs``; returns ``(model, fit info, n_train, cpu_s,
    wall_s)``.  A folder or checkpoints of another config or other data are discarded, so a
    resampled condition is trained again."""
    import torch
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from fcn_gnn.dataset import split_train_val
    from fcn_gnn.fit import fit, seed_everything
    from fcn_gnn.predict import FCNPredictor, save_model
    from fcn_gnn.schema import graph_kwargs, validate
    from fcn_gnn.study import config_hashes

    cfg = validate(OmegaConf.create(cfg_plain))
    c0, w0 = time.process_time(), time.perf_counter()
    tr, va = split_train_val(graphs, cfg.data.val_fraction, cfg.data.split_seed,
                             cfg.data.split_by)
    if cfg.data.half_turn_augment:
        from fcn_gnn.datamodule import augment_half_turn

        tr = augment_half_turn(tr, graph_kwargs(cfg))
    run_dir, model_dir = Path(run_dir), Path(model_dir)
    chash, legacy = config_hashes(cfg_plain)
    stamp, stamp_val = run_dir / "config_hash", f"{chash} {data_key}"
    if _reusable(model_dir, (chash, legacy), data_key):
        return (FCNPredictor.load(model_dir).model, {"reloaded": True}, len(tr),
                time.process_time() - c0, time.perf_counter() - w0)
    import shutil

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
    from fcn_gnn.predict import FCNPredictor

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
    from omegaconf import OmegaConf

    from fcn_gnn.baselines import make_baselines
    from fcn_gnn.dataset import split_train_val

    sp, cache, level = job["spec"], job["cache_dir"], job["level"]
    levels = list(sp["levels"])
    c0, w0 = time.process_time(), time.perf_counter()
    graphs = []
    for d in range(sp["draws"]):
        sig = levels[d % len(levels):] + levels[:d % len(levels)] if level == "mix" else level
        graphs += _graphs(sp["train"], cache, sig, d)[0]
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
            tests[(c.name, lev)] = (c, *_graphs(c, cache, lev, TEST_NOISE_SEED))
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
            met = None if (jammed or not g) else _metrics_node(p, g)
            rows.append(_row(tp, _params(c, noise_sigma=float(lev)), m, met,
                             c.sim["n_particles"], n_tr, jammed or not g,
                             _rel(job["model_dir"]), "node"))
    cost = {"graphs_cpu_s": data_cpu, "training_cpu_s": t_cpu, "training_wall_s": t_wall,
            "evaluation_cpu_s": time.process_time() - c2,
            "features_mlp_fit_cpu_s": base["features_mlp"].info["fit_cpu_s"],
            "wall_s": time.perf_counter() - w0}
    return {"rows": rows, "fit": info, "cost": cost, "n_graphs_built": len(graphs)}


def _job_edges(job) -> dict:
    """Pair-level models at one noise level (0 = clean) of the pair target ``job["target"]``
    (the edges study: frictional or not; the sliding study: sliding or sticking, of the
    frictional contacts)."""
    from omegaconf import OmegaConf

    from fcn_gnn.dataset import split_train_val
    from fcn_gnn.predict import FCNPredictor

    sp, cache, level = job["spec"], job["cache_dir"], float(job["level"])
    target = job.get("target", "frictional")
    c0, w0 = time.process_time(), time.perf_counter()
    node = FCNPredictor.load(job["node_model"])
    graphs = _graphs(sp["train"], cache, level, 0)[0]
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
        g, jammed = _graphs(c, cache, level, TEST_NOISE_SEED)
        for m, b in models.items():
            met = (None if (jammed or not g)
                   else _metrics_edge([b.predict(x) for x in g], g, target))
            rows.append(_row(tp, _params(c, noise_sigma=level), m, met, c.sim["n_particles"],
                             len(tr), jammed or not g, _rel(job["node_model"]), "edge"))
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
    from omegaconf import OmegaConf

    from fcn_gnn.baselines import make_baselines
    from fcn_gnn.dataset import split_train_val

    train_c, tests, k = job["train"], job["tests"], int(job["k"])
    dg = float(job["delta_strain"])
    c0, w0 = time.process_time(), time.perf_counter()
    graphs = _future_pairs(_graphs(train_c, job["cache_dir"])[0], k)
    tp = _params(train_c, delta_strain=dg)
    base = {"persistence": _Persistence()}  # needs no training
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
        mdir = _rel(job["model_dir"])
    else:  # every training start shear-jammed before two frames k apart
        import shutil

        shutil.rmtree(job["model_dir"], ignore_errors=True)  # a model of earlier data
        model, info, n_tr, mdir = None, {"untrainable": True}, 0, None
        log.warning("future/%s: no training pairs (every start of %s shear-jammed): "
                    "untrainable, only persistence is evaluated", job["key"], train_c.name)
    rows = []
    for c in tests:
        raw, jammed = _graphs(c, job["cache_dir"])
        g = _future_pairs(raw, k)
        preds = {} if model is None else {"deepgcn": _predict(model, g) if g else None}
        preds.update({n: [b.predict(x) for x in g] for n, b in base.items()})
        for m, p in preds.items():
            met = None if (jammed or not g) else _metrics_node(p, g)
            rows.append(_row(tp, _params(c, delta_strain=dg), m, met, c.sim["n_particles"],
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
    from fcn_gnn.io import read_run
    from fcn_gnn.study import _paths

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
    from omegaconf import OmegaConf

    from fcn_gnn.baselines import make_baselines
    from fcn_gnn.dataset import split_train_val
    from fcn_gnn.io import read_run
    from fcn_gnn.predict import FCNPredictor
    from fcn_gnn.study import _paths

    sp, cache = job["spec"], job["cache_dir"]
    w0 = time.perf_counter()
    if job.get("train_model"):  # smoke scale: a tiny model of our own
        graphs = _graphs(sp["train"], cache)[0]
        _train(job["cfg"], graphs, job["run_dir"], job["model_dir"],
               {"study": "size", "train_condition": sp["train"].name}, sp["train"].data_key())
    pred = FCNPredictor.load(job["model_dir"])
    gkw = dict(pred.graph_kwargs)
    inputs = pred.meta.get("inputs", "paper")
    train_graphs = _graphs(sp["train"], cache, gkw=gkw)[0]
    cfg = OmegaConf.create(job["cfg"])
    tr, _ = split_train_val(train_graphs, cfg.data.val_fraction, cfg.data.split_seed,
                            cfg.data.split_by)
    base = make_baselines(["gap_exact", "gap_fitted", "majority"], tr)
    rows, per_size = [], {}
    tp = _params(sp["train"])
    for c in sp["tests"]:
        g, jammed = _graphs(c, cache, gkw=gkw)
        preds = {"deepgcn": pred.predict_graphs(g, batch_size=1) if g else None}
        preds.update({n: [b.predict(x) for x in g] for n, b in base.items()})
        n = int(c.sim["n_particles"])
        for m, p in preds.items():
            met = None if (jammed or not g) else _metrics_node(p, g)
            r = _row(tp, _params(c, n_particles=n), m, met, n, len(tr), jammed or not g,
                     _rel(job["model_dir"]), "node", inputs=inputs)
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
    import torch

    from fcn_gnn.study import _setup_logging

    _setup_logging(job["log_file"], console=False)
    torch.set_num_threads(1)
    log.info("%s/%s: started", job["study"], job["key"])
    rec = _JOBS[job["study"]](job)
    rec.update({"study": job["study"], "key": job["key"], "config_hash": job["hash"],
                "overrides": list(job.get("overrides", []))})
    mj = Path(job["model_dir"]) / "model.json" if job.get("model_dir") else None
    if mj is not None and mj.is_file():
        from fcn_env.fileio import sha256_file

        rec["model_json_sha256"] = sha256_file(mj)
    from fcn_gnn.study import _atomic_json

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
        from fcn_gnn.study import job_done

        if rec.get("fit", {}).get("untrainable"):  # no model to check: its rows say why
            return True
        return job_done(job["rows_path"], job["model_dir"], [],
                        (job["hash"], job["legacy_hash"]))
    if job.get("model_dir"):  # another study's model: done only with that very model
        from fcn_env.fileio import sha256_file

        mj = Path(job["model_dir"]) / "model.json"
        return mj.is_file() and rec.get("model_json_sha256") == sha256_file(mj)
    return True


# ---------------------------------------------------------------------------- the studies
def _data_keys(obj) -> list:
    """Sorted ``condition name=cache key`` of every :class:`~fcn_gnn.studies.Condition` in a
    job's arguments (nested dicts, lists, tuples): part of the job's hash, so a job whose data
    would now be sampled differently (another time-step rule, another protocol) runs again."""
    from fcn_gnn.studies import Condition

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


def _jobs(study, scale, out, cache_dir, overrides=()) -> list:
    from fcn_gnn.study import config_hash

    extra = list(overrides)
    cfg = _cfg(scale, extra)
    if cfg["data"]["on_corrupt"] != "raise":  # this runner's sampling does not take it
        from fcn_gnn.study import StudyError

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
        hashed = {**c, "_job": {k: _rel(v) if isinstance(v, Path) else str(v)
                                for k, v in kw.items() if k != "spec"}, "_data": _data_keys(kw)}
        jobs.append({**base, **kw, "cfg": c, "key": key, "own_model": own_model,
                     "model_dir": str(model_dir or out / "models" / key),
                     "run_dir": str(out / "runs" / key),
                     "rows_path": str(out / "rows" / f"{key}.json"),
                     "hash": config_hash(hashed),
                     "legacy_hash": config_hash(hashed, legacy=True)})

    if study in ("noise", *_PAIR_STUDIES):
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


def run(study: str, scale: str = "full", results_dir="results", cache_dir=None,
        jobs: int = 2, only=None, overrides=(), console: bool = True) -> dict:
    """Run (or complete) one study; returns ``{"rows", "ran", "skipped", "missing"}``.
    ``overrides``: trainer-config overrides (Hydra syntax) of the DeepGCNs trained, e.g.
    ``["model.gap_scale=0.01"]`` (they enter the jobs' config hash: give a variant its own
    ``results_dir``).  The results folder ``results_dir/study`` is locked for the whole run
    (:func:`fcn_gnn.study.results_lock`): a second process on it stops at once with a
    ``StudyError`` naming the folder and the holder's PID."""
    from fcn_gnn.study import StudyError, results_lock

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
    import re

    from fcn_gnn.study import _setup_logging

    cache_dir = Path(cache_dir or os.environ.get("FCN_CACHE", "data/cache"))
    out = Path(results_dir) / study
    (out / "runs").mkdir(parents=True, exist_ok=True)
    (out / "runs" / ".gitignore").write_text("*\n")
    _setup_logging(out / "study.log", console=console)
    t0, c0 = time.perf_counter(), time.process_time()
    from fcn_gnn.studies import check_disjoint

    check_disjoint(specs.sampled_conditions(_data_study(study), scale))
    todo, skipped, missing = [], [], []
    for j in _jobs(study, scale, out, cache_dir, overrides):
        if only is not None and not re.search(only, j["key"]):
            continue
        if _done(j):
            skipped.append(j["key"])
            continue
        if study in _PAIR_STUDIES and not (Path(j["node_model"]) / "model.json").is_file():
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
            from joblib import Parallel, delayed

            Parallel(n_jobs=min(jobs, len(todo)))(delayed(_run_job)(j) for j in todo)
    rows = write_outputs(study, out, scale, cache_dir)
    _write_cost(study, out, {"finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                             "wall_s": time.perf_counter() - t0,
                             "runner_cpu_s": time.process_time() - c0,
                             "jobs_run": [j["key"] for j in todo], "jobs_skipped": skipped},
                cache_dir, scale)
    return {"rows": rows, "ran": [j["key"] for j in todo], "skipped": skipped,
            "missing": missing}


def _data_study(study: str) -> str:
    """The study whose conditions ``study`` reads (the pair studies read the noise study's)."""
    return "noise" if study in _PAIR_STUDIES else study


def _records(out: Path) -> list:
    return [json.loads(p.read_text()) for p in sorted((out / "rows").glob("*.json"))]


# ---------------------------------------------------------------------------- reports
_SHOW = {"noise": (("noise_sigma",), ("phi", "noise_sigma")),
         "edges": (("noise_sigma",), ("phi", "noise_sigma")),
         "sliding": (("noise_sigma",), ("phi", "noise_sigma")),
         "future": (("stress", "delta_strain"), ("phi", "stress", "delta_strain")),
         "size": ((), ("n_particles",))}
_MODELS = {"noise": ["deepgcn", "features_mlp", "gap_fitted", "gap_exact", "majority"],
           "edges": ["deepgcn", "features_mlp", "gap_fitted", "gap_exact", "majority"],
           "sliding": ["deepgcn", "features_mlp", "gap_fitted", "majority"],
           "future": ["deepgcn", "persistence", "rule_now", "features_mlp", "majority"],
           "size": ["deepgcn", "gap_exact", "gap_fitted", "majority"]}


def _label(d, keys) -> str:
    out = []
    for k in keys:
        v = d.get(k)
        out.append(f"{k}=mix" if isinstance(v, list) else f"{k}={v:g}")
    return ", ".join(out) or "–"


def markdown(study: str, rows) -> str:
    """Tables of a study: rows = (inputs, train, test), columns = models, cells
    accuracy [95 % CI] / MCC."""
    tk, sk = _SHOW[study]
    models = _MODELS[study]
    lines = [f"level = {rows[0]['level'] if rows else '?'}; accuracy = mean over graphs "
             "[95 % bootstrap interval] / MCC (pooled) [95 % bootstrap interval over graphs]\n",
             "| inputs | train | test | prevalence | " + " | ".join(models) + " | graphs |",
             "|---|---|---|---|" + "---|" * len(models) + "---|"]
    cells = {}
    for r in rows:
        key = (r["inputs"], _label(r["train"], tk), _label(r["test"], sk))
        cells.setdefault(key, {})[r["model"]] = r
    for (inputs, tr, te), by in cells.items():
        any_r = next(iter(by.values()))
        if any_r["jammed"]:
            cs, prev = ["shear-jammed"] * len(models), "–"
        else:
            cs = []
            for m in models:
                r = by.get(m)
                over = r.get("ci_over") if r is not None else None
                cs.append("–" if r is None or r["accuracy"] is None else
                          f"{r['accuracy']:.4f} {ci_text(r['accuracy_ci'], over)} / "
                          f"{r['mcc']:.3f} {ci_text(r['mcc_ci'], over)}")
            prev = f"{any_r['prevalence']:.3f}"
        lines.append(f"| {inputs} | {tr} | {te} | {prev} | " + " | ".join(cs) +
                     f" | {any_r['n_graphs']} |")
    return "\n".join(lines) + "\n"


def write_outputs(study: str, out: Path, scale: str, cache_dir) -> list:
    from fcn_gnn import report

    rows = [r for rec in _records(out) for r in rec["rows"]]
    param = {"noise": "noise_sigma", "edges": "noise_sigma", "sliding": "noise_sigma",
             "future": "delta_strain", "size": "n_particles"}[study]
    extra = (*_EXTRA_KEYS, "edge_target") if study == "sliding" else _EXTRA_KEYS
    report.write_summary(rows, out, param, extra_keys=extra,
                         markdown=markdown(study, rows) if rows else "no rows yet\n")
    if rows:
        figure(study, rows, out)
    return rows


def figure(study: str, rows, out: Path) -> Path:
    """noise/edges: MCC against sigma_x, one line per model, a panel per test phi (0.70,
    0.76, 0.80; the per-level models' rows solid, the mixture model dotted); future: MCC against
    delta_strain, a panel per (phi, stress); size: accuracy against N."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ok = [r for r in rows if r["mcc"] is not None]
    colours = {m: f"C{i}" for i, m in enumerate(_MODELS[study])}
    if study in ("noise", *_PAIR_STUDIES):
        phis = sorted({r["test"]["phi"] for r in ok})
        phis = [p for p in phis if round(p, 2) in (0.70, 0.76, 0.80)] or phis
        fig, axes = plt.subplots(1, len(phis), figsize=(4.2 * len(phis), 3.6), squeeze=False)
        for ax, phi in zip(axes[0], phis, strict=True):
            for m in _MODELS[study]:
                clean = [r["mcc"] for r in ok if r["model"] == m and r["test"]["phi"] == phi
                         and r["test"]["noise_sigma"] == 0]
                if clean and study == "sliding":  # clean inputs (no place on the log axis)
                    ax.axhline(clean[0], color=colours[m], lw=0.8, alpha=0.5)
                for mix, ls in ((False, "-"), (True, ":")):
                    pts = sorted((r["test"]["noise_sigma"], r["mcc"]) for r in ok
                                 if r["model"] == m and r["test"]["phi"] == phi
                                 and isinstance(r["train"]["noise_sigma"], list) == mix
                                 and r["test"]["noise_sigma"] > 0)
                    if pts:
                        x, y = zip(*pts, strict=True)
                        ax.plot(x, y, ls, marker="o", ms=3, color=colours[m],
                                label=m + (" (mixture)" if mix else ""))
            ax.set_xscale("log")
            ax.set_xlabel(r"$\sigma_x / a$")
            ax.set_ylabel("MCC (sliding | frictional contact)" if study == "sliding"
                          else f"MCC ({rows[0]['level']} level)")
            ax.set_title(f"test $\\phi$ = {phi:g}" + (" (thin lines: clean positions)"
                                                       if study == "sliding" else ""))
            ax.set_ylim(-0.05, 1.02)
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=7)
        path = out / {"noise": "mcc_vs_noise.png", "edges": "edge_mcc_vs_noise.png",
                      "sliding": "sliding_mcc_vs_noise.png"}[study]
    elif study == "future":
        panels = sorted({(r["test"]["phi"], r["test"]["stress"]) for r in ok})
        fig, axes = plt.subplots(1, max(len(panels), 1), figsize=(4.2 * max(len(panels), 1),
                                                                  3.6), squeeze=False)
        for ax, (phi, s) in zip(axes[0], panels, strict=True):
            for m in _MODELS[study]:
                pts = sorted((r["test"]["delta_strain"], r["mcc"]) for r in ok
                             if r["model"] == m and r["test"]["phi"] == phi
                             and r["test"]["stress"] == s)
                if pts:  # persistence dashed: on clean data rule_now lies on top of it
                    x, y = zip(*pts, strict=True)
                    ax.plot(x, y, "--" if m == "persistence" else "-",
                            marker="x" if m == "persistence" else "o", ms=4, color=colours[m],
                            label=m, zorder=3 if m == "persistence" else 2)
            ax.set_xscale("log")
            ax.set_xlabel(r"$\Delta\gamma$")
            ax.set_ylabel("MCC")
            ax.set_title(f"$\\phi$ = {phi:g}, $\\sigma/\\sigma_0$ = {s:g}")
            ax.grid(alpha=0.3)
        axes[0][0].legend(fontsize=7)
        path = out / "mcc_vs_delta_strain.png"
    else:  # accuracy, and the error rate 1 - accuracy on a log scale (0 is left out)
        fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.6))
        sizes = sorted({r["test"]["n_particles"] for r in ok})
        for k, ax in enumerate(axes):
            for inputs in sorted({r["inputs"] for r in ok}):
                for m in _MODELS[study]:
                    if m != "deepgcn" and inputs != "paper":
                        continue
                    pts = sorted((r["test"]["n_particles"],
                                  r["accuracy"] if k == 0 else 1.0 - r["accuracy"])
                                 for r in ok if r["model"] == m and r["inputs"] == inputs)
                    pts = [p for p in pts if k == 0 or p[1] > 0]
                    if pts:
                        x, y = zip(*pts, strict=True)
                        ax.plot(x, y, "-" if inputs == "paper" else "--", marker="o", ms=3,
                                color=colours[m], label=m + (
                                    f" ({inputs})" if m == "deepgcn" else ""))
            ax.set_xscale("log")
            ax.set_xticks(sizes, [str(n) for n in sizes])
            ax.minorticks_off()
            ax.set_xlabel("N (test; trained at 400)")
            ax.set_ylabel("accuracy" if k == 0 else "1 - accuracy")
            if k == 1:
                ax.set_yscale("log")
            ax.grid(alpha=0.3)
        axes[0].legend(fontsize=7)
        path = out / "accuracy_vs_n_particles.png"
    fig.tight_layout()
    from fcn_env.fileio import atomic_write

    with atomic_write(path, suffix=".tmp.png") as tmp:
        fig.savefig(tmp, dpi=110)
    plt.close(fig)
    return path


def _write_cost(study, out, sitting, cache_dir, scale) -> dict:
    from fcn_gnn.study import _atomic_json

    path = out / "cost.json"
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        old = {}
    recs = _records(out)
    jobs = {r["key"]: r["cost"] for r in recs}
    tot = {}
    for k in ("training_cpu_s", "training_wall_s", "evaluation_cpu_s", "graphs_cpu_s",
              "fit_cpu_s", "features_mlp_fit_cpu_s", "wall_s"):
        v = [c[k] for c in jobs.values() if k in c]
        if v:
            tot[k] = float(sum(v))
    data_cpu, seen = 0.0, set()
    from fcn_gnn.io import read_run
    from fcn_gnn.study import _paths

    for c in specs.sampled_conditions(_data_study(study), scale):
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


# ---------------------------------------------------------------------------- docs
def _cell(r, acc=True) -> str:
    if r is None:
        return "–"
    if r["jammed"] or r["mcc"] is None:
        return "shear-jammed"
    over = r.get("ci_over")
    m = f"{r['mcc']:.3f} {ci_text(r['mcc_ci'], over)}"
    if not acc:
        return m
    return f"{r['accuracy']:.4f} {ci_text(r['accuracy_ci'], over)} / {m}"


def _noise_tables(rows, models, phis) -> list:
    """MCC [95 % CI] against sigma_x per test phi; a per-level model and the mixture model
    in separate columns."""
    out = []
    mixed = lambda r: isinstance(r["train"]["noise_sigma"], list)  # noqa: E731
    cols = []  # (model, trained on the mixture?: None = either, the model does not depend)
    for m in models:
        flags = [mx for mx in (False, True) if any(r["model"] == m and mixed(r) == mx
                                                   for r in rows)]
        if m in ("gap_exact", "majority") or len(flags) == 1:
            flags = [None] if m in ("gap_exact", "majority") else flags
            cols += [(m, f) for f in flags]
        else:
            cols += [(m, f) for f in flags]
    both = any(f is True for _, f in cols) and any(f is False for _, f in cols)

    def head(m, f):
        return m if f is None or not both else f"{m} ({'mixture' if f else 'level'})"

    for phi in phis:
        sub = [r for r in rows if abs(r["test"]["phi"] - phi) < 1e-9]
        if not sub:
            continue
        out.append(f"Test φ = {phi:g}: MCC [95 % interval]"
                   + ("; (level) = trained at the test's σ_x, (mixture) = trained on all "
                      "levels" if both else "") + "\n")
        out.append("| σ_x / a | prevalence | " + " | ".join(head(m, f) for m, f in cols)
                   + " |")
        out.append("|---|---|" + "---|" * len(cols))
        for sig in sorted({r["test"]["noise_sigma"] for r in sub}):
            at = [r for r in sub if r["test"]["noise_sigma"] == sig]
            cells = []
            for m, mx in cols:  # noqa: B007
                r = next((r for r in at if r["model"] == m
                          and (mx is None or mixed(r) == mx)), None)
                cells.append(_cell(r, acc=False))
            prev = next((r["prevalence"] for r in at if r["prevalence"] is not None), None)
            out.append(f"| {sig:g} | {'–' if prev is None else f'{prev:.3f}'} | "
                       + " | ".join(cells) + " |")
        out.append("")
    return out


def _findings(study: str, rows) -> list:
    """A few sentences computed from the rows (so that no number in them is typed)."""
    ok = [r for r in rows if r["mcc"] is not None]

    def pick(model, **test):
        return [r for r in ok if r["model"] == model and all(
            abs(r["test"].get(k, -1) - v) < 1e-12 for k, v in test.items())]

    out = []
    if study in ("noise", "edges"):
        goal = 1e-2
        for phi in (0.80, 0.70):
            cands = {m: pick(m, phi=phi, noise_sigma=goal) for m in _MODELS[study]}
            if not cands["deepgcn"]:
                continue
            best = max(cands["deepgcn"], key=lambda r: r["mcc"])
            mix = ("mixture model" if isinstance(best["train"]["noise_sigma"], list)
                   else "level model" if study == "noise"
                   else "pair head fitted at the level on the mixture node model")
            others = ", ".join(f"{m} {max(r['mcc'] for r in v):.3f}" for m, v in cands.items()
                               if v and m != "deepgcn")
            out.append(f"At σ_x = 1e-2 a, test φ = {phi:g}: best DeepGCN ({mix}) MCC "
                       f"{best['mcc']:.3f} {ci_text(best['mcc_ci'], best.get('ci_over'))}, "
                       f"accuracy {best['accuracy']:.4f}; {others}"
                       + (f"; the issue's goal MCC ≥ 0.8 is {'met' if best['mcc'] >= 0.8 else 'not met'}"
                          if study == "noise" else "") + ".")
        return [" ".join(out) + "\n"] if out else []
    if study == "sliding":
        for phi in sorted({r["test"]["phi"] for r in pick("deepgcn", noise_sigma=0.0)}):
            at = {m: pick(m, phi=phi, noise_sigma=0.0) for m in _MODELS[study]}
            if not at["deepgcn"]:
                continue
            d = at["deepgcn"][0]
            out.append(f"Clean positions, test φ = {phi:g} (sliding fraction "
                       f"{d['prevalence']:.3f}): " + ", ".join(
                           f"{m} {v[0]['mcc']:.3f} {ci_text(v[0]['mcc_ci'], v[0].get('ci_over'))}"
                           for m, v in at.items() if v) + ".")
        return [" ".join(out) + "\n"] if out else []
    if study == "future":
        wins, ties, losses = [], [], []
        for r in pick("deepgcn"):
            p = next((q for q in pick("persistence") if q["test"] == r["test"]), None)
            if p is None:
                continue
            lab = (f"φ = {r['test']['phi']:g}, σ/σ0 = {r['test']['stress']:g}, "
                   f"Δγ = {r['test']['delta_strain']:g} ({r['mcc']:.3f} vs {p['mcc']:.3f})")
            if None in (*r["mcc_ci"], *p["mcc_ci"]):  # a single test start: no interval
                ties.append(lab)
            elif r["mcc_ci"][0] > p["mcc_ci"][1]:
                wins.append(lab)
            elif r["mcc_ci"][1] < p["mcc_ci"][0]:
                losses.append(lab)
            else:
                ties.append(lab)
        out.append("DeepGCN against persistence by MCC (95 % intervals apart = a win or a "
                   f"loss): wins at {'; '.join(wins) or 'none'}; losses at "
                   f"{'; '.join(losses) or 'none'}; overlapping intervals at "
                   f"{'; '.join(ties) or 'none'}.  By accuracy the DeepGCN is above persistence "
                   f"in {sum(r['accuracy'] > next(q['accuracy'] for q in pick('persistence') if q['test'] == r['test']) for r in pick('deepgcn'))} "
                   f"of {len(pick('deepgcn'))} conditions.\n")
    return out


def _variant_lines(d: Path, rows) -> list:
    """The DeepGCN of a variant (``results/noise/variants/NAME/noise/``, trained with other
    model settings on the same graphs) beside the default one, per test condition."""
    out = []
    for summ in sorted(d.glob("variants/*/noise/summary.json")):
        name = summ.parent.parent.name
        try:
            vrows = [r for r in json.loads(summ.read_text()) if r["model"] == "deepgcn"]
            rec = next(iter(json.loads(p.read_text())
                            for p in (summ.parent / "rows").glob("*.json")))
        except (OSError, ValueError, StopIteration):
            continue
        over = list(rec.get("overrides", []))
        if not over:  # a record without them: the model settings that differ from the default
            try:
                mk = [json.loads((m / rec["key"] / "model.json").read_text())["model_kwargs"]
                      for m in (summ.parent / "models", d / "models")]
                over = [f"model.{k}={mk[0][k]}" for k in sorted(mk[0])
                        if mk[0][k] != mk[1].get(k)]
            except (OSError, ValueError, KeyError):
                over = [name]
        cmd = (f"`python -m fcn_gnn.beyond noise --results results/noise/variants/{name} "
               f"--only '{rec['key']}$' {' '.join(over)}`")
        dk = _model_meta(summ.parent / "models" / rec["key"]).get("data_key")
        if dk is None or dk != _model_meta(d / "models" / rec["key"]).get("data_key"):
            out.append(f"Variant `{name}` ({', '.join(over) or name}): trained on data of "
                       "another sampling than the default model (made before the study was "
                       f"resampled), so not compared here; to compare, rerun {cmd}.\n")
            continue
        out.append(f"Variant `{name}` ({', '.join(over)}; command: {cmd}), DeepGCN against "
                   "the default one (MCC [95 % interval] / accuracy):\n")
        out.append("| train σ_x | test φ | test σ_x | default | variant |\n|---|---|---|---|---|")
        for v in sorted(vrows, key=lambda r: r["test"]["phi"]):
            base = next((r for r in rows if r["model"] == "deepgcn" and r["train"] == v["train"]
                         and r["test"] == v["test"]), None)
            fmt = lambda r: "–" if r is None or r["mcc"] is None else (  # noqa: E731
                f"{r['mcc']:.3f} {ci_text(r['mcc_ci'], r.get('ci_over'))} / "
                f"{r['accuracy']:.4f}")
            out.append(f"| {v['train']['noise_sigma']:g} | {v['test']['phi']:g} | "
                       f"{v['test']['noise_sigma']:g} | {fmt(base)} | {fmt(v)} |")
        out.append("")
    return out


def _cost_lines(d: Path) -> list:
    try:
        c = json.loads((d / "cost.json").read_text())
    except (OSError, ValueError):
        return []
    per = []
    for rec in _records(d):
        cj, fit = rec.get("cost", {}), rec.get("fit", {})
        if "training_cpu_s" in cj:
            per.append(f"| `{rec['key']}` | {fit.get('epochs_run', '–')} | "
                       f"{fit.get('best_epoch', '–')} | {cj['training_cpu_s']:.0f} | "
                       f"{cj['training_wall_s']:.0f} | {cj.get('wall_s', 0):.0f} |")
    lines = []
    if per:
        lines = ["| job | epochs run | best epoch | training CPU-s | training wall-s | job "
                 "wall-s (graphs, baselines, evaluation included) |",
                 "|---|---|---|---|---|---|", *per, ""]
    t = c.get("totals", {})
    parts = [f"{k.replace('_', ' ')} {v:.0f}" for k, v in t.items()]
    return lines + [f"Measured cost on this 2-core machine, shared with other jobs (seconds, summed over "
            f"the study's jobs): {', '.join(parts)}; simulation CPU of the run files the study "
            f"reads: {c.get('data_cpu_s', 0):.0f} CPU-s ({c.get('data_files', 0)} runs).\n"]


def write_doc(results_dir="results", doc_path="docs/beyond.md") -> Path:
    """``docs/beyond.md`` from ``results/{noise,edges,sliding,future,size}/`` (tables never typed)."""
    from fcn_gnn.report import atomic_text

    results_dir, doc_path = Path(results_dir), Path(doc_path)
    parts = [_DOC_HEAD]
    for study in STUDY_NAMES:
        d = results_dir / study
        parts.append(f"\n## {study}\n\n```\npython -m fcn_gnn.beyond {study}\n```\n")
        parts.append(_DOC_STUDY[study])
        try:
            rows = json.loads((d / "summary.json").read_text())
        except (OSError, ValueError):
            rows = []
        if not rows:
            parts.append(f"Not run yet at this commit: no rows in `results/{study}/`.\n")
            continue
        jobs = sorted({p.stem for p in (d / "rows").glob("*.json")})
        parts.append(f"Finished jobs: {', '.join(f'`{j}`' for j in jobs)}.  Full table: "
                     f"[results/{study}/summary.md]"
                     f"({os.path.relpath(d / 'summary.md', doc_path.parent)}).\n")
        parts += _findings(study, rows)
        if study == "noise":
            parts += _variant_lines(d, rows)
            if (d / "half_turn.md").is_file():  # scripts/results/noise_half_turn.py
                parts += ["### Half-turn averaging\n", (d / "half_turn.md").read_text()]
        if study in ("noise", *_PAIR_STUDIES):
            phis = sorted({r["test"]["phi"] for r in rows}, reverse=True)
            if len(phis) > 3:  # the training phi, the middle and the far end
                phis = [p for p in phis if round(p, 2) in (0.70, 0.76, 0.80)]
            parts += _noise_tables(rows, _MODELS[study], phis)
        else:
            parts.append(markdown(study, rows))
        if study == "size":
            try:
                per = {}
                for j in json.loads((d / "cost.json").read_text())["jobs"].values():
                    per.update(j.get("per_size", {}))
                parts.append("| N | simulator CPU-s per unit strain | simulator CPU-s per "
                             "new steady configuration (0.05 strain apart) | simulator CPU-s "
                             "per saved frame, warm-up of 1 strain included | predictor wall-s "
                             "per configuration (graph + DeepGCN, paper / engineered inputs, "
                             "1 thread) |\n|---|---|---|---|---|")
                pw = {}
                jobs_cost = json.loads((d / "cost.json").read_text())["jobs"]
                for _, j in sorted(jobs_cost.items(), key=lambda kv: "engineered" in kv[0]):
                    for n, v in j.get("per_size", {}).items():
                        pw.setdefault(n, []).append(f"{v['predict_wall_s_per_config']:.3f}")
                for n, v in sorted(per.items(), key=lambda kv: int(kv[0])):
                    parts.append(f"| {n} | {v['sim_cpu_s_per_strain']:.1f} | "
                                 f"{0.05 * v['sim_cpu_s_per_strain']:.2f} | "
                                 f"{v['sim_cpu_s_per_frame']:.1f} | {' / '.join(pw[n])} |")
                parts.append("")
            except (OSError, ValueError, KeyError):
                pass
        for fig in ("mcc_vs_noise.png", "edge_mcc_vs_noise.png", "sliding_mcc_vs_noise.png",
                    "mcc_vs_delta_strain.png", "accuracy_vs_n_particles.png"):
            if (d / fig).is_file():
                parts.append(f"![{fig}]({os.path.relpath(d / fig, doc_path.parent)})\n")
        parts += _cost_lines(d)
    atomic_text(doc_path, "\n".join(parts))
    return doc_path


_DOC_HEAD = """# Beyond the paper: noisy positions, edges, the FCN a strain later, system size

Generated by `python -m fcn_gnn.beyond docs` from `results/{noise,edges,sliding,future,size}/`
(`summary.json`, `cost.json`); do not edit the tables by hand.  Each study is one command,
`python -m fcn_gnn.beyond STUDY` (resumable: finished jobs are skipped, interrupted trainings
resume from their checkpoint; `--only REGEX` runs some jobs, `--jobs N` in parallel, `--scale
smoke` the tiny grid of the tests).  Rows have the paper studies' keys (docs/studies.md) plus
`level` (`node` / `edge`) and `mcc_ci` (95 % bootstrap interval of the pooled MCC over graphs,
2000 resamples); `train.noise_sigma` / `test.noise_sigma`, `test.delta_strain` and
`test.n_particles` where they apply.  Accuracy = fraction of particles (pairs) right per
graph, averaged over graphs, with its 95 % bootstrap interval.

On clean simulator output the geometric rule (`gap_exact`: F_N = kn·ā·overlap > F0) is exact,
so a network is worth running only where the rule fails; these studies are such places.
Data: N = 400, φ and σ/σ0 as stated, μs = 0.5, LF-DEM contact law, the paper studies'
sampling (fcn_gnn/studies.py) with the simulator's converged default time stepping (resampled
and retrained on 2026-12-15; the first results, made with the old explicit uncapped rule, are
in git history).  A job's hash covers the cache keys of the data it reads and a model records
the key of its training data, so a study whose data would now be sampled differently is
trained again.  At φ = 0.80, σ/σ0 = 10 a quarter of the training starts and 2 of the 4 test
starts shear-jam at N = 400 under converged steps: the φ = 0.80 test condition is reported as
jammed, and the training sets hold the frames of the starts that flowed
(`n_train_graphs` in the rows).  Resampling on 2026-12-17 (a fresh machine, same cache keys)
with the simulator's CG back-off after failed solves (2026-12-16: it changes which solve path
is taken, within the solver tolerance) gave other chaotic trajectories at φ = 0.80: 5 of 20
training starts jam (324 frames against 340) and 1 of the 4 test starts, so the φ = 0.80 test
condition flows; the resampled φ = 0.72–0.76 test starts give the same `gap_exact` rows to the
last digit.  The `edges` and `sliding` studies and the `_halfturn` variants below were run on
that sampling (the φ = 0.70 and 0.78 test starts in the cache date from 2026-12-16 and
reproduce the 2026-12-15 rows exactly); rerun on it, the edge study's MCCs moved by at most
0.022 (mean −0.002 for the DeepGCN pair head) from the 2026-12-15 ones; the noise
study's default models and rows, and the other variants, on the 2026-12-15 one.  The DeepGCN is the paper-input model `conf/model/deepgcn_gap`
(32 channels, gap computed inside the model, gap_scale 1e-4 a).  The non-graph learner
`features_mlp` (fcn_gnn/features.py) is an MLP on hand-made neighbourhood features (sorted gaps
to the 8 nearest neighbours, their radii and orientations sin 2θ / cos 2θ, neighbour counts
below gap thresholds, summed overlap; per pair the pair's own gap and orientation plus both
ends' features): whatever it gets right "uses the neighbourhood" gets right, so the DeepGCN's
margin over it is what message passing adds.  No gradient-boosted trees: the project has no
tree library among its dependencies.
"""

_DOC_STUDY = {
    "noise": """Gaussian noise σ_x on both coordinates of every position (radii known), labels
from the clean simulation.  Training: the frames of phi_sigma's φ = 0.80, σ/σ0 = 10
condition (20 starts × up to 20 frames; starts that shear-jam end early) × 8 noise draws,
split 80/20 by start (2080 training and 640 validation graphs on the converged data); one
DeepGCN per σ_x and one on the mixture (each frame's level rotates over its 8 draws).  The
goal level 1e-2 and the mixture are trained for at most 40 epochs (patience 8), the other
levels for at most 15 (patience 5) so that every level gets a model on two shared cores;
their best epochs lie at or near that cap (see the cost table), so their rows are lower
bounds for this model.  With 5 draws (1300 training graphs) the goal level's model scored
the same within the intervals (MCC 0.610 against 0.606 at φ = 0.78): more noise draws of the
same frames no longer help.  Test: the φ = 0.70 ... 0.80 test starts (seeds 1000-1003, disjoint from training),
80 graphs per φ, one fresh noise draw; a level's model at its own level, the mixture model at
every level.  Baselines fitted on the same training split: `gap_fitted` (overlap thresholds
per size pair by node MCC, per level), `features_mlp`; `gap_exact` and `majority`.
The half-turn r → −r is a symmetry of simple shear: `data.half_turn_augment=true` (an override
of this command) adds the half-turn of every training graph, and `symmetrize=True` averages a
saved model over both orientations at prediction (measured below); the variants whose names end
in `_halfturn` are trained with the augmentation (twice the training graphs per epoch).
""",
    "edges": """Every pair within the lubrication range (each undirected pair once) is labelled
frictional (sticking or sliding) or not; the pair rule `gap_exact`, `gap_fitted` (one overlap
threshold per size pair fitted by pair MCC), `majority` (never frictional), `features_mlp`
(pair features) and `deepgcn`: the same pair MLP given in addition the node logits of both ends
from the noise study's mixture DeepGCN (clean: phi_sigma's φ = 0.80 paper model); its
`model_dir` is that node model (the small pair head is refitted by the command, not saved).
Training: the noise study's 400 training frames at the level (first noise draw); test: its
test graphs.  Sticking against sliding: the `sliding` study.
""",
    "sliding": """Of the pairs in frictional contact in the clean simulation, which slide
(|F_t| = μs F_N, state 3) and which stick (state 2)?  The geometric rule says nothing here:
the tangential spring carries the history of the contact, so even clean positions leave the
answer to statistics of the neighbourhood; this is a place where a learner is needed on clean
data.  The pairs scored are the frictional contacts of the clean simulation that are edges of
the (noisy) graph (given the FCN, which of its contacts slide: with noisy inputs the FCN itself
must come from a model, so those rows are an upper bound for a two-stage prediction).  Same
graphs, splits and node models as the `edges` study (clean and every σ_x).  Models:
`gap_fitted` (one overlap threshold per size pair, a contact slides below it: a weaker normal
force caps the tangential one lower; fitted by MCC), `majority` (sticking), `features_mlp`
(pair features) and `deepgcn` (the same pair MLP given the node logits of both ends from the
noise study's node DeepGCN, as in `edges`).  Rows carry `edge_target` = `sliding`;
prevalence = the fraction sliding.
""",
    "future": """From the positions at strain γ predict which particles are in the FCN at
γ + Δγ (steady state).  Δγ = 0.05 and 0.2 from the cached steady runs (a frame every 0.05:
frame f with the labels of frame f + 1 or f + 4; training φ = 0.80, 20 starts; test the 4 test
starts at φ = 0.76 and 0.80); Δγ = 0.01 from a condition sampled for it with a frame every
0.01 (4 training starts × 30 frames at the training φ, 2 test starts at φ = 0.76 and 0.80, what
the CPU allowed).  At σ/σ0 = 100 every φ = 0.80 start shear-jams under converged steps
(docs/convergence.md), so the models of that stress are trained at φ = 0.70 (phi_sigma's other
training φ) and tested at 0.76: a transfer in φ as well as in strain.  One DeepGCN (paper inputs, at most 40 epochs) per (σ/σ0, Δγ).  Baselines:
`persistence` (today's labels, i.e. knowing the FCN now), `rule_now` (the exact rule on today's
positions: equal to persistence on clean data), `features_mlp`, `majority`.
""",
    "size": """The N = 400 models of phi_sigma (trained at φ = 0.70, σ/σ0 = 10 on 320 graphs;
paper and engineered inputs) and the baselines fitted on their training split, tested on
N = 400 (phi_sigma's 4 test starts × 20 frames), N = 1600 (2 starts × 10 frames) and
N = 6400 (2 starts × 4 frames), same φ, σ/σ0 and friction, steady state after a strain of 1.
Simulator cost per configuration = the runs' CPU seconds (warm-up included) / frames; the
predictor's = wall seconds of `FCNPredictor.predict` on one configuration (graph building
included; median of up to 6 calls).
""",
}


# ---------------------------------------------------------------------------- CLI
def main(argv=None) -> int:
    from fcn_gnn.study import StudyError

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
