"""Issue 21, the trainer's side: failures that looked like success.

* a diverged training (non-finite loss or weights) stops with an error naming the epoch and
  the likely cause, exits non-zero on the command line and writes no model folder;
* trainer values that were taken silently or refused without naming the key
  (``trainer.checkpoint_every=0``, ``trainer.optimizer.lr=-1``, ...) are refused by name;
* nothing in the repository unpickles (``scripts/results/ablate_model.py``'s graph cache included);
* cache keys and job hashes: ``stress=10`` and ``stress=10.0`` are one key, and the digests of
  configs written with floats are those of 845cc14 (regression anchors);
* ``data.on_corrupt=regenerate`` exists (trainer and study) and the advice names it;
* a condition without graphs is named, with the command that samples it.

Each test fails on 845cc14.
"""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from test_train import compose_cfg, shrink

from fcn_gnn.dataset import DatasetConfigError
from fcn_gnn.train import TrainConfigError, train

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
       "MKL_NUM_THREADS": "1", "NUMBA_NUM_THREADS": "1", "MPLBACKEND": "Agg"}


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("fcn_cache_quiet")


def _tiny(tmp_path, cache, extra=()):
    cfg = shrink(compose_cfg(["+exp=quickstart", "model.hidden=8", *extra]), tmp_path, cache)
    cfg.plots = False
    cfg.trainer.tensorboard = False
    return cfg


# ---------------------------------------------------------------------------- divergence
def test_diverged_training_stops_naming_epoch_and_cause(tmp_path, cache):
    """lr = 1e12: the validation loss is NaN from the first epoch; 845cc14 saved a model with
    best_epoch -1 and reported the majority class's metrics."""
    cfg = _tiny(tmp_path, cache, ["trainer.optimizer.lr=1e12"])
    cfg.trainer.max_epochs = 3
    match = (r"diverged at epoch 0 .*not finite: .*loss = nan.*learning rate is too high "
             r"\(trainer\.optimizer\.lr=1000000000000\.0")
    with pytest.raises(TrainConfigError, match=match) as e:
        train(cfg)
    assert type(e.value).__name__ == "TrainingDivergedError"
    assert not (tmp_path / "model").exists() and not (tmp_path / "metrics.json").exists()
    assert not (tmp_path / "checkpoints/last.pt").exists()  # no checkpoint of a NaN state


def _ring_graphs(n=4):
    """``n`` small random graphs (4 nodes on a ring, 5 edge features) and a tiny DeepGCN."""
    from torch_geometric.data import Data

    from fcn_gnn.model import DeepGCN

    ring = torch.tensor([[0, 1, 2, 3, 1, 2, 3, 0], [1, 2, 3, 0, 0, 1, 2, 3]])
    gen = torch.Generator().manual_seed(0)
    graphs = [Data(x=torch.rand(4, 1, generator=gen), edge_index=ring,
                   edge_attr=torch.rand(8, 5, generator=gen),
                   y=torch.tensor([0.0, 1.0, 0.0, 1.0])) for _ in range(n)]
    torch.manual_seed(0)
    return graphs, DeepGCN(node_dim=1, edge_dim=5, hidden=8)


def _tcfg(**kw):
    from fcn_gnn.schema import TrainerConfig

    return OmegaConf.structured(TrainerConfig(progress=False, tensorboard=False, **kw))


def test_diverged_training_names_non_finite_inputs(tmp_path):
    """A NaN feature makes the loss NaN: the error points at the graph, not at the rate."""
    from fcn_gnn.fit import fit

    graphs, model = _ring_graphs()
    graphs[1].x[2, 0] = float("nan")
    with pytest.raises(TrainConfigError, match=r"diverged at epoch 0 .*non-finite inputs "
                       r"\(graph 1 of the training split has non-finite 'x'\)"):
        fit(model, graphs[:2], graphs[2:], _tcfg(max_epochs=2), tmp_path, 0,
            torch.device("cpu"))


def test_quickstart_figures_do_not_depend_on_the_machine_speed(tmp_path):
    """845cc14's quickstart stopped training after trainer.max_time_s = 300 s, i.e. at another
    epoch on a slower or busier machine; a run stopped by that cap now says so."""
    from fcn_gnn.fit import fit

    assert compose_cfg(["+exp=quickstart"]).trainer.max_time_s is None
    graphs, model = _ring_graphs()
    info = fit(model, graphs[:2], graphs[2:], _tcfg(max_epochs=5, max_time_s=1e-9), tmp_path,
               0, torch.device("cpu"))
    assert info["stopped_by_max_time"] and info["epochs_run"] == 1
    graphs, model = _ring_graphs()
    info = fit(model, graphs[:2], graphs[2:], _tcfg(max_epochs=2), tmp_path / "b", 0,
               torch.device("cpu"))
    assert not info["stopped_by_max_time"] and info["epochs_run"] == 2


