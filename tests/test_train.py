"""Trainer tests: every experiment config end to end on tiny data through the real sampler
and simulator, sweeps (basic and joblib launchers), the Slurm preset, resume, determinism,
early stopping and config errors."""

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from hydra import compose, initialize_config_dir
from hydra.core.global_hydra import GlobalHydra
from omegaconf import OmegaConf

from fcn_gnn import CONF_DIR
from fcn_gnn.dataset import DatasetConfigError
from fcn_gnn.fit import EarlyStopping
from fcn_gnn.train import TrainConfigError, train

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[1]
CONF = CONF_DIR
EXPS = sorted(p.stem for p in (CONF / "exp").glob("*.yaml"))
TINY_STEADY = {"warmup_strain": 0.02, "frame_interval": 0.01}
MODELS = {"deepgcn", "gap_exact", "gap_fitted", "majority"}


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("fcn_cache")


def compose_cfg(overrides=(), hydra_cfg=False):
    """The composed config (typed by the schema ``train_schema``); with ``hydra_cfg=False`` as a
    plain ``DictConfig`` the tests may edit freely (``train`` validates it against the schema)."""
    GlobalHydra.instance().clear()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        cfg = compose("train", overrides=list(overrides), return_hydra_config=hydra_cfg)
    return cfg if hydra_cfg else OmegaConf.create(OmegaConf.to_container(cfg))


def shrink(cfg, out, cache, n=24, epochs=1):
    """The composed config on tiny data: N = n disks, 3 runs x 2 frames for training, one
    1-frame run per test condition, short strains (transient targets capped at 0.06)."""
    OmegaConf.set_struct(cfg, False)
    cfg.output_dir = str(out)
    cfg.data.cache_dir = str(cache)
    cfg.data.sim.n_particles = n
    cfg.trainer.max_epochs = epochs
    cfg.trainer.progress = False
    cfg.trainer.num_threads = 1
    s = cfg.data.sampling
    s.seeds = [0, 1, 2]
    s.n_frames = 2
    if s.mode == "steady":
        s.mode_kwargs = dict(TINY_STEADY)
    for t in list(cfg.data.tests) + [cfg.data.train]:
        mode = t.get("mode") or s.mode
        if t is not cfg.data.train:
            t.n_frames = 1
            t.seeds = [1000]
        if mode == "steady":
            t.mode_kwargs = dict(TINY_STEADY)
        else:
            tgt = (t.get("mode_kwargs") or s.mode_kwargs).get("target_strain", 0.04)
            t.mode_kwargs = {"target_strain": min(float(tgt), 0.06)}
    return cfg


def test_exp_is_not_in_primary_defaults():
    primary = OmegaConf.load(CONF / "train.yaml")
    names = [next(iter(d)) if not isinstance(d, str) else d for d in primary.defaults]
    assert not any(str(n).lstrip("+").startswith("exp") for n in names)
    assert {"data", "model", "trainer"} <= set(names)
    assert {"quickstart", "noise", "strain_transient"} <= set(EXPS)
    for e in EXPS:
        assert (CONF / "exp" / f"{e}.yaml").read_text().startswith("# @package _global_")


