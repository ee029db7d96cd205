"""Run a paper study end to end: ``python -m fcn_gnn.study NAME [options] [train overrides]``.

``NAME`` is a study of :data:`fcn_gnn.studies.STUDIES` (``phi_sigma``, ``mu_s``, ``mu_r``,
``strain``; ``smoke`` is a tiny grid for tests).  The runner

1. checks that no test start shares a packing with a training start
   (:func:`fcn_gnn.studies.check_disjoint`; an overlap is an error before anything runs);
2. samples what is missing into the cache (``--cache-dir``, ``$FCN_CACHE`` or ``data/cache``)
   with :func:`fcn_gnn.studies.sample_conditions` (``--sample-workers`` processes);
3. for every training condition x input set (``paper``, ``engineered``: ``conf/inputs/``)
   trains a DeepGCN (the trainer config ``conf/train.yaml`` + ``+inputs=NAME`` + the given
   overrides; 320 / 80 split by independent start, early stopping; :func:`fcn_gnn.fit.fit`),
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
only for the trainer config it was made with (:func:`config_hash`, which ignores progress
bars, threads, device and the like): after a change of config its checkpoints and model are
dropped and it trains afresh, never resuming a checkpoint of another config.

Lock: one process at a time per results folder.  The runner holds an exclusive lock on
``results/<study>/runs/.study.lock`` (``fcntl.flock``, :func:`results_lock`) from start to end;
a second study process on the same folder stops at once with an error naming the folder and
the holder's PID (it does not wait).  The lock covers everything the runner writes there
(rows, models, runs/ checkpoints and histories, summaries, figures, cost.json, study.log);
under it, temporary files left by killed writers are removed.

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
import contextlib
import json
import logging
import os
import sys
import time
from pathlib import Path

import numpy as np

from fcn_env.fileio import FolderLockedError, folder_lock, remove_stale_tmps, sha256_file
from fcn_gnn.studies import STUDIES, Condition, check_disjoint

log = logging.getLogger("fcn_gnn.study")

__all__ = ["StudyError", "run_study", "main", "INPUT_SETS", "job_done", "data_keys",
           "results_lock", "RESULTS_LOCK", "RULE_VERSION", "arrest_counts"]

ROOT = Path(__file__).resolve().parents[1]
INPUT_SETS = ("paper", "engineered")
#: model config (conf/model/) of each input set: the paper's inputs go to the DeepGCN whose
#: edge encoder computes the surface gap from r and the radii inside the model (issue 8 §3);
#: ``--model INPUTS=NAME`` chooses another (e.g. paper=deepgcn, the paper's linear encoder)
DEFAULT_MODELS = {"paper": "deepgcn_gap", "engineered": "deepgcn"}


#: version of the rule that classifies conditions as jammed (module docstring), recorded in every
#: rows file: 1 (no record) = jammed when half the starts jammed, 2 = only when no start flows
RULE_VERSION = 2


class StudyError(ValueError):
    """A study cannot run as asked (names the study, the option or file, and what is allowed)."""


# ---------------------------------------------------------------------------- helpers
def _atomic_json(path: Path, obj) -> None:
    from fcn_gnn.report import atomic_text

    atomic_text(path, json.dumps(obj, indent=1) + "\n")


def _rel(path: Path) -> str:
    path = Path(path).resolve()
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def _group_label(fixed: dict) -> str:
    return "_".join(f"{k}{v:g}" for k, v in sorted(fixed.items())) or "all"


def compose_train_cfg(inputs: str, overrides=(), model: str | None = None):
    """The trainer config of one input set: ``conf/train.yaml`` + ``+inputs=NAME`` +
    ``model=MODEL`` (default :data:`DEFAULT_MODELS`) + ``overrides``, validated by the
    schema."""
    from hydra import compose, initialize_config_dir
    from hydra.core.global_hydra import GlobalHydra

    from fcn_gnn import schema

    if inputs not in INPUT_SETS:
        raise StudyError(f"inputs={inputs!r} is invalid: allowed {list(INPUT_SETS)}")
    schema.register()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        cfg = compose("train", overrides=[f"+inputs={inputs}",
                                          f"model={model or DEFAULT_MODELS[inputs]}", *overrides])
    return schema.validate(cfg)


def _paths(cond: Condition, cache_dir, sample: bool, on_corrupt: str = "raise"):
    """Run files of a condition (sampling what is missing when ``sample``), or None when
    ``sample`` is false and some file is not in the cache; ``on_corrupt``: ``data.on_corrupt``
    (:func:`fcn_gnn.sample.ensure_dataset`)."""
    from fcn_gnn.sample import ensure_dataset, run_path

    samp = dict(cond.sampling)
    mode, n_frames = samp.pop("mode"), samp.pop("n_frames")
    cfg = cond.sim_config()
    if not sample and not all(run_path(cache_dir, cfg, mode, n_frames, s, **samp).is_file()
                              for s in cond.seeds):
        return None
    return ensure_dataset(cfg, mode, n_frames, list(cond.seeds), cache_dir, progress=False,
                          verify="header", on_corrupt=on_corrupt, **samp)


def _starts_of(meta: dict) -> list:
    """Per start of a run: ``(state, strain at arrest, resumed episodes)`` from its
    ``meta["arrest_starts"]``; files that predate it give arrested / flowing by ``jammed``
    (steady, episode) or ``jammed_starts`` (one start per frame otherwise), no episodes."""
    if "arrest_starts" in meta:
        return [(r["state"], r.get("strain_at_arrest"), int(r.get("n_resumed_episodes", 0)))
                for r in meta["arrest_starts"]]
    samp = meta.get("sampling", {})
    if samp.get("mode") in ("steady", "episode"):
        return [("arrested" if meta.get("jammed") else "flowing",
                 meta.get("jammed_at_strain"), 0)]
    jam = set(meta.get("jammed_starts", []))
    return [("arrested" if k in jam else "flowing", None, 0)
            for k in range(int(samp.get("n_frames", 1)))]


def arrest_counts(paths) -> dict:
    """``n_starts``, ``n_arrested`` (starts whose end state is a confirmed arrest),
    ``n_resumed_episodes`` (slow episodes that flowed again, all starts) and
    ``strain_at_arrest`` (per arrested start, None where a file predates the record) of a
    condition's run files."""
    from fcn_gnn.io import read_run

    starts = [s for p in paths for s in _starts_of(read_run(p, frames=False).attrs.get(
        "meta", {}))]
    arrested = [s for s in starts if s[0] == "arrested"]
    return {"n_starts": len(starts), "n_arrested": len(arrested),
            "n_resumed_episodes": int(sum(s[2] for s in starts)),
            "strain_at_arrest": [s[1] for s in arrested]}


