"""Studies beyond the paper: ``python -m fcn_gnn.beyond {noise,edges,sliding,future,size}
[options]``.

Each study writes ``results/<study>/`` like the paper studies (:mod:`fcn_gnn.study`):
``summary.json`` / ``.csv`` / ``.md`` (rows with the paper studies' keys plus ``level``),
a figure, ``cost.json``, ``study.log``, ``rows/<job>.json`` (a finished job) and
``models/<job>/`` (loadable by :meth:`fcn_gnn.predict.FCNPredictor.load`); ``runs/`` holds
checkpoints (not for git).  A job whose rows file exists, made with the same config, and whose
model folder verifies is skipped on the next run; an interrupted training resumes from its
last checkpoint; one process at a time per results folder (the lock of
:func:`fcn_gnn.runner.results_lock`).  Data come from the sample cache (``--cache-dir``,
``$FCN_CACHE``); what is missing is sampled.

This module lists each study's jobs (:func:`study_jobs`: their config, data keys and hash),
skips the finished ones (:func:`job_finished`) and runs the others (:func:`run`, the shared
:mod:`fcn_gnn.runner`).  Which conditions each study reads: :mod:`fcn_gnn.beyond_specs`; what
a job does: :mod:`fcn_gnn.beyond_jobs`; tables, figures and ``docs/beyond.md``:
:mod:`fcn_gnn.beyond_report`.

``noise``
    Gaussian noise sigma_x (:data:`~fcn_gnn.beyond_specs.NOISE_LEVELS`, units of a) on the
    positions, labels of the clean simulation.  Training: the 400 frames of ``phi_sigma``'s
    phi = 0.80, sigma/sigma0 = 10 condition, ``draws`` (8) noise draws each (2720 graphs from
    the 340 frames that flow), split 80/20 by start; one DeepGCN (paper inputs,
    ``fcn_gnn/conf/model/deepgcn_gap``) per level and one on the mixture (a frame's level rotates over
    the draws).  Test: the phi = 0.70 ... 0.80 test starts (seeds 1000-1003, disjoint from
    training), one draw each, at the model's level (the mixture model at every level).  Models: ``deepgcn``, ``gap_exact`` (the simulator's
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
import sys
import time
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from fcn_common.fileio import sha256_file
from fcn_gnn import beyond_specs as specs
from fcn_gnn.beyond_jobs import run_job
from fcn_gnn.beyond_report import read_records, write_doc, write_study_outputs
from fcn_gnn.beyond_specs import PAIR_STUDIES, STUDY_NAMES, data_study
from fcn_gnn.conditions import Condition
from fcn_gnn.jobs import (
    ROOT,
    StudyError,
    compose_train_cfg,
    condition_run_paths,
    config_hash,
    intervals_over_graphs,
    job_done,
    rel_path,
)
from fcn_gnn.runner import open_results, results_lock, run_jobs, write_cost
from fcn_gnn.studies import check_disjoint

log = logging.getLogger("fcn_gnn.study.beyond")

__all__ = ["STUDY_NAMES", "job_finished", "main", "run", "study_jobs"]

#: trainer overrides of the DeepGCNs trained here (the noise study's 2000 graphs per model
#: make an epoch 5x longer than a paper study's; the cap is part of the job's config hash)
TRAIN_OVERRIDES = {"full": ["trainer.max_epochs=40", "trainer.patience=8"],
                   "smoke": ["trainer.max_epochs=2", "trainer.checkpoint_every=1"]}
#: the noise study's other levels (not the goal level 1e-2 nor the mixture): a shorter cap
#: so that every level gets a model on two shared cores (docs/beyond.md says so)
SHORT_TRAINING = ("trainer.max_epochs=15", "trainer.patience=5")


# ---------------------------------------------------------------------------- finished jobs
def job_finished(job) -> bool:
    """A finished job: its record has the job's config hash (or the legacy one) and its
    model is the one recorded (its own: :func:`fcn_gnn.jobs.job_done`; another study's: the
    same ``model.json``)."""
    try:
        rec = json.loads(Path(job["rows_path"]).read_text())
    except (OSError, ValueError):
        return False
    if rec.get("config_hash") not in (job["hash"], job["legacy_hash"]):
        return False
    if intervals_over_graphs(rec):  # scored before intervals resampled starts: score again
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
def _cfg(scale, extra=()):
    """The trainer config of this study's DeepGCNs (paper inputs, :data:`TRAIN_OVERRIDES` of
    ``scale``, then ``extra``) as a plain dict."""
    cfg = compose_train_cfg("paper", ["trainer.tensorboard=false", "trainer.progress=false",
                                      *TRAIN_OVERRIDES[scale], *extra])
    return OmegaConf.to_container(cfg, resolve=True)


def _level_key(level) -> str:
    """A noise level in a job name: ``mix`` for the mixture, else ``f"{level:g}"``."""
    return "mix" if level == "mix" or isinstance(level, (list, tuple)) else f"{level:g}"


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


#: the fields of a :class:`~fcn_gnn.conditions.Condition` in a job's hash text, and the
#: defaults of the fields added later (left out of the text at their default, so that the
#: committed jobs keep their hashes)
_CONDITION_FIELDS = ("study", "role", "name", "sim", "sampling", "seeds", "select")
_CONDITION_LATER = {"noise_sigma": 0.0, "param": None, "value": None}


def _hash_text(v) -> str:
    """A job argument as it enters the job's hash: a Path relative to the repository, a
    condition (or a list of them) as the text of its fields, anything else ``str(v)``."""
    if isinstance(v, Path):
        return rel_path(v)
    if isinstance(v, Condition):
        later = [f"{k}={getattr(v, k)!r}" for k, d in _CONDITION_LATER.items()
                 if getattr(v, k) != d]
        return "Condition(" + ", ".join([*(f"{k}={getattr(v, k)!r}" for k in
                                           _CONDITION_FIELDS), *later]) + ")"
    if isinstance(v, list) and any(isinstance(x, Condition) for x in v):
        return "[" + ", ".join(_hash_text(x) if isinstance(x, Condition) else repr(x)
                               for x in v) + "]"
    return str(v)


def study_jobs(study, scale, out, cache_dir, overrides=()) -> list:
    """The job dictionaries of one study (results folder ``out``; keys: :mod:`fcn_gnn.beyond_jobs`)
    in run order, each with its ``hash`` (trainer config, the job's own arguments and the cache
    keys of the data it reads; the cache location left out) and ``legacy_hash``."""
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
        hashed = {**c, "_job": {k: _hash_text(v) for k, v in kw.items() if k != "spec"},
                  "_data": _data_keys(kw)}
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


def run(study: str, scale: str = "full", results_dir="results", cache_dir=None,
        jobs: int = 2, only=None, overrides=(), console: bool = True) -> dict:
    """Run (or complete) one study; returns ``{"rows", "ran", "skipped", "missing"}``.
    ``overrides``: trainer-config overrides (Hydra syntax) of the DeepGCNs trained, e.g.
    ``["model.gap_scale=0.01"]`` (they enter the jobs' config hash: give a variant its own
    ``results_dir``).  The results folder ``results_dir/study`` is locked for the whole run
    (:func:`fcn_gnn.runner.results_lock`): a second process on it stops at once with a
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
    open_results(out, console=console)
    t0, c0 = time.perf_counter(), time.process_time()
    check_disjoint(specs.sampled_conditions(data_study(study), scale))
    todo, skipped, missing = [], [], []
    for j in study_jobs(study, scale, out, cache_dir, overrides):
        if only is not None and not re.search(only, j["key"]):
            continue
        if job_finished(j):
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
    run_jobs(run_job, todo, jobs)
    rows = write_study_outputs(study, out)
    _write_cost(study, out, {"finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
                             "wall_s": time.perf_counter() - t0,
                             "runner_cpu_s": time.process_time() - c0,
                             "jobs_run": [j["key"] for j in todo], "jobs_skipped": skipped},
                cache_dir, scale)
    return {"rows": rows, "ran": [j["key"] for j in todo], "skipped": skipped,
            "missing": missing}


#: what the numbers of a beyond study's ``cost.json`` mean (:func:`fcn_gnn.runner.write_cost`)
COST_NOTE = ("per job: CPU seconds of the job's process (training includes the graphs of its "
             "split, evaluation the baselines' fits and all predictions); data_cpu_s: simulation "
             "CPU recorded in the run files the study reads (whoever sampled them; the "
             "noise/edges/future studies share phi_sigma's; run_files: per file, kept across "
             "sittings)")


def _write_cost(study, out, sitting, cache_dir, scale) -> dict:
    """``cost.json`` (:func:`fcn_gnn.runner.write_cost`): per job its record's cost and the
    run files the study reads."""
    return write_cost(out, study, {r["key"]: r["cost"] for r in read_records(out)}, sitting,
                      [p for c in specs.sampled_conditions(data_study(study), scale)
                       for p in condition_run_paths(c, cache_dir)], COST_NOTE, scale=scale)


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
