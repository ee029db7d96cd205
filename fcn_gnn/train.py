"""Train the DeepGCN FCN classifier and evaluate it with baselines across conditions.

Command line (Hydra)::

    python -m fcn_gnn.train +exp=quickstart [overrides]
    python -m fcn_gnn.train -m +exp=quickstart model.hidden=32,64          # sweep
    python -m fcn_gnn.train -m hydra/launcher=joblib +exp=quickstart ...     # local parallel
    python -m fcn_gnn.train -m hydra/launcher=slurm +exp=... ...              # Slurm (submitit)

Library: ``train(cfg) -> dict`` takes a composed config (``conf/train.yaml``) and returns
``{"metrics": ..., "best_epoch": ..., ...}``; the Hydra entry point is a thin wrapper.

Outputs in the run directory (``cfg.output_dir``, Hydra's run dir by default):
``metrics.json``, ``metrics.csv``, ``metrics.md``, ``history.csv``, ``tensorboard/``,
``checkpoints/{last,best}.pt``, ``baselines.json``, ``plots/*.png``.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
import random
import time
from pathlib import Path

import numpy as np
import torch
from omegaconf import DictConfig, ListConfig, OmegaConf

from fcn_gnn.baselines import make_baselines
from fcn_gnn.dataset import ConditionSpec, DatasetConfigError, FCNDataset, split_train_val
from fcn_gnn.metrics import METRIC_NAMES, binary_metrics

log = logging.getLogger(__name__)

__all__ = ["train", "main", "TrainConfigError", "build_conditions", "evaluate_model"]

#: top-level keys of the composed training config
TOP_KEYS = {"data", "model", "trainer", "seed", "output_dir", "baselines", "plots", "task_name",
            "hydra", "exp_name", "notes"}
DATA_KEYS = {"cache_dir", "node_features", "edge_features", "max_gap", "val_fraction",
             "split_by", "split_seed", "noise_seed", "sim", "sampling", "train", "tests",
             "test_seed_offset", "extra_edge_features", "overlap_scale"}
TRAINER_KEYS = {"max_epochs", "patience", "min_delta", "optimizer", "batch_size", "eval_batch_size",
                "device", "deterministic", "num_threads", "progress", "checkpoint_every",
                "resume", "tensorboard", "pos_weight", "max_time_s"}
SAMPLING_KEYS = {"mode", "n_frames", "seeds", "mode_kwargs", "noise_sigma"}


class TrainConfigError(ValueError):
    """A training config value is invalid (names the key, the value and what is allowed)."""


# ---------------------------------------------------------------------------- config checks
def _check_keys(node, allowed, where):
    if node is None:
        raise TrainConfigError(f"missing config section {where!r}")
    unknown = sorted(set(node.keys()) - set(allowed))
    if unknown:
        raise TrainConfigError(
            f"unknown config key(s) {[f'{where}.{k}' for k in unknown]}; "
            f"allowed in {where}: {sorted(allowed)}")


def validate_config(cfg: DictConfig) -> None:
    _check_keys(cfg, TOP_KEYS, "<root>")
    _check_keys(cfg.data, DATA_KEYS, "data")
    _check_keys(cfg.trainer, TRAINER_KEYS, "trainer")
    _check_keys(cfg.data.sampling, SAMPLING_KEYS, "data.sampling")
    t = cfg.trainer
    for key, lo in (("max_epochs", 1), ("patience", 1), ("batch_size", 1)):
        v = t[key]
        if isinstance(v, bool) or not isinstance(v, int) or v < lo:
            raise TrainConfigError(f"trainer.{key}={v!r} is invalid: must be an integer >= {lo}")
    if t.device not in ("auto", "cpu", "cuda") and not str(t.device).startswith("cuda:"):
        raise TrainConfigError(
            f"trainer.device={t.device!r} is invalid: allowed 'auto', 'cpu', 'cuda', 'cuda:N'")
    if "_target_" not in cfg.model:
        raise TrainConfigError("model._target_ is missing (e.g. fcn_gnn.model.DeepGCN)")
    from fcn_gnn.baselines import BASELINES

    for b in cfg.baselines:
        if b not in BASELINES:
            raise TrainConfigError(f"baselines entry {b!r} is invalid: allowed {sorted(BASELINES)}")


def _plain(node):
    return OmegaConf.to_container(node, resolve=True) if isinstance(
        node, (DictConfig, ListConfig)) else node


def build_conditions(cfg: DictConfig):
    """``(train_spec, [test_specs])`` from ``cfg.data`` (base sim + sampling defaults)."""
    d = cfg.data
    base_sim = dict(_plain(d.sim) or {})
    sampling = dict(_plain(d.sampling))

    def make(entry, where, is_test):
        entry = dict(_plain(entry) or {})
        spec = {k: v for k, v in sampling.items()}
        spec.update({k: v for k, v in entry.items() if k != "sim"})
        spec["sim"] = {**base_sim, **(entry.get("sim") or {})}
        spec.setdefault("name", where)
        if is_test and "seeds" not in entry:
            spec["seeds"] = [int(s) + int(d.test_seed_offset) for s in sampling["seeds"]]
        try:
            return ConditionSpec.from_mapping(spec, where)
        except TypeError as e:
            raise TrainConfigError(f"{where}: {e}") from e

    train_spec = make(d.train, "data.train", False)
    tests = [make(t, f"data.tests[{i}]", True) for i, t in enumerate(d.tests or [])]
    names = [t.name for t in tests]
    if len(set(names)) != len(names) or "val" in names:
        raise TrainConfigError(f"data.tests names must be unique and not 'val': {names}")
    return train_spec, tests


def graph_kwargs(cfg: DictConfig) -> dict:
    """Keyword arguments of :meth:`FCNDataset.from_spec` from ``cfg.data``."""
    d = cfg.data
    return dict(node_features=d.node_features, edge_features=d.edge_features,
                max_gap=float(d.max_gap), noise_seed=int(d.noise_seed),
                progress=bool(cfg.trainer.progress),
                extra_edge_features=tuple(d.extra_edge_features),
                overlap_scale=float(d.overlap_scale))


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
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise TrainConfigError(f"trainer.device={name!r} but CUDA is not available")
    return torch.device(name)


def atomic_save(obj, path: Path) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    torch.save(obj, tmp)
    os.replace(tmp, path)


def _atomic_text(path: Path, text: str) -> None:
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def _rng_state():
    st = {"torch": torch.get_rng_state(), "numpy": np.random.get_state(),
          "python": random.getstate()}
    if torch.cuda.is_available():
        st["cuda"] = torch.cuda.get_rng_state_all()
    return st


def _set_rng_state(st):
    torch.set_rng_state(st["torch"])
    np.random.set_state(st["numpy"])
    random.setstate(st["python"])
    if "cuda" in st and torch.cuda.is_available():
        torch.cuda.set_rng_state_all(st["cuda"])


def _loader(graphs, batch_size, shuffle, seed=0):
    from torch_geometric.loader import DataLoader

    gen = torch.Generator()
    gen.manual_seed(int(seed))
    return DataLoader(list(graphs), batch_size=batch_size, shuffle=shuffle, generator=gen)


def run_epoch(model, graphs, device, loss_fn, optimizer=None, batch_size=16, seed=0):
    """One pass; trains when ``optimizer`` is given.  Returns (mean loss per node, accuracy)."""
    train = optimizer is not None
    model.train(train)
    tot_loss, tot_nodes, accs = 0.0, 0, []
    for batch in _loader(graphs, batch_size, shuffle=train, seed=seed):
        batch = batch.to(device)
        with torch.set_grad_enabled(train):
            logits = model(batch.x, batch.edge_index, batch.edge_attr)
            loss = loss_fn(logits, batch.y)
            if train:
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
        n = batch.y.numel()
        tot_loss += float(loss.detach()) * n
        tot_nodes += n
        correct = ((logits.detach() > 0).float() == batch.y).float()
        per_graph = torch.zeros(batch.num_graphs, device=device).index_add_(
            0, batch.batch, correct)
        counts = torch.bincount(batch.batch, minlength=batch.num_graphs).clamp_min(1)
        accs.append((per_graph / counts).cpu())
    return tot_loss / max(tot_nodes, 1), float(torch.cat(accs).mean()) if accs else math.nan


@torch.no_grad()
def predict_graphs(model, graphs, device, batch_size=32):
    """List of (N_g,) bool numpy predictions, one per graph, in order."""
    model.eval()
    out = []
    for batch in _loader(graphs, batch_size, shuffle=False):
        batch = batch.to(device)
        p = (model(batch.x, batch.edge_index, batch.edge_attr) > 0).cpu().numpy()
        ptr = batch.ptr.cpu().numpy()
        out.extend(p[ptr[i]:ptr[i + 1]] for i in range(batch.num_graphs))
    return out


def evaluate_model(predict, graphs) -> dict:
    """Metrics of a predictor (callable graph -> bool array, or a list of predictions)."""
    preds = predict if isinstance(predict, list) else [predict(g) for g in graphs]
    labels = [g.y.numpy() > 0.5 for g in graphs]
    return binary_metrics(labels, preds)


def rheology_summary(graphs) -> dict:
    """Mean and standard deviation over graphs of Z_mu and the strain; eta_r as
    sigma / <shear rate> over the frames (the harmonic mean of the frames' eta_r: a frame
    caught with a momentarily negative shear rate has a negative eta_r, whose plain mean would
    mean nothing), with the standard deviation of the frames' 1/eta_r propagated to it."""
    out = {}
    for key in ("eta_r", "z_mu", "strain"):
        v = np.array([float(getattr(g, key).item()) for g in graphs if hasattr(g, key)])
        v = v[np.isfinite(v)]
        if key == "eta_r" and v.size:
            out["frames_eta_r"] = [float(x) for x in v]
            fluidity = 1.0 / v
            m = fluidity.mean()
            out[key] = float(1.0 / m) if m > 0 else None
            out[f"{key}_std"] = float(fluidity.std() / m**2) if m > 0 else None
            continue
        out[key] = float(v.mean()) if v.size else None
        out[f"{key}_std"] = float(v.std()) if v.size else None
    return out


