"""Inference speed of a trained model folder, measured in one run (writes docs/bench/inference.json).

    python scripts/bench/bench_inference.py [--model results/phi_sigma/models/train_phi0.7_stress10__paper]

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

Batch-size sweep (``batch_sweep``, issue 20 item 4): the 80 graphs cycled to 256, labelled by
:meth:`FCNPredictor.predict_graphs` at ``batch_size`` 8 / 32 / 128 / 256 with 1 and 2 torch
threads (``predictor``), and, as a reference measured in the same run, with the batching
before issue 20 (``unchunked_forward``: the whole batch concatenated and given to the model's
``forward``; run with ``PYTHONPATH`` at an older checkout, the same sweep measures that
checkout's code); each entry is the median of ``--repeats`` timings of all 256 graphs
(graphs per wall second, min and max, and the median per CPU second), with the 1-minute load
average before and after the sweep.  The machine is shared: compare ratios within one run.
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

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "scripts" / "bench"))  # bench_train
sys.path.insert(0, str(ROOT / "scripts" / "results"))  # ablate_model


SWEEP_BATCHES = (8, 32, 128, 256)
SWEEP_GRAPHS = 256


def _median_rate(fn, n, repeats):
    """Median, min and max of ``repeats`` timings of ``fn`` (``n`` graphs) in graphs per wall
    second, and the median per CPU second of the process (all its threads)."""
    fn()  # warm-up
    rates, cpu = [], []
    for _ in range(repeats):
        t, c = time.perf_counter(), time.process_time()
        fn()
        rates.append(n / (time.perf_counter() - t))
        cpu.append(n / max(time.process_time() - c, 1e-9))
    return {"median": float(np.median(rates)), "min": float(min(rates)),
            "max": float(max(rates)), "cpu_median": float(np.median(cpu)),
            "repeats": int(repeats)}


def batch_sweep(pred, graphs, repeats=5, threads=(1, 2)):
    """``{way: {threads: {batch: rate}}}`` over :data:`SWEEP_BATCHES` (module docstring)."""
    from fcn_gnn.inference import concat_graphs

    many = [graphs[k % len(graphs)] for k in range(SWEEP_GRAPHS)]
    model = pred.model.eval()

    def unchunked(bs):
        out = []
        with torch.inference_mode():
            for s in range(0, len(many), bs):
                out.append(model(*concat_graphs(many[s:s + bs])) > 0)
        return out

    ways = {"predictor": lambda bs: pred.predict_graphs(many, batch_size=bs),
            "unchunked_forward": unchunked}
    res = {w: {} for w in ways}
    load = [os.getloadavg()[0]]
    for th in threads:
        torch.set_num_threads(th)
        for w, fn in ways.items():
            res[w][str(th)] = {str(bs): _median_rate(lambda bs=bs, fn=fn: fn(bs), len(many),
                                                     repeats) for bs in SWEEP_BATCHES}
    torch.set_num_threads(1)
    load.append(os.getloadavg()[0])
    return {"graphs": len(many), "load_1min_before_after": load, **res}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--model", default=str(ROOT / "results/phi_sigma/models/"
                                           "train_phi0.7_stress10__paper"))
    ap.add_argument("--cache", default=os.environ.get("FCN_CACHE", str(ROOT / "data/cache")))
    ap.add_argument("--out", default=str(ROOT / "docs" / "bench" / "inference.json"))
    ap.add_argument("--repeats", type=int, default=5,
                    help="timings per entry of the batch-size sweep (their median is reported)")
    a = ap.parse_args(argv)
    if a.repeats < 1:
        raise SystemExit(f"--repeats={a.repeats} is invalid: must be >= 1")
    from bench_train import rate_per_s  # the same repeat-for-2-s rate as the training benchmark
    from torch_geometric.loader import DataLoader

    from fcn_common.fileio import atomic_write_text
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
    rates = {"pyg_collate_64": rate_per_s(pyg64, n),
             "trainer_predict_graphs": rate_per_s(lambda: predict_graphs(model, graphs, dev), n)}
    for th in (1, 2):
        torch.set_num_threads(th)
        rates[f"predictor_graphs_threads_{th}"] = rate_per_s(lambda: pred.predict_graphs(graphs), n)
    torch.set_num_threads(1)
    from fcn_gnn.sample import run_path

    s = dict(cond.sampling)
    mode, nf = s.pop("mode"), s.pop("n_frames")
    frames = read_run(run_path(a.cache, cond.sim_config(1000), mode, nf, 1000, **s)).frames
    rates["predictor_from_positions"] = rate_per_s(
        lambda: [pred.predict(f.positions, f.radii, f.box, f.shift) for f in frames], len(frames))
    sweep = batch_sweep(pred, graphs, a.repeats)
    out = dict(model=os.path.relpath(a.model, ROOT), graphs=n, condition=cond.name,
               labels_agree_with_pyg_collation=bool(same), graphs_per_s=rates,
               batch_sweep=sweep,
               load_before_after=os.getloadavg()[0], torch=torch.__version__,
               date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
               command="python scripts/bench/bench_inference.py "
               + " ".join(sys.argv[1:] if argv is None else argv))
    atomic_write_text(Path(a.out), json.dumps(out, indent=1))
    print("| way | graphs / wall s | graphs / CPU s |\n|---|---|---|")
    for k, v in rates.items():
        print(f"| {k} | {v['wall']:.0f} | {v['cpu']:.0f} |")
    print(f"labels agree with PyG collation: {same}")
    print("\n| way | threads | " + " | ".join(f"batch {b}" for b in SWEEP_BATCHES)
          + " |\n|---|---|" + "---|" * len(SWEEP_BATCHES))
    for w in ("predictor", "unchunked_forward"):
        for th, row in sweep[w].items():
            print(f"| {w} | {th} | " + " | ".join(
                f"{row[str(b)]['median']:.0f} ({row[str(b)]['cpu_median']:.0f})"
                for b in SWEEP_BATCHES) + " |")
    print(f"load (1 min) before / after the sweep: {sweep['load_1min_before_after']}")


if __name__ == "__main__":
    main()
