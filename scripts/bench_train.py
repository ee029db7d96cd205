"""Benchmark the DeepGCN trainer against the simulator (writes docs/benchmarks_training.md).

    python scripts/bench_train.py                       # paper scale: N = 400, 400 graphs
    python scripts/bench_train.py --n-particles 200 --seeds 10 --frames 16   # smaller

Measures, on this machine:
* training time to early stop (patience 15) on 80 % of seeds x frames graphs;
* inference graphs per second (batched, and one graph at a time);
* the cost of one configuration's FCN from the network (graph building + forward), from the
  geometric rules, and from the simulator (the strain between saved frames, and a fresh
  start: packing + warm-up strain), with the accuracy of each on the test condition.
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

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


NOTES = """## Notes

* Threads: an earlier run of this benchmark with `--threads 2` on the same machine, while other
  jobs kept it at a load of 4-6, took about 60 s per epoch (against 2.6-5.5 s with one thread):
  torch's OpenMP threads spin when the cores are oversubscribed. The quickstart therefore sets
  `trainer.num_threads: 1`; on an idle many-core machine or a GPU set it as you like.
* Reproducibility: the run is seeded; running this script twice gave the same per-epoch losses,
  the same early-stopping epoch (114, best 98) and the same accuracies.
* The paper's raw feature set (`--features paper`) was not benchmarked at N = 400 here; at
  N = 200 it plateaus near 0.80 accuracy (docs/training.md).