# ---------------------------------------------------------------------------- training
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


HISTORY_FIELDS = ["epoch", "train_loss", "train_accuracy", "val_loss", "val_accuracy", "lr",
                  "epoch_time_s", "best"]


def fit(model, train_graphs, val_graphs, tcfg, out_dir: Path, seed: int, device):
    """Adam + BCEWithLogits with early stopping on validation loss; keeps the best weights.

    Writes ``history.csv``, TensorBoard events and ``checkpoints/{last,best}.pt``; resumes
    from ``tcfg.resume`` (a checkpoint path, or ``"auto"`` = this run's ``last.pt``).
    Returns a dict with the history and timing.
    """
    from hydra.utils import instantiate
    from tqdm.auto import tqdm

    ckpt_dir = out_dir / "checkpoints"
    ckpt_dir.mkdir(parents=True, exist_ok=True)
    opt_factory = instantiate(tcfg.optimizer, _partial_=True)
    optimizer = opt_factory(model.parameters())
    pos_weight = None if tcfg.pos_weight is None else torch.tensor(float(tcfg.pos_weight),
                                                                   device=device)
    loss_fn = torch.nn.BCEWithLogitsLoss(pos_weight=pos_weight)
    stopper = EarlyStopping(tcfg.patience, tcfg.min_delta)
    history, start_epoch = [], 0
    best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    resume = tcfg.resume
    if resume == "auto":
        resume = ckpt_dir / "last.pt" if (ckpt_dir / "last.pt").exists() else None
    if resume:
        resume = Path(resume)
        if not resume.is_file():
            raise TrainConfigError(f"trainer.resume={str(resume)!r}: no such checkpoint file")
        ck = torch.load(resume, map_location=device, weights_only=False)
        model.load_state_dict(ck["model"])
        optimizer.load_state_dict(ck["optimizer"])
        stopper.load_state_dict(ck["stopper"])
        best_state = ck["best_model"]
        history = ck["history"]
        start_epoch = ck["epoch"] + 1
        _set_rng_state(ck["rng"])
        log.info("resumed from %s at epoch %d", resume, start_epoch)
    writer = _tensorboard(out_dir / "tensorboard", tcfg.tensorboard)
    hist_path = out_dir / "history.csv"
    with open(hist_path, "w", newline="") as f:
        w = csv.DictWriter(f, HISTORY_FIELDS)
        w.writeheader()
        w.writerows(history)
    t0 = time.perf_counter()
    bar = tqdm(range(start_epoch, tcfg.max_epochs), desc="train", disable=not tcfg.progress,
               initial=start_epoch, total=tcfg.max_epochs, dynamic_ncols=True)
    epoch = start_epoch - 1
    for epoch in bar:
        if stopper.stop:
            break
        te = time.perf_counter()
        tr_loss, tr_acc = run_epoch(model, train_graphs, device, loss_fn, optimizer,
                                    tcfg.batch_size, seed=seed * 100003 + epoch)
        va_loss, va_acc = run_epoch(model, val_graphs, device, loss_fn, None,
                                    tcfg.eval_batch_size)
        improved = stopper.step(va_loss, epoch)
        if improved:
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        row = {"epoch": epoch, "train_loss": tr_loss, "train_accuracy": tr_acc,
               "val_loss": va_loss, "val_accuracy": va_acc,
               "lr": optimizer.param_groups[0]["lr"], "epoch_time_s": time.perf_counter() - te,
               "best": int(improved)}
        history.append(row)
        with open(hist_path, "a", newline="") as f:
            csv.DictWriter(f, HISTORY_FIELDS).writerow(row)
        if writer is not None:
            for k in ("train_loss", "val_loss"):
                writer.add_scalar(f"loss/{k[:-5]}", row[k], epoch)
            for k in ("train_accuracy", "val_accuracy"):
                writer.add_scalar(f"accuracy/{k[:-9]}", row[k], epoch)
        bar.set_postfix(loss=f"{tr_loss:.4f}", val_loss=f"{va_loss:.4f}", val_acc=f"{va_acc:.4f}")
        state = {"model": model.state_dict(), "optimizer": optimizer.state_dict(),
                 "stopper": stopper.state_dict(), "best_model": best_state, "history": history,
                 "epoch": epoch, "rng": _rng_state(), "hparams": getattr(model, "hparams", {})}
        if tcfg.checkpoint_every and (epoch + 1) % int(tcfg.checkpoint_every) == 0:
            atomic_save(state, ckpt_dir / "last.pt")
        if improved:
            atomic_save({"model": best_state, "epoch": epoch,
                         "hparams": getattr(model, "hparams", {})}, ckpt_dir / "best.pt")
        if tcfg.max_time_s and time.perf_counter() - t0 > float(tcfg.max_time_s):
            log.warning("trainer.max_time_s=%s reached at epoch %d", tcfg.max_time_s, epoch)
            break
    bar.close()
    stopped_early = stopper.stop
    if writer is not None:
        writer.close()
    model.load_state_dict(best_state)
    return {"history": history, "best_epoch": stopper.best_epoch, "best_val_loss": stopper.best,
            "epochs_run": len(history), "stopped_early": bool(stopped_early),
            "train_time_s": time.perf_counter() - t0, "last_epoch": epoch}


