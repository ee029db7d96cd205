"""Benchmark the trainer's loop and inference (writes docs/benchmarks/training.md and
docs/bench/bench_train.json).

    python scripts/bench/bench_train.py                                  # every configuration
    python scripts/bench/bench_train.py --configs engineered_linear,paper_gap --threads 1

Data: the ``phi_sigma`` study's runs in the cache (N = 400, phi = 0.70, sigma/sigma0 = 10,
CLM, mu_s = 0.5; 20 starts x 20 frames split 320 / 80 by start as the trainer does), tested on
the study's test condition at phi = 0.70 when its files exist, else on ``--test``.  The script
never samples: it reads the files that exist (fcn_gnn.studies / fcn_gnn.sample.run_path).

Every configuration is trained in this call by the trainer's own loop
(:func:`fcn_gnn.fit.fit`: Adam lr 5e-3, BCEWithLogits, early stopping with patience 15 on the
validation loss, checkpoints every epoch) on the same graphs, so their times compare within
the run.  Inference is measured three ways on the test graphs:

* ``fcn_gnn.fit.predict_graphs``: the trainer's evaluation (concatenation of the three tensors
  the model reads, at most 8 graphs per batch on a CPU; ``scripts/bench/bench_inference.py`` compares
  it with PyG collation);
* :meth:`fcn_gnn.FCNPredictor.predict_graphs`: concatenation of the three tensors the model
  reads, batch 8, ``torch.inference_mode``, with 1 and 2 torch threads;
* :meth:`fcn_gnn.FCNPredictor.predict` from positions (graph building included), one
  configuration at a time.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np
import torch

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "scripts" / "results"))  # ablate_model

#: name -> (description, Hydra overrides of fcn_gnn/conf/train.yaml)
CONFIGS = {
    "engineered_linear": (
        "engineered inputs (paper + overlap/1e-3 a, standardised), paper model (linear "
        "encoders): the setup of the earlier 299 s measurement",
        ["+inputs=engineered", "model=deepgcn"]),
    "paper_linear": ("the paper's inputs and model (linear encoders, raw inputs)",
                     ["+inputs=paper", "model=deepgcn"]),
    "paper_gap": ("the paper's inputs, model=deepgcn_gap with model.hidden=64 (the paper's width)",
                  ["+inputs=paper", "model=deepgcn_gap", "model.hidden=64"]),
    "paper_gap_h32": ("the paper's inputs, model=deepgcn_gap (hidden 32; recommended)",
                      ["+inputs=paper", "model=deepgcn_gap", "model.hidden=32"]),
    "paper_gap_h32_pygloop": (
        "as paper_gap_h32 with the loop before 2026-12-15: batches by PyG's DataLoader "
        "collation, validation batches of 64 (same batches and weights updates)",
        ["+inputs=paper", "model=deepgcn_gap", "model.hidden=32", "trainer.eval_batch_size=64"]),
    "paper_gap_h32_cosine40": (
        "as paper_gap_h32 with a cosine learning-rate schedule over at most 40 epochs",
        ["+inputs=paper", "model=deepgcn_gap", "model.hidden=32", "trainer.max_epochs=40",
         "++trainer.scheduler={_target_:torch.optim.lr_scheduler.CosineAnnealingLR,T_max:40}"]),
    "paper_gap_h32_cosine30_lr1e-2": (
        "as paper_gap_h32 with lr 1e-2 and a cosine schedule over at most 30 epochs",
        ["+inputs=paper", "model=deepgcn_gap", "model.hidden=32", "trainer.max_epochs=30",
         "trainer.optimizer.lr=0.01",
         "++trainer.scheduler={_target_:torch.optim.lr_scheduler.CosineAnnealingLR,T_max:30}"]),
}
#: configurations trained through PyG's DataLoader collation (the loop's earlier batching)
PYG_LOOP = {"paper_gap_h32_pygloop"}


def _pyg_batches(graphs, batch_size, shuffle, seed=0):
    """The batches of ``fcn_gnn.fit.train_batches`` made by PyG's DataLoader collation."""
    from torch_geometric.loader import DataLoader

    gen = torch.Generator()
    gen.manual_seed(int(seed))
    for b in DataLoader(list(graphs), batch_size=int(batch_size), shuffle=shuffle,
                        generator=gen):
        yield b.x, b.edge_index, b.edge_attr, b.y, b.batch, b.num_graphs