def test_diverged_training_exits_nonzero_on_the_command_line(tmp_path, cache, monkeypatch,
                                                            capsys):
    """``python -m fcn_gnn.train`` (its entry point, in this process: the data of the test
    above are reused) exits non-zero with the message; 845cc14 exited 0."""
    from hydra.core.global_hydra import GlobalHydra

    from fcn_gnn import train as train_module

    out = tmp_path / "run"
    steady = "{warmup_strain:0.02,frame_interval:0.01}"
    monkeypatch.setattr(sys, "argv", [
        "fcn_gnn.train", "+exp=quickstart", "model.hidden=8", "trainer.optimizer.lr=1e12",
        f"data.cache_dir={cache}", f"output_dir={out}", "data.sim.n_particles=24",
        "data.sampling.seeds=[0,1,2]", "data.sampling.n_frames=2",
        f"data.sampling.mode_kwargs={steady}",
        f"data.tests=[{{name:phi0.76,param:phi,value:0.76,sim:{{phi:0.76}},n_frames:1,"
        f"seeds:[1000],mode_kwargs:{steady}}}]", "trainer.progress=false",
        "trainer.tensorboard=false", "plots=false", "trainer.max_epochs=2",
        f"hydra.run.dir={tmp_path / 'hydra'}"])
    GlobalHydra.instance().clear()
    with pytest.raises(SystemExit) as e:
        train_module.main()
    assert e.value.code not in (0, None)
    err = capsys.readouterr().err
    assert re.search(r"diverged at epoch 0 .*trainer\.optimizer\.lr", err), err[-3000:]
    assert not (out / "model").exists() and not (out / "metrics.json").exists()


# ---------------------------------------------------------------------------- trainer values
@pytest.mark.parametrize("override, match", [
    ("trainer.checkpoint_every=0", r"trainer\.checkpoint_every=0 is invalid: must be an "
                                   r"integer >= 1"),
    ("trainer.checkpoint_every=-2", r"trainer\.checkpoint_every=-2 is invalid"),
    ("trainer.optimizer.lr=-1", r"trainer\.optimizer\.lr=-1 is invalid: must be a finite "
                                r"number > 0"),
    ("trainer.optimizer.lr=0", r"trainer\.optimizer\.lr=0 is invalid"),
    ("trainer.optimizer.lr=inf", r"trainer\.optimizer\.lr=inf is invalid"),
    ("trainer.optimizer.weight_decay=-0.1", r"trainer\.optimizer\.weight_decay=-0\.1 is "
                                            r"invalid: must be a finite number >= 0"),
    ("+trainer.optimizer.betas=[0.9,1.5]", r"trainer\.optimizer\.betas=.* two numbers in "
                                           r"\[0, 1\)"),
    ("trainer.min_delta=-1", r"trainer\.min_delta=-1\.0 is invalid"),
    ("trainer.max_time_s=0", r"trainer\.max_time_s=0\.0 is invalid: must be null or"),
    ("trainer.pos_weight=0", r"trainer\.pos_weight=0\.0 is invalid: must be null or"),
])
def test_trainer_values_are_refused_by_name(override, match, tmp_path, cache):
    """845cc14 trained with checkpoint_every=0 (no checkpoint: resume silently impossible),
    min_delta < 0, max_time_s = 0 or pos_weight = 0, and let torch refuse lr=-1 without the
    key's name; now each is refused before any sampling or training."""
    with pytest.raises(TrainConfigError, match=match):
        train(_tiny(tmp_path, cache, [override]))
    assert not (tmp_path / "checkpoints").exists()


# ---------------------------------------------------------------------------- no unpickling
#: regular expressions that do not match their own source text, so no file is excluded
UNSAFE = re.compile(r"weights_only\s*=\s*False|pickle\.load|allow_pickle\s*=\s*True")