@pytest.mark.parametrize("exp", EXPS)
def test_every_exp_runs_one_epoch_on_tiny_data(exp, tmp_path, cache):
    cfg = shrink(compose_cfg([f"+exp={exp}"]), tmp_path / "run", cache)
    n_tests = len(cfg.data.tests)
    res = train(cfg)
    out = Path(res["output_dir"])
    m = json.loads((out / "metrics.json").read_text())
    # a condition is scored, or skipped because its tiny runs shear-jammed before a frame
    assert set(m["conditions"]) | set(m["skipped"]) == {"val"} | {t.name for t in cfg.data.tests}
    assert len(m["conditions"]) + len(m["skipped"]) == n_tests + 1
    assert len(m["conditions"]) >= 2
    for reason in m["skipped"].values():
        assert "jammed" in reason
    for name, entry in m["conditions"].items():
        assert set(entry["models"]) == MODELS, name
        for model, mm in entry["models"].items():
            assert 0.0 <= mm["accuracy"] <= 1.0 and -1.0 <= mm["mcc"] <= 1.0, (name, model)
            assert mm["n_graphs"] >= 1
    rows = list(csv.DictReader(open(out / "metrics.csv")))
    assert len(rows) == 4 * len(m["conditions"])
    assert {r["model"] for r in rows} == MODELS
    hist = list(csv.DictReader(open(out / "history.csv")))
    assert len(hist) == 1 and res["epochs_run"] == 1
    assert (out / "checkpoints" / "last.pt").is_file()
    assert (out / "checkpoints" / "best.pt").is_file()
    assert list((out / "tensorboard").glob("events.out.tfevents.*"))
    plots = {p.name for p in (out / "plots").glob("*.png")}
    assert "training_curves.png" in plots and "snapshot_val.png" in plots
    assert any(p.startswith("accuracy_vs_") for p in plots)
    if exp != "noise":
        assert any(p.startswith("rheology_vs_") for p in plots)
    for entry in m["conditions"].values():
        rh = entry["rheology"]
        assert rh["z_mu"] >= 0
        # eta_r = sigma/<shear rate>: None only where the frames' mean shear rate is not
        # positive (a tiny system caught recoiling), never a negative viscosity
        fluid = [1 / e for e in rh["frames_eta_r"]]
        assert (rh["eta_r"] > 0) if np.mean(fluid) > 0 else rh["eta_r"] is None
    assert any(p.startswith("snapshot_") and p != "snapshot_val.png" for p in plots)
    # the sampler wrote the runs the experiment needed into the cache
    assert list(Path(cache).glob("*/seed_*.h5"))
    # on clean inputs the exact CLM rule reproduces the simulator's labels
    for name, entry in m["conditions"].items():
        if exp != "noise" or name in ("sigma0",):
            assert entry["models"]["gap_exact"]["accuracy"] == 1.0, name


def test_quickstart_is_small_and_documented():
    cfg = compose_cfg(["+exp=quickstart"])
    assert cfg.data.sim.n_particles <= 200
    assert len(cfg.data.sampling.seeds) * cfg.data.sampling.n_frames <= 200
    assert len(cfg.data.tests) >= 1
    text = (CONF / "exp" / "quickstart.yaml").read_text()
    assert "N = 200" in text and "minutes" in text


def test_defaults_match_paper():
    cfg = compose_cfg([])
    assert cfg.model.hidden == 64 and cfg.model.num_layers == 2
    assert cfg.model.aggr == "softmax" and cfg.model.learn_t
    assert cfg.trainer.optimizer._target_ == "torch.optim.Adam"
    assert cfg.trainer.optimizer.lr == 0.005 and cfg.trainer.patience == 15
    assert cfg.data.val_fraction == 0.2
    assert cfg.data.sim.n_particles == 400
    assert len(cfg.data.sampling.seeds) * cfg.data.sampling.n_frames == 400


def _tiny_quickstart(tmp_path, cache, extra=()):
    cfg = compose_cfg(["+exp=quickstart", "model.hidden=8", "model.dropout=0.2", *extra])
    return shrink(cfg, tmp_path, cache)


COSINE4 = {"_target_": "torch.optim.lr_scheduler.CosineAnnealingLR", "T_max": 4}


