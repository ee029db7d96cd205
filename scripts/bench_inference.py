"""Inference speed of a trained model folder, measured in one run (writes docs/bench/inference.json).

    python scripts/bench_inference.py [--model results/phi_sigma/models/train_phi0.7_stress10__paper]

Graphs: the phi_sigma study's test condition at phi = 0.70, sigma/sigma0 = 10 (N = 400, 4 starts
x 20 frames) from the cache, built with the model's own graph settings.  Ways measured, each
repeated for >= 2 s after a warm-up (graphs per wall second and per CPU second of the process):

* ``pyg_collate_64``: PyG ``DataLoader`` collation in batches of 64 under ``torch.no_grad``
  (the trainer's evaluation before it used the predictor's batching);
* ``trainer_predict_graphs``: :func:`fcn_gnn.fit.predict_graphs` (concatenation of ``x``,
  ``edge_index``, ``edge_attr``; batches of at most 8 on a CPU);
* ``predictor_graphs_threads_T``: :meth:`FCNPredictor.predict_graphs` with T torch threads;
* ``predictor_from_positions``: :meth:`FCNPredictor.predict` from positions (graph building
  included), one configuration at a time.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import numpy as np  # noqa: E402
import torch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=str(ROOT / "results/phi_sigma/models/"
                                           "train_phi0.7_stress10__paper"))
    ap.add_argument("--cache", default=os.environ.get("FCN_CACHE", str(ROOT / "data/cache")))
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "inference.json"))
    a = ap.parse_args(argv)
    from bench_train import _rate  # the same repeat-for-2-s rate as the training benchmark
    from torch_geometric.loader import DataLoader

    from fcn_env.fileio import atomic_write_text
    from fcn_gnn import FCNPredictor
    from fcn_gnn.fit import predict_graphs
    from fcn_gnn.io import read_run
    from fcn_gnn.studies import STUDIES

    torch.set_num_threads(1)
    pred = FCNPredictor.load(a.model)
    cond = next(c for c in STUDIES["phi_sigma"].conditions() if c.name == "test_phi0.7_stress10")
    from ablate_model import condition_graphs

    gkw = {k: v for k, v in pred.graph_kwargs.items()
           if k in ("node_features", "edge_features", "max_gap", "extra_edge_features",
                    "overlap_scale")}
    graphs, _ = condition_graphs(cond, [a.cache], max_seeds=4, **gkw)
    if not graphs:
        raise SystemExit(f"no cached graphs of {cond.name} under {a.cache}")
    n = len(graphs)
    model = pred.model.eval()
    dev = torch.device("cpu")

    def pyg64():
        out = []
        with torch.no_grad():
            for b in DataLoader(graphs, batch_size=64):
                p = (model(b.x, b.edge_index, b.edge_attr) > 0).numpy()
                out.extend(np.split(p, b.ptr.numpy()[1:-1]))
        return out

    same = all(np.array_equal(x, y) for x, y in zip(pyg64(), predict_graphs(model, graphs, dev),
                                                    strict=True))
    rates = {"pyg_collate_64": _rate(pyg64, n),
             "trainer_predict_graphs": _rate(lambda: predict_graphs(model, graphs, dev), n)}
    for th in (1, 2):
        torch.set_num_threads(th)
        rates[f"predictor_graphs_threads_{th}"] = _rate(lambda: pred.predict_graphs(graphs), n)
    torch.set_num_threads(1)
    from fcn_gnn.sample import run_path

    s = dict(cond.sampling)
    mode, nf = s.pop("mode"), s.pop("n_frames")
    frames = read_run(run_path(a.cache, cond.sim_config(1000), mode, nf, 1000, **s)).frames
    rates["predictor_from_positions"] = _rate(
        lambda: [pred.predict(f.positions, f.radii, f.box, f.shift) for f in frames], len(frames))
    out = dict(model=os.path.relpath(a.model, ROOT), graphs=n, condition=cond.name,
               labels_agree_with_pyg_collation=bool(same), graphs_per_s=rates,
               load_before_after=os.getloadavg()[0], torch=torch.__version__,
               date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
               command="python scripts/bench_inference.py " + " ".join(argv or []))
    atomic_write_text(Path(a.out), json.dumps(out, indent=1))
    print("| way | graphs / wall s | graphs / CPU s |\n|---|---|---|")
    for k, v in rates.items():
        print(f"| {k} | {v['wall']:.0f} | {v['cpu']:.0f} |")
    print(f"labels agree with PyG collation: {same}")


if __name__ == "__main__":
    main()
