"""Ablation of the DeepGCN on the paper's inputs (issue 8 section 3): what each design choice buys.

    python scripts/results/ablate_model.py                          # every variant, seed 0
    python scripts/results/ablate_model.py --variants paper,gap_rbf --seeds 0,1

Data: the ``phi_sigma`` study's sampled runs in the cache (``fcn_gnn.studies``): training
condition phi = 0.70, sigma/sigma0 = 10 (20 starts x 20 frames, split 80/20 by start as the
trainer does), tested on the test conditions phi = 0.70 (in distribution, other starts) and
phi = 0.80 (the hardest extrapolation), 4 starts x 20 frames each.  Only files that exist are
used (the script never samples); the numbers of graphs are written with the results.

Inputs are the paper's for every variant: node ``[a]``, edges ``[r, dx, dy, sin, cos]``
(``edge_features: paper``, no engineered feature).  The variants differ only in the model (and,
for one, the loss weight); all use the same data, split, seeds and training loop: Adam
lr 5e-3, BCEWithLogitsLoss, batch 16, early stopping with patience 15 on the validation loss
(best weights kept), at most ``--max-epochs`` epochs.  The loop is the trainer's algorithm
with a lighter batching (concatenation of the tensors the model reads).

Writes ``docs/bench/ablation.json`` (every number, per variant and seed) and
``docs/bench/ablation.md`` (the table pasted into docs/training.md).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shlex
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))

BASE = dict(hidden=64, num_layers=2, dropout=0.1, aggr="softmax", learn_t=True, mlp_layers=2)
GAP = dict(edge_encoder="gap_rbf", gap_scale=1e-4)
#: name -> (what it tests, DeepGCN kwargs, training options)
VARIANTS = {
    "paper": ("the paper's model: linear encoders on raw inputs",
              dict(BASE), {}),
    "paper_std": ("+ input standardisation (training mean/std)",
                  dict(BASE, standardize=True), {}),
    "paper_std_balanced": ("+ standardisation + loss weight pos_weight = n_neg/n_pos",
                           dict(BASE, standardize=True), {"balanced": True}),
    "gap_unscaled": ("gap h = r - a_i - a_j computed inside, unscaled, linear encoder",
                     dict(BASE, standardize=True, **{**GAP, "gap_scale": 1.0}, gap_transform="linear",
                          num_rbf=0, edge_mlp_layers=1), {}),
    "gap_scaled": ("h / 1e-4, linear encoder",
                   dict(BASE, standardize=True, **GAP, gap_transform="linear", num_rbf=0,
                        edge_mlp_layers=1), {}),
    "gap_asinh": ("asinh(h / 1e-4), linear encoder",
                  dict(BASE, standardize=True, **GAP, num_rbf=0, edge_mlp_layers=1), {}),
    "gap_asinh_mlp": ("asinh(h / 1e-4), 2-layer MLP encoder",
                      dict(BASE, standardize=True, **GAP, num_rbf=0, edge_mlp_layers=2), {}),
    "gap_rbf": ("asinh(h / 1e-4) + 32 RBF, 2-layer MLP encoder",
                dict(BASE, standardize=True, **GAP, num_rbf=32, edge_mlp_layers=2), {}),
    "gap_rbf_noraw": ("gap_rbf without the raw edge features in the encoder",
                      dict(BASE, standardize=True, **GAP, num_rbf=32, edge_mlp_layers=2,
                           raw_edge_features=False), {}),
    "gap_rbf_raw": ("gap_rbf without input standardisation: fcn_gnn/conf/model/deepgcn_gap.yaml, "
                    "recommended",
                    dict(BASE, standardize=False, **GAP, num_rbf=32, edge_mlp_layers=2), {}),
    "gap_rbf_h32": ("gap_rbf with 32 hidden channels (faster)",
                    dict(BASE, hidden=32, standardize=True, **GAP, num_rbf=32,
                         edge_mlp_layers=2), {}),
}


# ---------------------------------------------------------------------------- data
def condition_graphs(cond, cache, max_seeds=None, **graph_kwargs):
    """Graphs of the existing (complete) runs of a study condition, and the seeds used
    (``graph_kwargs``: ``frame_to_data``'s feature arguments; default the paper's inputs)."""
    from fcn_gnn.dataset import frame_to_data
    from fcn_gnn.io import read_run
    from fcn_gnn.sample import run_path

    s = dict(cond.sampling)
    mode, n_frames = s.pop("mode"), s.pop("n_frames")
    caches = [cache] if isinstance(cache, (str, Path)) else list(cache)
    graphs, seeds = [], []
    for seed in cond.seeds:
        cands = [run_path(c, cond.sim_config(seed), mode, n_frames, seed, **s) for c in caches]
        p = next((q for q in cands if q.exists()), None)
        if p is None:
            continue
        run = read_run(p)
        for fi, fr in enumerate(run.frames[:n_frames]):
            graphs.append(frame_to_data(fr, run.config, seed=int(run.config.seed),
                                        frame_index=fi, **graph_kwargs))
        seeds.append(int(seed))
        if max_seeds and len(seeds) >= max_seeds:
            break
    return graphs, seeds


def study_sample_command(cond, cache) -> str:
    """The command that samples the runs of study condition ``cond`` into ``cache``."""
    return (f"python -m fcn_gnn.studies sample {cond.study} --only '^{cond.name}$' "
            f"--cache-dir {shlex.quote(str(cache))}")


#: format of the --graph-cache file: plain tensors only (``Data.to_dict`` per graph)
GRAPH_CACHE_FORMAT = 1


def save_graph_cache(path, key: str, data: dict) -> None:
    """Write ``data`` (``{set: {"graphs": [Data], "seeds": [int]}}``) for ``key`` as tensors,
    numbers and strings only, atomically and with its SHA-256 (:func:`fcn_gnn.fit.atomic_save`):
    it loads with ``torch.load(weights_only=True)``, so no pickled code can run."""
    from fcn_gnn.fit import atomic_save

    plain = {name: {"graphs": [dict(g.to_dict()) for g in d["graphs"]],
                    "seeds": [int(s) for s in d["seeds"]]} for name, d in data.items()}
    atomic_save({"format": GRAPH_CACHE_FORMAT, "key": key, "data": plain}, Path(path))


def load_graph_cache(path, key: str):
    """The data :func:`save_graph_cache` wrote for ``key``, or None: no file, another key or
    format, or a file that fails its checksum or does not load with ``weights_only=True`` (a
    pickle of objects: never unpickled; reported, and the graphs are built again)."""
    from torch_geometric.data import Data

    from fcn_gnn.fit import load_checkpoint
    from fcn_gnn.schema import TrainConfigError

    if not Path(path).exists():
        return None
    try:
        d = load_checkpoint(path)
    except TrainConfigError as e:
        print(f"--graph-cache {path} is not used: {e}", flush=True)
        return None
    if not isinstance(d, dict) or d.get("format") != GRAPH_CACHE_FORMAT or d.get("key") != key:
        return None
    return {name: {"graphs": [Data(**g) for g in v["graphs"]], "seeds": list(v["seeds"])}
            for name, v in d["data"].items()}


def load_data(cache, train_name, test_names, graph_cache=None):
    """Graphs of the training condition and of each test set; a test set is a condition
    name, optionally ``NAME:K`` for its first K existing starts (e.g. the phi = 0.80 training
    condition's starts, packings disjoint from phi = 0.70's, as an extrapolation set).
    ``graph_cache``: a file keeping the graphs between calls (:func:`save_graph_cache`)."""
    from fcn_gnn.studies import STUDIES

    conds = {c.name: c for c in STUDIES["phi_sigma"].conditions()}
    key = json.dumps([train_name, test_names])
    if graph_cache:
        cached = load_graph_cache(graph_cache, key)
        if cached is not None:
            return cached
    data = {}
    for spec in [train_name, *test_names]:
        name, _, k = spec.partition(":")
        if name not in conds:
            raise SystemExit(f"condition {name!r} is not in the phi_sigma study: {sorted(conds)}")
        graphs, seeds = condition_graphs(conds[name], cache, max_seeds=int(k) if k else None)
        if not graphs and spec == train_name:
            from fcn_gnn.dataset import no_graphs_message

            caches = [cache] if isinstance(cache, (str, Path)) else list(cache)
            raise SystemExit("error: " + no_graphs_message(
                name, study_sample_command(conds[name], caches[0])))
        data[spec] = {"graphs": graphs, "seeds": seeds}
        print(f"{spec}: {len(graphs)} graphs from seeds {seeds}", flush=True)
    if graph_cache:
        save_graph_cache(graph_cache, key, data)
    return data


# ---------------------------------------------------------------------------- training loop
def collate(graphs):
    """(x, edge_index, edge_attr, y, graph index of each node) of a list of graphs."""
    sizes = torch.tensor([g.num_nodes for g in graphs])
    offs = torch.cumsum(sizes, 0) - sizes
    x = torch.cat([g.x for g in graphs])
    ei = torch.cat([g.edge_index + o for g, o in zip(graphs, offs.tolist(), strict=True)], 1)
    ea = torch.cat([g.edge_attr for g in graphs])
    y = torch.cat([g.y for g in graphs])
    return x, ei, ea, y, torch.repeat_interleave(torch.arange(len(graphs)), sizes)


def fit(model, train, val, *, lr=5e-3, batch_size=16, max_epochs=300, patience=15, seed=0,
        pos_weight=None):
    gen = torch.Generator().manual_seed(seed)
    opt = torch.optim.Adam(model.parameters(), lr=lr)
    loss_fn = torch.nn.BCEWithLogitsLoss(
        pos_weight=None if pos_weight is None else torch.tensor(float(pos_weight)))
    val_batches = [collate(val[s:s + 64]) for s in range(0, len(val), 64)]
    best, best_epoch, bad, best_state = float("inf"), -1, 0, None
    t0 = time.perf_counter()
    epoch = -1
    for epoch in range(max_epochs):
        model.train()
        perm = torch.randperm(len(train), generator=gen).tolist()
        for s in range(0, len(perm), batch_size):
            x, ei, ea, y, _ = collate([train[i] for i in perm[s:s + batch_size]])
            loss = loss_fn(model(x, ei, ea), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
        model.eval()
        tot = n = 0.0
        with torch.inference_mode():
            for x, ei, ea, y, _ in val_batches:
                tot += float(loss_fn(model(x, ei, ea), y)) * y.numel()
                n += y.numel()
        v = tot / n
        if not np.isfinite(v):  # diverged: stop, naming the epoch (no model is saved)
            raise SystemExit(f"error: training diverged at epoch {epoch}: validation loss {v!r}"
                             f" (lr={lr!r} too high, or non-finite inputs)")
        if v < best:
            best, best_epoch, bad = v, epoch, 0
            best_state = {k: t.detach().clone() for k, t in model.state_dict().items()}
        else:
            bad += 1
            if bad >= patience:
                break
    model.load_state_dict(best_state)
    return {"epochs": epoch + 1, "best_epoch": best_epoch, "best_val_loss": best,
            "train_time_s": time.perf_counter() - t0}


def evaluate(model, graphs):
    from fcn_gnn.metrics import binary_metrics

    model.eval()
    preds = []
    with torch.inference_mode():
        for s in range(0, len(graphs), 64):
            chunk = graphs[s:s + 64]
            x, ei, ea, _, _ = collate(chunk)
            p = (model(x, ei, ea) > 0).numpy()
            sizes = np.cumsum([g.num_nodes for g in chunk])[:-1]
            preds.extend(np.split(p, sizes))
    m = binary_metrics([g.y.numpy() > 0.5 for g in graphs], preds)
    return {k: m[k] for k in ("accuracy", "mcc", "prevalence", "n_graphs")}


# ---------------------------------------------------------------------------- diagnostics
def float32_rule(graphs):
    """The exact CLM rule evaluated on the float32 inputs the network gets (gap from the
    float32 r and radii), against the labels: if float32 resolution were the problem, this
    would fall short of 1."""
    from fcn_gnn.baselines import GapExact
    from fcn_gnn.metrics import binary_metrics

    preds = []
    for g in graphs:
        a = g.x[:, 0].double()
        src, dst = g.edge_index
        ov = (a[src] + a[dst] - g.edge_attr[:, 0].double()).numpy()
        kn, f0 = float(g.kn), float(g.F0)
        k = kn * 0.5 * (a[src] + a[dst]).numpy()
        p = np.zeros(g.num_nodes, dtype=bool)
        p[src.numpy()[(ov > 0) & (k * ov > f0)]] = True
        preds.append(p)
    labels = [g.y.numpy() > 0.5 for g in graphs]
    f32 = binary_metrics(labels, preds)
    ex = binary_metrics(labels, [GapExact().predict(g) for g in graphs])
    return {"gap_exact_float64_positions": ex["accuracy"],
            "gap_exact_float32_inputs": f32["accuracy"],
            "nodes_differing": int(sum(int(np.sum(p != GapExact().predict(g)))
                                       for p, g in zip(preds, graphs, strict=True)))}


def encoder_weight_scale(model):
    """Largest |weight| on r (edge column 0) of a linear edge encoder, in units of the input's
    own scale: the weight needed to resolve 1e-4 in r is ~1e4 / (std of r if standardised)."""
    if model.edge_encoder_kind != "linear":
        return None
    w = model.edge_encoder.weight[:, 0].detach().abs().max().item()
    scale = float(model.edge_std[0]) if model.standardize else 1.0
    return {"max_abs_weight_on_r": w, "r_input_scale": scale,
            "resolvable_dr": scale / w if w > 0 else float("inf")}


# ---------------------------------------------------------------------------- main
def markdown(results, meta):
    tests = meta["tests"]
    import re

    def label(c):
        m = re.search(r"phi([0-9.]+)", c)
        return f"φ = {float(m.group(1)):.2f}" if m else c

    head = ["variant", "what it tests", f"acc {label(meta['in_dist'])}",
            f"MCC {label(meta['in_dist'])}", f"acc {label(meta['extrap'])}",
            f"MCC {label(meta['extrap'])}", "epochs", "train s (wall, shared)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in results.items():
        runs = r["runs"]

        def mean(cond, key, runs=runs):
            v = [run["metrics"][cond][key] for run in runs if cond in run["metrics"]]
            return (np.mean(v), np.std(v)) if v else (np.nan, np.nan)

        def fmt(cond, key, runs=runs):
            m, s = mean(cond, key, runs)
            return f"{m:.4f}" + (f" ± {s:.4f}" if len(runs) > 1 else "")

        ep = np.mean([run["fit"]["epochs"] for run in runs])
        ts = np.mean([run["fit"]["train_time_s"] for run in runs])
        lines.append(f"| `{name}` | {r['what']} | {fmt(meta['in_dist'], 'accuracy')} | "
                     f"{fmt(meta['in_dist'], 'mcc')} | {fmt(meta['extrap'], 'accuracy')} | "
                     f"{fmt(meta['extrap'], 'mcc')} | {ep:.0f} | {ts:.0f} |")
    del tests
    run0 = next(iter(results.values()))["runs"][0]["metrics"]
    prev = ", ".join(f"{label(c)} (`{c}`): prevalence {m['prevalence']:.3f} (majority-class accuracy "
                     f"{max(m['prevalence'], 1 - m['prevalence']):.3f})"
                     for c, m in run0.items() if c in (meta["in_dist"], meta["extrap"]))
    diag = meta["float32_diagnostic"]
    f32 = ", ".join(f"{c}: {d['gap_exact_float32_inputs']:.5f} ({d['nodes_differing']} nodes "
                    "differ from the float64 rule)" for c, d in diag.items())
    return ("\n".join(lines) + "\n\n" + f"Labels: {prev}. The exact CLM rule evaluated on the "
            f"network's own float32 inputs (gap = float32 r - a_i - a_j): {f32}.\n")


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--seeds", default="0")
    ap.add_argument("--max-epochs", type=int, default=300)
    ap.add_argument("--patience", type=int, default=15)
    ap.add_argument("--batch-size", type=int, default=16)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--cache", default=os.environ.get("FCN_CACHE", str(ROOT / "data/cache")))
    ap.add_argument("--extra-cache", default="",
                    help="comma-separated caches searched after --cache (e.g. a private "
                         "sample of a test condition with the study's exact config)")
    ap.add_argument("--graph-cache", default=None,
                    help="optional .pt file to keep the built graphs between calls")
    ap.add_argument("--train", default="train_phi0.7_stress10")
    ap.add_argument("--tests", default="test_phi0.7_stress10,test_phi0.8_stress10")
    ap.add_argument("--in-dist", default="test_phi0.7_stress10",
                    help="test set of the in-distribution column ('val' if it has no graphs)")
    ap.add_argument("--extrap", default="test_phi0.8_stress10",
                    help="test set of the extrapolation column")
    ap.add_argument("--out", default=str(ROOT / "docs/bench/ablation.json"))
    ap.add_argument("--model-root", default=str(ROOT / "outputs/ablation"),
                    help="trained models are saved here (fcn_gnn.predict model folders)")
    ap.add_argument("--eval-only", action="store_true",
                    help="evaluate the models saved in --model-root on the current test sets "
                         "instead of training")
    ap.add_argument("--merge", action="store_true",
                    help="keep the variants already in --out that this call does not run")
    return ap.parse_args()


def train_or_load(name, seed, args, train, val, pos_fraction):
    """Variant ``name``'s model of ``seed`` and its fit record: trained on ``train`` (early
    stopping on ``val``) and saved under ``--model-root``, or with ``--eval-only`` loaded from
    there; ``pos_fraction`` = (positive labels, nodes) of ``train`` for the balanced loss."""
    from fcn_gnn.model import DeepGCN
    from fcn_gnn.predict import FCNPredictor, save_model

    _, kw, topt = VARIANTS[name]
    mdir = Path(args.model_root) / f"{name}_s{seed}"
    if args.eval_only:
        pred = FCNPredictor.load(mdir)
        return pred.model, pred.meta["fit"]
    n_pos, n_tot = pos_fraction
    torch.manual_seed(seed)
    model = DeepGCN(node_dim=1, edge_dim=5, **kw)
    if kw.get("standardize"):
        model.fit_scaler(train)
    pw = (n_tot - n_pos) / n_pos if topt.get("balanced") else None
    info = fit(model, train, val, batch_size=args.batch_size,
               max_epochs=args.max_epochs, patience=args.patience, seed=seed,
               pos_weight=pw)
    save_model(mdir, model, graph_kwargs={"node_features": "radius",
                                          "edge_features": "paper"},
               meta={"variant": name, "seed": seed, "fit": info,
                     "train": args.train, "pos_weight": pw})
    return model, info


def run_variant(name, args, train, val, evalsets, pos_fraction) -> dict:
    """Variant ``name`` over every ``--seeds`` seed: its record in the JSON's ``variants``
    (each seed's fit, metrics on ``evalsets`` and encoder weight scale)."""
    what, kw, topt = VARIANTS[name]
    runs = []
    for seed in [int(s) for s in args.seeds.split(",")]:
        model, info = train_or_load(name, seed, args, train, val, pos_fraction)
        met = {c: evaluate(model, gs) for c, gs in evalsets.items()}
        runs.append({"seed": seed, "fit": info, "metrics": met,
                     "encoder_weight": encoder_weight_scale(model)})
        print(f"{name} seed {seed}: {info['epochs']} epochs ({info['train_time_s']:.0f} s) "
              + " ".join(f"{c}={m['accuracy']:.4f}/{m['mcc']:.3f}" for c, m in met.items()),
              flush=True)
    return {"what": what, "model": kw, "train_options": topt,
            "n_parameters": int(sum(p.numel() for p in model.parameters())),
            "runs": runs}


def write_outputs(out, meta, results, args, train, val) -> None:
    """``--out`` (every number) and beside it the .md table with its command line."""
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"meta": meta, "variants": results}, indent=1) + "\n")
    md = markdown(results, meta)
    out.with_suffix(".md").write_text(
        f"Command: `{meta['command']}` ({meta['date']}; {meta['machine']}).\n"
        f"Train {args.train}: {len(train)} / {len(val)} graphs (split by start); "
        + ", ".join(f"{c}: {n} graphs" for c, n in meta["n_graphs"].items()
                    if c not in ("train", "val")) + ".\n\n" + md)
    print(md)


