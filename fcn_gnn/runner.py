"""The runner every study shares (:mod:`fcn_gnn.study`, :mod:`fcn_gnn.beyond`): its results
folder, log, lock, workers and ``cost.json``.

A study is a list of job dictionaries (its definition); :func:`run_jobs` runs them one after
the other or in joblib processes, each calling the study's job function, which writes the
job's rows file (:mod:`fcn_gnn.jobs`).  Around that:

- :func:`open_results`: ``<results>/<study>/`` with ``runs/`` (checkpoints and histories,
  ignored by git) and the log ``study.log`` (:func:`setup_logging`);
- :func:`results_lock`: one process at a time per results folder (``runs/.study.lock``);
- :func:`write_cost`: ``<results>/<study>/cost.json``, one format for every study (below),
  with :func:`cost_totals` and :func:`run_file_ledger`.

``cost.json`` (seconds; CPU of the processes that did the work, wall of the work):

- ``study``, ``scale`` (beyond studies: ``full`` or ``smoke``; absent for the paper studies);
- ``jobs``: ``{job key: cost}``, the ``cost`` of every finished job's rows file as the job
  wrote it (a paper study job: ``{"graphs" | "training" | "evaluation": {"cpu_s", "wall_s"},
  "threads"}``; a beyond job: flat ``training_cpu_s``, ``evaluation_cpu_s``, ``wall_s``, ...,
  and the size study's ``per_size``; a job that reloaded a model trained in an earlier sitting
  carries that sitting's training seconds, :func:`fcn_gnn.jobs.earlier_training`);
  ``jobs_finished``: their number;
- ``totals``: flat sums (:func:`cost_totals`): every job's seconds under one flat key each
  (``training_cpu_s`` whether the job wrote ``training_cpu_s`` or ``training: {cpu_s}``),
  summed over the finished jobs, and ``sampling_cpu_s`` / ``sampling_wall_s`` summed over
  the sittings that sampled (the paper studies);
- ``graphs``, ``training``, ``evaluation``, ``sampling``: the same totals by phase,
  ``{"cpu_s", "wall_s"}`` (the keys the totals hold), for the readers of the paper studies;
- ``run_files``: the ledger ``{"<cache key>/<run file>": simulation CPU seconds}`` of the
  study's run files (:func:`run_file_ledger`: merged over sittings, so a file gone from the
  cache keeps its entry and a file read again replaces it); ``before_ledger``: what an older
  ``cost.json`` counted that the ledger has not seen (``{"cpu_s", "files"}``), absent when
  nothing; ``data_cpu_s`` and ``data_files``: the ledger's sum and count plus
  ``before_ledger``'s;
- ``sittings``: one entry per sitting of the study (what the runner passed), oldest first;
  ``note``: what the numbers mean.
"""

from __future__ import annotations

import contextlib
import json
import logging
import sys
import warnings
from pathlib import Path

from joblib import Parallel, delayed

from fcn_common.fileio import FolderLockedError, folder_lock, remove_stale_tmps
from fcn_common.values import is_real
from fcn_gnn.io import read_run
from fcn_gnn.jobs import StudyError, atomic_json

log = logging.getLogger("fcn_gnn.study")

__all__ = ["RESULTS_LOCK", "PHASES", "open_results", "results_lock", "run_jobs",
           "run_file_ledger", "setup_logging", "cost_totals", "write_cost"]

#: the lock file of a results folder, relative to it (in ``runs/``, which git ignores)
RESULTS_LOCK = Path("runs") / ".study.lock"


def setup_logging(log_file, console: bool = True) -> None:
    """Log ``fcn_gnn`` at INFO to ``log_file`` (once per file and process) and, with
    ``console``, the runner's own lines and every warning to stderr."""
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


def open_results(out: Path, console: bool = True) -> Path:
    """Create results folder ``out`` with ``runs/`` (git-ignored) and start logging to
    ``out/study.log``; returns the log file."""
    out = Path(out)
    (out / "runs").mkdir(parents=True, exist_ok=True)  # checkpoints and histories: not for git
    (out / "runs" / ".gitignore").write_text("*\n")
    log_file = out / "study.log"
    setup_logging(log_file, console=console)
    return log_file


