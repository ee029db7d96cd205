"""Test-session settings: one thread per numeric library (the suite runs on 2 cores and
spawns subprocesses and vector-env workers, which inherit these)."""

import importlib.util
import os
from pathlib import Path

import pytest

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")


SCRIPTS = Path(__file__).resolve().parents[1] / "scripts"


@pytest.fixture
def load_script():
    """Import a script of ``scripts/`` by its path under it (``"results/step_labels"``) as a
    module, without running its ``main``."""

    def load(relpath: str):
        path = SCRIPTS / f"{relpath}.py"
        spec = importlib.util.spec_from_file_location(path.stem, path)
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        return module

    return load