"""


def compose(overrides):
    from hydra import compose as hcompose
    from hydra import initialize_config_dir

    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return hcompose("train", overrides=overrides)


def sim_cost(paths):
    """Simulator wall seconds per unit strain and per run, from the sampler's metadata."""
    from fcn_gnn.io import read_run

    walls, cpus, strains = [], [], []
    for p in paths:
        meta = read_run(p, frames=False).attrs["meta"]
        s = meta["sampling"]
        walls.append(float(meta["wall_time"]))
        cpus.append(float(meta["cpu_time"]))
        strains.append(meta["increments_done"] * float(s.get("rheology_interval", 0.01)))
    tot = np.sum(strains)
    return (float(np.sum(walls) / tot), float(np.mean(walls)), float(np.mean(strains)),
            float(np.sum(cpus) / tot))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n-particles", type=int, default=400)
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--max-epochs", type=int, default=300)
    ap.add_argument("--threads", type=int, default=1,
                    help="torch threads (1 is fastest for these small graphs on a busy machine)")
    ap.add_argument("--cache", default=os.environ.get("FCN_CACHE", str(ROOT / "data/cache")))
    ap.add_argument("--out", default=str(ROOT / "docs/benchmarks_training.md"))
    ap.add_argument("--run-dir", default=str(ROOT / "outputs/bench_train"))
    ap.add_argument("--features", default="gap+overlap", choices=["paper", "gap+overlap"])
    args = ap.parse_args()
    torch.set_num_threads(args.threads)

    from omegaconf import OmegaConf

    from fcn_env.graph import build_graph
    from fcn_gnn.baselines import GapExact
    from fcn_gnn.sample import ensure_dataset
    from fcn_gnn.train import build_conditions, train

    feats = (["data.edge_features=paper", "data.extra_edge_features=[]",
              "model.standardize=false"] if args.features == "paper" else [])
    seeds = ",".join(str(s) for s in range(args.seeds))
    cfg = compose(["+exp=quickstart", f"data.sim.n_particles={args.n_particles}",
                   f"data.sampling.seeds=[{seeds}]", f"data.sampling.n_frames={args.frames}",
                   "data.sampling.mode_kwargs={warmup_strain:1.0,frame_interval:0.05}",
                   f"trainer.max_epochs={args.max_epochs}", "trainer.progress=false",
                   "trainer.max_time_s=null", f"trainer.num_threads={args.threads}",
                   f"data.cache_dir={args.cache}", *feats])
    OmegaConf.set_struct(cfg, False)
    cfg.output_dir = str(Path(args.run_dir) / f"N{args.n_particles}_{args.features}")
    cfg.data.tests[0].mode_kwargs = {"warmup_strain": 1.0, "frame_interval": 0.05}
    cfg.exp_name = "bench_train"

    # ---- sampling (cached runs are reused; their recorded wall time is what counts)
    train_spec, tests = build_conditions(cfg)
    t0 = time.perf_counter()
    paths = ensure_dataset(train_spec.sim_config(), train_spec.mode, train_spec.n_frames,
                           train_spec.seeds, args.cache, progress=False,
                           **train_spec.mode_kwargs)
    test_paths = ensure_dataset(tests[0].sim_config(), tests[0].mode, tests[0].n_frames,
                                tests[0].seeds, args.cache, progress=False,
                                **tests[0].mode_kwargs)
    sample_wall = time.perf_counter() - t0
    s_per_strain, s_per_run, strain_per_run, _ = sim_cost(paths)
    t_per_strain, _, _, t_cpu_per_strain = sim_cost(test_paths)
    load0 = os.getloadavg()

    # ---- training (early stopping), evaluation
    res = train(cfg)
    m = res["metrics"]["conditions"]
    test_name = tests[0].name

    # ---- inference speed and per-configuration costs on the test graphs
    from hydra.utils import instantiate

    from fcn_gnn.dataset import FCNDataset
    from fcn_gnn.train import graph_kwargs, predict_graphs

    ds = FCNDataset.from_spec(tests[0], args.cache, **graph_kwargs(cfg))
    graphs = ds.graphs
    model = instantiate(cfg.model, node_dim=graphs[0].x.shape[1],
                        edge_dim=graphs[0].edge_attr.shape[1])
    ck = torch.load(Path(cfg.output_dir) / "checkpoints/best.pt", weights_only=False)
    model.load_state_dict(ck["model"])
    model.eval()
    dev = torch.device("cpu")
    predict_graphs(model, graphs[:4], dev)  # warm-up
    reps = max(1, 200 // len(graphs))
    t = time.perf_counter()
    for _ in range(reps):
        predict_graphs(model, graphs, dev, batch_size=64)
    gps_batched = reps * len(graphs) / (time.perf_counter() - t)
    t = time.perf_counter()
    with torch.no_grad():
        for g in graphs:
            model(g.x, g.edge_index, g.edge_attr)
    ms_forward1 = 1e3 * (time.perf_counter() - t) / len(graphs)
    from fcn_gnn.io import read_run

    frames = read_run(test_paths[0]).frames
    t = time.perf_counter()
    for fr in frames:
        build_graph(fr.positions, fr.radii, fr.box, fr.shift, max_gap=0.5,
                    edge_features=cfg.data.edge_features)
    ms_graph = 1e3 * (time.perf_counter() - t) / len(frames)
    t = time.perf_counter()
    for g in graphs:
        GapExact().predict(g)
    ms_gap = 1e3 * (time.perf_counter() - t) / len(graphs)

    frame_strain = 0.05
    load1 = os.getloadavg()
    rows = [
        ("simulator, next frame (strain 0.05 of a running simulation), CPU time",
         1e3 * t_cpu_per_strain * frame_strain, 1.0, 1.0),
        ("simulator, next frame, wall time as recorded by the sampler",
         1e3 * t_per_strain * frame_strain, 1.0, 1.0),
        ("simulator, fresh start (strain 1.0 warm-up; packing excluded), CPU time",
         1e3 * (t_cpu_per_strain * 1.0), 1.0, 1.0),
        ("DeepGCN (graph building + one-graph forward)", ms_graph + ms_forward1,
         m[test_name]["models"]["deepgcn"]["accuracy"], m[test_name]["models"]["deepgcn"]["mcc"]),
        ("DeepGCN batched (graph building + forward at the batched rate)",
         ms_graph + 1e3 / gps_batched, m[test_name]["models"]["deepgcn"]["accuracy"],
         m[test_name]["models"]["deepgcn"]["mcc"]),
        ("gap_exact rule (graph building + rule)", ms_graph + ms_gap,
         m[test_name]["models"]["gap_exact"]["accuracy"], m[test_name]["models"]["gap_exact"]["mcc"]),
        ("gap_fitted rule (graph building + rule)", ms_graph + ms_gap,
         m[test_name]["models"]["gap_fitted"]["accuracy"],
         m[test_name]["models"]["gap_fitted"]["mcc"]),
    ]
    tr = res
    lines = [
        "# Training and inference benchmarks",
        "",
        f"Command: `python scripts/bench_train.py --n-particles {args.n_particles} --seeds "
        f"{args.seeds} --frames {args.frames} --features {args.features}` "
        f"({time.strftime('%Y-%m-%d')}).",
        f"Machine: {platform.processor() or platform.machine()}, {os.cpu_count()} CPU cores, "
        f"torch {torch.__version__} with {args.threads} threads, device {tr['device']}; "
        f"no GPU. The machine is shared: 1-minute load average {load0[0]:.1f} before "
        f"training and {load1[0]:.1f} after (2 cores); the simulator times were recorded by the "
        "sampler when the runs were made (possibly under another load; CPU time is the fairer "
        "number).",
        "",
        f"Data: N = {args.n_particles}, phi = {cfg.data.sim.phi}, sigma/sigma0 = "
        f"{cfg.data.sim.stress}, mu_s = {cfg.data.sim.mu_s}, CLM (F0 = "
        f"{cfg.data.sim.critical_load}); {args.seeds} seeds x {args.frames} frames (warm-up "
        "strain 1, a frame every 0.05 strain), split by seed 80/20; test at "
        f"{test_name} ({len(graphs)} graphs). Edge features: {cfg.data.edge_features} + "
        f"{list(cfg.data.extra_edge_features)}, standardised: {cfg.model.standardize}.",
        "",
        "## Training",
        "",
        "| quantity | value |",
        "|---|---|",
        f"| training graphs / validation graphs | {tr['n_train']} / {tr['n_val']} |",
        f"| epochs run (best epoch) | {tr['epochs_run']} ({tr['best_epoch']}) |",
        f"| stopped early (patience {cfg.trainer.patience}) | {tr['stopped_early']} |",
        f"| training wall time | {tr['train_time_s']:.1f} s "
        f"({tr['train_time_s'] / max(tr['epochs_run'], 1):.2f} s/epoch) |",
        f"| dataset sampling + graph building (this call; cached runs are not re-simulated) | "
        f"{sample_wall:.1f} s + {tr['data_time_s']:.1f} s |",
        f"| simulator wall time per run (recorded by the sampler) | {s_per_run:.1f} s for "
        f"strain {strain_per_run:.2f} |",
        f"| model parameters | {tr['n_parameters']} |",
        "",
        "## Inference",
        "",
        f"* batched (64 graphs per batch, PyG DataLoader collation included): "
        f"{gps_batched:.0f} graphs/s",
        f"* one graph at a time: {ms_forward1:.2f} ms per forward pass",
        f"* graph building (fcn_env.graph.build_graph): {ms_graph:.2f} ms per configuration",
        "",
        "## Cost per configuration against accuracy (test condition "
        f"{test_name})",
        "",
        "The simulator defines the labels (accuracy 1 by construction). Its cost is the time "
        f"it needs per configuration: {1e3 * t_cpu_per_strain:.0f} CPU ms "
        f"({1e3 * t_per_strain:.0f} wall ms) per unit strain at {test_name} (training "
        f"condition: {1e3 * s_per_strain:.0f} wall ms per unit strain). Network and rules "
        "need the positions of a configuration, i.e. they replace the simulator only where "
        "positions come from elsewhere (experiment, or a cheaper simulation without labels).",
        "",
        "| method | ms per configuration | accuracy | MCC |",
        "|---|---|---|---|",
    ]
    lines += [f"| {name} | {ms:.2f} | {acc:.4f} | {mcc:.4f} |" for name, ms, acc, mcc in rows]
    lines += [
        "",
        "## All metrics of this run",
        "",
        (Path(cfg.output_dir) / "metrics.md").read_text(),
        "Reading: on clean simulator positions the exact geometric rule reproduces the labels "
        "at the cost of building the graph; the network is cheaper than the simulator but is "
        "neither cheaper nor more accurate than the geometric rule. Its use is where the rule "
        "does not apply (unknown kn/F0, noisy positions): see the noise experiment.",
        "",
    ]
    lines.append(NOTES)
    Path(args.out).write_text("\n".join(lines))
    summary = dict(train_time_s=tr["train_time_s"], epochs=tr["epochs_run"],
                   gps_batched=gps_batched, ms_forward1=ms_forward1, ms_graph=ms_graph,
                   sim_ms_per_strain=1e3 * t_per_strain,
                   acc={k: v["accuracy"] for k, v in m[test_name]["models"].items()})
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
