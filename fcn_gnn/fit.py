"""The training loop: Adam + BCEWithLogits, early stopping on validation loss, checkpoints, resume.

:func:`fit` trains a model in place and leaves the best weights in it.  Per run directory it
writes ``history.csv``, TensorBoard events (optional) and ``checkpoints/{last,best}.pt``.

Checkpoints hold only tensors, numbers, strings, lists and dicts, so they load with
``torch.load(weights_only=True)`` (no pickled code runs when a checkpoint is read): the
random-number states are stored as tensors and plain numbers, the config as a JSON string.
A checkpoint is written atomically (temporary file, then rename) with its SHA-256 beside it,
the pair changing as one unit (:func:`atomic_save`: a kill at any point leaves the old or the
new checkpoint loadable); resuming verifies it and first removes the temporary files of killed
runs.  Resuming continues bit-identically (same weights, history and RNG).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import random
import time
from pathlib import Path

import numpy as np
import torch
from hydra.utils import instantiate
from tqdm.auto import tqdm

from fcn_common.fileio import atomic_write, atomic_write_text, remove_stale_tmps, sha256_file
from fcn_common.values import as_int, is_real
from fcn_gnn.inference import concat_graphs, concat_logits
from fcn_gnn.schema import TrainConfigError

log = logging.getLogger(__name__)

__all__ = ["EarlyStopping", "fit", "run_epoch", "predict_graphs", "seed_everything",
           "train_batches", "pick_device", "atomic_save", "load_checkpoint", "HISTORY_FIELDS",
           "CHECKPOINT_FORMAT", "TrainingDivergedError", "check_trainer"]

#: 2: weights_only-loadable (RNG states as tensors, config as JSON), SHA-256 side file
CHECKPOINT_FORMAT = 2
HISTORY_FIELDS = ["epoch", "train_loss", "train_accuracy", "val_loss", "val_accuracy", "lr",
                  "epoch_time_s", "best"]


class TrainingDivergedError(TrainConfigError):
    """The training loss, the validation loss or the weights became non-finite (NaN or inf):
    the run stops and writes no model (names the epoch and the likely cause)."""


# ---------------------------------------------------------------------------- config checks
#: optimizer arguments checked when present: (lower bound, bound excluded)
_OPTIMIZER_BOUNDS = {"lr": (0.0, True), "weight_decay": (0.0, False),
                     "momentum": (0.0, False), "eps": (0.0, True)}


def _finite_at_least(key: str, value, lo: float, strict: bool, nullable: bool = False) -> None:
    """``value`` must be a finite number >= ``lo`` (> ``lo`` if ``strict``), or null if
    ``nullable``; else :class:`TrainConfigError` naming ``key``, the value and the range."""
    if value is None and nullable:
        return
    ok = is_real(value) and math.isfinite(value) and (value > lo if strict else value >= lo)
    if not ok:
        raise TrainConfigError(
            f"{key}={value!r} is invalid: must be {'null or ' if nullable else ''}a finite "
            f"number {'>' if strict else '>='} {lo:g}")


def check_trainer(tcfg) -> None:
    """Refuse the ``trainer`` values that the loop would take silently or that torch rejects
    without naming the key: ``checkpoint_every`` (an integer >= 1: epochs between the
    checkpoints that resume needs), ``min_delta`` (>= 0), ``pos_weight`` (null or > 0),
    ``max_time_s`` (null or > 0 s), and the optimizer's ``lr`` (> 0), ``weight_decay`` and
    ``momentum`` (>= 0), ``eps`` (> 0) and ``betas`` (two numbers in [0, 1)) where present.
    Raises :class:`TrainConfigError` naming the key, the value and what is allowed."""
    ce = tcfg.checkpoint_every
    if as_int(ce) is None or ce < 1:
        raise TrainConfigError(
            f"trainer.checkpoint_every={ce!r} is invalid: must be an integer >= 1 (a checkpoint "
            "every that many epochs; resuming needs them)")
    _finite_at_least("trainer.min_delta", tcfg.min_delta, 0.0, False)
    _finite_at_least("trainer.pos_weight", tcfg.pos_weight, 0.0, True, nullable=True)
    _finite_at_least("trainer.max_time_s", tcfg.max_time_s, 0.0, True, nullable=True)
    opt = tcfg.optimizer
    for k, (lo, strict) in _OPTIMIZER_BOUNDS.items():
        if k in opt:
            _finite_at_least(f"trainer.optimizer.{k}", opt[k], lo, strict)
    if "betas" in opt:
        b = list(opt["betas"]) if not isinstance(opt["betas"], (str, int, float)) else None
        if b is None or len(b) != 2 or not all(is_real(x) and 0.0 <= x < 1.0 for x in b):
            raise TrainConfigError(f"trainer.optimizer.betas={opt['betas']!r} is invalid: "
                                   "must be two numbers in [0, 1)")


def _non_finite_inputs(graphs, split: str) -> str | None:
    """Where the first non-finite node feature, edge feature or label of ``graphs`` is."""
    for i, g in enumerate(graphs):
        for attr in ("x", "edge_attr", "y"):
            t = getattr(g, attr, None)
            if t is not None and t.is_floating_point() and not bool(torch.isfinite(t).all()):
                return f"graph {i} of the {split} split has non-finite {attr!r}"
    return None


def _divergence_message(epoch, tr_loss, va_loss, model, train_graphs, val_graphs, tcfg) -> str:
    """The error of a run that diverged at ``epoch``: what became non-finite, and why."""
    bad_weights = [k for k, v in model.state_dict().items()
                   if v.is_floating_point() and not bool(torch.isfinite(v).all())]
    what = [f"{n} loss = {v!r}" for n, v in (("training", tr_loss), ("validation", va_loss))
            if not math.isfinite(v)]
    if bad_weights:
        what.append(f"{len(bad_weights)} weight tensor(s) of the model (the first: "
                    f"{bad_weights[0]!r})")
    inputs = _non_finite_inputs(train_graphs, "training") or _non_finite_inputs(
        val_graphs, "validation")
    if inputs is not None:
        cause = f"non-finite inputs ({inputs}): check the data"
    else:
        lr = tcfg.optimizer.get("lr", "the optimizer's default")
        cause = (f"the learning rate is too high (trainer.optimizer.lr={lr!r}; the inputs are "
                 "finite): lower it, e.g. tenfold")
    return (f"training diverged at epoch {epoch} (epochs count from 0): not finite: "
            f"{'; '.join(what)}.  Likely cause: {cause}.  No model is written for this run "
            "(history.csv holds its epochs)")


def _epoch_finite(tr_loss, va_loss, model) -> bool:
    """Both losses and every floating tensor of the model's state are finite."""
    return math.isfinite(tr_loss) and math.isfinite(va_loss) and all(
        bool(torch.isfinite(v).all()) for v in model.state_dict().values()
        if v.is_floating_point())