# ---------------------------------------------------------------------------- outputs
CSV_FIELDS = ["condition", "param", "value", "model"] + list(METRIC_NAMES)


def write_metrics(metrics: dict, out_dir: Path) -> None:
    _atomic_text(out_dir / "metrics.json", json.dumps(metrics, indent=2, sort_keys=False))
    buf = io.StringIO()
    w = csv.DictWriter(buf, CSV_FIELDS)
    w.writeheader()
    for cond, entry in metrics["conditions"].items():
        for model, m in entry["models"].items():
            w.writerow({"condition": cond, "param": entry["param"], "value": entry["value"],
                        "model": model, **{k: m[k] for k in METRIC_NAMES}})
    _atomic_text(out_dir / "metrics.csv", buf.getvalue())
    _atomic_text(out_dir / "metrics.md", metrics_markdown(metrics))


def metrics_markdown(metrics: dict, keys=("accuracy", "mcc", "f1", "balanced_accuracy",
                                          "prevalence")) -> str:
    lines = ["| condition | param | value | model | " + " | ".join(keys) + " | graphs |",
             "|---|---|---|---|" + "---|" * len(keys) + "---|"]
    for cond, entry in metrics["conditions"].items():
        for model, m in entry["models"].items():
            vals = " | ".join(f"{m[k]:.4f}" for k in keys)
            lines.append(f"| {cond} | {entry['param']} | {entry['value']} | {model} | {vals} | "
                         f"{m['n_graphs']} |")
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------------- main entry
def train(cfg: DictConfig) -> dict:
    """Sample (if needed), train, evaluate and write outputs; returns the metrics dict."""
    from hydra.utils import instantiate

    validate_config(cfg)
    if cfg.output_dir is None:
        raise TrainConfigError("output_dir is null (set it, or run through the Hydra entry point)")
    out_dir = Path(cfg.output_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    tcfg, dcfg = cfg.trainer, cfg.data
    if tcfg.num_threads:
        torch.set_num_threads(int(tcfg.num_threads))
    seed = int(cfg.seed)
    seed_everything(seed, bool(tcfg.deterministic))
    device = pick_device(str(tcfg.device))
    train_spec, test_specs = build_conditions(cfg)
    gkw = graph_kwargs(cfg)
    cache = Path(dcfg.cache_dir)
    t_data = time.perf_counter()
    try:
        full = FCNDataset.from_spec(train_spec, cache, **gkw)
        train_graphs, val_graphs = split_train_val(full, dcfg.val_fraction, dcfg.split_seed,
                                                   dcfg.split_by)
        tests, skipped = [], {}
        for s in test_specs:
            ds = FCNDataset.from_spec(s, cache, allow_empty=True, **gkw)
            if len(ds) == 0:  # e.g. every run of the condition shear-jammed before a frame
                skipped[s.name] = "no frames (the runs shear-jammed before the first frame)"
                log.warning("test condition %r skipped: %s", s.name, skipped[s.name])
            else:
                tests.append((s, ds))
    except (ValueError, KeyError) as e:  # DatasetConfigError, ConfigError, sampler errors
        if isinstance(e, DatasetConfigError | TrainConfigError):
            raise
        raise TrainConfigError(f"building the datasets failed: {e}") from e
    data_time = time.perf_counter() - t_data
    log.info("data: %d train / %d val graphs, %d test sets (%.1f s)", len(train_graphs),
             len(val_graphs), len(tests), data_time)

    g0 = train_graphs[0]
    # re-seed so the weights do not depend on how much randomness data loading used
    seed_everything(seed, bool(tcfg.deterministic))
    model = instantiate(cfg.model, node_dim=int(g0.x.shape[1]),
                        edge_dim=int(g0.edge_attr.shape[1])).to(device)
    if getattr(model, "standardize", False):
        model.fit_scaler(train_graphs)
        model.to(device)
    fit_info = fit(model, train_graphs, val_graphs, tcfg, out_dir, seed, device)

    # ---- evaluation: DeepGCN and baselines on validation and every test set
    baselines = make_baselines(list(cfg.baselines), train_graphs)
    conds = [("val", train_spec, val_graphs)] + [(s.name, s, ds.graphs) for s, ds in tests]
    metrics = {"conditions": {}, "skipped": skipped}
    predictions = {}
    t_inf = 0.0
    n_inf = 0
    for name, spec, graphs in conds:
        t = time.perf_counter()
        preds = predict_graphs(model, graphs, device, tcfg.eval_batch_size)
        t_inf += time.perf_counter() - t
        n_inf += len(graphs)
        entry = {"param": spec.param if name != "val" else train_spec.param,
                 "value": spec.value if name != "val" else train_spec.value,
                 "models": {"deepgcn": evaluate_model(preds, graphs)}}
        predictions[name] = {"deepgcn": preds}
        for bname, b in baselines.items():
            bp = [b.predict(g) for g in graphs]
            entry["models"][bname] = evaluate_model(bp, graphs)
            predictions[name][bname] = bp
        entry["rheology"] = rheology_summary(graphs)
        metrics["conditions"][name] = entry
    metrics["training"] = {k: v for k, v in fit_info.items() if k != "history"}
    metrics["training"].update(
        n_train=len(train_graphs), n_val=len(val_graphs), data_time_s=data_time,
        inference_graphs_per_s=n_inf / t_inf if t_inf > 0 else None, device=str(device),
        n_parameters=int(sum(p.numel() for p in model.parameters())))
    write_metrics(metrics, out_dir)
    _atomic_text(out_dir / "baselines.json", json.dumps(
        {n: b.describe() for n, b in baselines.items() if hasattr(b, "describe")}, indent=2))
    if cfg.plots:
        from fcn_gnn import plots

        plots.make_all(out_dir / "plots", fit_info["history"], metrics,
                       {name: graphs for name, _, graphs in conds}, predictions)
    summary = {c: {m: round(v["accuracy"], 4) for m, v in e["models"].items()}
               for c, e in metrics["conditions"].items()}
    log.info("accuracy per condition and model: %s", json.dumps(summary))
    return {"metrics": metrics, "output_dir": str(out_dir), **metrics["training"]}


def _task(cfg: DictConfig):
    """The Hydra task: fills ``output_dir`` from Hydra's run dir and calls :func:`train`."""
    from hydra.core.hydra_config import HydraConfig

    if cfg.output_dir is None:
        OmegaConf.set_struct(cfg, False)
        cfg.output_dir = HydraConfig.get().runtime.output_dir
        OmegaConf.set_struct(cfg, True)
    result = train(cfg)
    return result["best_val_loss"]


def main():
    """Console entry point (``python -m fcn_gnn.train``)."""
    import hydra

    conf = str(Path(__file__).resolve().parents[1] / "conf")
    return hydra.main(version_base="1.3", config_path=conf, config_name="train")(_task)()


if __name__ == "__main__":
    # run the functions of the importable module, not of ``__main__``: launchers that pickle
    # the task (joblib, submitit) can then refer to it by name
    from fcn_gnn import train as _module

    _module.main()