def _jammed(paths) -> tuple[bool, int, int]:
    """(jammed, arrested starts, starts) of a condition's runs: jammed when no start flows
    (rule 2, module docstring)."""
    c = arrest_counts(paths)
    n_j, n = c["n_arrested"], c["n_starts"]
    return (n > 0 and n_j == n), n_j, n


def _graphs(cond: Condition, paths, gkw: dict) -> list:
    from fcn_gnn.dataset import FCNDataset

    ds = FCNDataset.from_runs(paths, name=cond.name, allow_empty=True, **gkw)
    graphs = ds.graphs
    if cond.select:
        lo = float(cond.select["strain"]) - 1e-6
        hi = float(cond.select["strain"]) + float(cond.select.get("window", 0.0)) + 1e-6
        graphs = [g for g in graphs if lo <= float(g.strain.item()) <= hi]
    return graphs


#: settings that do not change what a job computes (left out of its config hash)
_HASH_IGNORED = {"trainer": ("progress", "resume", "tensorboard", "num_threads", "device",
                             "eval_batch_size"), "<root>": ("output_dir", "plots", "notes"),
                 "data": ("on_corrupt",)}


#: keys added after models were committed, by section, with the value that trains as before:
#: a config holding that value hashes as if the key did not exist
_HASH_INERT_DEFAULTS = {"trainer": {"scheduler": {}}, "data": {"half_turn_augment": False}}


#: where the data lie, not what they are (their identity is the jobs' data keys): left out of
#: the hash, so that moving the cache (``$FCN_CACHE``) reruns nothing
_HASH_LOCATIONS = {"data": ("cache_dir",)}


def _canonical_data(data) -> None:
    """In place: the conditions' ``sim`` and ``mode_kwargs`` of a config's ``data`` node with
    the integers of float fields as floats (:func:`fcn_gnn.sample.canonical_sim`), so that
    ``data.sim.stress=10`` hashes as ``10.0`` (floats hash as they always did)."""
    from fcn_gnn.sample import canonical_mode_kwargs, canonical_sim

    if not isinstance(data, dict):
        return
    conds = [data, data.get("sampling"), data.get("train"), *(data.get("tests") or [])]
    for node in (n for n in conds if isinstance(n, dict)):
        for k, canon in (("sim", canonical_sim), ("mode_kwargs", canonical_mode_kwargs)):
            if isinstance(node.get(k), dict):
                node[k] = canon(node[k])