def compose(overrides):
    from hydra import compose as hcompose
    from hydra import initialize_config_dir

    from fcn_gnn import CONF_DIR, schema

    schema.register()
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base="1.3"):
        return hcompose("train", overrides=overrides)


def sim_cost(paths):
    """Simulator (wall s, CPU s) per unit strain, from the sampler's metadata of the runs."""
    from fcn_gnn.io import read_run

    walls, cpus, strains = [], [], []
    for p in paths:
        meta = read_run(p, frames=False).attrs["meta"]
        s = meta["sampling"]
        walls.append(float(meta["wall_time"]))
        cpus.append(float(meta["cpu_time"]))
        strains.append(meta["increments_done"] * float(s.get("rheology_interval", 0.01)))
    tot = float(np.sum(strains))
    return float(np.sum(walls) / tot), float(np.sum(cpus) / tot)


def rate_per_s(fn, n, min_s=2.0):
    """Items per wall second and per CPU second (of this process, all threads) of ``fn``
    (processing ``n`` items), repeated for >= min_s.  On a shared machine the CPU rate is
    the steadier number; on an idle one the two agree for one thread."""
    fn()  # warm-up
    reps, t0, c0 = 0, time.perf_counter(), time.process_time()
    while True:
        fn()
        reps += 1
        dt = time.perf_counter() - t0
        if dt >= min_s:
            return {"wall": reps * n / dt, "cpu": reps * n / (time.process_time() - c0)}


