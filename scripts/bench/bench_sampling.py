"""Benchmark the dataset sampler and write docs/benchmarks/sampling.md.

Measures, through the real code path (:func:`fcn_gnn.sample.ensure_dataset`, fresh cache):

* steady state at N = 400, phi = 0.76, sigma/sigma0 = 10 (CLM, mu_s = 0.5): warm-up strain
  1.0, then a frame every 0.05 of strain; CPU and wall time of the warm-up and of each frame,
  frames per CPU-second, and the time of a 400-frame dataset (measured when ``--frames 400``,
  otherwise extrapolated from the measured frames, and said so);
* transient starts at the same condition sheared to strain 0.04 (one frame each);
* the HDF5 size per frame of the files written.

Usage::

    python scripts/bench/bench_sampling.py                 # 40 steady frames, 8 transient starts
    python scripts/bench/bench_sampling.py --frames 400    # the full dataset (long)
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

import numpy as np  # noqa: E402

import fcn_env  # noqa: E402
import fcn_gnn.sample as sample_mod  # noqa: E402
import fcn_gnn.sample.record as record_mod  # noqa: E402  (looks frame_from_sim up)
from fcn_env import SimConfig  # noqa: E402
from fcn_gnn.io import read_run  # noqa: E402


def _timed_frames():
    """Wrap the sampler's frame snapshot to log (cpu, wall) at every frame."""
    stamps = []
    real = record_mod.frame_from_sim

    def wrapped(sim):
        out = real(sim)
        stamps.append((time.process_time(), time.perf_counter()))
        return out

    record_mod.frame_from_sim = wrapped
    return stamps, lambda: setattr(record_mod, "frame_from_sim", real)


def bench_steady(cfg, n_frames, cache):
    stamps, restore = _timed_frames()
    c0, w0 = time.process_time(), time.perf_counter()
    try:
        (path,) = sample_mod.ensure_dataset(cfg, "steady", n_frames, [0], cache, progress=False,
                                            warmup_strain=1.0, frame_interval=0.05,
                                            rheology_interval=0.01)
    finally:
        restore()
    c1, w1 = time.process_time(), time.perf_counter()
    run = read_run(path)
    warm_cpu, warm_wall = stamps[0][0] - c0, stamps[0][1] - w0
    per_cpu = (stamps[-1][0] - stamps[0][0]) / max(1, len(stamps) - 1)
    per_wall = (stamps[-1][1] - stamps[0][1]) / max(1, len(stamps) - 1)
    sub = run.rheology["substeps"]
    n_warm = 100
    return dict(path=path, run=run, total_cpu=c1 - c0, total_wall=w1 - w0, warm_cpu=warm_cpu,
                warm_wall=warm_wall, per_cpu=per_cpu, per_wall=per_wall,
                write_cpu=(c1 - c0) - (stamps[-1][0] - c0),
                size=path.stat().st_size, n=len(run.frames),
                steps_warm=int(sub[:n_warm].sum()), steps_frames=int(sub[n_warm:].sum()),
                eta_r=float(np.mean(run.rheology["eta_r"][n_warm:])),
                Z_mu=float(np.mean(run.rheology["Z_mu"][n_warm:])))


def bench_transient(cfg, n_starts, cache):
    c0, w0 = time.process_time(), time.perf_counter()
    (path,) = sample_mod.ensure_dataset(cfg, "transient", n_starts, [0], cache, progress=False,
                                        target_strain=0.04, rheology_interval=0.01)
    c1, w1 = time.process_time(), time.perf_counter()
    run = read_run(path)
    return dict(cpu=c1 - c0, wall=w1 - w0, n=len(run.frames), size=path.stat().st_size)


def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--frames", type=int, default=40, help="steady frames to sample (400 = full)")
    ap.add_argument("--starts", type=int, default=8, help="transient starts to sample")
    ap.add_argument("--out", default=str(ROOT / "docs" / "benchmarks" / "sampling.md"))
    args = ap.parse_args(argv)
    if args.frames < 2:
        ap.error("--frames must be >= 2 (the per-frame cost needs two frames)")
    return args


def git_revision() -> str:
    """The short commit of the tree, '(fcn_env modified)' when fcn_env/ has changes, or
    'unknown' without git."""
    try:
        import subprocess

        rev = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                             capture_output=True, text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(ROOT), "status", "--porcelain", "fcn_env"],
                               capture_output=True, text=True, check=True).stdout.strip()
        rev += " (fcn_env modified)" if dirty else ""
    except (OSError, subprocess.CalledProcessError):
        rev = "unknown"
    return rev