def config_hash(cfg: dict, legacy: bool = False) -> str:
    """SHA-256 of a job's trainer config (a plain dict) without :data:`_HASH_IGNORED` and
    :data:`_HASH_LOCATIONS`.  ``legacy=True``: the hash of records made before the locations
    were left out (they hold the cache path of their sitting; :func:`config_hashes`)."""
    c = json.loads(json.dumps(cfg))
    _canonical_data(c.get("data"))
    if not legacy:
        for section, keys in _HASH_LOCATIONS.items():
            for k in keys:
                if isinstance(c.get(section), dict):
                    c[section].pop(k, None)
    for k in _HASH_IGNORED["<root>"]:
        c.pop(k, None)
    for section in ("trainer", "data"):
        for k in _HASH_IGNORED[section]:
            if isinstance(c.get(section), dict):
                c[section].pop(k, None)
    for section, inert in _HASH_INERT_DEFAULTS.items():  # added later: old hashes hold
        for k, v in inert.items():
            if k in c.get(section, {}) and c[section][k] == v:
                c[section].pop(k)
    from fcn_gnn.sample import content_digest

    return content_digest(c)


def config_hashes(cfg: dict) -> tuple:
    """``(hash, legacy hash)`` of a config: a record holding either was made with it (the
    legacy one only under the cache path of that record's sitting)."""
    return config_hash(cfg), config_hash(cfg, legacy=True)


def _hash_in(recorded, wanted) -> bool:
    return recorded in ((wanted,) if isinstance(wanted, str) else tuple(wanted))


def data_keys(conditions) -> dict:
    """``{condition name: cache key of its data}`` (:func:`fcn_gnn.sample.sampling_key`): what a
    finished job records, so that a job whose data would now be sampled differently (another
    time-step rule, another protocol) is run again rather than skipped."""
    return {c.name: c.data_key() for c in conditions}


def job_done(rows_path: Path, model_dir: Path, test_names, cfg_hash=None,
             keys: dict | None = None) -> bool:
    """A finished job: rows file readable, covering ``test_names``, made with the config of
    hash ``cfg_hash`` (if given; a str or the tuple of :func:`config_hashes`) from the data of
    cache keys ``keys`` (if given: every listed condition recorded with that key), and a model
    folder whose ``model.json`` and weights match the recorded checksums."""
    try:
        rec = json.loads(Path(rows_path).read_text())
        if cfg_hash is not None and not _hash_in(rec.get("config_hash"), cfg_hash):
            return False
        if keys is not None:
            have = rec.get("data_keys") or {}
            if any(have.get(name) != k for name, k in keys.items()):
                return False
        if _old_rule(rec):
            return False
        doc_path = Path(model_dir) / "model.json"
        if rec.get("model_json_sha256") != sha256_file(doc_path):
            return False
        doc = json.loads(doc_path.read_text())
        if sha256_file(Path(model_dir) / doc["weights"]["file"]) != doc["weights"]["sha256"]:
            return False
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return set(test_names) <= set(rec.get("tests", []))


def _old_rule(rec: dict) -> bool:
    """A rows file written under an older jammed rule whose classification may change: one
    with a jammed test condition (rule 1 dropped every frame of a condition half of whose
    starts jammed)."""
    return int(rec.get("rule_version", 1)) < RULE_VERSION and any(
        r.get("jammed") for r in rec.get("rows", []))


