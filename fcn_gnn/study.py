"""Run a paper study end to end: ``python -m fcn_gnn.study NAME [options] [train overrides]``.

``NAME`` is a study of :data:`fcn_gnn.studies.STUDIES` (``phi_sigma``, ``mu_s``, ``mu_r``,
``strain``; ``smoke`` is a tiny grid for tests).  The runner

1. checks that no test start shares a packing with a training start
   (:func:`fcn_gnn.studies.check_disjoint`; an overlap is an error before anything runs);
2. samples what is missing into the cache (``--cache-dir``, ``$FCN_CACHE`` or ``data/cache``)
   with :func:`fcn_gnn.studies.sample_conditions` (``--sample-workers`` processes);
3. for every training condition x input set (``paper``, ``engineered``: ``fcn_gnn/conf/inputs/``)
   trains a DeepGCN with the one trainer (:func:`fcn_gnn.trainer.train_model`; the trainer
   config ``fcn_gnn/conf/train.yaml`` + ``+inputs=NAME`` + the given overrides; 320 / 80 split by
   independent start, half-turns added when ``data.half_turn_augment``, early stopping),
   saves it as ``results/<study>/models/<train>__<inputs>/`` (``fcn_gnn.predict.save_model``),
   fits the baselines on the training split and evaluates all of them on every test
   condition of the group (:func:`fcn_gnn.evaluate.evaluate`);
4. writes ``results/<study>/``: ``summary.json`` / ``.csv`` / ``.md``
   (:func:`fcn_gnn.report.write_summary`), ``accuracy_vs_<param>.png``,
   ``rheology_vs_<param>.png``, ``rheology.json``, ``cost.json``, ``study.log``;
   ``rows/<train>__<inputs>.json`` (a finished job: its rows, costs and the checksum of its
   model folder) and ``runs/<train>__<inputs>/`` (checkpoints and history; not for git).

Resume: a job whose model folder verifies (weights SHA-256 as recorded in ``model.json``,
``model.json`` as recorded in its rows file) and whose rows cover every test condition of
its group is skipped; an interrupted training continues from ``runs/.../checkpoints/last.pt``;
a complete model folder without rows is evaluated without retraining.  So a study can be
completed over several sittings, and ``--group`` runs one group at a time.  A job is finished
only for the trainer config it was made with (:func:`fcn_gnn.jobs.config_hash`, which ignores
progress bars, threads, device and the like): after a change of config its checkpoints and
model are dropped and it trains afresh, never resuming a checkpoint of another config.  The
job layer (hash, data keys, staleness, rows) is :mod:`fcn_gnn.jobs`, the runner (folder, log,
lock, workers) :mod:`fcn_gnn.runner`, one job :mod:`fcn_gnn.study_job`.

Lock: one process at a time per results folder.  The runner holds an exclusive lock on
``results/<study>/runs/.study.lock`` (``fcntl.flock``, :func:`fcn_gnn.runner.results_lock`)
from start to end; a second study process on the same folder stops at once with an error
naming the folder and the holder's PID (it does not wait).  The lock covers everything the
runner writes there (rows, models, runs/ checkpoints and histories, summaries, figures,
cost.json, study.log); under it, temporary files left by killed writers are removed.

Arrest (issue 19; rule :data:`RULE_VERSION` = 2): a condition keeps the frames of its flowing
starts whatever the others do (and the frames its arrested starts wrote while they flowed); a
test condition is reported ``jammed`` (metrics null) only when no start flows (every start
arrested: ``meta["arrest_starts"]`` of the run files, or ``meta["jammed"]`` /
``meta["jammed_starts"]`` of files that predate it).  Its FCN rows then come from its
arrested condition (``fcn_gnn.studies``: sampler mode ``arrest``, one frame per start at
confirmed arrest), whose rows carry ``state: "arrested"`` and accuracies (``jammed`` true there
too when no start of it flowed).  Rows carry ``state`` ("flowing" or "arrested": what the
scored frames are), ``n_arrested`` (starts of the test condition that arrested) and
``n_resumed_episodes``; ``rheology.json`` the same per condition with the strains at arrest.
Rows files written under rule 1 (a condition was jammed when half its starts jammed, and all
its frames were dropped) that hold a jammed test condition are not finished: the next sitting
evaluates them again, reloading the model (never retraining a complete model folder).
``--no-train`` makes sure of it: a job without a complete model is skipped, not trained.

Parallelism: ``--jobs`` training jobs at once (joblib processes) with ``--threads`` torch
threads each; on this 2-core machine ``--jobs 2 --threads 1`` (the default) is the faster of
the two ways to use both cores (docs/studies.md).
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import tempfile
import time
from pathlib import Path

import torch
from joblib import Parallel, delayed
from omegaconf import OmegaConf

from fcn_gnn import report, schema
from fcn_gnn.dataset import check_on_corrupt, graph_kwargs
from fcn_gnn.fit import fit
from fcn_gnn.jobs import (
    DEFAULT_MODELS,
    INPUT_SETS,
    StudyError,
    atomic_json,
    compose_train_cfg,
    condition_graphs,
    condition_paths,
    condition_run_paths,
    config_hashes,
    data_keys,
    job_done,
    model_complete,
)
from fcn_gnn.runner import open_results, results_lock, run_jobs, write_cost
from fcn_gnn.studies import STUDIES, check_disjoint, sample_conditions
from fcn_gnn.study_job import run_job
from fcn_gnn.trainer import build_model, training_split

log = logging.getLogger("fcn_gnn.study")

__all__ = ["StudyError", "run_study", "main", "write_outputs", "bench_parallel"]


def _group_label(fixed: dict) -> str:
    return "_".join(f"{k}{v:g}" for k, v in sorted(fixed.items())) or "all"


# ---------------------------------------------------------------------------- the study
def run_study(name: str, results_dir="results", cache_dir=None, jobs: int = 2,
              threads: int = 1, sample_workers: int = 2, inputs=INPUT_SETS, groups=None,
              sample: bool = True, overrides=(), console: bool = True,
              models: dict | None = None, train: bool = True) -> dict:
    """Run (or complete) study ``name``; returns ``{"rows": [...], "cost": {...},
    "skipped_jobs": [...], "ran_jobs": [...], "missing_data": [...]}`` (module docstring).

    The results folder ``results_dir/name`` is locked for the whole run
    (:func:`fcn_gnn.runner.results_lock`): a second process on it stops at once with a
    :class:`StudyError`.  ``train=False`` (``--no-train``): only evaluate models whose folders
    are complete (a job without one is skipped and logged; one whose config or data changed
    is an error)."""
    if name not in STUDIES:
        raise StudyError(f"study {name!r} is unknown: allowed {sorted(STUDIES)}")
    for opt, v in (("jobs", jobs), ("threads", threads), ("sample_workers", sample_workers)):
        if isinstance(v, bool) or not isinstance(v, int) or v < 1:
            raise StudyError(f"{opt}={v!r} is invalid: must be an integer >= 1")
    # before anything runs or is written: a test sharing a packing is an error
    check_disjoint(STUDIES[name].conditions())
    with results_lock(Path(results_dir) / name):
        return _run_study(name, results_dir, cache_dir, jobs, threads, sample_workers, inputs,
                          groups, sample, overrides, console, models, train)


def _selected_groups(name: str, groups) -> list:
    """The study's ``(fixed, trains, tests)`` groups, only those labelled in ``groups``."""
    grouped = STUDIES[name].group_conditions()
    labels = [_group_label(f) for f, _, _ in grouped]
    if groups is None:
        return grouped
    bad = [g for g in groups if g not in labels]
    if bad:
        raise StudyError(f"groups {bad} are not groups of study {name!r}: allowed {labels}")
    return [g for g, lab in zip(grouped, labels, strict=True) if lab in groups]


