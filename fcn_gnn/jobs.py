"""The job layer of every study runner (:mod:`fcn_gnn.study`, :mod:`fcn_gnn.beyond`).

A *job* trains (or reuses) one model and scores it; it is finished when its rows file
``rows/<key>.json`` records the config hash (:func:`config_hash`) and the data keys
(:func:`data_keys`) it was made with, and the model folder it names still verifies
(:func:`job_done`).  This module holds what every runner needs for that:

- config: :func:`compose_train_cfg` (the trainer config of an input set, :data:`INPUT_SETS`,
  :data:`DEFAULT_MODELS`);
- identity: :func:`config_hash` / :func:`config_hashes` (what a job computes, without progress
  bars, threads, locations), :func:`hash_in`, :func:`data_keys` (the cache keys of its data);
- staleness: :func:`job_done`, :func:`model_complete`, :func:`earlier_training` (what
  the sitting that trained a reloaded model recorded of it), the run folder's stamp
  (:func:`stamp_stale`, :func:`write_stamp`: a change of config or data drops the checkpoints);
- data of a condition: :func:`condition_paths` (run files, sampled if asked),
  :func:`condition_graphs`, :func:`arrest_counts` / :func:`condition_jammed` (arrest rule
  :data:`RULE_VERSION`), :func:`arrest_entry`;
- records: :func:`summary_row` (one row of ``summary.json``), :func:`atomic_json`,
  :func:`rel_path` (paths in records, relative to the repository).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from hydra.errors import OverrideParseException

from fcn_common.fileio import sha256_file
from fcn_gnn import CONF_DIR, schema
from fcn_gnn.dataset import FCNDataset
from fcn_gnn.io import read_run
from fcn_gnn.keys import canonical_mode_kwargs, canonical_sim, content_digest
from fcn_gnn.report import atomic_text
from fcn_gnn.sample import ensure_dataset, run_path

__all__ = ["ROOT", "RULE_VERSION", "StudyError", "INPUT_SETS", "DEFAULT_MODELS",
           "compose_train_cfg", "atomic_json", "rel_path", "config_hash",
           "config_hashes", "hash_in", "data_keys", "intervals_over_graphs", "job_done",
           "model_complete",
           "stamp_stale", "trained_on", "write_stamp", "condition_paths",
           "condition_run_paths",
           "condition_graphs", "arrest_counts", "arrest_counts_of", "earlier_training", "condition_jammed", "arrest_entry",
           "summary_row"]

ROOT = Path(__file__).resolve().parents[1]

#: version of the rule that classifies conditions as jammed (:mod:`fcn_gnn.study`), recorded in
#: every rows file: 1 (no record) = jammed when half the starts jammed, 2 = only when no start
#: flows
RULE_VERSION = 2


class StudyError(ValueError):
    """A study cannot run as asked (names the study, the option or file, and what is allowed)."""


# ---------------------------------------------------------------------------- records
def atomic_json(path: Path, obj) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically (temporary file, then rename)."""
    atomic_text(path, json.dumps(obj, indent=1) + "\n")


def rel_path(path) -> str:
    """``path`` relative to the repository root (as records store it), else absolute."""
    path = Path(path).resolve()
    try:
        return str(path.relative_to(ROOT))
    except ValueError:
        return str(path)


def summary_row(train_p, test_p, inputs, model, m, n_particles, n_train, jammed, model_dir,
                arrest=None) -> dict:
    """One summary row (:data:`fcn_gnn.report.SUMMARY_KEYS`) of ``model`` trained at
    parameters ``train_p`` and scored at ``test_p`` with metrics ``m``
    (:func:`fcn_gnn.metrics.binary_metrics`; None: not scored); ``arrest``: ``state``,
    ``n_arrested``, ``n_resumed_episodes`` of the test condition (optional keys)."""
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