def _model_complete(model_dir: Path) -> bool:
    try:
        doc = json.loads((Path(model_dir) / "model.json").read_text())
        return sha256_file(Path(model_dir) / doc["weights"]["file"]) == doc["weights"]["sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        return False


# ---------------------------------------------------------------------------- one job
def _row(train_p, test_p, inputs, model, m, n_particles, n_train, jammed, model_dir,
         arrest=None):
    """One summary row (fcn_gnn.report.SUMMARY_KEYS); ``arrest``: ``state``, ``n_arrested``,
    ``n_resumed_episodes`` of the test condition (optional keys)."""
    row = {"train": train_p, "test": test_p, "inputs": inputs, "model": model,
           "accuracy": None if m is None else float(m["accuracy"]),
           "accuracy_ci": None if m is None or m["accuracy_ci_low"] is None
           else [float(m["accuracy_ci_low"]), float(m["accuracy_ci_high"])],
           # the interval resamples independent starts (fcn_gnn.metrics), or graphs where the
           # graphs do not name their start
           "ci_over": None if m is None else m.get("ci_over", "graphs"),
           "n_starts": None if m is None else m.get("n_starts"),
           "mcc": None if m is None else float(m["mcc"]),
           "prevalence": None if m is None else float(m["prevalence"]),
           "n_graphs": 0 if m is None else int(m["n_graphs"]),
           "n_particles": int(n_particles), "n_train_graphs": int(n_train),
           "jammed": bool(jammed)}
    if model == "deepgcn":
        row["model_dir"] = model_dir
    if arrest is not None:
        row.update({k: arrest[k] for k in ("state", "n_arrested", "n_resumed_episodes")})
    return row


def _train_job(job: dict) -> dict:
    """Train (or resume, or reload) one model and evaluate it; writes the rows file."""
    import torch
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from fcn_gnn.baselines import make_baselines
    from fcn_gnn.dataset import split_train_val
    from fcn_gnn.evaluate import evaluate, rheology_by_start
    from fcn_gnn.fit import fit, pick_device, predict_graphs, seed_everything
    from fcn_gnn.schema import graph_kwargs, validate

    _setup_logging(job["log_file"], console=False)
    torch.set_num_threads(int(job["threads"]))
    cfg = validate(OmegaConf.create(job["cfg"]))
    tcfg = cfg.trainer
    study, inputs = job["study"], job["inputs"]
    train_c: Condition = job["train"]
    tests: list = job["tests"]
    key = f"{train_c.name}__{inputs}"
    model_dir, run_dir, rows_path = Path(job["model_dir"]), Path(job["run_dir"]), Path(
        job["rows_path"])
    gkw = graph_kwargs(cfg)
    load_kw = dict(gkw, noise_seed=int(cfg.data.noise_seed))
    c0, w0 = time.process_time(), time.perf_counter()
    train_paths = _paths(train_c, job["cache_dir"], True, cfg.data.on_corrupt)
    graphs = _graphs(train_c, train_paths, load_kw)
    if len(graphs) < 2:
        t_jam, t_nj, t_n = _jammed(train_paths)
        if t_n and t_nj == t_n:  # every start shear-jammed: a result to report, not an error
            log.warning("%s/%s: all %d starts of training condition %s shear-jammed (%d "
                        "frames): no model", study, key, t_n, train_c.name, len(graphs))
            import shutil

            # a model and rows of an earlier sampling of this condition are stale now
            rows_path.unlink(missing_ok=True)
            shutil.rmtree(model_dir, ignore_errors=True)
            return {"untrainable": {"train": train_c.name, "inputs": inputs,
                                    "jammed_starts": t_nj, "starts": t_n,
                                    "frames": len(graphs)}}
        raise StudyError(f"{study}: training condition {train_c.name} has {len(graphs)} frames "
                         f"(its runs shear-jammed?): cannot train")
    tr, va = split_train_val(graphs, cfg.data.val_fraction, cfg.data.split_seed,
                             cfg.data.split_by)
    test_data = []
    for c in tests:
        paths = _paths(c, job["cache_dir"], True, cfg.data.on_corrupt)
        jammed, n_j, n = _jammed(paths)
        g = _graphs(c, paths, load_kw)
        if not g and not jammed and not c.arrested:  # arrested: every start flowed, no frame
            raise StudyError(f"{study}: test condition {c.name} has no frames in {paths[0].parent} "
                             f"although {n - n_j} of its {n} starts flow")
        arrest = {**arrest_counts(paths), "state": "arrested" if c.arrested else "flowing"}
        test_data.append((c, g, jammed, n_j, n, arrest))
    data_cpu, data_wall = time.process_time() - c0, time.perf_counter() - w0

    device = pick_device(str(tcfg.device))
    seed = int(cfg.seed)
    c1, w1 = time.process_time(), time.perf_counter()
    chash, legacy = config_hashes(job["cfg"])
    # the stamp covers the trainer config and the training data's cache key: a change of
    # either drops the checkpoints and the model (never resume or reuse across them)
    train_key = data_keys([train_c])[train_c.name]
    stamp_val = f"{chash} {train_key}"
    stamp = run_dir / "config_hash"
    try:  # a model from an earlier sitting (perhaps committed) records its training data
        old_key = json.loads(rows_path.read_text()).get("data_keys", {}).get(train_c.name)
    except (OSError, ValueError, AttributeError):
        old_key = None
    stale = stamp.is_file() and stamp.read_text().split() not in (
        stamp_val.split(), [legacy, train_key])
    if (stale or (old_key is not None and old_key != train_key)) and job.get("no_train"):
        raise StudyError(f"{study}/{key}: --no-train, but the trainer config or the training "
                         "data changed since the model was made: it would be trained afresh")
    if stale or (old_key is not None and old_key != train_key):
        import shutil

        log.warning("%s/%s: the trainer config or the training data changed since the last "
                    "sitting (%s -> %s): training afresh", study, key,
                    stamp.read_text().strip() if stale else old_key, stamp_val)
        shutil.rmtree(run_dir / "checkpoints", ignore_errors=True)
        shutil.rmtree(model_dir, ignore_errors=True)
    run_dir.mkdir(parents=True, exist_ok=True)
    stamp.write_text(stamp_val + "\n")
    if job.get("no_train") and not _model_complete(model_dir):
        raise StudyError(f"{study}/{key}: --no-train, but the model folder {model_dir} is not "
                         "complete")
    if _model_complete(model_dir):  # trained in an earlier sitting: evaluate only
        from fcn_gnn.predict import FCNPredictor

        model = FCNPredictor.load(model_dir).model.to(device)
        fit_info = {"reloaded": True}
        log.info("%s/%s: model folder complete, evaluating without retraining", study, key)
    else:
        seed_everything(seed, bool(tcfg.deterministic))
        g0 = tr[0]
        model = instantiate(cfg.model, node_dim=int(g0.x.shape[1]),
                            edge_dim=int(g0.edge_attr.shape[1])).to(device)
        if getattr(model, "standardize", False):
            model.fit_scaler(tr)
            model.to(device)
        OmegaConf.set_struct(cfg, False)
        cfg.trainer.resume = "auto"
        fit_info = fit(model, tr, va, cfg.trainer, run_dir, seed, device,
                       json.dumps(OmegaConf.to_container(cfg, resolve=True)))
        fit_info = {k: v for k, v in fit_info.items() if k != "history"}
        if fit_info["resumed_from_epoch"]:
            log.info("%s/%s: resumed training at epoch %d", study, key,
                     fit_info["resumed_from_epoch"])
        from fcn_gnn.predict import save_model

        val_acc = float(np.mean([np.mean(p == (g.y.numpy() > 0.5)) for p, g in zip(
            predict_graphs(model, va, device), va, strict=True)]))
        save_model(model_dir, model.cpu(), graph_kwargs=gkw, meta={
            "study": study, "train_condition": train_c.name,
            "train": train_c.params(STUDIES[study].param), "sim": train_c.sim,
            "sampling": train_c.sampling, "inputs": inputs, "model_config": job["model_config"],
            "n_train_graphs": len(tr),
            "n_val_graphs": len(va), "val_accuracy": val_acc,
            "best_epoch": fit_info["best_epoch"], "epochs_run": fit_info["epochs_run"]})
        model.to(device)
    train_cpu, train_wall = time.process_time() - c1, time.perf_counter() - w1

    c2, w2 = time.process_time(), time.perf_counter()
    baselines = make_baselines(list(cfg.baselines), tr)
    # a flowing condition none of whose starts flows has no FCN rows (its arrested condition
    # has them); an arrested condition scores its frames at arrest
    scored = [(c.name, None, None, g) for c, g, jammed, _, _, _ in test_data
              if g and (c.arrested or not jammed)]
    ev = evaluate(model, scored, baselines, device, int(tcfg.eval_batch_size))
    param = STUDIES[study].param
    tp = train_c.params(param)
    n_part = int(train_c.sim["n_particles"])
    rows, rheo = [], {}
    rel_model = _rel(model_dir)
    for c, g, jammed, n_j, n, arrest in test_data:
        scores = bool(g) and (c.arrested or not jammed)
        for m in ["deepgcn", *cfg.baselines]:
            met = ev["conditions"][c.name]["models"][m] if scores else None
            # an arrested condition without frames: every start flowed (not jammed)
            r = _row(tp, c.params(param), inputs, m, met, c.sim["n_particles"], len(tr),
                     jammed if c.arrested else (jammed or not g), rel_model, arrest)
            if met is None:
                r["n_graphs"] = len(g)
            rows.append(r)
        rheo[c.name] = {"role": "test", "params": c.params(param), "jammed": bool(jammed),
                        "jammed_starts": n_j, "starts": n, **rheology_by_start(g),
                        **_arrest_entry(arrest)}
    # a training condition trains on the frames of its flowing starts and those its arrested
    # starts wrote before they arrested (or, arrested, on its frames at arrest)
    t_jam, t_nj, t_n = _jammed(train_paths)
    rheo[train_c.name] = {"role": "train", "params": tp, "jammed": bool(t_jam),
                          "jammed_starts": t_nj, "starts": t_n,
                          **rheology_by_start(graphs),
                          **_arrest_entry({**arrest_counts(train_paths), "state": "arrested"
                                           if train_c.arrested else "flowing"})}
    eval_cpu, eval_wall = time.process_time() - c2, time.perf_counter() - w2
    rec = {"study": study, "train": train_c.name, "inputs": inputs,
           "model_config": job["model_config"],
           "tests": [c.name for c in tests], "rows": rows, "rheology": rheo,
           "n_particles": n_part, "fit": fit_info,
           "cost": {"graphs": {"cpu_s": data_cpu, "wall_s": data_wall},
                    "training": {"cpu_s": train_cpu, "wall_s": train_wall},
                    "evaluation": {"cpu_s": eval_cpu, "wall_s": eval_wall},
                    "threads": int(job["threads"])},
           "model_json_sha256": sha256_file(model_dir / "model.json"), "config_hash": chash,
           "data_keys": data_keys([train_c, *tests]), "rule_version": RULE_VERSION}
    _atomic_json(rows_path, rec)  # written last: marks the job finished
    log.info("%s/%s done: training %.0f CPU-s / %.0f s, evaluation %.0f CPU-s", study, key,
             train_cpu, train_wall, eval_cpu)
    return rec["cost"]


def _arrest_entry(arrest: dict) -> dict:
    """The arrest record of a condition in ``rheology.json``: state, counts, strains at
    arrest (and their mean where known); an arrested condition has no viscosity (its frames'
    instantaneous creep rates are noise about 0, of either sign): ``eta_r`` None."""
    gam = [g for g in arrest["strain_at_arrest"] if g is not None]
    none = {"eta_r": None, "eta_r_err": None} if arrest["state"] == "arrested" else {}
    return {**none, "state": arrest["state"], "n_arrested": arrest["n_arrested"],
            "n_resumed_episodes": arrest["n_resumed_episodes"],
            "strain_at_arrest": arrest["strain_at_arrest"],
            "strain_at_arrest_mean": float(np.mean(gam)) if gam else None}


# ---------------------------------------------------------------------------- the study
def _setup_logging(log_file, console=True):
    root = logging.getLogger("fcn_gnn")
    root.setLevel(logging.INFO)
    if log_file is not None and not any(getattr(h, "_fcn_study", None) == str(log_file)
                                        for h in root.handlers):
        Path(log_file).parent.mkdir(parents=True, exist_ok=True)
        fh = logging.FileHandler(log_file)
        fh.setFormatter(logging.Formatter("%(asctime)s %(process)d %(name)s %(levelname)s "
                                          "%(message)s"))
        fh._fcn_study = str(log_file)
        root.addHandler(fh)
    if console and not any(getattr(h, "_fcn_console", False) for h in root.handlers):
        sh = logging.StreamHandler(sys.stderr)
        sh.setFormatter(logging.Formatter("%(asctime)s %(message)s", "%H:%M:%S"))
        # quiet console: the runner's own lines and warnings (everything goes to study.log)
        sh.addFilter(lambda r: r.name.startswith("fcn_gnn.study") or r.levelno >= logging.WARNING)
        sh._fcn_console = True
        root.addHandler(sh)


#: the lock file of a results folder, relative to it (in ``runs/``, which git ignores)
RESULTS_LOCK = Path("runs") / ".study.lock"


def _nested_results(folder: Path) -> bool:
    """A results folder of its own inside another (e.g. ``noise/variants/<v>/noise``)."""
    return (Path(folder) / RESULTS_LOCK).exists()


@contextlib.contextmanager
def results_lock(out):
    """Hold the exclusive lock of results folder ``out`` (``out/runs/.study.lock``,
    :func:`fcn_env.fileio.folder_lock`) for a study run; another process holding it is a
    :class:`StudyError` naming the folder and its PID (no waiting).  Under the lock the
    temporary files of killed writers are removed from ``out`` (nested results folders
    excepted): no other study process writes there while it is held."""
    out = Path(out)
    try:
        with folder_lock(out / RESULTS_LOCK, what=f"results folder {out}"):
            gone = remove_stale_tmps(out, recursive=True, prune=_nested_results)
            if gone:
                log.info("%s: removed %d temporary files of killed writers", out, len(gone))
            yield out
    except FolderLockedError as e:
        raise StudyError(str(e)) from None


def run_study(name: str, results_dir="results", cache_dir=None, jobs: int = 2,
              threads: int = 1, sample_workers: int = 2, inputs=INPUT_SETS, groups=None,
              sample: bool = True, overrides=(), console: bool = True,
              models: dict | None = None, train: bool = True) -> dict:
    """Run (or complete) study ``name``; returns ``{"rows": [...], "cost": {...},
    "skipped_jobs": [...], "ran_jobs": [...], "missing_data": [...]}`` (module docstring).

    The results folder ``results_dir/name`` is locked for the whole run
    (:func:`results_lock`): a second process on it stops at once with a :class:`StudyError`.
    ``train=False`` (``--no-train``): only evaluate models whose folders are complete (a job
    without one is skipped and logged; one whose config or data changed is an error)."""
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


def _run_study(name, results_dir, cache_dir, jobs, threads, sample_workers, inputs, groups,
               sample, overrides, console, models, train=True) -> dict:
    """:func:`run_study` under the results folder's lock (arguments checked there)."""
    study = STUDIES[name]
    cache_dir = Path(cache_dir or os.environ.get("FCN_CACHE", "data/cache"))
    out = Path(results_dir) / name
    out.mkdir(parents=True, exist_ok=True)
    log_file = out / "study.log"
    (out / "runs").mkdir(exist_ok=True)  # checkpoints and histories: not for git
    (out / "runs" / ".gitignore").write_text("*\n")
    _setup_logging(log_file, console=console)
    t_start, c_start = time.perf_counter(), time.process_time()
    grouped = study.group_conditions()
    labels = [_group_label(f) for f, _, _ in grouped]
    if groups is not None:
        bad = [g for g in groups if g not in labels]
        if bad:
            raise StudyError(f"groups {bad} are not groups of study {name!r}: allowed {labels}")
        grouped = [g for g, lab in zip(grouped, labels, strict=True) if lab in groups]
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
    from fcn_gnn.dataset import check_on_corrupt

    on_corrupt = check_on_corrupt(cfgs[inputs[0]].data.on_corrupt) if inputs else "raise"
    log.info("study %s: %d groups, inputs %s (models %s), cache %s", name, len(grouped), inputs,
             {i: models[i] for i in inputs}, cache_dir)

    # ---- sampling
    needed = {c.name: c for _, tr, te in grouped for c in [*tr, *te]}
    samp = {"cpu_s": 0.0, "wall_s": 0.0, "runs": 0}
    missing = []
    if sample:
        from fcn_gnn.studies import sample_conditions

        t0 = time.perf_counter()
        res = sample_conditions(list(needed.values()), cache_dir, sample_workers, log=log.info,
                                on_corrupt=on_corrupt)
        samp = {"cpu_s": float(sum(r[3] for r in res)), "wall_s": time.perf_counter() - t0,
                "runs": len(res)}
    else:
        missing = [c.name for c in needed.values() if _paths(c, cache_dir, False) is None]
        if missing:
            log.warning("no sampling (--no-sample): conditions not (fully) in the cache are "
                        "skipped: %s", missing)

    # ---- jobs
    from omegaconf import OmegaConf

    todo, skipped = [], []
    for _, trains, tests in grouped:
        tests_ok = [c for c in tests if c.name not in missing]
        for tc in trains:
            if tc.name in missing or not tests_ok:
                continue
            for i in inputs:
                key = f"{tc.name}__{i}"
                mdir, rpath = out / "models" / key, out / "rows" / f"{key}.json"
                plain = OmegaConf.to_container(cfgs[i], resolve=True)
                if job_done(rpath, mdir, [c.name for c in tests_ok], config_hashes(plain),
                            data_keys([tc, *tests_ok])):
                    skipped.append(key)
                    log.info("%s/%s finished in an earlier sitting: skipped", name, key)
                    continue
                if not train and not _model_complete(mdir):
                    log.warning("%s/%s: --no-train and no complete model folder: skipped",
                                name, key)
                    continue
                todo.append({"study": name, "inputs": i, "train": tc, "tests": tests_ok,
                             "cfg": plain,
                             "model_dir": str(mdir), "run_dir": str(out / "runs" / key),
                             "rows_path": str(rpath), "cache_dir": str(cache_dir),
                             "threads": threads, "log_file": str(log_file), "key": key,
                             "no_train": not train,
                             "model_config": models[i]})
    t0 = time.perf_counter()
    if todo:
        log.info("%d training jobs (%d at a time, %d torch threads each)", len(todo),
                 min(jobs, len(todo)), threads)
        if jobs == 1 or len(todo) == 1:
            results = [_train_job(j) for j in todo]
        else:
            import warnings

            from joblib import Parallel, delayed

            with warnings.catch_warnings():  # loky's note on workers it recycles: noise here
                warnings.filterwarnings("ignore", message="A worker stopped while some jobs")
                results = Parallel(n_jobs=min(jobs, len(todo)))(
                    delayed(_train_job)(j) for j in todo)
    else:
        results = []
    jobs_wall = time.perf_counter() - t0
    # training conditions whose every start shear-jammed: no model, reported in cost.json
    untrainable = [r["untrainable"] for r in results if isinstance(r, dict) and "untrainable" in r]

    # ---- report (every finished job of the study, this sitting's and earlier ones)
    summary = write_outputs(name, out)
    sitting = {"finished_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
               "wall_s": time.perf_counter() - t_start,
               "runner_cpu_s": time.process_time() - c_start, "sampling": samp,
               "jobs_run": [j["key"] for j in todo], "jobs_skipped": skipped,
               "untrainable": untrainable,
               "jobs_wall_s": jobs_wall, "jobs": jobs, "threads": threads}
    cost = _write_cost(name, out, sitting, cache_dir)
    log.info("study %s: %d rows in %s (%.0f s this sitting)", name, len(summary),
             out / "summary.json", sitting["wall_s"])
    return {"rows": summary, "cost": cost, "skipped_jobs": skipped, "untrainable": untrainable,
            "ran_jobs": [j["key"] for j in todo], "missing_data": missing}


def _records(name: str, out: Path) -> list:
    """Rows files of the jobs the study defines now, in the study's order; a job whose
    training data were sampled under another definition (its recorded cache key is not the
    condition's key now: another time-step rule, another protocol) is left out until the
    runner has done it again, so a summary never mixes two sampling rules."""
    study = STUDIES[name]
    recs = []
    for _, trains, _ in study.group_conditions():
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
                recs.append(rec)
    return recs


def write_outputs(name: str, out: Path) -> list:
    """summary.{json,csv,md}, rheology.json and the figures from the finished jobs."""
    from fcn_gnn import report

    study = STUDIES[name]
    recs = _records(name, out)
    rows = [r for rec in recs for r in rec["rows"]]
    rheo = {}
    for rec in recs:
        rheo.update(rec["rheology"])
    report.write_summary(rows, out, study.param)
    _atomic_json(out / "rheology.json", rheo)
    groups = [(_group_label(f), f) for f, _, _ in study.group_conditions()]
    if rows:
        report.study_figures(rows, rheo, out, study.param, groups)
    return rows


def _write_cost(name: str, out: Path, sitting: dict, cache_dir: Path) -> dict:
    from fcn_gnn.io import read_run
    from fcn_gnn.sample import run_path

    path = out / "cost.json"
    try:
        old = json.loads(path.read_text())
    except (OSError, ValueError):
        old = {}
    sittings = [*old.get("sittings", []), sitting]
    recs = _records(name, out)
    tot = {}
    for phase in ("graphs", "training", "evaluation"):
        tot[phase] = {k: float(sum(r["cost"][phase][k] for r in recs))
                      for k in ("cpu_s", "wall_s")}
    tot["sampling"] = {k: float(sum(s["sampling"][k] for s in sittings))
                       for k in ("cpu_s", "wall_s")}
    # simulation CPU of every run file of the study in the cache (whoever sampled it)
    data_cpu, n_files = 0.0, 0
    seen = set()
    for c in STUDIES[name].conditions():
        samp = dict(c.sampling)
        mode, n_frames = samp.pop("mode"), samp.pop("n_frames")
        for s in c.seeds:
            p = run_path(cache_dir, c.sim_config(), mode, n_frames, s, **samp)
            if p in seen or not p.is_file():
                continue
            seen.add(p)
            try:
                data_cpu += float(read_run(p, frames=False).attrs["meta"].get("cpu_time", 0.0))
                n_files += 1
            except Exception:  # noqa: BLE001 - an unreadable file is reported by sampling
                pass
    cost = {"study": name, **tot, "data_cpu_s": data_cpu, "data_files": n_files,
            "jobs_finished": len(recs), "sittings": sittings,
            "note": "training/evaluation/graphs: sums over finished jobs (CPU of the job's "
                    "process, wall of the job); sampling: sums over sittings (CPU of the "
                    "sampler processes); data_cpu_s: simulation CPU recorded in the study's "
                    "run files"}
    _atomic_json(path, cost)
    return cost


# ---------------------------------------------------------------------------- parallel bench
def _bench_fit(graphs, inputs_cfg: dict, threads: int, epochs: int) -> float:
    import torch
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from fcn_gnn.dataset import split_train_val
    from fcn_gnn.fit import fit, seed_everything
    from fcn_gnn.schema import validate

    torch.set_num_threads(int(threads))
    cfg = validate(OmegaConf.create(inputs_cfg))
    cfg.trainer.max_epochs, cfg.trainer.patience = int(epochs), 10**6
    cfg.trainer.checkpoint_every = int(epochs) + 1  # no checkpoint inside the timed run
    tr, va = split_train_val(graphs, cfg.data.val_fraction, cfg.data.split_seed,
                             cfg.data.split_by)
    seed_everything(0)
    model = instantiate(cfg.model, node_dim=int(tr[0].x.shape[1]),
                        edge_dim=int(tr[0].edge_attr.shape[1]))
    if getattr(model, "standardize", False):
        model.fit_scaler(tr)
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        t = time.perf_counter()
        fit(model, tr, va, cfg.trainer, Path(d), 0, torch.device("cpu"))
        return time.perf_counter() - t


def bench_parallel(name: str, train_name: str, cache_dir, epochs: int = 5) -> dict:
    """Wall seconds to train the two input sets' models of one training condition for
    ``epochs`` epochs: two joblib jobs of one torch thread each against one after the other
    with two threads (the two ways ``run_study`` can use two cores)."""
    from joblib import Parallel, delayed

    from fcn_gnn.schema import graph_kwargs

    cond = next((c for c in STUDIES[name].conditions() if c.name == train_name), None)
    if cond is None:
        raise StudyError(f"{name}: no condition {train_name!r}")
    paths = _paths(cond, cache_dir, False)
    if paths is None:
        raise StudyError(f"{name}/{train_name}: data not in the cache {cache_dir}")
    cfgs = {i: compose_train_cfg(i, ["trainer.tensorboard=false", "trainer.progress=false"])
            for i in INPUT_SETS}
    from omegaconf import OmegaConf

    data = {i: _graphs(cond, paths, dict(graph_kwargs(c), noise_seed=0))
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
                    help="model config (conf/model/) of an input set; default "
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
                                 f"{list(INPUT_SETS)} and NAME a file of conf/model/")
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