@pytest.mark.parametrize("sched", [{}, COSINE4], ids=["constant_lr", "cosine"])
def test_resume_continues_bit_identically(tmp_path, cache, sched):
    """A run stopped after 2 of 4 epochs and resumed equals the uninterrupted run (weights,
    losses, metrics, and with a schedule the learning rates it trained with)."""
    def cfg_of(where, epochs):
        c = _tiny_quickstart(tmp_path / where, cache)
        c.trainer.max_epochs = epochs
        c.trainer.patience = 100
        c.trainer.scheduler = sched
        c.plots = False
        return c

    r_full = train(cfg_of("full", 4))
    train(cfg_of("part", 2))
    resumed = cfg_of("part", 4)
    resumed.trainer.resume = "auto"
    r_res = train(resumed)
    a = torch.load(tmp_path / "full/checkpoints/last.pt", weights_only=True)
    b = torch.load(tmp_path / "part/checkpoints/last.pt", weights_only=True)
    assert a["epoch"] == b["epoch"] == 3
    for k in a["model"]:
        assert torch.equal(a["model"][k], b["model"][k]), k
    assert [h["val_loss"] for h in a["history"]] == [h["val_loss"] for h in b["history"]]
    assert r_full["metrics"]["conditions"] == r_res["metrics"]["conditions"]
    hist = list(csv.DictReader(open(tmp_path / "part/history.csv")))
    assert [int(h["epoch"]) for h in hist] == [0, 1, 2, 3]
    lrs = [float(h["lr"]) for h in hist]
    assert lrs == [h["lr"] for h in a["history"]]
    if not sched:
        assert len(set(lrs)) == 1
    else:  # cosine over 4 epochs: lr_k = lr_0 (1 + cos(pi k / 4)) / 2
        np.testing.assert_allclose(lrs, [lrs[0] * (1 + np.cos(np.pi * k / 4)) / 2
                                         for k in range(4)], rtol=1e-9)


def test_resume_refuses_a_changed_schedule(tmp_path, cache):
    cfg = _tiny_quickstart(tmp_path / "run", cache)
    cfg.trainer.max_epochs = 1
    cfg.plots = False
    train(cfg)
    cfg = _tiny_quickstart(tmp_path / "run", cache)
    cfg.trainer.max_epochs = 2
    cfg.trainer.scheduler = COSINE4
    cfg.trainer.resume = "auto"
    cfg.plots = False
    with pytest.raises(TrainConfigError, match="without a trainer.scheduler"):
        train(cfg)


def test_constant_lr_keeps_committed_config_hashes(tmp_path, cache):
    """trainer.scheduler was added after the studies' models were committed: {} (constant rate)
    hashes as if the key did not exist, a schedule changes the hash; a schedule is given on the
    command line as a Hydra dict, and one without _target_ is refused."""
    from fcn_gnn.jobs import config_hash

    base = {"trainer": {"max_epochs": 300, "optimizer": {"_target_": "torch.optim.Adam"}}}
    h0 = config_hash(base)
    assert config_hash({"trainer": {**base["trainer"], "scheduler": {}}}) == h0
    assert config_hash({"trainer": {**base["trainer"], "scheduler": COSINE4}}) != h0
    cfg = _tiny_quickstart(tmp_path, cache, [
        "++trainer.scheduler={_target_:torch.optim.lr_scheduler.CosineAnnealingLR,T_max:4}"])
    assert OmegaConf.to_container(cfg.trainer.scheduler) == COSINE4
    from fcn_gnn.schema import validate

    assert validate(cfg).trainer.scheduler.T_max == 4
    with pytest.raises(TrainConfigError, match="trainer.scheduler=.*no _target_"):
        validate(_tiny_quickstart(tmp_path, cache, ["++trainer.scheduler={T_max:4}"]))


def test_same_seed_same_result_other_seed_differs(tmp_path, cache):
    r = []
    for i, seed in enumerate((0, 0, 1)):
        cfg = _tiny_quickstart(tmp_path / str(i), cache, [f"seed={seed}"])
        cfg.trainer.max_epochs = 2
        cfg.plots = False
        r.append(train(cfg))
    va = [x["metrics"]["conditions"]["val"]["models"]["deepgcn"] for x in r]
    h = [[row["train_loss"] for row in
          csv.DictReader(open(tmp_path / str(i) / "history.csv"))] for i in range(3)]
    assert h[0] == h[1] and va[0] == va[1]
    assert h[0] != h[2]