def _sample(needed: list, cache_dir: Path, sample: bool, workers: int, on_corrupt: str):
    """Sample the conditions ``needed`` into the cache; ``(cost, missing)``: sampling cost, and
    without ``sample`` the names of the conditions not (fully) in the cache."""
    if not sample:
        missing = [c.name for c in needed if condition_paths(c, cache_dir, False) is None]
        if missing:
            log.warning("no sampling (--no-sample): conditions not (fully) in the cache are "
                        "skipped: %s", missing)
        return {"cpu_s": 0.0, "wall_s": 0.0, "runs": 0}, missing
    t0 = time.perf_counter()
    res = sample_conditions(needed, cache_dir, workers, log=log.info, on_corrupt=on_corrupt)
    return {"cpu_s": float(sum(r[3] for r in res)), "wall_s": time.perf_counter() - t0,
            "runs": len(res)}, []


def _define_jobs(name, grouped, missing, cfgs, models, out, base: dict, train: bool):
    """``(todo, skipped)``: the job dictionaries of every training condition x input set of
    ``grouped`` not finished yet (:mod:`fcn_gnn.study_job`), and the keys of finished ones."""
    todo, skipped = [], []
    for _, trains, tests in grouped:
        tests_ok = [c for c in tests if c.name not in missing]
        for tc in trains:
            if tc.name in missing or not tests_ok:
                continue
            for i, cfg in cfgs.items():
                key = f"{tc.name}__{i}"
                mdir, rpath = out / "models" / key, out / "rows" / f"{key}.json"
                plain = OmegaConf.to_container(cfg, resolve=True)
                if job_done(rpath, mdir, [c.name for c in tests_ok], config_hashes(plain),
                            data_keys([tc, *tests_ok])):
                    skipped.append(key)
                    log.info("%s/%s finished in an earlier sitting: skipped", name, key)
                    continue
                if not train and not model_complete(mdir):
                    log.warning("%s/%s: --no-train and no complete model folder: skipped",
                                name, key)
                    continue
                todo.append({**base, "inputs": i, "train": tc, "tests": tests_ok,
                             "cfg": plain, "model_dir": str(mdir),
                             "run_dir": str(out / "runs" / key), "rows_path": str(rpath),
                             "key": key, "no_train": not train, "model_config": models[i]})
    return todo, skipped


