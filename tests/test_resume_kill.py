"""Work that must resume (issue 21, item 6): training killed at random points resumes to the
same final weights, every kill point inside ``fit.atomic_save`` leaves a loadable checkpoint
(the old one or the new one), and a results folder takes one study process at a time.

The killed runs are real processes (``multiprocessing`` fork of this one, so that no run pays
torch's import again) ended by SIGKILL: either from outside after a random delay, or by the run
itself just before or just after its k-th ``os.replace`` (the renames that publish a checkpoint
and its checksum), the points where an interleaving bug shows."""

import multiprocessing as mp
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from fcn_gnn import CONF_DIR

ROOT = Path(__file__).resolve().parents[1]
N_GRAPHS, N_NODES = 16, 20


# ---------------------------------------------------------------------------- a tiny training
def _graphs():
    """Synthetic graphs (random features and labels, fixed seed): the trainer's inputs
    without a simulation."""
    from torch_geometric.data import Data

    g = torch.Generator().manual_seed(11)
    out = []
    for _ in range(N_GRAPHS):
        src = torch.arange(N_NODES).repeat_interleave(3)
        dst = (src + torch.randint(1, N_NODES, (src.numel(),), generator=g)) % N_NODES
        out.append(Data(x=torch.rand(N_NODES, 1, generator=g),
                        edge_index=torch.stack([src, dst]),
                        edge_attr=torch.rand(src.numel(), 3, generator=g),
                        y=(torch.rand(N_NODES, generator=g) < 0.3).float()))
    return out


def _trainer_cfg(epochs):
    """fcn_gnn/conf/trainer/default.yaml under the schema, with fcn_gnn/conf/exp/smoke.yaml's trainer
    settings, a fixed number of epochs, and resume from this run's last checkpoint."""
    from omegaconf import OmegaConf

    from fcn_gnn.schema import TrainerConfig

    smoke = OmegaConf.load(CONF_DIR / "exp/smoke.yaml")
    return OmegaConf.merge(OmegaConf.structured(TrainerConfig),
                           OmegaConf.load(CONF_DIR / "trainer/default.yaml"), smoke.trainer,
                           {"max_epochs": epochs, "patience": 10**6, "progress": False,
                            "tensorboard": False, "device": "cpu", "resume": "auto",
                            "batch_size": 4})


def _train(out_dir, epochs):
    """Build the smoke experiment's model (fcn_gnn/conf/exp/smoke.yaml on fcn_gnn/conf/model/deepgcn.yaml) and
    fit it, resuming from ``out_dir``'s last checkpoint; returns the final state dict."""
    from hydra.utils import instantiate
    from omegaconf import OmegaConf

    from fcn_gnn.fit import fit, seed_everything

    torch.set_num_threads(1)
    graphs = _graphs()
    tr, va = graphs[:12], graphs[12:]
    mcfg = OmegaConf.merge(OmegaConf.load(CONF_DIR / "model/deepgcn.yaml"),
                           OmegaConf.load(CONF_DIR / "exp/smoke.yaml").model)
    seed_everything(0)
    model = instantiate(mcfg, node_dim=1, edge_dim=3)
    if model.standardize:
        model.fit_scaler(tr)
    fit(model, tr, va, _trainer_cfg(epochs), Path(out_dir), 0, torch.device("cpu"))
    return {k: v.clone() for k, v in model.state_dict().items()}


def _killed_run(out_dir, epochs, when, k):
    """Child process: train, SIGKILLing itself ``when`` ("before"/"after") its ``k``-th
    ``os.replace`` (``when=None``: only the parent kills it)."""
    if when is not None:
        real, count = os.replace, [0]

        def replace(src, dst):
            count[0] += 1
            if when == "before" and count[0] == k:
                os.kill(os.getpid(), signal.SIGKILL)
            real(src, dst)
            if when == "after" and count[0] == k:
                os.kill(os.getpid(), signal.SIGKILL)

        os.replace = replace
    _train(out_dir, epochs)


