"""The runner every study shares (:mod:`fcn_gnn.study`, :mod:`fcn_gnn.beyond`): its results
folder, log, lock, workers and the sittings of ``cost.json``.

A study is a list of job dictionaries (its definition); :func:`run_jobs` runs them one after
the other or in joblib processes, each calling the study's job function, which writes the
job's rows file (:mod:`fcn_gnn.jobs`).  Around that:

- :func:`open_results`: ``<results>/<study>/`` with ``runs/`` (checkpoints and histories,
  ignored by git) and the log ``study.log`` (:func:`setup_logging`);
- :func:`results_lock`: one process at a time per results folder (``runs/.study.lock``);
- :func:`sittings`, :func:`run_files_cpu`: what ``cost.json`` records across sittings.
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
from fcn_gnn.io import read_run
from fcn_gnn.jobs import StudyError

log = logging.getLogger("fcn_gnn.study")

__all__ = ["RESULTS_LOCK", "open_results", "results_lock", "run_jobs", "run_files_cpu",
           "setup_logging", "sittings"]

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


def sittings(cost_path: Path, sitting: dict) -> list:
    """The sittings recorded in ``cost_path`` (none if unreadable) followed by ``sitting``."""
    try:
        old = json.loads(Path(cost_path).read_text())
    except (OSError, ValueError):
        old = {}
    return [*old.get("sittings", []), sitting]


def run_files_cpu(paths) -> tuple[float, int]:
    """(simulation CPU seconds recorded in the run files ``paths``, files read): each distinct
    existing file once; an unreadable file is skipped (sampling reports it)."""
    cpu, n = 0.0, 0
    for p in dict.fromkeys(paths):
        if not Path(p).is_file():
            continue
        try:
            cpu += float(read_run(p, frames=False).attrs["meta"].get("cpu_time", 0.0))
            n += 1
        except Exception:  # noqa: BLE001 - an unreadable file is reported by sampling
            pass
    return cpu, n