def _run_study(name, results_dir, cache_dir, jobs, threads, sample_workers, inputs, groups,
               sample, overrides, console, models, train=True) -> dict:
    """:func:`run_study` under the results folder's lock (arguments checked there)."""
    cache_dir = Path(cache_dir or os.environ.get("FCN_CACHE", "data/cache"))
    out = Path(results_dir) / name
    log_file = open_results(out, console)
    t_start, c_start = time.perf_counter(), time.process_time()
    grouped = _selected_groups(name, groups)
    inputs = list(inputs)
    for i in inputs:
        if i not in INPUT_SETS:
            raise StudyError(f"inputs entry {i!r} is invalid: allowed {list(INPUT_SETS)}")
    models = {**DEFAULT_MODELS, **(models or {})}
    cfgs = {i: compose_train_cfg(i, ["trainer.tensorboard=false",
                                     f"trainer.progress={str(sys.stderr.isatty()).lower()}",
                                     *overrides], models[i]) for i in inputs}
    # data.on_corrupt (the same overrides for every input set): what sampling does with a
    # cached file that fails its checks
    on_corrupt = check_on_corrupt(cfgs[inputs[0]].data.on_corrupt) if inputs else "raise"
    log.info("study %s: %d groups, inputs %s (models %s), cache %s", name, len(grouped), inputs,
             {i: models[i] for i in inputs}, cache_dir)
    needed = {c.name: c for _, tr, te in grouped for c in [*tr, *te]}
    samp, missing = _sample(list(needed.values()), cache_dir, sample, sample_workers,
                            on_corrupt)
    base = {"study": name, "cache_dir": str(cache_dir), "threads": threads,
            "log_file": str(log_file)}
    todo, skipped = _define_jobs(name, grouped, missing, cfgs, models, out, base, train)
    t0 = time.perf_counter()
    if todo:
        log.info("%d training jobs (%d at a time, %d torch threads each)", len(todo),
                 min(jobs, len(todo)), threads)
    results = run_jobs(run_job, todo, jobs)
    jobs_wall = time.perf_counter() - t0
    # training conditions whose every start shear-jammed: no model, reported in cost.json
    untrainable = [r["untrainable"] for r in results if isinstance(r, dict) and "untrainable" in r]
    # report: every finished job of the study, this sitting's and earlier ones
    recs = _records(name, out)
    summary = write_outputs(name, out, recs)
    sitting = {"finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
               "wall_s": time.perf_counter() - t_start,
               "runner_cpu_s": time.process_time() - c_start, "sampling": samp,
               "jobs_run": [j["key"] for j in todo], "jobs_skipped": skipped,
               "untrainable": untrainable,
               "jobs_wall_s": jobs_wall, "jobs": jobs, "threads": threads}
    cost = _write_cost(name, out, sitting, cache_dir, recs)
    log.info("study %s: %d rows in %s (%.0f s this sitting)", name, len(summary),
             out / "summary.json", sitting["wall_s"])
    return {"rows": summary, "cost": cost, "skipped_jobs": skipped, "untrainable": untrainable,
            "ran_jobs": [j["key"] for j in todo], "missing_data": missing}