def test_early_stopping_stops_and_keeps_best(tmp_path, cache):
    es = EarlyStopping(patience=2)
    assert es.step(1.0, 0) and not es.step(1.0, 1) and not es.stop
    assert not es.step(1.5, 2) and es.stop and es.best_epoch == 0
    cfg = _tiny_quickstart(tmp_path, cache)
    # a BCE loss (>= 0; the first epoch's is below 1) cannot fall by min_delta = 10: no new best
    # (lr = 0 is refused: trainer.optimizer.lr must be > 0)
    cfg.trainer.min_delta = 10.0
    cfg.trainer.patience = 3
    cfg.trainer.max_epochs = 50
    cfg.plots = False
    res = train(cfg)
    assert res["stopped_early"] and res["epochs_run"] == 4 and res["best_epoch"] == 0


@pytest.mark.parametrize("override, match", [
    ("+data.bogus=1", r"data\.bogus"),
    ("+trainer.lr=0.1", r"trainer\.lr.*allowed in trainer"),
    ("+colour=red", r"colour"),
    ("trainer.device=tpu", r"trainer\.device='tpu'"),
    ("trainer.patience=0", r"trainer\.patience=0"),
    ("baselines=[gap_exact,oracle]", r"'oracle'.*allowed"),
])
def test_config_errors_name_key_value_allowed(override, match, tmp_path, cache):
    cfg = shrink(compose_cfg(["+exp=quickstart", override]), tmp_path, cache)
    with pytest.raises(TrainConfigError, match=match):
        train(cfg)


def test_schema_rejects_unknown_keys_at_composition():
    """fcn_gnn/conf/train.yaml starts from the registered schema: a misspelt key without '+' fails
    while Hydra composes, naming the key."""
    from hydra.errors import ConfigCompositionException

    with pytest.raises(ConfigCompositionException, match=r"bogus"):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            compose("train", overrides=["+exp=quickstart", "data.bogus=1"])
    with pytest.raises(ConfigCompositionException, match=r"max_epochs"):
        GlobalHydra.instance().clear()
        with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
            compose("train", overrides=["trainer.max_epochs=many"])


def test_checkpoints_load_weights_only_and_are_checksummed(tmp_path, cache):
    from fcn_gnn.fit import load_checkpoint

    cfg = _tiny_quickstart(tmp_path, cache)
    cfg.plots = False
    train(cfg)
    last = tmp_path / "checkpoints/last.pt"
    ck = torch.load(last, weights_only=True)  # tensors, numbers, strings only
    assert ck["format"] == 2 and json.loads(ck["config_json"])["exp_name"] == "quickstart"
    assert (tmp_path / "checkpoints/last.pt.sha256").is_file()
    data = bytearray(last.read_bytes())
    data[-10] ^= 0xFF
    last.write_bytes(bytes(data))
    with pytest.raises(TrainConfigError, match=r"last\.pt.*checksum"):
        load_checkpoint(last)


def test_condition_errors(tmp_path, cache):
    cfg = shrink(compose_cfg(["+exp=quickstart"]), tmp_path, cache)
    cfg.data.tests[0].colour = "red"
    with pytest.raises(DatasetConfigError, match=r"data\.tests\[0\].*'colour'.*allowed"):
        train(cfg)
    cfg = shrink(compose_cfg(["+exp=quickstart", "data.sampling.mode=steadyish"]), tmp_path, cache)
    with pytest.raises(DatasetConfigError, match=r"mode='steadyish'.*allowed"):
        train(cfg)
    cfg = shrink(compose_cfg(["+exp=quickstart", "data.sim.phi=0.95"]), tmp_path, cache)
    with pytest.raises(DatasetConfigError, match=r"phi=0\.95"):
        train(cfg)