def bench_config(name, overrides, graphs_by_inputs, test_name, args, max_epochs):
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from fcn_gnn.dataset import FCNDataset, graph_kwargs, split_train_val
    from fcn_gnn.fit import fit, predict_graphs, seed_everything
    from fcn_gnn.metrics import binary_metrics
    from fcn_gnn.predict import FCNPredictor

    # a configuration's own max_epochs (a schedule's length) wins over the script's cap
    own = any(o.startswith("trainer.max_epochs=") for o in overrides)
    cfg = compose(["trainer.progress=false", "trainer.tensorboard=false",
                   f"trainer.num_threads={args.threads}", "trainer.max_time_s=null",
                   *([] if own else [f"trainer.max_epochs={max_epochs}"]), *overrides])
    gkw = graph_kwargs(cfg)
    key = "engineered" if gkw["extra_edge_features"] else "paper"
    data = graphs_by_inputs[key]
    train, val = split_train_val(FCNDataset(data["train"]), float(cfg.data.val_fraction),
                                 seed=0, by="run")
    test = data["test"]
    torch.set_num_threads(args.threads)
    seed_everything(0, True)
    g0 = train[0]
    model = instantiate(cfg.model, node_dim=int(g0.x.shape[1]),
                        edge_dim=int(g0.edge_attr.shape[1]))
    if model.standardize:
        model.fit_scaler(train)
    out_dir = Path(args.run_dir) / name
    import fcn_gnn.fit as fit_mod

    own_batches = fit_mod.train_batches
    if name in PYG_LOOP:
        fit_mod.train_batches = _pyg_batches
    try:
        c0 = time.process_time()
        info = fit(model, train, val, cfg.trainer, out_dir, 0, torch.device("cpu"),
                   json.dumps(OmegaConf.to_container(cfg, resolve=True)))
        train_cpu = time.process_time() - c0
    finally:
        fit_mod.train_batches = own_batches
    model.eval()
    pred = FCNPredictor(model, gkw)
    labels = [g.y.numpy() > 0.5 for g in test]
    p_trainer = predict_graphs(model, test, torch.device("cpu"), batch_size=64)
    p_pred = pred.predict_graphs(test, batch_size=8)
    same = all(np.array_equal(a, b) for a, b in zip(p_trainer, p_pred, strict=True))
    met = binary_metrics(labels, p_pred)
    vmet = binary_metrics([g.y.numpy() > 0.5 for g in val],
                          pred.predict_graphs(val, batch_size=8))
    n = len(test)
    rates = {"trainer_predict_graphs": rate_per_s(
        lambda: predict_graphs(model, test, torch.device("cpu"), batch_size=64), n)}
    for th in (1, 2):
        torch.set_num_threads(th)
        rates[f"predictor_graphs_{th}thread"] = rate_per_s(
            lambda: pred.predict_graphs(test, batch_size=8), n)
    torch.set_num_threads(args.threads)
    frames = data["frames"]

    def from_positions():
        for fr in frames:
            pred.predict(fr.positions, fr.radii, fr.box, fr.shift)

    rates["predictor_from_positions"] = rate_per_s(from_positions, len(frames))
    return {"description": CONFIGS[name][0], "overrides": overrides,
            "model": OmegaConf.to_container(cfg.model, resolve=True), "graph_kwargs": gkw,
            "batch_size": int(cfg.trainer.batch_size), "threads": args.threads,
            "n_parameters": int(sum(p.numel() for p in model.parameters())),
            "train_time_s": info["train_time_s"], "train_cpu_s": train_cpu,
            "epochs_run": info["epochs_run"],
            "best_epoch": info["best_epoch"], "stopped_early": info["stopped_early"],
            "s_per_epoch": info["train_time_s"] / max(info["epochs_run"], 1),
            "val": {k: vmet[k] for k in ("accuracy", "mcc")},
            "test": {k: met[k] for k in ("accuracy", "mcc", "prevalence", "n_graphs")},
            "test_name": test_name, "trainer_and_predictor_agree": bool(same),
            "inference_graphs_per_s": rates}


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--configs", default="paper_gap,paper_gap_h32",
                    help="configurations trained to early stop")
    ap.add_argument("--probe", default="engineered_linear,paper_linear",
                    help="configurations trained for --probe-epochs only (their s/epoch and "
                         "inference speed; the epochs to early stop come from a full run)")
    ap.add_argument("--probe-epochs", type=int, default=3)
    ap.add_argument("--max-epochs", type=int, default=300)
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads for training (1 is fastest on this busy machine)")
    ap.add_argument("--cache", default=os.environ.get("FCN_CACHE", str(ROOT / "data/cache")))
    ap.add_argument("--extra-cache", default="",
                    help="comma-separated caches searched after --cache")
    ap.add_argument("--test", default="test_phi0.7_stress10",
                    help="test condition (falls back to 4 starts of train_phi0.8_stress10)")
    ap.add_argument("--out", default=str(ROOT / "docs/benchmarks/training.md"))
    ap.add_argument("--json", default=str(ROOT / "docs/bench/bench_train.json"))
    ap.add_argument("--run-dir", default=str(ROOT / "outputs/bench_train"))
    return ap.parse_args()


def load_graphs(args, configs, train_c, test_c, test_spec):
    """The training and test graphs of each input kind (``paper``, ``engineered``) one of
    ``configs`` reads, with the seeds they came from; exits saying what to sample when a
    condition has no files (the script never samples)."""
    from ablate_model import condition_graphs, study_sample_command

    from fcn_gnn.dataset import no_graphs_message

    graphs_by_inputs = {}
    for key, gkw in (("paper", {}), ("engineered", {"extra_edge_features": ("overlap",)})):
        if not any((key == "engineered") == ("+inputs=engineered" in CONFIGS[c][1])
                   for c in configs):
            continue
        tr, tr_seeds = condition_graphs(train_c, args.cache, **gkw)
        te, te_seeds = condition_graphs(test_c, args.cache, max_seeds=4, **gkw)
        for c, g in ((train_c, tr), (test_c, te)):  # the script never samples: say how to
            if not g:
                raise SystemExit("error: " + no_graphs_message(
                    c.name, study_sample_command(c, args.cache[0])) + (
                    f" (the test condition --test {args.test} has none either)"
                    if c is test_c and test_spec != args.test else ""))
        graphs_by_inputs[key] = {"train": tr, "test": te, "seeds": (tr_seeds, te_seeds)}
    return graphs_by_inputs