def _nested_results(folder: Path) -> bool:
    """A results folder of its own inside another (e.g. ``noise/variants/<v>/noise``)."""
    return (Path(folder) / RESULTS_LOCK).exists()


@contextlib.contextmanager
def results_lock(out):
    """Hold the exclusive lock of results folder ``out`` (``out/runs/.study.lock``,
    :func:`fcn_common.fileio.folder_lock`) for a study run; another process holding it is a
    :class:`~fcn_gnn.jobs.StudyError` naming the folder and its PID (no waiting).  Under the
    lock the temporary files of killed writers are removed from ``out`` (nested results
    folders excepted): no other study process writes there while it is held."""
    out = Path(out)
    try:
        with folder_lock(out / RESULTS_LOCK, what=f"results folder {out}"):
            gone = remove_stale_tmps(out, recursive=True, prune=_nested_results)
            if gone:
                log.info("%s: removed %d temporary files of killed writers", out, len(gone))
            yield out
    except FolderLockedError as e:
        raise StudyError(str(e)) from None


def run_jobs(job_fn, todo: list, workers: int) -> list:
    """``[job_fn(job) for job in todo]``, in ``min(workers, len(todo))`` joblib processes when
    that is more than one (results in the order of ``todo``)."""
    if not todo:
        return []
    if workers == 1 or len(todo) == 1:
        return [job_fn(j) for j in todo]
    with warnings.catch_warnings():  # loky's note on workers it recycles: noise here
        warnings.filterwarnings("ignore", message="A worker stopped while some jobs")
        return Parallel(n_jobs=min(workers, len(todo)))(delayed(job_fn)(j) for j in todo)


# ---------------------------------------------------------------------------- cost.json
#: the phases ``cost.json`` also gives as ``{phase: {"cpu_s", "wall_s"}}``
PHASES = ("graphs", "training", "evaluation", "sampling")

#: the order of the totals (the beyond studies' order of old); other keys follow, sorted
_TOTALS_ORDER = ("training_cpu_s", "training_wall_s", "evaluation_cpu_s", "evaluation_wall_s",
                 "graphs_cpu_s", "graphs_wall_s", "fit_cpu_s", "features_mlp_fit_cpu_s",
                 "wall_s", "sampling_cpu_s", "sampling_wall_s")


def _read_json(path: Path) -> dict:
    """The JSON object in ``path``, {} if missing or unreadable."""
    try:
        old = json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}
    return old if isinstance(old, dict) else {}


def _flat_seconds(cost: dict) -> dict:
    """The seconds of one job's cost under flat keys: a number under a key ending in ``_s``
    as it is, a phase's ``{"cpu_s": c, "wall_s": w}`` as ``<phase>_cpu_s`` / ``<phase>_wall_s``;
    anything else (``threads``, the size study's ``per_size``) is not a time to sum."""
    out = {}
    for k, v in cost.items():
        if is_real(v) and k.endswith("_s"):
            out[k] = float(v)
        elif isinstance(v, dict):
            out.update({f"{k}_{kk}": float(vv) for kk, vv in v.items()
                        if kk in ("cpu_s", "wall_s") and is_real(vv)})
    return out


def cost_totals(job_costs, sits) -> dict:
    """``totals`` of ``cost.json``: the flat seconds of the costs ``job_costs`` summed key by
    key, then ``sampling_cpu_s`` / ``sampling_wall_s`` summed over the sittings ``sits`` that
    record ``sampling``; in :data:`_TOTALS_ORDER`, other keys after it, sorted."""
    tot: dict = {}
    for c in job_costs:
        for k, v in _flat_seconds(c).items():
            tot[k] = tot.get(k, 0.0) + v
    samp = [s["sampling"] for s in sits if isinstance(s.get("sampling"), dict)]
    if samp:
        for k in ("cpu_s", "wall_s"):
            tot[f"sampling_{k}"] = float(sum(s.get(k, 0.0) for s in samp))
    order = [k for k in _TOTALS_ORDER if k in tot] + sorted(set(tot) - set(_TOTALS_ORDER))
    return {k: tot[k] for k in order}