# ---------------------------------------------------------------------------- config
#: the input sets of a study job (``fcn_gnn/conf/inputs/NAME.yaml``)
INPUT_SETS = ("paper", "engineered")
#: model config (fcn_gnn/conf/model/) of each input set: the paper's inputs go to the DeepGCN whose
#: edge encoder computes the surface gap from r and the radii inside the model (issue 8 §3);
#: ``--model INPUTS=NAME`` chooses another (e.g. paper=deepgcn, the paper's linear encoder)
DEFAULT_MODELS = {"paper": "deepgcn_gap", "engineered": "deepgcn"}


def compose_train_cfg(inputs: str, overrides=(), model: str | None = None):
    """The trainer config of one input set: ``fcn_gnn/conf/train.yaml`` + ``+inputs=NAME`` +
    ``model=MODEL`` (default :data:`DEFAULT_MODELS`) + ``overrides``, validated by the
    schema."""
    if inputs not in INPUT_SETS:
        raise StudyError(f"inputs={inputs!r} is invalid: allowed {list(INPUT_SETS)}")
    schema.register()
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        try:
            cfg = compose("train", overrides=[f"+inputs={inputs}",
                                              f"model={model or DEFAULT_MODELS[inputs]}",
                                              *overrides])
        except OverrideParseException as e:
            # a stray word on the command line (e.g. a second group after --group) lands here
            raise StudyError(f"a trainer override is invalid: {str(e).splitlines()[0]}; "
                             "each is KEY=VALUE in Hydra syntax "
                             "(every word after the options is read as one; repeat --group "
                             "for several groups)") from None
    return schema.validate(cfg)