# ---------------------------------------------------------------------------- helpers
def seed_everything(seed: int, deterministic: bool = True) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    if deterministic:
        torch.use_deterministic_algorithms(True, warn_only=True)
        if torch.backends.cudnn.is_available():
            torch.backends.cudnn.deterministic = True
            torch.backends.cudnn.benchmark = False


def pick_device(name: str) -> torch.device:
    """``"auto"``: the GPU when there is one, else the CPU."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise TrainConfigError(f"trainer.device={name!r} but CUDA is not available")
    return torch.device(name)


def _side(path: Path) -> Path:
    """The checksum side file of a checkpoint: ``<path>.sha256``."""
    return path.with_name(path.name + ".sha256")


def _side_digests(side: Path) -> list[str]:
    """The digests a side file lists (one per line; two while a save is being made)."""
    return [ln.strip() for ln in side.read_text().splitlines() if ln.strip()]


def _matching_digest(path: Path) -> str | None:
    """The SHA-256 of checkpoint ``path`` when it is a file that its side file lists (or that
    has no side file); None otherwise (missing, or not what its side file says)."""
    if not path.is_file():
        return None
    side, digest = _side(path), sha256_file(path)
    return digest if not side.exists() or digest in _side_digests(side) else None


def atomic_save(obj, path: Path) -> None:
    """``torch.save`` to a temporary name, then rename; ``<path>.sha256`` holds its SHA-256.

    Checkpoint and side file change as one unit: the side file is first rewritten to list the
    new digest and that of the checkpoint in place, then the checkpoint is renamed over
    ``path``, then the side file is rewritten to the new digest alone (every step an atomic
    rename).  A process killed at any point leaves a pair that :func:`load_checkpoint`
    accepts: the old checkpoint or the new one (and at worst an orphan temporary file,
    :func:`fcn_common.fileio.remove_stale_tmps`).
    """
    path = Path(path)
    side = _side(path)
    with atomic_write(path) as tmp:
        torch.save(obj, tmp)
        digest = sha256_file(tmp)
        # the checkpoint in place, while it matches its side file (or has none)
        current = _matching_digest(path)
        keep = [] if current is None else [current]
        atomic_write_text(side, "\n".join([digest, *keep]) + "\n")
    atomic_write_text(side, digest + "\n")


def load_checkpoint(path: Path, map_location="cpu") -> dict:
    """``torch.load(weights_only=True)`` after checking the SHA-256 side file (if present): the
    checkpoint's digest must be one the side file lists (:func:`atomic_save`)."""
    path = Path(path)
    side = _side(path)
    if side.exists() and sha256_file(path) not in _side_digests(side):
        raise TrainConfigError(f"checkpoint {str(path)!r} does not match its checksum {side}: "
                               "damaged or half-written; delete it to start afresh")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except Exception as e:  # noqa: BLE001 - name the file
        raise TrainConfigError(f"checkpoint {str(path)!r} cannot be loaded with "
                               f"weights_only=True: {e}") from e