def main():
    args = parse_args()
    torch.set_num_threads(args.threads)
    from fcn_gnn.dataset import FCNDataset, split_train_val

    names = [v for v in args.variants.split(",") if v]
    for v in names:
        if v not in VARIANTS:
            raise SystemExit(f"--variants entry {v!r} is unknown; allowed: {list(VARIANTS)}")
    tests = [t for t in args.tests.split(",") if t]
    caches = [args.cache, *[c for c in args.extra_cache.split(",") if c]]
    data = load_data(caches, args.train, tests, args.graph_cache)
    train_all = data[args.train]["graphs"]
    train, val = split_train_val(FCNDataset(train_all), 0.2, seed=0, by="run")
    evalsets = {"val": val, **{t: data[t]["graphs"] for t in tests if data[t]["graphs"]}}
    in_dist = args.in_dist if args.in_dist in evalsets else "val"
    extrap = args.extrap if args.extrap in evalsets else (tests[-1] if tests else "val")
    n_pos = float(sum(float(g.y.sum()) for g in train))
    n_tot = float(sum(g.num_nodes for g in train))
    out = Path(args.out)
    results = {}
    if args.merge and out.exists():
        results = json.loads(out.read_text())["variants"]
    diag = {c: float32_rule(gs) for c, gs in evalsets.items()}
    print("float32 diagnostic:", json.dumps(diag), flush=True)
    for name in names:
        results[name] = run_variant(name, args, train, val, evalsets, (n_pos, n_tot))
    meta = {"command": "python scripts/results/ablate_model.py " + " ".join(sys.argv[1:]),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores (shared), "
                       f"torch {torch.__version__}, {args.threads} thread(s)",
            "train": args.train, "tests": tests, "in_dist": in_dist, "extrap": extrap,
            "n_graphs": {"train": len(train), "val": len(val),
                         **{c: len(g) for c, g in evalsets.items() if c != "val"}},
            "seeds_used": {c: d["seeds"] for c, d in data.items()},
            "caches": caches,
            "training": {"lr": 5e-3, "batch_size": args.batch_size, "patience": args.patience,
                         "max_epochs": args.max_epochs, "loss": "BCEWithLogitsLoss"},
            "float32_diagnostic": diag}
    write_outputs(out, meta, results, args, train, val)


if __name__ == "__main__":
    main()