def test_training_killed_at_random_points_resumes_to_the_same_weights(tmp_path):
    """8 runs killed (3 by the clock, 5 at a rename), each resuming the last; a final
    uninterrupted resume ends with weights, best weights, optimizer state and history equal
    to those of a run never interrupted, and no temporary file is left."""
    epochs = 24
    ref = _train(tmp_path / "ref", epochs)  # (pays the imports)
    t0 = time.perf_counter()
    again = _train(tmp_path / "again", epochs)
    t_ref = time.perf_counter() - t0  # an uninterrupted run's wall time
    assert all(torch.equal(again[k], v) for k, v in ref.items())  # deterministic
    ref_ck = torch.load(tmp_path / "ref/checkpoints/last.pt", weights_only=True)

    rng = random.Random(21)
    plan = [("clock", None), ("after", 1), ("before", 2), ("clock", None), ("after", 4),
            ("before", 3), ("clock", None), ("after", 3)]
    ctx = mp.get_context("fork")
    run = tmp_path / "killed"
    killed = 0
    for when, k in plan:
        p = ctx.Process(target=_killed_run,
                        args=(run, epochs, None if when == "clock" else when, k))
        p.start()
        if when == "clock":
            p.join(rng.uniform(0.05, 0.3) * t_ref)  # at most ~7 of the 24 epochs
            if p.is_alive():
                p.kill()
        p.join(120)
        assert not p.is_alive(), "a training run hung"
        assert p.exitcode in (0, -signal.SIGKILL), (
            f"run ({when}, {k}) failed with exit code {p.exitcode}: it could not resume")
        killed += p.exitcode == -signal.SIGKILL
    assert killed >= 6  # most runs were killed before they finished
    final = _train(run, epochs)
    for name, v in ref.items():
        assert torch.equal(final[name], v), name
    ck = torch.load(run / "checkpoints/last.pt", weights_only=True)
    assert ck["epoch"] == ref_ck["epoch"] == epochs - 1
    for part in ("model", "best_model"):
        for name, v in ref_ck[part].items():
            assert torch.equal(ck[part][name], v), (part, name)
    assert str(ck["optimizer"]) == str(ref_ck["optimizer"])
    assert [h["val_loss"] for h in ck["history"]] == [h["val_loss"] for h in ref_ck["history"]]
    left = sorted(os.listdir(run / "checkpoints"))
    assert left == ["best.pt", "best.pt.sha256", "last.pt", "last.pt.sha256"], left


# ---------------------------------------------------------------------------- atomic_save
class _Kill(BaseException):
    """A simulated kill: nothing after it runs (not even the temporary file's removal)."""


def _save_killed_at(monkeypatch, obj, path, k):
    """``atomic_save(obj, path)`` stopped before its ``k``-th file operation (a checkpoint or
    text write, a rename); returns the number of operations it got to (k if it was stopped)."""
    import pathlib

    from fcn_gnn import fit

    ops = [0]

    def step():
        ops[0] += 1
        if ops[0] == k:
            raise _Kill

    real_save, real_write, real_replace = torch.save, pathlib.Path.write_text, os.replace
    with monkeypatch.context() as m:
        m.setattr(torch, "save", lambda *a, **kw: (step(), real_save(*a, **kw)))
        m.setattr(pathlib.Path, "write_text", lambda *a, **kw: (step(), real_write(*a, **kw)))
        m.setattr(os, "replace", lambda *a: (step(), real_replace(*a)))
        m.setattr(pathlib.Path, "unlink", lambda *a, **kw: None)  # a kill removes nothing
        try:
            fit.atomic_save(obj, path)
        except _Kill:
            return k
    return ops[0]


def _kill_points(monkeypatch, tmp_path, before):
    """Every kill point of one ``atomic_save`` after a start ``before`` (see the test); returns
    the checkpoint ``load_checkpoint`` finds after each (None: no file)."""
    from fcn_gnn.fit import atomic_save, load_checkpoint

    old, new = {"v": torch.tensor([1.0])}, {"v": torch.tensor([2.0])}
    k, seen = 1, []
    while True:
        path = tmp_path / before / f"k{k}" / "last.pt"
        path.parent.mkdir(parents=True)
        if before != "none":
            atomic_save(old, path)
            if before == "legacy":
                (path.parent / "last.pt.sha256").unlink()
        if _save_killed_at(monkeypatch, new, path, k) < k:  # ran to the end: no operation k
            break
        seen.append(float(load_checkpoint(path)["v"]) if path.exists() else None)
        atomic_save({"v": torch.tensor([3.0])}, path)  # the resumed run saves again
        assert float(load_checkpoint(path)["v"]) == 3.0
        k += 1
    assert float(load_checkpoint(path)["v"]) == 2.0  # the save that was not stopped
    return seen


def test_every_kill_point_inside_atomic_save_leaves_the_old_or_the_new_checkpoint(
        tmp_path, monkeypatch):
    """Stopped before each of its file operations in turn, ``atomic_save`` leaves a checkpoint
    that ``load_checkpoint`` reads: the previous one until the new one is in place, then the
    new one (never an error, never back to the old); the next save works.  Starts: a previous
    checkpoint with its checksum file, one without (``legacy``), none (then no file, or the
    new one)."""
    for before, first in (("previous", 1.0), ("legacy", 1.0), ("none", None)):
        seen = _kill_points(monkeypatch, tmp_path, before)
        assert len(seen) >= 4, seen  # the checkpoint, the checksum, the renames
        assert seen[0] == first and seen[-1] == 2.0, (before, seen)
        assert seen == sorted(seen, key=lambda v: -1.0 if v is None else v), (before, seen)
        assert set(seen) <= {first, 2.0}, (before, seen)


