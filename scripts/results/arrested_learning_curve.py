"""Does a model trained on arrested starts get better with more of them?  (issue 19, § 2)

A training condition of arrested starts gives one graph per start (the configuration at
confirmed arrest), so it holds fewer graphs than a flowing one for the same CPU.  This script
measures the learning curve on a pool of arrested starts that is already sampled:

* the pool's starts are shuffled once (``--split-seed``); the first ``--test-starts`` are held
  out as the test set, the training sets are nested prefixes of the rest (``--sizes``);
* for each size and each model seed (``--model-seeds``) the paper's DeepGCN (``+inputs=NAME``,
  the study trainer config: 20 % of the starts for validation and early stopping, split by
  start) is trained on those starts' graphs and scored on the held-out starts and on every
  ``--other`` pool of arrested starts (all their starts; other μs, other σ);
* ``--reference`` model folders (e.g. the committed model trained on flowing φ = 0.70 frames)
  are scored on the same sets, as is the majority baseline of each training set.

Accuracies carry intervals over starts (``fcn_gnn.metrics.binary_metrics`` with ``groups``;
each test start is one graph).  Every finished (size, seed) is written at once (atomically) to
``--out``; a rerun skips what is there, so the script resumes.  Run folders (checkpoints) go to
``--work-dir`` (git-ignored).

    python scripts/results/arrested_learning_curve.py data/cache/0982ebf7e6940d8a \\
        --other data/cache/f3d4a0480c807790 data/cache/07e8a0b85409f7b0 \\
        --reference results/phi_sigma/models/train_phi0.7_stress100__paper \\
        --out docs/bench/arrested_learning_curve.json
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

from fcn_common.fileio import atomic_write_text  # noqa: E402
from fcn_gnn.baselines import Majority  # noqa: E402
from fcn_gnn.dataset import FCNDataset, graph_kwargs  # noqa: E402
from fcn_gnn.fit import predict_graphs  # noqa: E402
from fcn_gnn.jobs import compose_train_cfg  # noqa: E402
from fcn_gnn.metrics import binary_metrics  # noqa: E402
from fcn_gnn.predict import FCNPredictor  # noqa: E402
from fcn_gnn.trainer import train_model, training_split  # noqa: E402


def pool_graphs(key_dir: Path, gkw: dict) -> dict:
    """``{start seed: graph}`` of the complete run files of one cache key (one frame per start
    at arrest; starts that flowed through the strain cap have none and are left out)."""
    paths = sorted(key_dir.glob("seed_*.h5"))
    if not paths:
        raise SystemExit(f"{key_dir}: no run files (seed_*.h5)")
    graphs = FCNDataset.from_runs(paths, name=key_dir.name, allow_empty=True, **gkw)
    out = {}
    for g in graphs:
        s = int(g.seed.item())
        if s in out:
            raise SystemExit(f"{key_dir}: start {s} has more than one frame: not an arrested pool")
        out[s] = g
    return out


def condition_of(key_dir: Path) -> dict:
    """What a pool's starts were sampled at (its ``sampling.json``): φ, σ/σ0, μs, μr, the
    critical load, N and the step."""
    c = json.loads((key_dir / "sampling.json").read_text())["config"]
    return {k: c[k] for k in ("phi", "stress", "mu_s", "mu_r", "critical_load", "n_particles",
                              "disp_max")}


def score(preds: list, graphs: list) -> dict:
    """Accuracy (interval over starts), MCC and prevalence of per-graph predictions."""
    labels = [g.y.numpy() > 0.5 for g in graphs]
    m = binary_metrics(labels, [np.asarray(p, dtype=bool) for p in preds],
                       groups=[int(g.seed.item()) for g in graphs])
    return {k: m[k] for k in ("accuracy", "accuracy_ci_low", "accuracy_ci_high", "mcc", "n_starts",
                                "prevalence")
            if k in m}


def majority(train: list, graphs: list) -> dict:
    """The training set's majority label for every node (``fcn_gnn.baselines.Majority``)."""
    base = Majority().fit(train)
    return score([base.predict(g) for g in graphs], graphs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("pool", type=Path, help="cache key folder of the arrested training pool")
    ap.add_argument("--other", type=Path, nargs="*", default=[],
                    help="cache key folders of other arrested conditions (all starts tested)")
    ap.add_argument("--reference", type=Path, nargs="*", default=[],
                    help="model folders scored on the same test sets")
    ap.add_argument("--sizes", type=int, nargs="+", default=[10, 20, 40, 60])
    ap.add_argument("--test-starts", type=int, default=20)
    ap.add_argument("--model-seeds", type=int, nargs="+", default=[0, 1])
    ap.add_argument("--split-seed", type=int, default=0)
    ap.add_argument("--inputs", default="paper")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--work-dir", type=Path, default=ROOT / "data" / "learning_curve")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--override", nargs="*", default=[],
                    help="trainer config overrides (e.g. trainer.max_epochs=100); they change "
                         "what is trained: use another --out")
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)

    base = ["trainer.tensorboard=false", "trainer.progress=false",
            f"trainer.num_threads={a.threads}", *a.override]
    cfg0 = compose_train_cfg(a.inputs, base)
    gkw = graph_kwargs(cfg0)
    pool = pool_graphs(a.pool, gkw)
    order = np.random.default_rng(a.split_seed).permutation(sorted(pool))
    if len(order) < a.test_starts + max(a.sizes):
        raise SystemExit(f"{a.pool}: {len(order)} arrested starts, fewer than --test-starts "
                         f"{a.test_starts} + the largest --sizes {max(a.sizes)}")
    test_seeds = [int(s) for s in order[:a.test_starts]]
    rest = [int(s) for s in order[a.test_starts:]]
    sets = {"held_out": [pool[s] for s in test_seeds]}
    for p in a.other:
        sets[p.name] = list(pool_graphs(p, gkw).values())

    out = json.loads(a.out.read_text()) if a.out.exists() else {}
    if out and (out.get("pool") != a.pool.name or out.get("test_seeds") != test_seeds
                or out.get("overrides", []) != list(a.override)):
        raise SystemExit(f"{a.out} was written for another pool, split or overrides: remove it "
                         "or give another --out")
    conds = {"held_out": condition_of(a.pool), **{p.name: condition_of(p) for p in a.other}}
    out.update({"pool": a.pool.name, "test_seeds": test_seeds, "inputs": a.inputs,
                "sets": {k: len(v) for k, v in sets.items()}, "set_conditions": conds,
                "overrides": list(a.override),
                "command": "python scripts/results/arrested_learning_curve.py "
                           + " ".join(sys.argv[1:] if argv is None else argv)})
    out.setdefault("reference", {})
    out.setdefault("runs", {})

    def save():
        atomic_write_text(a.out, json.dumps(out, indent=1, sort_keys=True) + "\n")

    save()
    for m in a.reference:
        if str(m) in out["reference"]:
            continue
        pred = FCNPredictor.load(m)
        out["reference"][str(m)] = {
            name: score(predict_graphs(pred.model, g, torch.device("cpu")), g)
            for name, g in sets.items()}
        save()
    for k in a.sizes:
        for seed in a.model_seeds:
            tag = f"k{k}_seed{seed}"
            if tag in out["runs"]:
                continue
            cfg = compose_train_cfg(a.inputs, [*base, f"seed={seed}"])
            graphs = [pool[s] for s in rest[:k]]
            tr, va = training_split(cfg, graphs)
            c0 = time.process_time()
            model, info = train_model(cfg, tr, va, a.work_dir / tag, torch.device("cpu"),
                                      resume="auto")
            cpu = time.process_time() - c0
            model.eval()
            out["runs"][tag] = {
                "n_starts": k, "model_seed": seed, "n_train_graphs": len(tr),
                "n_val_graphs": len(va), "best_epoch": info["best_epoch"],
                "epochs_run": info["epochs_run"], "training_cpu_s": round(cpu, 1),
                "scores": {name: score(predict_graphs(model, g, torch.device("cpu")), g)
                           for name, g in sets.items()},
                "majority": {name: majority(tr, g) for name, g in sets.items()}}
            save()
            print(f"{tag}: {len(tr)} train / {len(va)} val graphs, {cpu:.0f} CPU-s, held-out "
                  f"accuracy {out['runs'][tag]['scores']['held_out']['accuracy']:.4f}",
                  flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
