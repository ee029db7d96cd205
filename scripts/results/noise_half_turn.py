"""Half-turn averaging (``FCNPredictor(..., symmetrize=True)``) on the noise study's models.

Simple shear is invariant under the half-turn r -> -r (fcn_env.geometry.half_turn), so the
FCN of a configuration and of its half-turn are the same particles; the DeepGCN is not
invariant (its edge features carry the signed separation).  This script evaluates every saved
model of ``results/noise`` (each level's own model at its level, the mixture model and the
σ_x = 1e-2 variants at 1e-2) on the noise study's test graphs, plain and half-turn averaged,
and writes ``results/noise/half_turn.json`` and ``half_turn.md`` (included in docs/beyond.md
by ``python -m fcn_gnn.beyond docs``).  The MCC difference has a paired 95 % bootstrap
interval (the same resampled graphs for both).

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

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))


def paired(labels, plain, sym, n_boot=2000, seed=0) -> dict:
    """Pooled MCC of both predictions, their 95 % intervals and that of the difference, from
    one bootstrap over graphs."""
    from fcn_gnn.metrics import confusion_by_graph, pooled_mcc

    a, b = confusion_by_graph(labels, plain), confusion_by_graph(labels, sym)
    idx = np.random.default_rng(seed).integers(0, len(a), size=(n_boot, len(a)))
    ma, mb = pooled_mcc(a[idx].sum(1)), pooled_mcc(b[idx].sum(1))
    q = lambda v: [float(np.quantile(v, 0.025)), float(np.quantile(v, 0.975))]  # noqa: E731
    pa, pb = float(pooled_mcc(a.sum(0))), float(pooled_mcc(b.sum(0)))
    return {"mcc_plain": pa, "mcc_plain_ci": q(ma), "mcc_half_turn": pb,
            "mcc_half_turn_ci": q(mb), "delta": pb - pa, "delta_ci": q(mb - ma)}


def models(res: Path) -> list:
    """(name, train level, model folder) of every saved noise model."""
    from fcn_gnn.beyond_specs import NOISE_LEVELS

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
    import torch

    torch.set_num_threads(int(os.environ.get("OMP_NUM_THREADS", "1")))
    from fcn_gnn.beyond import TEST_NOISE_SEED, _graphs
    from fcn_gnn.beyond_specs import spec
    from fcn_gnn.predict import FCNPredictor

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
                g, jammed = _graphs(cond, cache, test_lev, TEST_NOISE_SEED)
                if jammed or not g:
                    continue
                y = [np.asarray(x.y) > 0.5 for x in g]
                plain = pred.predict_graphs(g)
                sym = pred.predict_graphs(g, symmetrize=True)
                r = {"model": name, "model_dir": os.path.relpath(d, ROOT),
                     "train_noise_sigma": lev, "test_phi": float(cond.sim["phi"]),
                     "test_noise_sigma": float(test_lev), "graphs": len(g),
                     **paired(y, plain, sym)}
                rows.append(r)
                print(f"phi {phi:g} {name:22s} σ_x {test_lev:g}: MCC {r['mcc_plain']:.3f} -> "
                      f"{r['mcc_half_turn']:.3f} (Δ {r['delta']:+.3f} "
                      f"[{r['delta_ci'][0]:+.3f}, {r['delta_ci'][1]:+.3f}])", flush=True)
    meta = {"command": "python scripts/results/noise_half_turn.py --phis "
                       + " ".join(f"{p:g}" for p in a.phis),
            "date": time.strftime("%Y-%m-%d %H:%M"), "cpu_s": time.process_time() - c0}
    (res / "half_turn.json").write_text(json.dumps({"_meta": meta, "rows": rows}, indent=1))
    lines = ["Half-turn averaging (`FCNPredictor.predict(..., symmetrize=True)`, "
             "`python -m fcn_gnn.predict --symmetrize`): the logits of a configuration "
             "averaged with those of its half-turn r → −r, a symmetry of simple shear that "
             "the DeepGCN's signed edge features do not have; the saved models, no "
             f"retraining.  `{meta['command']}` ({meta['date']}; evaluation {meta['cpu_s']:.0f} CPU-s, test data cached); "
             "test graphs as above; Δ with its paired 95 % bootstrap interval over graphs.", "",
             "| model | test φ | σ_x | MCC plain [95 %] | MCC half-turn averaged [95 %] | Δ [95 %] |",
             "|---|---|---|---|---|---|"]
    ci = lambda v: f"[{v[0]:.3f}, {v[1]:.3f}]"  # noqa: E731
    for r in rows:
        lines.append(f"| {r['model']} | {r['test_phi']:g} | {r['test_noise_sigma']:g} | "
                     f"{r['mcc_plain']:.3f} {ci(r['mcc_plain_ci'])} | {r['mcc_half_turn']:.3f} "
                     f"{ci(r['mcc_half_turn_ci'])} | {r['delta']:+.3f} "
                     f"[{r['delta_ci'][0]:+.3f}, {r['delta_ci'][1]:+.3f}] |")
    (res / "half_turn.md").write_text("\n".join(lines) + "\n")
    print(f"wrote {res / 'half_turn.json'} and {res / 'half_turn.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