# ---------------------------------------------------------------------------- one process a folder
_HOLDER = """
import contextlib, pathlib, sys, time
from fcn_gnn import CONF_DIR
from fcn_gnn.runner import results_lock
with contextlib.ExitStack() as stack:
    for folder in sys.argv[1:]:
        stack.enter_context(results_lock(folder))
        (pathlib.Path(folder) / "work.txt").write_text("the holder's work\\n")
    print("held", flush=True)
    time.sleep(120)
"""


def _snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file()}


def test_a_second_study_process_on_a_results_folder_stops_with_the_holder_pid(tmp_path,
                                                                                capsys):
    """While another process holds ``results/smoke`` and ``results/noise`` (the lock the
    runners take), ``run_study``, ``beyond.run`` and ``python -m fcn_gnn.study`` on them stop
    at once naming the folder and the holder's PID, and change nothing there (no waiting:
    the refusal is immediate); once the holder is killed the lock is free again."""
    from fcn_gnn import beyond
    from fcn_gnn.runner import results_lock
    from fcn_gnn.study import StudyError, main, run_study

    out = tmp_path / "results"
    holder = subprocess.Popen([sys.executable, "-c", _HOLDER, str(out / "smoke"),
                               str(out / "noise")], stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        before = _snapshot(out)
        in_use = "results folder {} is in use by another process: pid {} on host"
        t0 = time.perf_counter()
        with pytest.raises(StudyError) as e:
            run_study("smoke", results_dir=out, console=False)
        assert in_use.format(out / "smoke", holder.pid) in str(e.value)
        with pytest.raises(StudyError) as e:
            beyond.run("noise", scale="smoke", results_dir=out, console=False)
        assert in_use.format(out / "noise", holder.pid) in str(e.value)
        capsys.readouterr()
        assert main(["smoke", "--results", str(out)]) == 2
        assert in_use.format(out / "smoke", holder.pid) in capsys.readouterr().err
        assert time.perf_counter() - t0 < 10  # refused at once, not after waiting
        assert _snapshot(out) == before  # the refused runs wrote nothing
        assert (out / "smoke" / "work.txt").read_text() == "the holder's work\n"
    finally:
        holder.kill()
        holder.wait()
    with results_lock(out / "smoke"):  # a killed holder's lock is released
        pass


def test_results_lock_removes_what_killed_writers_left_outside_nested_results(tmp_path):
    """Under the lock of ``results/noise`` the temporary files of killed writers go (rows,
    checkpoints, figures), while a nested results folder with a lock of its own
    (``variants/<v>/noise``) and the files of live writers are left alone."""
    from fcn_gnn.runner import RESULTS_LOCK, results_lock

    p = subprocess.Popen([sys.executable, "-c", "pass"])
    p.wait()
    dead = p.pid
    out = tmp_path / "noise"
    stale = [out / f".summary.json.{dead}.0123abcd.tmp",
             out / "rows" / f".job.json.{dead}.0123abcd.tmp",
             out / "runs" / "job" / "checkpoints" / f".last.pt.{dead}.0123abcd.tmp",
             out / f".fig.png.{dead}.0123abcd.tmp.png"]
    kept = [out / f".summary.json.{os.getpid()}.0123abcd.tmp", out / "rows" / "job.json",
            out / "variants" / "v" / "noise" / f".summary.json.{dead}.0123abcd.tmp"]
    for f in stale + kept:
        f.parent.mkdir(parents=True, exist_ok=True)
        f.write_text("x")
    (out / "variants" / "v" / "noise" / RESULTS_LOCK).parent.mkdir(parents=True)
    (out / "variants" / "v" / "noise" / RESULTS_LOCK).write_text("")
    with results_lock(out):
        assert not any(f.exists() for f in stale)
        assert all(f.exists() for f in kept)


def test_a_resumed_run_writes_a_missing_best_checkpoint_again(tmp_path):
    """A run killed between the side file and the rename of its first best.pt leaves
    best.pt.sha256 without best.pt; a resumed run that never improves again (here: nothing left
    to train) writes best.pt again from the best weights last.pt holds, matching its side file."""
    from fcn_gnn.fit import load_checkpoint

    _train(tmp_path, 3)
    ck = tmp_path / "checkpoints"
    (ck / "best.pt").unlink()
    assert (ck / "best.pt.sha256").is_file()
    _train(tmp_path, 3)  # resumes at epoch 3 of 3: no epoch runs
    best = load_checkpoint(ck / "best.pt")  # checks the side file
    last = torch.load(ck / "last.pt", weights_only=True)
    assert best["epoch"] == last["stopper"]["best_epoch"]
    for name, v in last["best_model"].items():
        assert torch.equal(best["model"][name], v), name
    assert sorted(os.listdir(ck)) == ["best.pt", "best.pt.sha256", "last.pt", "last.pt.sha256"]