def _rng_state() -> dict:
    name, keys, pos, has_gauss, cached = np.random.get_state()
    version, pstate, gauss = random.getstate()
    st = {"torch": torch.get_rng_state(),
          "numpy": {"name": str(name), "keys": torch.from_numpy(keys.astype(np.int64)),
                    "pos": int(pos), "has_gauss": int(has_gauss), "cached": float(cached)},
          "python": {"version": int(version), "state": list(pstate), "gauss": gauss}}
    if torch.cuda.is_available():
        st["cuda"] = torch.cuda.get_rng_state_all()
    return st


def _set_rng_state(st: dict) -> None:
    torch.set_rng_state(st["torch"])
    n = st["numpy"]
    np.random.set_state((n["name"], n["keys"].numpy().astype(np.uint32), n["pos"],
                         n["has_gauss"], n["cached"]))
    p = st["python"]
    random.setstate((p["version"], tuple(p["state"]), p["gauss"]))
    if "cuda" in st and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(st["cuda"])


def train_batches(graphs, batch_size, shuffle, seed=0):
    """Mini-batches of ``graphs`` as ``(x, edge_index, edge_attr, y, batch, num_graphs)``:
    the tensors the loop reads, concatenated (:func:`fcn_gnn.inference.concat_graphs`), with
    ``batch`` the graph index of every node.  The order is that of PyG's
    ``DataLoader(shuffle=shuffle, generator=torch.Generator().manual_seed(seed))`` (its base
    seed, then one ``torch.randperm`` per epoch; a test compares the two), so the model sees
    the batches PyG's collation would give it; that collation also copies every other
    attribute of every graph (~5 % of an epoch at N = 400), which the loop does not read."""
    graphs = list(graphs)
    n = len(graphs)
    if shuffle:
        gen = torch.Generator()
        gen.manual_seed(int(seed))
        # torch's DataLoader first draws its workers' base seed from the generator
        torch.empty((), dtype=torch.int64).random_(generator=gen)
        order = torch.randperm(n, generator=gen).tolist()
    else:
        order = list(range(n))
    for s in range(0, n, int(batch_size)):
        chunk = [graphs[i] for i in order[s:s + int(batch_size)]]
        x, ei, ea = concat_graphs(chunk)
        y = torch.cat([g.y for g in chunk])
        sizes = torch.tensor([int(g.x.shape[0]) for g in chunk])
        yield x, ei, ea, y, torch.repeat_interleave(torch.arange(len(chunk)), sizes), len(chunk)