def header_lines(args, cfg, rev, load0, load1) -> list:
    """The page's title, how it was produced (command, versions, machine, load) and the
    condition sampled."""
    return [
        "# Sampling benchmarks",
        "",
        f"Produced by `python scripts/bench/bench_sampling.py --frames {args.frames} --starts "
        f"{args.starts}` on {time.strftime('%Y-%m-%d')}; fcn_env {fcn_env.__version__} at "
        f"commit {rev}, "
        f"Python {platform.python_version()}, {platform.processor() or platform.machine()}, "
        f"{os.cpu_count()} CPU cores visible, "
        f"NUMBA_NUM_THREADS={os.environ.get('NUMBA_NUM_THREADS', 'default')}. "
        "CPU time is `time.process_time()` of the sampling process (all its threads); "
        "wall time is `time.perf_counter()`. Both go through the real sampler "
        "(`fcn_gnn.sample.ensure_dataset`: packing, shearing, observing, HDF5 write and "
        "read-back check) into a fresh cache. 5-minute load average "
        f"{load0:.1f} at the start and {load1:.1f} at the end (other jobs on the machine "
        "inflate wall time more than CPU time).",
        "",
        "Condition: N = 400, phi = 0.76, sigma/sigma0 = 10, mu_s = 0.5, mu_r = 0, "
        "Critical Load Model (F0 = 1), all other SimConfig fields at their defaults "
        f"(kn = {cfg.kn_value:g}, disp_max = {cfg.disp_max:g}, solver = {cfg.solver}).",
        "",
    ]


def steady_lines(s, full=400) -> list:
    """The steady-state table of :func:`bench_steady`'s results ``s``, with the time of a
    ``full``-frame dataset (measured if ``s`` has that many frames, else estimated)."""
    measured_full = s["n"] == full
    if measured_full:
        est_cpu, est_wall = s["total_cpu"], s["total_wall"]
    else:
        est_cpu = s["warm_cpu"] + (full - 1) * s["per_cpu"] + s["write_cpu"] * full / s["n"]
        est_wall = s["warm_wall"] + (full - 1) * s["per_wall"]
    fps_cpu = 1.0 / s["per_cpu"]
    fps_all = s["n"] / s["total_cpu"]
    lines = [
        "## Steady state (warm-up strain 1.0, a frame every 0.05 of strain)",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| frames measured | {s['n']} |",
        f"| packing + warm-up (strain 1.0) | {s['warm_cpu']:.1f} CPU s ({s['warm_wall']:.1f} s "
        f"wall), {s['steps_warm']} simulator steps |",
        f"| per frame (strain 0.05) | {s['per_cpu']:.2f} CPU s ({s['per_wall']:.2f} s wall), "
        f"{s['steps_frames'] / max(1, s['n'] - 1):.0f} steps |",
        f"| **frames per CPU-second** (steady, after warm-up) | **{fps_cpu:.3f}** |",
        f"| frames per CPU-second including warm-up and I/O, this run | {fps_all:.3f} |",
        f"| mean eta_r, Z_mu after warm-up | {s['eta_r']:.1f}, {s['Z_mu']:.2f} |",
        f"| **400-frame dataset** | **{est_cpu / 60:.1f} CPU min ({est_wall / 60:.1f} min "
        f"wall)**, {'measured' if measured_full else 'estimated'} |",
        f"| HDF5 size per frame | {s['size'] / s['n'] / 1024:.1f} KiB ({s['size'] / 1024:.0f} "
        f"KiB for {s['n']} frames, rheology every 0.01 included) |",
        "",
    ]
    if not measured_full:
        lines += [
            f"The 400-frame time is an **estimate**: measured warm-up + 399 x the measured mean "
            f"cost of the {s['n'] - 1} frame intervals sampled after it (+ I/O scaled by frame "
            "count). The rheology is statistically steady after the warm-up, so the per-frame "
            "cost should not drift; run with `--frames 400` to measure it.",
            "",
        ]
    return lines


def transient_lines(t) -> list:
    """The transient-start table of :func:`bench_transient`'s results ``t``."""
    return [
        "## Transient starts (fresh packing sheared to strain 0.04, one frame each)",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| starts | {t['n']} |",
        f"| per start | {t['cpu'] / t['n']:.2f} CPU s ({t['wall'] / t['n']:.2f} s wall) |",
        f"| **frames per CPU-second** (transient) | **{t['n'] / t['cpu']:.3f}** |",
        f"| 400 starts (estimated) | {400 * t['cpu'] / t['n'] / 60:.1f} CPU min |",
        f"| HDF5 size per frame | {t['size'] / t['n'] / 1024:.1f} KiB |",
        "",
        "Runs of different seeds or conditions are independent processes: a Hydra sweep "
        "(`python -m fcn_gnn.sample -m hydra/launcher=joblib ...`) scales with the cores.",
        "",
    ]


def main(argv=None):
    args = parse_args(argv)
    cfg = SimConfig(n_particles=400, phi=0.76, stress=10.0)
    load0 = os.getloadavg()[1]
    rev = git_revision()
    with tempfile.TemporaryDirectory() as tmp:
        s = bench_steady(cfg, args.frames, Path(tmp) / "steady")
        t = bench_transient(cfg, args.starts, Path(tmp) / "transient")
    load1 = os.getloadavg()[1]
    lines = header_lines(args, cfg, rev, load0, load1) + steady_lines(s) + transient_lines(t)
    Path(args.out).write_text("\n".join(lines))
    print("\n".join(lines))


if __name__ == "__main__":
    main()