def _records(name: str, out: Path) -> dict:
    """``{job key: rows file}`` of the jobs the study defines now, in the study's order; a job
    whose training data were sampled under another definition (its recorded cache key is not
    the condition's key now: another time-step rule, another protocol) is left out until the
    runner has done it again, and so are a job's rows (and rheology entries) on a test
    condition sampled under another definition (:func:`_drop_stale_tests`), so a summary
    never mixes two sampling rules."""
    study = STUDIES[name]
    recs = {}
    for _, trains, tests in study.group_conditions():
        for tc in trains:
            for i in INPUT_SETS:
                p = out / "rows" / f"{tc.name}__{i}.json"
                if not p.is_file():
                    continue
                rec = json.loads(p.read_text())
                if (rec.get("data_keys") or {}).get(tc.name) != tc.data_key():
                    log.info("%s: rows of %s__%s are from data of another sampling: left out "
                             "of the summary until the job runs again", name, tc.name, i)
                    continue
                recs[f"{tc.name}__{i}"] = _drop_stale_tests(name, f"{tc.name}__{i}", rec, tests)
    return recs


def _drop_stale_tests(name: str, key: str, rec: dict, tests: list) -> dict:
    """``rec`` without its rows and rheology entries of the test conditions whose recorded
    cache key is not theirs now (a row is matched to its condition by its test parameters, its
    ``state`` and its ``n_particles``; rows of rule 1 have no state and were flowing
    conditions)."""
    keys, param = rec.get("data_keys") or {}, STUDIES[name].param
    stale = [c for c in tests if c.name in keys and keys[c.name] != c.data_key()]
    if not stale:
        return rec
    log.info("%s: rows of %s on %s are from data of another sampling: left out of the summary "
             "until the job runs again", name, key, ", ".join(c.name for c in stale))
    drop = {(json.dumps(c.params(param), sort_keys=True), "arrested" if c.arrested else
             "flowing", int(c.sim["n_particles"])) for c in stale}
    rows = [r for r in rec["rows"] if (json.dumps(r["test"], sort_keys=True),
                                       r.get("state") or "flowing",
                                       int(r["n_particles"])) not in drop]
    rheo = {k: v for k, v in (rec.get("rheology") or {}).items()
            if k not in {c.name for c in stale}}
    return {**rec, "rows": rows, "rheology": rheo}


def write_outputs(name: str, out: Path, recs: dict | None = None) -> list:
    """summary.{json,csv,md}, rheology.json and the figures from the finished jobs (their
    records ``recs``, :func:`_records`, read from ``out`` when not given)."""
    study = STUDIES[name]
    recs = list((_records(name, out) if recs is None else recs).values())
    rows = [r for rec in recs for r in rec["rows"]]
    rheo = {}
    for rec in recs:
        rheo.update(rec["rheology"])
    report.write_summary(rows, out, study.param)
    atomic_json(out / "rheology.json", rheo)
    groups = [(_group_label(f), f) for f, _, _ in study.group_conditions()]
    if rows:
        report.study_figures(rows, rheo, out, study.param, groups)
    return rows


#: what the numbers of a paper study's ``cost.json`` mean (:func:`fcn_gnn.runner.write_cost`)
COST_NOTE = ("training/evaluation/graphs: sums over finished jobs (CPU of the job's process, wall "
             "of the job); sampling: sums over sittings (CPU of the sampler processes); "
             "data_cpu_s: simulation CPU recorded in the study's run files (run_files: per file, "
             "kept across sittings)")


def _write_cost(name: str, out: Path, sitting: dict, cache_dir: Path, recs: dict) -> dict:
    """``cost.json`` (:func:`fcn_gnn.runner.write_cost`) of the finished jobs (their records
    ``recs``) and every run file of the study (whoever sampled it)."""
    return write_cost(out, name, {k: r["cost"] for k, r in recs.items()}, sitting,
                      [p for c in STUDIES[name].conditions()
                       for p in condition_run_paths(c, cache_dir)], COST_NOTE)


# ---------------------------------------------------------------------------- parallel bench
def _bench_fit(graphs, inputs_cfg: dict, threads: int, epochs: int) -> float:
    torch.set_num_threads(int(threads))
    cfg = schema.validate(OmegaConf.create(inputs_cfg))
    cfg.trainer.max_epochs, cfg.trainer.patience = int(epochs), 10**6
    cfg.trainer.checkpoint_every = int(epochs) + 1  # no checkpoint inside the timed run
    cfg.seed = 0
    tr, va = training_split(cfg, graphs)
    model = build_model(cfg, tr, torch.device("cpu"))
    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        fit(model, tr, va, cfg.trainer, Path(d), 0, torch.device("cpu"))
        return time.perf_counter() - t