def run_epoch(model, graphs, device, loss_fn, optimizer=None, batch_size=16, seed=0):
    """One pass; trains when ``optimizer`` is given (batches in a fresh order drawn from
    ``seed``).  Returns (mean loss per node, mean accuracy per graph)."""
    train = optimizer is not None
    model.train(train)
    tot_loss, tot_nodes, accs = 0.0, 0, []
    for x, ei, ea, y, bvec, n_g in train_batches(graphs, batch_size, shuffle=train, seed=seed):
        x, ei, ea, y, bvec = (t.to(device) for t in (x, ei, ea, y, bvec))
        with torch.set_grad_enabled(train):
            logits = model(x, ei, ea)
            loss = loss_fn(logits, y)
            if train:
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
        n = y.numel()
        tot_loss += float(loss.detach()) * n
        tot_nodes += n
        correct = ((logits.detach() > 0).float() == y).float()
        per_graph = torch.zeros(n_g, device=device).index_add_(0, bvec, correct)
        counts = torch.bincount(bvec, minlength=n_g).clamp_min(1)
        accs.append((per_graph / counts).cpu())
    return tot_loss / max(tot_nodes, 1), float(torch.cat(accs).mean()) if accs else math.nan


def predict_graphs(model, graphs, device, batch_size=8):
    """List of (N_g,) bool numpy predictions, one per graph, in order (the predictor's
    concatenation batching, :func:`fcn_gnn.inference.concat_logits`: about 2x PyG's collation
    on a CPU, docs/training.md; it cuts any ``batch_size`` into cache-sized pieces)."""
    model.eval()
    return [lg > 0.0 for lg in concat_logits(model, graphs, device, batch_size)]


class EarlyStopping:
    def __init__(self, patience=15, min_delta=0.0):
        self.patience, self.min_delta = int(patience), float(min_delta)
        self.best, self.best_epoch, self.bad = math.inf, -1, 0

    def step(self, value, epoch) -> bool:
        """Record ``value``; True if it is a new best."""
        if value < self.best - self.min_delta:
            self.best, self.best_epoch, self.bad = float(value), epoch, 0
            return True
        self.bad += 1
        return False

    @property
    def stop(self):
        return self.bad >= self.patience

    def state_dict(self):
        return {"best": self.best, "best_epoch": self.best_epoch, "bad": self.bad}

    def load_state_dict(self, d):
        self.best, self.best_epoch, self.bad = d["best"], d["best_epoch"], d["bad"]


def _tensorboard(logdir, enabled):
    if not enabled:
        return None
    try:
        from torch.utils.tensorboard import SummaryWriter
    except ImportError as e:  # listed in pyproject; say so loudly rather than skip silently
        raise TrainConfigError(
            "trainer.tensorboard=true but tensorboard is not importable "
            f"({e}); install it (pip install tensorboard) or set trainer.tensorboard=false"
        ) from e
    return SummaryWriter(log_dir=str(logdir))


# ---------------------------------------------------------------------------- fit
def _optimization(model, tcfg, device) -> tuple:
    """``(optimizer, scheduler or None, loss)`` of the ``trainer`` node: ``optimizer`` and
    ``scheduler`` are ``_target_`` nodes (a scheduler is stepped once per epoch, a
    ``ReduceLROnPlateau`` on the validation loss), the loss BCEWithLogits (``pos_weight``)."""
    optimizer = instantiate(tcfg.optimizer, _partial_=True)(model.parameters())
    scheduler = None
    if getattr(tcfg, "scheduler", None):  # {} or absent: constant learning rate
        scheduler = instantiate(tcfg.scheduler, _partial_=True)(optimizer)
    pos_weight = None if tcfg.pos_weight is None else torch.tensor(float(tcfg.pos_weight),
                                                                   device=device)
    return optimizer, scheduler, torch.nn.BCEWithLogitsLoss(pos_weight=pos_weight)


