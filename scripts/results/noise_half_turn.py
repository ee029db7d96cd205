"""Half-turn averaging (``FCNPredictor(..., symmetrize=True)``) on the noise study's models.

Simple shear is invariant under the half-turn r -> -r (fcn_env.geometry.half_turn), so the
FCN of a configuration and of its half-turn are the same particles; the DeepGCN is not
invariant (its edge features carry the signed separation).  This script evaluates every saved
model of ``results/noise`` (each level's own model at its level, the mixture model and the
σ_x = 1e-2 variants at 1e-2) on the noise study's test graphs, plain and half-turn averaged,
and writes ``results/noise/half_turn.json`` (whose table
:func:`fcn_gnn.beyond_report.half_turn_markdown` puts in docs/beyond.md, ``python -m
fcn_gnn.beyond docs``) and that table as ``half_turn.md``.  The MCCs and their difference have
paired 95 % bootstrap intervals that resample independent starts (each start's graphs
together, the same resampled starts for both; ``ci_over: "starts"``).

    python scripts/results/noise_half_turn.py [--phis 0.70 0.78]

Reads (samples if missing) the test data from the cache (``FCN_CACHE`` or data/cache).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from fcn_gnn.beyond_jobs import TEST_NOISE_SEED, load_condition  # noqa: E402
from fcn_gnn.beyond_report import half_turn_markdown  # noqa: E402
from fcn_gnn.beyond_specs import NOISE_LEVELS, spec  # noqa: E402
from fcn_gnn.evaluate import start_groups  # noqa: E402
from fcn_gnn.metrics import paired_mcc  # noqa: E402
from fcn_gnn.predict import FCNPredictor  # noqa: E402


def paired(labels, plain, sym, groups) -> dict:
    """Pooled MCC of both predictions, their 95 % intervals and that of the difference, from
    one bootstrap over the independent starts ``groups`` of the graphs
    (:func:`fcn_gnn.metrics.paired_mcc`), under this file's keys."""
    r = paired_mcc(labels, plain, sym, groups=groups)
    return {"ci_over": "graphs" if groups is None else "starts",
            "n_starts": None if groups is None else len(set(groups)), "mcc_plain": r["mcc_a"], "mcc_plain_ci": r["mcc_a_ci"], "mcc_half_turn": r["mcc_b"],
            "mcc_half_turn_ci": r["mcc_b_ci"], "delta": r["delta"], "delta_ci": r["delta_ci"]}


def models(res: Path) -> list:
    """(name, train level, model folder) of every saved noise model."""
    out = [(f"noise{lev:g}", lev, res / "models" / f"train_phi0.8_noise{lev:g}")
           for lev in NOISE_LEVELS]
    out.append(("noisemix", "mix", res / "models" / "train_phi0.8_noisemix"))
    for v in sorted((res / "variants").glob("*/noise/models/train_phi0.8_noise0.01")):
        out.append((f"{v.parts[-4]} (1e-2)", 0.01, v))
    return [m for m in out if (m[2] / "model.json").is_file()]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--phis", type=float, nargs="+", default=[0.70, 0.78])
    ap.add_argument("--results", default=str(ROOT / "results" / "noise"))
    a = ap.parse_args(argv)
    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    res = Path(a.results)
    cache = os.environ.get("FCN_CACHE", str(ROOT / "data" / "cache"))
    tests = {round(c.sim["phi"], 2): c for c in spec("noise")["tests"]}
    unknown = [p for p in a.phis if round(p, 2) not in tests]
    if unknown:
        raise SystemExit(f"--phis {unknown}: not test conditions of the noise study "
                         f"(allowed {sorted(tests)})")
    rows, c0 = [], time.process_time()
    for phi in a.phis:
        cond = tests[round(phi, 2)]
        for name, lev, d in models(res):
            pred = FCNPredictor.load(d)
            # the mixture model at the goal level, every other model at its own level
            for test_lev in ([0.01] if lev == "mix" else [lev]):
                g, jammed = load_condition(cond, cache, test_lev, TEST_NOISE_SEED)
                if jammed or not g:
                    continue
                y = [np.asarray(x.y) > 0.5 for x in g]
                plain = pred.predict_graphs(g)
                sym = pred.predict_graphs(g, symmetrize=True)
                r = {"model": name, "model_dir": os.path.relpath(d, ROOT),
                     "train_noise_sigma": lev, "test_phi": float(cond.sim["phi"]),
                     "test_noise_sigma": float(test_lev), "graphs": len(g),
                     **paired(y, plain, sym, start_groups(g))}
                rows.append(r)
                print(f"phi {phi:g} {name:22s} σ_x {test_lev:g}: MCC {r['mcc_plain']:.3f} -> "
                      f"{r['mcc_half_turn']:.3f} (Δ {r['delta']:+.3f} "
                      f"[{r['delta_ci'][0]:+.3f}, {r['delta_ci'][1]:+.3f}])", flush=True)
    meta = {"command": "python scripts/results/noise_half_turn.py --phis "
                       + " ".join(f"{p:g}" for p in a.phis),
            "date": time.strftime("%Y-%m-%d %H:%M"), "cpu_s": time.process_time() - c0}
    (res / "half_turn.json").write_text(json.dumps({"_meta": meta, "rows": rows}, indent=1))
    (res / "half_turn.md").write_text(half_turn_markdown({"_meta": meta, "rows": rows}))
    print(f"wrote {res / 'half_turn.json'} and {res / 'half_turn.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
