"""Do the labels of a frame depend on the time step?  Issue 19 section 4, measured.

The paper studies sample phi >= 0.78 at the converged near-jamming step (disp_max = 5e-4,
``fcn_gnn.studies.NEAR_JAMMING_SIM``); the studies beyond the paper keep the 2e-3 data they were
run on (``fcn_gnn.beyond_specs.BEYOND_DISP_MAX``).  Both sample the same test packings (seeds
1000-1003), so every phi >= 0.78 test condition that the cache holds at both steps is compared
here, start by start: per start the mean over its frames of the prevalence (fraction of
particles in the FCN, the node label), Z_mu (2 M_mu / N), the frictional fraction of contacts,
the accuracy of ``gap_exact`` (F_N = kn a overlap > F0 from the geometry alone, against the
simulator's labels), eta_r (sigma / <shear rate> over the start's frames) and whether the start
arrested.  Per condition and step: mean and standard error over the flowing starts (a start
is the unit; frames of one start are not independent), the difference between the steps and
that difference over its combined standard error (|z| > 2: the step moves it beyond the
ensemble spread).

    python scripts/results/step_labels.py --out docs/bench/step_labels.json

Reads the cache only (``--cache-dir``, default data/cache); conditions not complete at both
steps are listed as missing.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from fcn_common.fileio import atomic_write_text  # noqa: E402
from fcn_env.observables import coordination  # noqa: E402
from fcn_gnn.baselines import GapExact  # noqa: E402
from fcn_gnn.beyond_specs import sampled_conditions  # noqa: E402
from fcn_gnn.dataset import frame_to_data  # noqa: E402
from fcn_gnn.io import read_run  # noqa: E402
from fcn_gnn.jobs import arrest_counts, condition_paths  # noqa: E402
from fcn_gnn.studies import STUDIES  # noqa: E402

#: per-start statistics compared between the steps, in table order
STATS = ("prevalence", "Z_mu", "frictional_fraction", "gap_exact_accuracy", "eta_r")


def pairs(min_phi: float = 0.78) -> list:
    """``(beyond condition at 2e-3, paper-study condition at 5e-4)`` for every test condition
    at phi >= ``min_phi`` that a study beyond the paper reads and ``phi_sigma`` also samples
    (same name, same seeds)."""
    paper = {c.name: c for c in STUDIES["phi_sigma"].conditions("test")}
    out, seen = [], set()
    for s in ("noise", "future"):  # edges and sliding read the noise study's conditions
        for c in sampled_conditions(s):
            p = paper.get(c.name)
            if (c.role != "test" or c.sim["phi"] < min_phi or p is None or c.seeds != p.seeds
                    or c.data_key() in seen or c.sim["disp_max"] == p.sim["disp_max"]):
                continue
            seen.add(c.data_key())
            out.append((c, p))
    return out


def start_stats(path: Path) -> dict:
    """The statistics of one start (one run file): means over its frames, its arrest state."""
    run = read_run(path)
    state = "arrested" if arrest_counts([path])["n_arrested"] else "flowing"
    out = {"seed": int(run.config.seed), "state": state, "n_frames": len(run.frames)}
    if not run.frames:
        return {**out, **{k: None for k in STATS}}
    co = [coordination(len(f.radii), f.contact_pairs, f.contact_states) for f in run.frames]
    ge = GapExact()
    acc = [float(np.mean(ge.predict(frame_to_data(f, run.config)) == f.node_labels.astype(bool)))
           for f in run.frames]
    eta = np.array([f.eta_r for f in run.frames], dtype=float)
    eta = eta[np.isfinite(eta) & (eta > 0)]
    return {**out,
            "prevalence": float(np.mean([f.node_labels.mean() for f in run.frames])),
            "Z_mu": float(np.mean([c["Z_mu"] for c in co])),
            "frictional_fraction": float(np.mean([c["frictional_fraction"] for c in co])),
            "gap_exact_accuracy": float(np.mean(acc)),
            "eta_r": float(1.0 / np.mean(1.0 / eta)) if eta.size else None}


def _mean_se(values) -> tuple:
    v = np.array([x for x in values if x is not None], dtype=float)
    if not v.size:
        return None, None, 0
    se = float(v.std(ddof=1) / math.sqrt(v.size)) if v.size > 1 else None
    return float(v.mean()), se, int(v.size)


def compare(coarse, fine, cache_dir: Path) -> dict:
    """The comparison of one condition at the two steps (module docstring)."""
    steps = {}
    for c in (coarse, fine):
        paths = condition_paths(c, cache_dir, False)
        starts = [start_stats(Path(p)) for p in paths]
        flowing = [s for s in starts if s["state"] == "flowing"]
        summ = {}
        for k in STATS:
            m, se, n = _mean_se(s[k] for s in flowing)
            summ[k] = {"mean": m, "se": se, "n_starts": n}
        steps[f"{c.sim['disp_max']:g}"] = {
            "cache_key": c.data_key(), "starts": starts, "summary": summ,
            "n_starts": len(starts), "n_arrested": len(starts) - len(flowing)}
    a, b = (steps[f"{c.sim['disp_max']:g}"]["summary"] for c in (coarse, fine))
    diff = {}
    for k in STATS:
        if a[k]["mean"] is None or b[k]["mean"] is None:
            diff[k] = None
            continue
        d = b[k]["mean"] - a[k]["mean"]
        se = math.hypot(a[k]["se"] or 0.0, b[k]["se"] or 0.0)
        diff[k] = {"fine_minus_coarse": d, "se": se, "z": d / se if se > 0 else None}
    return {"condition": fine.name, "phi": fine.sim["phi"], "stress": fine.sim["stress"],
            "coarse_disp_max": coarse.sim["disp_max"], "fine_disp_max": fine.sim["disp_max"],
            "seeds": list(fine.seeds), "steps": steps, "difference": diff}


def run(cache_dir: Path) -> dict:
    done, missing = [], []
    for coarse, fine in pairs():
        if any(condition_paths(c, cache_dir, False) is None for c in (coarse, fine)):
            missing.append(fine.name)
            continue
        done.append(compare(coarse, fine, cache_dir))
    return {"command": "python scripts/results/step_labels.py --out docs/bench/step_labels.json",
            "stats": list(STATS), "conditions": done, "missing": missing}


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cache-dir", type=Path, default=ROOT / "data" / "cache")
    ap.add_argument("--out", type=Path, help="write the JSON here (else print it)")
    a = ap.parse_args(argv)
    text = json.dumps(run(a.cache_dir), indent=1) + "\n"
    if a.out:
        atomic_write_text(a.out, text)
        print(f"wrote {a.out}")
    else:
        print(text)


if __name__ == "__main__":
    main()