def _resume(tcfg, ckpt_dir: Path, model, optimizer, scheduler, stopper, device) -> tuple:
    """``(best weights, history, first epoch)``: from ``trainer.resume`` (a checkpoint path, or
    ``"auto"`` = ``ckpt_dir/last.pt`` if it exists) with the model, optimizer, scheduler,
    stopper and random-number states restored; else a fresh start."""
    resume = tcfg.resume
    if resume == "auto":
        resume = ckpt_dir / "last.pt" if (ckpt_dir / "last.pt").exists() else None
    if not resume:
        return {k: v.detach().clone() for k, v in model.state_dict().items()}, [], 0
    resume = Path(resume)
    if not resume.is_file():
        raise TrainConfigError(f"trainer.resume={str(resume)!r}: no such checkpoint file")
    ck = load_checkpoint(resume, map_location=device)
    model.load_state_dict(ck["model"])
    optimizer.load_state_dict(ck["optimizer"])
    if (scheduler is None) != (ck.get("scheduler") is None):
        raise TrainConfigError(
            f"trainer.resume={str(resume)!r}: the checkpoint was written "
            f"{'without' if ck.get('scheduler') is None else 'with'} a trainer.scheduler "
            f"and this run has {'none' if scheduler is None else 'one'}")
    if scheduler is not None:
        scheduler.load_state_dict(ck["scheduler"])
    stopper.load_state_dict(ck["stopper"])
    _set_rng_state(ck["rng"])
    log.info("resumed from %s at epoch %d", resume, ck["epoch"] + 1)
    return ck["best_model"], ck["history"], ck["epoch"] + 1


class _EpochLog:
    """Callback writing each epoch's row to ``history.csv`` (rewritten with the resumed rows
    first) and, when enabled, to TensorBoard (``loss/*``, ``accuracy/*``)."""

    def __init__(self, out_dir: Path, history: list, tensorboard: bool):
        self.path = out_dir / "history.csv"
        self.writer = _tensorboard(out_dir / "tensorboard", tensorboard)
        with open(self.path, "w", newline="") as f:
            w = csv.DictWriter(f, HISTORY_FIELDS)
            w.writeheader()
            w.writerows(history)

    def on_epoch_end(self, row: dict) -> None:
        with open(self.path, "a", newline="") as f:
            csv.DictWriter(f, HISTORY_FIELDS).writerow(row)
        if self.writer is not None:
            for k in ("train_loss", "val_loss"):
                self.writer.add_scalar(f"loss/{k[:-5]}", row[k], row["epoch"])
            for k in ("train_accuracy", "val_accuracy"):
                self.writer.add_scalar(f"accuracy/{k[:-9]}", row[k], row["epoch"])

    def close(self) -> None:
        if self.writer is not None:
            self.writer.close()


class _Checkpoints:
    """Callback saving ``checkpoints/last.pt`` every ``checkpoint_every`` epochs (everything a
    bit-identical resume needs) and ``checkpoints/best.pt`` at every new best."""

    def __init__(self, ckpt_dir: Path, every: int, hparams: dict, config_json: str | None):
        self.dir, self.every = ckpt_dir, int(every)
        self.meta = {"hparams": hparams, "config_json": config_json}

    def on_epoch_end(self, epoch, improved, model, optimizer, scheduler, stopper, best_state,
                     history) -> None:
        if (epoch + 1) % self.every == 0:
            atomic_save({"format": CHECKPOINT_FORMAT, "model": model.state_dict(),
                         "optimizer": optimizer.state_dict(), "stopper": stopper.state_dict(),
                         "scheduler": None if scheduler is None else scheduler.state_dict(),
                         "best_model": best_state, "history": history, "epoch": epoch,
                         "rng": _rng_state(), **self.meta}, self.dir / "last.pt")
        if improved:
            self.save_best(best_state, epoch)

    def save_best(self, best_state, epoch) -> None:
        atomic_save({"format": CHECKPOINT_FORMAT, "model": best_state, "epoch": epoch,
                     **self.meta}, self.dir / "best.pt")

    def restore_best(self, best_state, epoch) -> None:
        """Write ``best.pt`` again from a resumed run's best weights when it is missing or
        does not match its side file: a run killed between the side file and the rename of
        its first ``best.pt`` left none, and a resumed run that never improves again would
        not write it."""
        if _matching_digest(self.dir / "best.pt") is None:
            self.save_best(best_state, epoch)


def _train_epoch(model, train_graphs, val_graphs, tcfg, device, loss_fn, optimizer, seed,
                 epoch) -> dict:
    """One epoch of training and validation: its ``history.csv`` row (``best`` still 0)."""
    te = time.perf_counter()
    tr_loss, tr_acc = run_epoch(model, train_graphs, device, loss_fn, optimizer,
                                tcfg.batch_size, seed=seed * 100003 + epoch)
    va_loss, va_acc = run_epoch(model, val_graphs, device, loss_fn, None, tcfg.eval_batch_size)
    return {"epoch": epoch, "train_loss": tr_loss, "train_accuracy": tr_acc,
            "val_loss": va_loss, "val_accuracy": va_acc,
            "lr": optimizer.param_groups[0]["lr"], "epoch_time_s": time.perf_counter() - te,
            "best": 0}