def test_slurm_launcher_preset_composes():
    cfg = compose_cfg(["+exp=quickstart", "hydra/launcher=slurm"], hydra_cfg=True)
    lc = cfg.hydra.launcher
    assert lc._target_.endswith("submitit_launcher.SlurmLauncher")
    assert lc.timeout_min == 240 and lc.cpus_per_task == 8 and lc.gpus_per_node == 0
    assert "partition" in lc and "submitit_folder" in lc
    gpu = compose_cfg(["+exp=quickstart", "hydra/launcher=slurm_gpu",
                       "hydra.launcher.partition=gpu"], hydra_cfg=True).hydra.launcher
    assert gpu.gpus_per_node == 1 and gpu.partition == "gpu"
    from hydra.utils import instantiate

    # construct the launcher (no job is submitted); the ${hydra.*} interpolations only
    # resolve inside a real run, so fill those two fields in
    conf = OmegaConf.to_container(lc, resolve=False) | {"submitit_folder": "x", "name": "fcn"}
    launcher = instantiate(conf)
    assert type(launcher).__name__ == "SlurmLauncher"


def _sweep(tmp_path, cache, extra):
    tiny = ("{name:phi0.76,param:phi,value:0.76,sim:{phi:0.76},n_frames:1,seeds:[1000],"
            "mode_kwargs:{warmup_strain:0.02,frame_interval:0.01}}")
    cmd = [sys.executable, "-m", "fcn_gnn.train", "-m", "+exp=quickstart",
           "model.hidden=4,8", "data.sim.n_particles=24", "data.sampling.n_frames=2",
           "data.sampling.seeds=[0,1,2]",
           "data.sampling.mode_kwargs={warmup_strain:0.02,frame_interval:0.01}",
           f"data.tests=[{tiny}]", "trainer.max_epochs=1", "trainer.progress=false",
           "trainer.num_threads=1", "plots=false", f"data.cache_dir={cache}",
           f"hydra.sweep.dir={tmp_path}", *extra]
    env = dict(os.environ, OMP_NUM_THREADS="1")
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300, env=env)
    assert p.returncode == 0, p.stderr[-3000:]
    runs = sorted(tmp_path.glob("*/metrics.json"))
    assert len(runs) == 2, list(tmp_path.iterdir())
    hidden = sorted(json.loads(r.read_text())["training"]["n_parameters"] for r in runs)
    assert hidden[0] < hidden[1]  # the two jobs really used hidden=4 and hidden=8
    return p


def test_multirun_sweep_basic_launcher(tmp_path, cache):
    _sweep(tmp_path, cache, [])