def condition_files(args, test_c, seeds):
    """The run file of each test seed, the first cache of ``args.cache`` that has it."""
    from fcn_gnn.sample import run_path

    s = dict(test_c.sampling)
    mode, nf = s.pop("mode"), s.pop("n_frames")
    return [next(q for q in (run_path(c, test_c.sim_config(sd), mode, nf, sd, **s)
                             for c in args.cache) if q.exists())
            for sd in seeds]


def run_configs(args, names, probes, graphs_by_inputs, test_spec) -> dict:
    """:func:`bench_config` of every configuration, ``names`` to early stop (at most
    ``--max-epochs``) and ``probes`` for ``--probe-epochs``, printing each as it ends."""
    results = {}
    for c in names + probes:
        results[c] = bench_config(c, CONFIGS[c][1], graphs_by_inputs, test_spec, args,
                                  max_epochs=args.max_epochs if c in names else
                                  args.probe_epochs)
        results[c]["probe"] = c in probes
        r = results[c]
        print(f"{c}: {r['train_time_s']:.0f} s, {r['epochs_run']} epochs, test acc "
              f"{r['test']['accuracy']:.4f}, inference {r['inference_graphs_per_s']}", flush=True)
    return results


def main():
    args = parse_args()
    names = [c for c in args.configs.split(",") if c]
    probes = [c for c in args.probe.split(",") if c and c not in names]
    for c in names + probes:
        if c not in CONFIGS:
            raise SystemExit(f"--configs entry {c!r} is unknown; allowed: {list(CONFIGS)}")
    torch.set_num_threads(args.threads)
    from ablate_model import condition_graphs

    from fcn_gnn.io import read_run
    from fcn_gnn.studies import STUDIES

    conds = {c.name: c for c in STUDIES["phi_sigma"].conditions()}
    args.cache = [args.cache, *[c for c in args.extra_cache.split(",") if c]]
    train_c = conds["train_phi0.7_stress10"]
    test_spec = args.test
    test_c = conds[test_spec]
    if not condition_graphs(test_c, args.cache, max_seeds=1)[1]:
        test_spec = "train_phi0.8_stress10"
        test_c = conds[test_spec]
    t0 = time.perf_counter()
    graphs_by_inputs = load_graphs(args, names + probes, train_c, test_c, test_spec)
    t_graphs = time.perf_counter() - t0
    seeds_used = next(iter(graphs_by_inputs.values()))["seeds"]
    test_paths = condition_files(args, test_c, seeds_used[1])
    frames = [fr for p in test_paths[:1] for fr in read_run(p).frames]
    for d in graphs_by_inputs.values():
        d["frames"] = frames
    wall_strain, cpu_strain = sim_cost(test_paths)
    load0 = os.getloadavg()
    results = run_configs(args, names, probes, graphs_by_inputs, test_spec)
    load1 = os.getloadavg()
    meta = {"command": "python scripts/bench/bench_train.py " + " ".join(sys.argv[1:]),
            "date": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
            "machine": f"{platform.machine()}, {os.cpu_count()} CPU cores, torch "
                       f"{torch.__version__}, no GPU",
            "load_before": load0[0], "load_after": load1[0],
            "train_seeds": seeds_used[0], "test": test_spec, "test_seeds": seeds_used[1],
            "json": os.path.relpath(args.json, ROOT), "graph_building_s": t_graphs,
            "sim_wall_s_per_strain": wall_strain,
            "sim_cpu_s_per_strain": cpu_strain}
    Path(args.json).parent.mkdir(parents=True, exist_ok=True)
    Path(args.json).write_text(json.dumps({"meta": meta, "configs": results}, indent=1) + "\n")
    Path(args.out).write_text(markdown(meta, results))
    print(markdown(meta, results))