def bench_parallel(name: str, train_name: str, cache_dir, epochs: int = 5) -> dict:
    """Wall seconds to train the two input sets' models of one training condition for
    ``epochs`` epochs: two joblib jobs of one torch thread each against one after the other
    with two threads (the two ways ``run_study`` can use two cores)."""
    cond = next((c for c in STUDIES[name].conditions() if c.name == train_name), None)
    if cond is None:
        raise StudyError(f"{name}: no condition {train_name!r}")
    paths = condition_paths(cond, cache_dir, False)
    if paths is None:
        raise StudyError(f"{name}/{train_name}: data not in the cache {cache_dir}")
    cfgs = {i: compose_train_cfg(i, ["trainer.tensorboard=false", "trainer.progress=false"])
            for i in INPUT_SETS}
    data = {i: condition_graphs(cond, paths, dict(graph_kwargs(c), noise_seed=0))
            for i, c in cfgs.items()}
    plain = {i: OmegaConf.to_container(c, resolve=True) for i, c in cfgs.items()}
    t = time.perf_counter()
    Parallel(n_jobs=2)(delayed(_bench_fit)(data[i], plain[i], 1, epochs) for i in INPUT_SETS)
    par = time.perf_counter() - t
    t = time.perf_counter()
    for i in INPUT_SETS:
        _bench_fit(data[i], plain[i], 2, epochs)
    ser = time.perf_counter() - t
    return {"condition": train_name, "graphs": len(data["paper"]), "epochs": epochs,
            "jobs2_threads1_wall_s": par, "jobs1_threads2_wall_s": ser,
            "load_average": os.getloadavg()}


# ---------------------------------------------------------------------------- CLI
def main(argv=None) -> int:
    ap = argparse.ArgumentParser(
        prog="python -m fcn_gnn.study",
        description="Sample, train, evaluate and report a paper study (fcn_gnn/study.py).")
    ap.add_argument("name", choices=sorted(STUDIES))
    ap.add_argument("overrides", nargs="*",
                    help="trainer config overrides (Hydra syntax), e.g. trainer.max_epochs=100")
    ap.add_argument("--results", default="results", help="results folder (default: results)")
    ap.add_argument("--cache-dir", default=None, help="sample cache ($FCN_CACHE or data/cache)")
    ap.add_argument("--jobs", type=int, default=2, help="training jobs at once (default 2)")
    ap.add_argument("--threads", type=int, default=1, help="torch threads per job (default 1)")
    ap.add_argument("--sample-workers", type=int, default=2)
    ap.add_argument("--inputs", nargs="+", default=list(INPUT_SETS), choices=INPUT_SETS)
    ap.add_argument("--model", action="append", default=[], metavar="INPUTS=NAME",
                    help="model config (fcn_gnn/conf/model/) of an input set; default "
                         + ", ".join(f"{k}={v}" for k, v in DEFAULT_MODELS.items()))
    ap.add_argument("--group", action="append", default=None,
                    help="run only this group (repeatable), e.g. stress10; default: all")
    ap.add_argument("--no-sample", action="store_true",
                    help="do not sample; skip conditions whose data are not in the cache")
    ap.add_argument("--no-train", action="store_true",
                    help="evaluate only: jobs whose model folder is complete are evaluated "
                         "(e.g. on newly sampled arrested conditions), others skipped")
    ap.add_argument("--bench-parallel", metavar="TRAIN_CONDITION", default=None,
                    help="only measure 2 jobs x 1 thread against 1 job x 2 threads on this "
                         "cached training condition (prints JSON)")
    ap.add_argument("--bench-epochs", type=int, default=5)
    a = ap.parse_intermixed_args(argv)
    if a.bench_parallel:
        cache = a.cache_dir or os.environ.get("FCN_CACHE", "data/cache")
        print(json.dumps(bench_parallel(a.name, a.bench_parallel, cache, a.bench_epochs)))
        return 0
    try:
        models = {}
        for m in a.model:
            k, sep, v = m.partition("=")
            if not sep or k not in INPUT_SETS or not v:
                raise StudyError(f"--model {m!r} is invalid: INPUTS=NAME with INPUTS in "
                                 f"{list(INPUT_SETS)} and NAME a file of fcn_gnn/conf/model/")
            models[k] = v
        res = run_study(a.name, a.results, a.cache_dir, a.jobs, a.threads, a.sample_workers,
                        a.inputs, a.group, not a.no_sample, a.overrides, models=models,
                        train=not a.no_train)
    except (StudyError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{len(res['rows'])} rows -> {Path(a.results) / a.name / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
