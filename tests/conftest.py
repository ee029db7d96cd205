"""Test-session settings: one thread per numeric library (the suite runs on 2 cores and
spawns subprocesses and vector-env workers, which inherit these)."""

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS", "NUMBA_NUM_THREADS"):
    os.environ.setdefault(_var, "1")