def _phases(totals: dict) -> dict:
    """The totals of :data:`PHASES` as ``{phase: {"cpu_s", "wall_s"}}`` (keys the totals hold)."""
    out = {}
    for ph in PHASES:
        d = {k: totals[f"{ph}_{k}"] for k in ("cpu_s", "wall_s") if f"{ph}_{k}" in totals}
        if d:
            out[ph] = d
    return out


def run_file_meta(path: Path):
    """The metadata of run file ``path`` (its frames are not read), None when it is missing or
    unreadable (sampling reports that)."""
    if not path.is_file():
        return None
    try:
        return read_run(path, frames=False).attrs["meta"]
    except Exception:  # noqa: BLE001 - an unreadable file is reported by sampling
        return None


def meta_cpu(meta: dict) -> float:
    """Simulation CPU seconds a run file's metadata records (``meta["cpu_time"]``)."""
    return float(meta.get("cpu_time", 0.0))


def run_file_cpu(path: Path):
    """Simulation CPU seconds recorded in run file ``path``, None when it is missing or
    unreadable (sampling reports that)."""
    meta = run_file_meta(path)
    return None if meta is None else meta_cpu(meta)


def run_file_ledger(old: dict, run_paths) -> tuple[dict, dict | None]:
    """``(run_files, before_ledger)`` of ``cost.json`` (module docstring) from the previous
    ``cost.json`` ``old`` ({} if none) and the study's run files now ``run_paths``.

    Every readable file of ``run_paths`` enters the ledger (``"<cache key>/<file name>"``) with
    the CPU it records, replacing its entry (a file sampled again); entries of files not in the
    cache keep their value; entries not among ``run_paths`` (files the study no longer reads)
    are dropped.  An ``old`` with ``data_cpu_s`` but no ledger (written before it) leaves the
    part of its total the cache does not hold now as ``before_ledger``; a file entering the
    ledger later takes its CPU (and one file) out of ``before_ledger``, never below zero, so the
    total neither shrinks below the old one nor counts a file twice."""
    wanted = {f"{Path(p).parent.name}/{Path(p).name}": Path(p) for p in run_paths}
    prev = old.get("run_files")
    ledger = {k: float(v) for k, v in (prev or {}).items() if k in wanted}
    known = set(ledger)
    for k, p in wanted.items():
        cpu = run_file_cpu(p)
        if cpu is not None:
            ledger[k] = cpu
    ledger = dict(sorted(ledger.items()))
    if prev is None and is_real(old.get("data_cpu_s")):  # seeding from an older format
        before = {"cpu_s": float(old["data_cpu_s"]) - sum(ledger.values()),
                  "files": int(old.get("data_files", 0)) - len(ledger)}
    else:
        before = dict(old.get("before_ledger") or {"cpu_s": 0.0, "files": 0})
        new = [k for k in ledger if k not in known]
        before["cpu_s"] -= sum(ledger[k] for k in new)
        before["files"] -= len(new)
    before = {"cpu_s": max(0.0, before["cpu_s"]), "files": max(0, before["files"])}
    if before["cpu_s"] <= 1e-6 and before["files"] == 0:
        before = None
    return ledger, before


def write_cost(out: Path, study: str, job_costs: dict, sitting: dict, run_paths, note: str,
               scale: str | None = None) -> dict:
    """Write ``out/cost.json`` (module docstring) and return it: the finished jobs' costs
    ``job_costs`` (``{key: cost}``), the sittings so far with ``sitting`` appended, the ledger
    of the study's run files ``run_paths`` (cache paths, present or not) merged with the
    previous file's, and ``note``."""
    path = Path(out) / "cost.json"
    old = _read_json(path)
    sits = [*old.get("sittings", []), sitting]
    totals = cost_totals(job_costs.values(), sits)
    ledger, before = run_file_ledger(old, run_paths)
    b = before or {"cpu_s": 0.0, "files": 0}
    cost = {"study": study, **({} if scale is None else {"scale": scale}),
            "totals": totals, **_phases(totals),
            "data_cpu_s": float(sum(ledger.values())) + b["cpu_s"],
            "data_files": len(ledger) + b["files"], "jobs_finished": len(job_costs),
            "jobs": dict(job_costs), "run_files": ledger,
            **({} if before is None else {"before_ledger": before}),
            "sittings": sits, "note": note}
    atomic_json(path, cost)
    return cost
