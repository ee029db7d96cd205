"""The scripts' layout and their imports: ``scripts/bench/`` (benchmarks), ``scripts/results/``
(generators of result files and pages) and ``scripts/maintenance/`` (one-off migrations) hold
every script, and each one imports (its ``main`` is not run), so a module moved or renamed in
the packages cannot leave a script broken unseen.  One subprocess imports them all (~10 s)."""

import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
FOLDERS = ("bench", "results", "maintenance")

IMPORT_ALL = """
import importlib.util, sys, traceback
failed = []
for path in sys.argv[1:]:
    name = path.rsplit("/", 1)[-1][:-3]
    try:
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    except Exception:
        failed.append(path + "\\n" + traceback.format_exc(limit=3))
print("\\n".join(failed))
sys.exit(1 if failed else 0)
"""


def test_scripts_are_sorted_by_purpose():
    top = sorted(p.name for p in (ROOT / "scripts").iterdir() if p.name != "__pycache__")
    assert top == sorted(FOLDERS), top
    assert all(p.name.startswith("bench_") for p in (ROOT / "scripts" / "bench").glob("*.py"))


def test_every_script_imports():
    scripts = sorted(str(p) for f in FOLDERS for p in (ROOT / "scripts" / f).glob("*.py"))
    assert len(scripts) >= 16
    env = {**os.environ, "PYTHONPATH": str(ROOT), "MPLBACKEND": "Agg",
           "OPENBLAS_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    r = subprocess.run([sys.executable, "-c", IMPORT_ALL, *scripts], cwd=ROOT, env=env,
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