def markdown(meta, results) -> str:
    lines = [
        "# Training and inference benchmarks",
        "",
        f"Command: `{meta['command']}` ({meta['date']}). Machine: {meta['machine']}; shared "
        f"with other jobs (1-minute load {meta['load_before']:.1f} before, "
        f"{meta['load_after']:.1f} after, on 2 cores), so compare rows of this run with each "
        "other rather than with other runs. All JSON: "
        f"`{meta.get('json', 'docs/bench/bench_train.json')}`.",
        "",
        "Data: the `phi_sigma` study's runs (N = 400, phi = 0.70, sigma/sigma0 = 10, CLM, "
        f"mu_s = 0.5), starts {meta['train_seeds'][0]}-{meta['train_seeds'][-1]} x 20 frames "
        f"split 320 / 80 by start; test `{meta['test']}` (starts {meta['test_seeds']}). "
        "Training: the trainer's loop `fcn_gnn.fit.fit` (Adam lr 5e-3 at a constant "
        "rate unless the config's description says otherwise, batch as listed, early stopping "
        "patience 15 on validation loss, a checkpoint every epoch), CPU.",
        "",
        "## Training",
        "",
        "Train s: wall time (in brackets: CPU time of the process).",
        "",
        "| config | what | params | batch | epochs (best) | s/epoch (CPU) | train s (CPU) | val acc | "
        "test acc | test MCC |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for c, r in results.items():
        probe = f" ({r['epochs_run']}-epoch probe: s/epoch only)" if r["probe"] else ""
        lines.append(
            f"| `{c}`{probe} | {r['description']} | {r['n_parameters']} | {r['batch_size']} | "
            f"{r['epochs_run']} ({r['best_epoch']}) | {r['s_per_epoch']:.2f} "
            f"({r['train_cpu_s'] / max(r['epochs_run'], 1):.2f}) | "
            f"{r['train_time_s']:.0f} ({r['train_cpu_s']:.0f}) | {r['val']['accuracy']:.4f} | "
            f"{r['test']['accuracy']:.4f} | {r['test']['mcc']:.4f} |")
    lines += [
        "",
        "## Inference (graphs per second, test graphs of N = 400)",
        "",
        "Per wall second, and in brackets per CPU second of the process (all its threads): "
        "the bracket is the steadier number on this shared machine.",
        "",
        "| config | trainer `predict_graphs` (concatenation, ≤ 8 graphs per batch on a CPU) | "
        "`FCNPredictor.predict_graphs` 1 thread | 2 threads | `FCNPredictor.predict` from positions "
        "(graph building included) |",
        "|---|---|---|---|---|",
    ]
    for c, r in results.items():
        q = {k: f"{v['wall']:.0f} ({v['cpu']:.0f})" for k, v in
             r["inference_graphs_per_s"].items()}
        lines.append(f"| `{c}` | {q['trainer_predict_graphs']} | "
                     f"{q['predictor_graphs_1thread']} | {q['predictor_graphs_2thread']} "
                     f"| {q['predictor_from_positions']} |")
    lines += [
        "",
        "The predictor and the trainer's evaluation gave identical labels on every test graph: "
        + str(all(r["trainer_and_predictor_agree"] for r in results.values())) + ".",
        "",
        "## Cost per configuration",
        "",
        f"Simulator (recorded by the sampler for the test runs): {meta['sim_cpu_s_per_strain']:.1f}"
        f" CPU s ({meta['sim_wall_s_per_strain']:.1f} wall s) per unit strain, i.e. "
        f"{50 * meta['sim_cpu_s_per_strain']:.0f} CPU ms for the strain 0.05 between two "
        "frames. The network needs positions from elsewhere (experiment, or a simulation "
        "without labels); on clean simulator positions the exact geometric rule `gap_exact` "
        "reproduces the labels at the cost of building the graph.",
        "",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