def fit(model, train_graphs, val_graphs, tcfg, out_dir: Path, seed: int, device,
        config_json: str | None = None) -> dict:
    """Adam + BCEWithLogits with early stopping on validation loss; keeps the best weights.

    ``tcfg`` is the ``trainer`` node (:class:`fcn_gnn.schema.TrainerConfig`); resumes from
    ``tcfg.resume`` (a checkpoint path, or ``"auto"`` = ``out_dir/checkpoints/last.pt`` if it
    exists).  ``config_json`` (the run's config) is stored in the checkpoints.  Returns the
    history and timings.
    """
    check_trainer(tcfg)
    out_dir = Path(out_dir)
    ckpt_dir = out_dir / "checkpoints"
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    remove_stale_tmps(ckpt_dir)  # checkpoints half-written by a killed run
    optimizer, scheduler, loss_fn = _optimization(model, tcfg, device)
    on_plateau = isinstance(scheduler, torch.optim.lr_scheduler.ReduceLROnPlateau)
    stopper = EarlyStopping(tcfg.patience, tcfg.min_delta)
    best_state, history, start_epoch = _resume(tcfg, ckpt_dir, model, optimizer, scheduler,
                                               stopper, device)
    epoch_log = _EpochLog(out_dir, history, tcfg.tensorboard)
    checkpoints = _Checkpoints(ckpt_dir, tcfg.checkpoint_every,
                               json.loads(json.dumps(getattr(model, "hparams", {}))), config_json)
    if start_epoch > 0 and stopper.best_epoch >= 0:
        checkpoints.restore_best(best_state, stopper.best_epoch)
    t0, c0 = time.perf_counter(), time.process_time()
    bar = tqdm(range(start_epoch, tcfg.max_epochs), desc="train", disable=not tcfg.progress,
               initial=start_epoch, total=tcfg.max_epochs, dynamic_ncols=True)
    epoch, timed_out = start_epoch - 1, False
    try:
        for epoch in bar:
            if stopper.stop:
                break
            row = _train_epoch(model, train_graphs, val_graphs, tcfg, device, loss_fn,
                               optimizer, seed, epoch)
            improved = stopper.step(row["val_loss"], epoch)
            if improved:
                best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
            row["best"] = int(improved)
            if scheduler is not None:  # the row keeps the rate this epoch trained with
                scheduler.step(row["val_loss"]) if on_plateau else scheduler.step()
            history.append(row)
            epoch_log.on_epoch_end(row)
            bar.set_postfix(loss=f"{row['train_loss']:.4f}", val_loss=f"{row['val_loss']:.4f}",
                            val_acc=f"{row['val_accuracy']:.4f}")
            if not _epoch_finite(row["train_loss"], row["val_loss"], model):
                raise TrainingDivergedError(_divergence_message(  # no checkpoint of it
                    epoch, row["train_loss"], row["val_loss"], model, train_graphs,
                    val_graphs, tcfg))
            checkpoints.on_epoch_end(epoch, improved, model, optimizer, scheduler, stopper,
                                     best_state, history)
            if tcfg.max_time_s and time.perf_counter() - t0 > float(tcfg.max_time_s):
                log.warning("trainer.max_time_s=%s reached at epoch %d: the result depends on "
                            "the machine's speed and load", tcfg.max_time_s, epoch)
                timed_out = True
                break
    finally:
        bar.close()
        epoch_log.close()
    model.load_state_dict(best_state)
    return {"history": history, "best_epoch": stopper.best_epoch, "best_val_loss": stopper.best,
            "epochs_run": len(history), "stopped_early": bool(stopper.stop),
            "stopped_by_max_time": timed_out,
            "train_time_s": time.perf_counter() - t0,
            "train_cpu_s": time.process_time() - c0, "last_epoch": epoch,
            "resumed_from_epoch": start_epoch}
