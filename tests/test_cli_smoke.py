"""``python -m fcn_gnn.study`` and ``python -m fcn_gnn.beyond`` end to end through their command
lines at smoke scale (N = 40, a few frames, 3 epochs): exit code 0, the result files with their
keys, the sample cache where ``$FCN_CACHE`` / ``--cache-dir`` put it (nothing under the working
folder's ``data/cache``), and trainer overrides that reach the trained models.  About 15 s each
on one core; the API-level checks of the same studies are in test_study.py and test_beyond.py."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

from fcn_gnn import report
from fcn_gnn.report import SUMMARY_KEYS

FAST = ["trainer.max_epochs=3", "trainer.patience=100", "model.hidden=8"]
#: keys a row may carry besides SUMMARY_KEYS (the report's optional ones, where it has them)
OPTIONAL = set(getattr(report, "OPTIONAL_SUMMARY_KEYS", ()))
THREADS = {k: "1" for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS",
                            "NUMBA_NUM_THREADS")}


def _run(module, args, cwd, **env):
    """Run ``python -m module args`` in ``cwd`` with extra environment ``env``."""
    full = {k: v for k, v in os.environ.items() if k != "FCN_CACHE"}
    full.update(THREADS, MPLBACKEND="Agg", **env)
    return subprocess.run([sys.executable, "-m", module, *args], cwd=cwd, env=full,
                          capture_output=True, text=True, timeout=300)


def _rows_and_models(out, n_rows, extra_keys=()):
    """The rows of ``out/summary.json`` (``n_rows`` of them, with the report's keys and any of
    its optional ones) and the model.json of every DeepGCN row's model folder."""
    rows = json.loads((out / "summary.json").read_text())
    assert len(rows) == n_rows
    models = {}
    for r in rows:
        want = set(SUMMARY_KEYS) - ({"model_dir"} if r["model"] != "deepgcn" else set())
        assert want | set(extra_keys) <= set(r) <= want | set(extra_keys) | OPTIONAL, r
        assert 0.0 <= r["accuracy"] <= 1.0 and r["n_particles"] == 40
        if r["model"] == "deepgcn":
            mdir = Path(r["model_dir"])
            assert mdir.parent == out / "models", mdir
            models[mdir] = json.loads((mdir / "model.json").read_text())
    with open(out / "summary.csv", newline="") as f:
        assert len(list(csv.DictReader(f))) == n_rows
    return rows, models


def _check_fast_models(models, n_models):
    """The command line's trainer overrides reached every trained model."""
    assert len(models) == n_models
    for m in models.values():
        assert m["model_kwargs"]["hidden"] == 8 and m["meta"]["epochs_run"] == 3


def test_study_command_line_smoke(tmp_path):
    """The smoke study (2 training conditions x 2 input sets x 2 tests x 4 models) with the cache
    taken from ``$FCN_CACHE``."""
    cache = tmp_path / "cache"
    p = _run("fcn_gnn.study", ["smoke", *FAST, "--results", "results", "--jobs", "1",
                               "--sample-workers", "1"], tmp_path, FCN_CACHE=str(cache))
    assert p.returncode == 0, p.stderr[-3000:]
    out = tmp_path / "results" / "smoke"
    assert f"32 rows -> {os.path.join('results', 'smoke', 'summary.json')}" in p.stdout
    rows, models = _rows_and_models(out, 32)
    _check_fast_models(models, 4)
    assert {r["model"] for r in rows} == {"deepgcn", "gap_exact", "gap_fitted", "majority"}
    for f in ("summary.md", "accuracy_vs_phi.png", "rheology_vs_phi.png", "rheology.json",
              "study.log"):
        assert (out / f).is_file(), f
    cost = json.loads((out / "cost.json").read_text())
    assert {"sampling", "training", "evaluation", "data_files", "jobs_finished"} <= set(cost)
    assert cost["jobs_finished"] == 4 and cost["data_files"] == len(list(cache.glob("*/*.h5")))
    assert cost["data_files"] == 10
    assert not (tmp_path / "data").exists()  # the default cache folder was not used


def test_beyond_command_line_smoke(tmp_path):
    """The noise study beyond the paper (3 jobs: two noise levels and their mixture; 40 rows)
    with ``--cache-dir`` and ``$FCN_CACHE`` unset."""
    p = _run("fcn_gnn.beyond", ["noise", "--scale", "smoke", "--results", "results",
                                "--cache-dir", "cache", "--jobs", "1"], tmp_path)
    assert p.returncode == 0, p.stderr[-3000:]
    out = tmp_path / "results" / "noise"
    assert "40 rows ->" in p.stdout and "(ran 3, skipped 0, waiting 0)" in p.stdout
    rows, models = _rows_and_models(out, 40, extra_keys=("level", "mcc_ci"))
    assert {r["model"] for r in rows} == {"deepgcn", "features_mlp", "gap_fitted", "gap_exact",
                                           "majority"}
    assert all(r["level"] == "node" for r in rows)
    assert len(models) == 3
    for f in ("summary.md", "mcc_vs_noise.png", "study.log"):
        assert (out / f).is_file(), f
    cost = json.loads((out / "cost.json").read_text())
    assert {"totals", "jobs", "data_files"} <= set(cost) and len(cost["jobs"]) == 3
    assert cost["data_files"] == len(list((tmp_path / "cache").glob("*/*.h5"))) > 0
    assert not (tmp_path / "data").exists()
