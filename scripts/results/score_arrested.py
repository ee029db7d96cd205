"""Score committed models on the arrested starts of a condition sampled so far.

A condition of arrested starts (``fcn_gnn.studies``, names ending in ``_arrested``; sampler mode
``arrest``: one frame per start, at confirmed arrest) becomes a study row only when all its
starts are in the cache (``python -m fcn_gnn.study``).  While it is being sampled, this script
scores the frames already there (all of them, or the starts sampled so far), so that the condition
can be looked at before its study row exists: one frame per
start, intervals resampling starts (``fcn_gnn.metrics.binary_metrics`` with ``groups``).  Its
output says ``"study_row": false``: no baselines, not a row of ``results/``.

    python scripts/results/score_arrested.py data/cache/0982ebf7e6940d8a \\
        results/phi_sigma/models/train_phi0.7_stress100__paper \\
        results/phi_sigma/models/train_phi0.7_stress100__engineered \\
        --out docs/bench/arrested_scores_phi0.80_s100.json
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from fcn_common.fileio import atomic_write_text  # noqa: E402
from fcn_gnn.io import read_run  # noqa: E402
from fcn_gnn.metrics import binary_metrics  # noqa: E402
from fcn_gnn.predict import FCNPredictor  # noqa: E402


def score(cache_key: Path, models: list) -> dict:
    """Metrics of each model folder on every complete run file of ``cache_key``."""
    files = sorted(cache_key.glob("seed_*.h5"))
    if not files:
        raise SystemExit(f"{cache_key}: no run files (seed_*.h5)")
    runs = {p.stem: read_run(p).frames for p in files}
    frames = [(seed, f) for seed, fr in runs.items() for f in fr]
    if not frames:
        raise SystemExit(f"{cache_key}: no start has arrested yet")
    strains = np.array([f.strain for _, f in frames])
    labels = [f.node_labels.astype(bool) for _, f in frames]
    starts = [s for s, _ in frames]
    sampling = json.loads((cache_key / "sampling.json").read_text())
    out = {"cache_key": cache_key.name, "sampling": sampling, "n_run_files": len(files),
           "n_frames": len(frames), "n_starts_flowed": sum(not fr for fr in runs.values()),
           "strain_at_arrest": {"median": float(np.median(strains)), "min": float(strains.min()),
                                "max": float(strains.max())},
           "fcn_fraction": float(np.mean(np.concatenate(labels))),
           "study_row": False, "models": {}}
    for m in models:
        pred = FCNPredictor.load(m)
        preds = [pred.predict(f.positions, f.radii, f.box, f.shift).astype(bool)
                 for _, f in frames]
        out["models"][str(m)] = binary_metrics(labels, preds, groups=starts, mcc_ci=True)
    return out


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cache_key", type=Path, help="a cache folder data/cache/<key>/")
    ap.add_argument("models", nargs="+", help="model folders (results/<study>/models/...)")
    ap.add_argument("--out", type=Path, help="write the JSON here (else print it)")
    a = ap.parse_args(argv)
    text = json.dumps(score(a.cache_key, a.models), indent=1) + "\n"
    if a.out:
        atomic_write_text(a.out, text)
    else:
        print(text)


if __name__ == "__main__":
    main()