def test_multirun_sweep_joblib_launcher(tmp_path, cache):
    p = _sweep(tmp_path, cache, ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2"])
    assert "Joblib" in p.stdout + p.stderr


def test_inference_predictions_match_checkpoint(tmp_path, cache):
    """best.pt reloads into a model that reproduces the reported validation accuracy."""
    from hydra.utils import instantiate

    from fcn_gnn.conditions import build_conditions
    from fcn_gnn.dataset import FCNDataset, graph_kwargs, split_train_val
    from fcn_gnn.fit import predict_graphs
    from fcn_gnn.metrics import binary_metrics

    cfg = _tiny_quickstart(tmp_path, cache)
    cfg.trainer.max_epochs = 2
    cfg.plots = False
    res = train(cfg)
    ck = torch.load(tmp_path / "checkpoints/best.pt", weights_only=True)
    spec, _ = build_conditions(cfg)
    ds = FCNDataset.from_spec(spec, cache, **graph_kwargs(cfg))
    _, val = split_train_val(ds, cfg.data.val_fraction, cfg.data.split_seed, cfg.data.split_by)
    model = instantiate(cfg.model, node_dim=val[0].x.shape[1], edge_dim=val[0].edge_attr.shape[1])
    model.load_state_dict(ck["model"])
    p = predict_graphs(model, val, torch.device("cpu"))
    m = binary_metrics([g.y.numpy() > 0.5 for g in val], p)
    assert m["accuracy"] == pytest.approx(
        res["metrics"]["conditions"]["val"]["models"]["deepgcn"]["accuracy"])
    assert np.isfinite(res["inference_graphs_per_s"])


def test_loop_batches_equal_pyg_collation():
    """The loop's own batching (``fcn_gnn.fit.train_batches``) gives, batch by batch, the tensors
    and the graph order PyG's DataLoader gives with the same generator seed (graphs of
    different sizes, shuffled and in order)."""
    from torch_geometric.data import Data
    from torch_geometric.loader import DataLoader

    from fcn_gnn.fit import train_batches

    rng = np.random.default_rng(3)
    graphs = []
    for k in range(11):
        n, e = 5 + k, 7 + 2 * k
        graphs.append(Data(x=torch.tensor(rng.random((n, 2)), dtype=torch.float32),
                           edge_index=torch.tensor(rng.integers(0, n, (2, e))),
                           edge_attr=torch.tensor(rng.random((e, 3)), dtype=torch.float32),
                           y=torch.tensor(rng.random(n) > 0.5, dtype=torch.float32),
                           tag=torch.tensor([k])))
    for shuffle, seed in ((True, 5), (True, 6), (False, 0)):
        gen = torch.Generator()
        gen.manual_seed(seed)
        ref = list(DataLoader(graphs, batch_size=4, shuffle=shuffle, generator=gen))
        got = list(train_batches(graphs, 4, shuffle, seed))
        assert len(got) == len(ref) == 3
        for (x, ei, ea, y, bvec, n_g), b in zip(got, ref, strict=True):
            assert n_g == b.num_graphs
            for mine, theirs in ((x, b.x), (ei, b.edge_index), (ea, b.edge_attr), (y, b.y),
                                 (bvec, b.batch)):
                assert torch.equal(mine, theirs)
    orders = [[int(t) for t in b.tag] for b in DataLoader(graphs, 4, shuffle=True,
                                                          generator=torch.Generator())]
    assert sorted(sum(orders, [])) == list(range(11))


def test_fast_trainer_is_the_benchmarked_schedule(load_script):
    """fcn_gnn/conf/trainer/fast.yaml composes to the trainer node that scripts/bench/bench_train.py measured
    as paper_gap_h32_cosine30_lr1e-2 (docs/benchmarks/training_schedule.md)."""
    bench = load_script("bench/bench_train")
    measured = [o for o in bench.CONFIGS["paper_gap_h32_cosine30_lr1e-2"][1]
                if o.startswith(("trainer.", "++trainer."))]
    a = compose_cfg(["trainer=fast"]).trainer
    b = compose_cfg(measured).trainer
    assert OmegaConf.to_container(a, resolve=True) == OmegaConf.to_container(b, resolve=True)
    assert a.scheduler.T_max == a.max_epochs == 30


def test_half_turn_augment_doubles_the_training_split_only(tmp_path, cache):
    """data.half_turn_augment adds the half-turn of every training graph (same labels) and
    leaves validation and test graphs alone; the default keeps committed config hashes."""
    from fcn_gnn.datamodule import load_run_data
    from fcn_gnn.jobs import config_hash
    from fcn_gnn.schema import validate

    base = load_run_data(validate(_tiny_quickstart(tmp_path, cache)))
    aug = load_run_data(validate(_tiny_quickstart(tmp_path, cache,
                                                  ["data.half_turn_augment=true"])))
    n = len(base.train)
    assert n > 0 and len(aug.train) == 2 * n and len(aug.val) == len(base.val)
    assert [len(g) for _, g in aug.tests] == [len(g) for _, g in base.tests]
    for g, h in zip(aug.train[:n], aug.train[n:], strict=True):
        assert torch.equal(g.y, h.y) and g.edge_index.shape == h.edge_index.shape
        assert not torch.equal(g.edge_attr, h.edge_attr)  # signed features: a new graph
    plain = OmegaConf.to_container(_tiny_quickstart(tmp_path, cache))
    plain["data"].pop("half_turn_augment", None)
    assert config_hash(OmegaConf.to_container(_tiny_quickstart(tmp_path, cache))) == \
        config_hash(plain)
    on = OmegaConf.to_container(_tiny_quickstart(tmp_path, cache, ["data.half_turn_augment=true"]))
    assert config_hash(on) != config_hash(plain)