def test_nothing_in_the_repository_unpickles():
    """The grep of .ci/run, visible in pytest: tracked and new (not ignored) files."""
    files = subprocess.run(["git", "ls-files", "--cached", "--others", "--exclude-standard"],
                           cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    assert len(files) > 50
    hits = []
    for f in files:
        p = ROOT / f
        if not p.is_file() or p.stat().st_size > 5_000_000:
            continue
        text = p.read_bytes().decode("utf-8", errors="ignore")
        hits += [f"{f}: {m.group(0)}" for m in UNSAFE.finditer(text)]
    assert not hits, hits
    ci = (ROOT / ".ci/run").read_text()
    assert "weights_only\\s*=\\s*False|pickle\\.load|allow_pickle\\s*=\\s*True" in ci


def _ablate():
    sys.path.insert(0, str(ROOT / "scripts" / "results"))
    import ablate_model

    return ablate_model


class _Payload:
    """Unpickling it creates ``marker`` (code a crafted file would run)."""

    def __init__(self, marker):
        self.marker = str(marker)

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_ablate_graph_cache_is_never_unpickled(tmp_path, capsys):
    """845cc14 unpickled --graph-cache (torch.load of any object): a crafted file ran code."""
    marker = tmp_path / "pwned"
    crafted = tmp_path / "graphs.pt"
    torch.save({"key": "x", "data": _Payload(marker)}, crafted)
    with pytest.raises(SystemExit, match=r"condition 'train_phi0\.7_stress10' has no graphs.*"
                       r"python -m fcn_gnn\.studies sample phi_sigma --only "
                       r"'\^train_phi0\.7_stress10\$'"):
        _ablate().load_data([str(tmp_path / "empty")], "train_phi0.7_stress10", [], crafted)
    assert not marker.exists()
    assert "weights_only=True" in capsys.readouterr().out


def test_ablate_graph_cache_round_trip(tmp_path):
    from torch_geometric.data import Data

    ab = _ablate()
    g = Data(x=torch.rand(3, 1), edge_index=torch.tensor([[0, 1], [1, 0]]),
             edge_attr=torch.rand(2, 5), y=torch.tensor([0.0, 1.0, 1.0]),
             pos=torch.rand(3, 2, dtype=torch.float64),
             fcn_states=torch.tensor([2], dtype=torch.int8), seed=torch.tensor([7]))
    data = {"train": {"graphs": [g, g], "seeds": [7]}}
    path = tmp_path / "graphs.pt"
    ab.save_graph_cache(path, "k", data)
    assert torch.load(path, weights_only=True)["format"] == ab.GRAPH_CACHE_FORMAT
    back = ab.load_graph_cache(path, "k")
    assert back["train"]["seeds"] == [7] and len(back["train"]["graphs"]) == 2
    h = back["train"]["graphs"][1]
    assert sorted(h.keys()) == sorted(g.keys())
    for k in g.keys():
        assert torch.equal(h[k], g[k]) and h[k].dtype == g[k].dtype, k
    assert ab.load_graph_cache(path, "another key") is None


# ---------------------------------------------------------------------------- cache keys
SIM = dict(n_particles=400, phi=0.70, size_ratio=1.4, stress=10.0, mu_s=0.5, mu_r=0.0,
           critical_load=1.0)


def test_cache_key_of_10_and_10_0_is_one(tmp_path):
    """845cc14 gave stress=10 another key than stress=10.0 (the same data sampled twice)."""
    from fcn_env import SimConfig
    from fcn_gnn.sample import ensure_dataset, run_path, sampling_key

    kw = dict(warmup_strain=1.0, frame_interval=0.05)
    key = sampling_key(SimConfig(**SIM), "steady", 20, **kw)
    as_ints = dict(SIM, stress=10, mu_r=0, critical_load=1)
    assert sampling_key(SimConfig(**as_ints), "steady", 20, **kw) == key
    assert sampling_key(SimConfig(**SIM), "steady", 20, warmup_strain=1, frame_interval=0.05) \
        == key
    assert sampling_key(SimConfig(**dict(SIM, stress=10.5)), "steady", 20, **kw) != key
    tiny = dict(n_particles=24, phi=0.70, stress=10, mu_s=0.5)
    small = dict(warmup_strain=0.01, frame_interval=0.01)
    (p,) = ensure_dataset(SimConfig(**tiny), "steady", 1, [0], tmp_path, progress=False, **small)
    assert p == run_path(tmp_path, SimConfig(**dict(tiny, stress=10.0)), "steady", 1, 0, **small)


def test_cache_key_of_a_float_config_is_that_of_845cc14():
    """Regression anchor: the key of the default training condition as 845cc14 computed it
    (numbers of float fields written as floats keep their key).  A change here means every
    cached dataset is sampled again and every committed study job's data key mismatches: a new
    SimConfig field needs its legacy value in fcn_env.config.LEGACY_VALUES (or a deliberate,
    documented new anchor)."""
    from fcn_env import SimConfig
    from fcn_gnn.sample import sampling_key

    key = sampling_key(SimConfig(**SIM), "steady", 20, warmup_strain=1.0, frame_interval=0.05)
    assert key == "744d52059b7fb95b"


def test_job_hash_of_10_and_10_0_is_one_and_old_hashes_are_kept():
    """The study's job hash: the paper job's digest of 845cc14 (anchor); data.sim.stress=10
    and data.on_corrupt=regenerate (an operational key) leave it unchanged."""
    from fcn_gnn.jobs import compose_train_cfg, config_hash

    cfgs = {o: OmegaConf.to_container(compose_train_cfg("paper", [
        "trainer.tensorboard=false", "trainer.progress=false", *o]), resolve=True)
        for o in [(), ("data.sim.stress=10",), ("data.on_corrupt=regenerate",)]}
    assert {o: config_hash(c) for o, c in cfgs.items()} == {o: "0d49adda28c40a3b" for o in cfgs}
    assert cfgs[("data.on_corrupt=regenerate",)]["data"]["on_corrupt"] == "regenerate"


# ---------------------------------------------------------------------------- on_corrupt
def test_trainer_takes_data_on_corrupt(tmp_path, cache):
    """845cc14 advised on_corrupt='regenerate', which the trainer had no key for."""
    cfg = _tiny(tmp_path / "a", tmp_path / "cache")
    cfg.trainer.max_epochs = 1
    cfg.save_model = False
    train(cfg)
    victim = sorted((tmp_path / "cache").glob("*/seed_1.h5"))[0]
    victim.write_bytes(b"not an HDF5 file")
    from fcn_gnn.io import DatasetError

    with pytest.raises(DatasetError, match=r"cached run is unusable.*data\.on_corrupt="
                       r"regenerate"):
        train(cfg)
    cfg.data.on_corrupt = "regenerate"
    train(cfg)
    assert victim.with_name("seed_1.h5.corrupt").read_bytes() == b"not an HDF5 file"
    assert victim.stat().st_size > 1000
    cfg.data.on_corrupt = "ignore"
    with pytest.raises(DatasetConfigError, match=r"data\.on_corrupt='ignore' is invalid: "
                       r"allowed \['raise', 'regenerate'\]"):
        train(cfg)


def test_study_sampling_takes_on_corrupt(tmp_path):
    """The study command's sampling (fcn_gnn.studies.sample_conditions) regenerates a corrupt
    cached file when asked (python -m fcn_gnn.study NAME data.on_corrupt=regenerate)."""
    from fcn_gnn.conditions import Condition
    from fcn_gnn.io import DatasetError
    from fcn_gnn.studies import sample_conditions

    cond = Condition("smoke", "train", "c", dict(n_particles=24, phi=0.70, stress=10.0,
                                                 mu_s=0.5), dict(mode="steady", n_frames=1,
                                                                  warmup_strain=0.01,
                                                                  frame_interval=0.01), (0,))
    ((_, _, path, _),) = sample_conditions([cond], tmp_path, 1, log=lambda m: None)
    Path(path).write_bytes(b"garbage")
    with pytest.raises(DatasetError, match="on_corrupt"):
        sample_conditions([cond], tmp_path, 1, log=lambda m: None)
    sample_conditions([cond], tmp_path, 1, log=lambda m: None, on_corrupt="regenerate")
    assert Path(path + ".corrupt").read_bytes() == b"garbage"


# ---------------------------------------------------------------------------- no graphs
def test_split_without_graphs_names_the_condition_and_the_command():
    from fcn_gnn.dataset import FCNDataset, split_train_val

    with pytest.raises(DatasetConfigError, match=r"condition 'train_x' has no graphs: its run "
                       r"files are not in the cache.*python -m fcn_gnn\.studies sample"):
        split_train_val(FCNDataset([], name="train_x"))
    with pytest.raises(DatasetConfigError, match=r"condition 'c' has no graphs.*sample them "
                       r"with make_them"):
        split_train_val(FCNDataset([], name="c"), sample_command="make_them")


def test_bench_train_on_an_empty_cache_says_what_to_sample(tmp_path, monkeypatch):
    """845cc14 ended in a divide-by-zero warning and 'needs at least 2 runs to split, got 0'."""
    import warnings

    sys.path.insert(0, str(ROOT / "scripts" / "bench"))
    import bench_train

    monkeypatch.setattr(sys, "argv", [
        "bench_train.py", "--cache", str(tmp_path), "--run-dir", str(tmp_path / "runs"),
        "--out", str(tmp_path / "b.md"), "--json", str(tmp_path / "b.json")])
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        with pytest.raises(SystemExit) as e:
            bench_train.main()
    msg = str(e.value.code)
    assert "condition 'train_phi0.7_stress10' has no graphs" in msg, msg
    assert (f"python -m fcn_gnn.studies sample phi_sigma --only '^train_phi0.7_stress10$' "
            f"--cache-dir {tmp_path}") in msg
    assert not (tmp_path / "b.json").exists()