# ---------------------------------------------------------------------------- identity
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
    the integers of float fields as floats (:func:`fcn_gnn.keys.canonical_sim`), so that
    ``data.sim.stress=10`` hashes as ``10.0`` (floats hash as they always did)."""
    if not isinstance(data, dict):
        return
    conds = [data, data.get("sampling"), data.get("train"), *(data.get("tests") or [])]
    for node in (n for n in conds if isinstance(n, dict)):
        for k, canon in (("sim", canonical_sim), ("mode_kwargs", canonical_mode_kwargs)):
            if isinstance(node.get(k), dict):
                node[k] = canon(node[k])


def config_hash(cfg: dict, legacy: bool = False) -> str:
    """Hash (:func:`fcn_gnn.keys.content_digest`) of a job's trainer config (a plain dict)
    without :data:`_HASH_IGNORED` and :data:`_HASH_LOCATIONS`, and without the keys of
    :data:`_HASH_INERT_DEFAULTS` where they hold their inert value.  ``legacy=True``: the hash
    of records made before the locations were left out (they hold the cache path of their
    sitting; :func:`config_hashes`)."""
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
    return content_digest(c)


def config_hashes(cfg: dict) -> tuple:
    """``(hash, legacy hash)`` of a config: a record holding either was made with it (the
    legacy one only under the cache path of that record's sitting)."""
    return config_hash(cfg), config_hash(cfg, legacy=True)


def hash_in(recorded, wanted) -> bool:
    """``recorded`` is ``wanted`` (a hash) or one of ``wanted`` (:func:`config_hashes`)."""
    return recorded in ((wanted,) if isinstance(wanted, str) else tuple(wanted))


def data_keys(conditions) -> dict:
    """``{condition name: cache key of its data}`` (:func:`fcn_gnn.sample.sampling_key`): what a
    finished job records, so that a job whose data would now be sampled differently (another
    time-step rule, another protocol) is run again rather than skipped."""
    return {c.name: c.data_key() for c in conditions}


# ---------------------------------------------------------------------------- staleness
def model_complete(model_dir: Path) -> bool:
    """A model folder whose weights match the SHA-256 its ``model.json`` records."""
    try:
        doc = json.loads((Path(model_dir) / "model.json").read_text())
        return sha256_file(Path(model_dir) / doc["weights"]["file"]) == doc["weights"]["sha256"]
    except (OSError, ValueError, KeyError, TypeError):
        return False


def _old_rule(rec: dict) -> bool:
    """A rows file written under an older jammed rule whose classification may change: one
    with a jammed test condition (rule 1 dropped every frame of a condition half of whose
    starts jammed)."""
    return int(rec.get("rule_version", 1)) < RULE_VERSION and any(
        r.get("jammed") for r in rec.get("rows", []))


def intervals_over_graphs(rec: dict) -> bool:
    """A record scored before intervals resampled independent starts (issue 19 section 5): a
    row with metrics whose ``ci_over`` is not ``"starts"`` (its frames were resampled as if
    independent, too narrow).  Its job is scored again from the same model."""
    return any(r.get("ci_over") != "starts" and (r.get("accuracy") is not None
                                                 or r.get("mcc") is not None)
               for r in rec.get("rows", []))


def trained_on(model_dir: Path) -> int | None:
    """Training graphs a model folder records (``meta.n_train_graphs``), else None."""
    try:
        return int(json.loads((Path(model_dir) / "model.json").read_text())["meta"]
                   ["n_train_graphs"])
    except (OSError, ValueError, KeyError, TypeError):
        return None


def earlier_training(rows_path: Path, model_dir: Path) -> tuple[dict, dict]:
    """``(fit info, cost)`` of a model reloaded from an earlier sitting: the ``fit`` that the
    job's rows file ``rows_path`` recorded (marked ``"reloaded": True``) and its ``cost``, whose
    training seconds are this model's, when the file was written for the ``model.json`` that
    ``model_dir`` holds now (a sitting that reloads the model carries them on instead of its
    reload time); else ``({"reloaded": True}, {})``."""
    try:
        rec = json.loads(Path(rows_path).read_text())
        same = rec.get("model_json_sha256") == sha256_file(Path(model_dir) / "model.json")
    except (OSError, ValueError, AttributeError):
        rec, same = {}, False
    if not (same and isinstance(rec, dict)):
        rec = {}
    return {**(rec.get("fit") or {}), "reloaded": True}, rec.get("cost") or {}


def job_done(rows_path: Path, model_dir: Path, test_names, cfg_hash=None,
             keys: dict | None = None) -> bool:
    """A finished job: rows file readable, covering ``test_names``, made with the config of
    hash ``cfg_hash`` (if given; a str or the tuple of :func:`config_hashes`) from the data of
    cache keys ``keys`` (if given: every listed condition recorded with that key), whose
    intervals resample starts (:func:`intervals_over_graphs`), and a model folder whose
    ``model.json`` and weights match the recorded checksums and whose training set has the
    size its rows name."""
    try:
        rec = json.loads(Path(rows_path).read_text())
        if intervals_over_graphs(rec):
            return False
        if cfg_hash is not None and not hash_in(rec.get("config_hash"), cfg_hash):
            return False
        if keys is not None:
            have = rec.get("data_keys") or {}
            if any(have.get(name) != k for name, k in keys.items()):
                return False
        if _old_rule(rec):
            return False
        if rec.get("model_json_sha256") != sha256_file(Path(model_dir) / "model.json"):
            return False
        # rows that name more (or fewer) training graphs than the model was trained on: the
        # condition gives other frames now (an older jammed rule dropped some), retrain
        n_model = trained_on(model_dir)
        if n_model is not None and any(
                r.get("model") == "deepgcn" and r.get("n_train_graphs") not in (None, n_model)
                for r in rec.get("rows", [])):
            return False
        if not model_complete(model_dir):
            return False
    except (OSError, ValueError, KeyError, TypeError):
        return False
    return set(test_names) <= set(rec.get("tests", []))


def stamp_stale(run_dir: Path, hashes: tuple, data_key: str) -> bool:
    """The run folder's stamp (``run_dir/config_hash``: ``"<config hash> <data key>"``, written
    by :func:`write_stamp`) exists and names another config (neither of ``hashes``, the tuple
    of :func:`config_hashes`) or other data: its checkpoints must not be resumed."""
    stamp = Path(run_dir) / "config_hash"
    return stamp.is_file() and stamp.read_text().split() not in [[h, data_key] for h in hashes]


def write_stamp(run_dir: Path, chash: str, data_key: str) -> None:
    """Create ``run_dir`` and stamp it with the config hash and data key it trains with."""
    Path(run_dir).mkdir(parents=True, exist_ok=True)
    (Path(run_dir) / "config_hash").write_text(f"{chash} {data_key}\n")


# ---------------------------------------------------------------------------- condition data
def condition_run_paths(cond, cache_dir) -> list:
    """The cache paths of a condition's run files (one per seed), whether or not they exist."""
    samp = dict(cond.sampling)
    mode, n_frames = samp.pop("mode"), samp.pop("n_frames")
    cfg = cond.sim_config()
    return [run_path(cache_dir, cfg, mode, n_frames, s, **samp) for s in cond.seeds]


def condition_paths(cond, cache_dir, sample: bool, on_corrupt: str = "raise"):
    """Run files of a condition (sampling what is missing when ``sample``), or None when
    ``sample`` is false and some file is not in the cache; ``on_corrupt``: ``data.on_corrupt``
    (:func:`fcn_gnn.sample.ensure_dataset`)."""
    if not sample and not all(p.is_file() for p in condition_run_paths(cond, cache_dir)):
        return None
    samp = dict(cond.sampling)
    mode, n_frames = samp.pop("mode"), samp.pop("n_frames")
    return ensure_dataset(cond.sim_config(), mode, n_frames, list(cond.seeds), cache_dir,
                          progress=False, verify="header", on_corrupt=on_corrupt, **samp)


def condition_graphs(cond, paths, gkw: dict) -> list:
    """The graphs of a condition's run files (graph settings ``gkw``), restricted to its strain
    window when the condition selects one (``cond.select``: ``strain``, ``window``)."""
    ds = FCNDataset.from_runs(paths, name=cond.name, allow_empty=True, **gkw)
    graphs = ds.graphs
    if cond.select:
        lo = float(cond.select["strain"]) - 1e-6
        hi = float(cond.select["strain"]) + float(cond.select.get("window", 0.0)) + 1e-6
        graphs = [g for g in graphs if lo <= float(g.strain.item()) <= hi]
    return graphs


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
    return arrest_counts_of([read_run(p, frames=False).attrs.get("meta", {}) for p in paths])


def arrest_counts_of(metas) -> dict:
    """:func:`arrest_counts` from the run files' metadata, already read."""
    starts = [s for m in metas for s in _starts_of(m)]
    arrested = [s for s in starts if s[0] == "arrested"]
    return {"n_starts": len(starts), "n_arrested": len(arrested),
            "n_resumed_episodes": int(sum(s[2] for s in starts)),
            "strain_at_arrest": [s[1] for s in arrested]}


def condition_jammed(paths) -> tuple[bool, int, int]:
    """(jammed, arrested starts, starts) of a condition's runs: jammed when no start flows
    (rule :data:`RULE_VERSION` = 2)."""
    c = arrest_counts(paths)
    n_j, n = c["n_arrested"], c["n_starts"]
    return (n > 0 and n_j == n), n_j, n


def arrest_entry(arrest: dict) -> dict:
    """The arrest record of a condition in ``rheology.json``: state, counts, strains at
    arrest (and their mean where known); an arrested condition has no viscosity (its frames'
    instantaneous creep rates are noise about 0, of either sign): ``eta_r`` None."""
    gam = [g for g in arrest["strain_at_arrest"] if g is not None]
    none = {"eta_r": None, "eta_r_err": None} if arrest["state"] == "arrested" else {}
    return {**none, "state": arrest["state"], "n_arrested": arrest["n_arrested"],
            "n_resumed_episodes": arrest["n_resumed_episodes"],
            "strain_at_arrest": arrest["strain_at_arrest"],
            "strain_at_arrest_mean": float(np.mean(gam)) if gam else None}
