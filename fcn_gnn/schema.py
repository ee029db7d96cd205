"""The one schema of the trainer's config: dataclasses registered with Hydra's ConfigStore.

``fcn_gnn/conf/train.yaml`` starts from the schema node ``train_schema`` (its defaults list), so Hydra
checks keys and types while it composes; :func:`validate` checks a config built any other way
(a hand-made ``DictConfig``, a test that edits a composed one) against the same dataclasses and
turns OmegaConf's errors into :class:`TrainConfigError` / :class:`DatasetConfigError` naming
the key, the value and what is allowed.  The key sets are the dataclasses' fields: nothing
else lists them.

``model`` and ``trainer.optimizer`` are ``_target_`` nodes checked by the class they
instantiate (``DeepGCN`` and ``torch.optim.*`` reject unknown arguments themselves).

The ``data`` node becomes :class:`fcn_gnn.conditions.Condition` values
(:func:`fcn_gnn.conditions.build_conditions`) and graph-builder arguments
(:func:`fcn_gnn.dataset.graph_kwargs`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from typing import Any

from hydra.core.config_store import ConfigStore
from omegaconf import DictConfig, ListConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException

from fcn_gnn.baselines import BASELINES
from fcn_gnn.conditions import MAPPING_KEYS, DatasetConfigError

__all__ = ["TrainConfig", "DataConfig", "TrainerConfig", "SamplingConfig", "ConditionConfig",
           "TrainConfigError", "register", "validate"]


class TrainConfigError(ValueError):
    """A training config value is invalid (names the key, the value and what is allowed)."""


# ---------------------------------------------------------------------------- schema
@dataclass
class SamplingConfig:
    """How conditions are sampled (``fcn_gnn.sample.ensure_dataset``); a condition may
    override any of these."""

    mode: str = "steady"
    n_frames: int = 20
    seeds: list[int] = field(default_factory=lambda: list(range(20)))
    mode_kwargs: dict[str, Any] = field(default_factory=dict)
    noise_sigma: Any = 0.0  # a number, or a list the graphs cycle through


@dataclass
class ConditionConfig:
    """One training or test condition: ``sim`` overrides ``data.sim``; a null field takes the
    value of ``data.sampling`` (test seeds: the training seeds + ``data.test_seed_offset``)."""

    name: str | None = None
    param: str | None = None
    value: Any = None
    sim: dict[str, Any] = field(default_factory=dict)
    mode: str | None = None
    n_frames: int | None = None
    seeds: list[int] | None = None
    mode_kwargs: dict[str, Any] | None = None
    noise_sigma: Any = None


# a condition entry's keys are those of the one condition spec (fcn_gnn.conditions)
if {f.name for f in dataclasses.fields(ConditionConfig)} != set(MAPPING_KEYS):  # pragma: no cover
    raise RuntimeError(f"ConditionConfig's fields must be fcn_gnn.conditions.MAPPING_KEYS "
                       f"{list(MAPPING_KEYS)}")


@dataclass
class DataConfig:
    cache_dir: str = "data/cache"
    node_features: str = "radius"
    edge_features: str = "paper"
    extra_edge_features: list[str] = field(default_factory=list)
    overlap_scale: float = 1.0e-3
    max_gap: float = 0.5
    val_fraction: float = 0.2
    split_by: str = "run"
    split_seed: int = 0
    noise_seed: int = 0
    #: add the half-turn of every training graph (fcn_gnn.dataset.half_turn_data; a symmetry
    #: of simple shear: the labels carry over) to the training split, not to validation
    half_turn_augment: bool = False
    #: a cached run file that fails its checks: "raise" (stop, naming it) or "regenerate"
    #: (move it aside to ``*.corrupt`` and sample it again); not part of a job's config hash
    on_corrupt: str = "raise"
    test_seed_offset: int = 1000
    sim: dict[str, Any] = field(default_factory=dict)
    sampling: SamplingConfig = field(default_factory=SamplingConfig)
    train: ConditionConfig = field(default_factory=lambda: ConditionConfig(name="train"))
    tests: list[ConditionConfig] = field(default_factory=list)


@dataclass
class TrainerConfig:
    max_epochs: int = 300
    patience: int = 15
    min_delta: float = 0.0
    optimizer: dict[str, Any] = field(
        default_factory=lambda: {"_target_": "torch.optim.Adam", "lr": 0.005})
    #: learning-rate schedule: {} (constant rate), or a ``_target_`` node of a
    #: ``torch.optim.lr_scheduler`` class built on the optimizer and stepped once per epoch
    #: (``ReduceLROnPlateau`` on the validation loss), e.g.
    #: ``++trainer.scheduler={_target_:torch.optim.lr_scheduler.CosineAnnealingLR,T_max:40}``
    #: (``++``: the keys of a schedule are not in the schema)
    scheduler: dict[str, Any] = field(default_factory=dict)
    batch_size: int = 16
    eval_batch_size: int = 8
    device: str = "auto"
    deterministic: bool = True
    num_threads: int | None = None
    progress: bool = True
    checkpoint_every: int = 1
    resume: str | None = None
    tensorboard: bool = True
    pos_weight: float | None = None
    max_time_s: float | None = None


@dataclass
class TrainConfig:
    data: DataConfig = field(default_factory=DataConfig)
    model: dict[str, Any] = field(default_factory=dict)
    trainer: TrainerConfig = field(default_factory=TrainerConfig)
    task_name: str = "train"
    exp_name: str = "default"
    notes: str | None = None
    seed: int = 0
    output_dir: str | None = None
    baselines: list[str] = field(default_factory=lambda: ["gap_exact", "gap_fitted",
                                                          "majority"])
    plots: bool = True
    #: also write the trained model as a predictor folder (fcn_gnn.predict.save_model)
    save_model: bool = True


def register() -> None:
    """Register the schema with Hydra's ConfigStore (``train_schema``, and one node per
    group: ``data/schema``, ``trainer/schema``)."""
    cs = ConfigStore.instance()
    cs.store(name="train_schema", node=TrainConfig)
    cs.store(group="data", name="schema", node=DataConfig)
    cs.store(group="trainer", name="schema", node=TrainerConfig)


# ---------------------------------------------------------------------------- validation
_SECTIONS = {TrainConfig: "<root>", DataConfig: "data", TrainerConfig: "trainer",
             SamplingConfig: "data.sampling"}


def _fields(cls) -> list[str]:
    return sorted(f.name for f in dataclasses.fields(cls))


def _condition_key_error(raw: dict) -> DatasetConfigError | None:
    allowed = _fields(ConditionConfig)
    data = raw.get("data") or {}
    entries = [("data.train", data.get("train"))]
    entries += [(f"data.tests[{i}]", t) for i, t in enumerate(data.get("tests") or [])]
    for where, entry in entries:
        if isinstance(entry, dict):
            unknown = sorted(set(entry) - set(allowed))
            if unknown:
                return DatasetConfigError(f"{where}: unknown key(s) {unknown}; allowed: {allowed}")
    return None


def validate(cfg) -> DictConfig:
    """``cfg`` merged onto the schema (a typed ``DictConfig``), with every value checked;
    raises :class:`TrainConfigError` (or :class:`DatasetConfigError` for a condition)."""
    raw = OmegaConf.to_container(cfg, resolve=True) if isinstance(cfg, (DictConfig, ListConfig)) \
        else dict(cfg)
    raw.pop("hydra", None)
    try:
        out = OmegaConf.merge(OmegaConf.structured(TrainConfig), raw)
    except OmegaConfBaseException as e:
        obj = getattr(e, "object_type", None)
        if obj is ConditionConfig:
            err = _condition_key_error(raw)
            if err is not None:
                raise err from e
        key = getattr(e, "full_key", None) or getattr(e, "key", None) or "?"
        where = _SECTIONS.get(obj, str(key).rsplit(".", 1)[0] if "." in str(key) else "<root>")
        allowed = f"; allowed in {where}: {_fields(obj)}" if obj in _SECTIONS else ""
        first = str(e).splitlines()[0]
        raise TrainConfigError(f"config key {key!r}: {first}{allowed}") from e
    _check_values(out)
    return out


def _check_values(cfg: DictConfig) -> None:
    t = cfg.trainer
    for key, lo in (("max_epochs", 1), ("patience", 1), ("batch_size", 1),
                    ("eval_batch_size", 1)):
        if t[key] < lo:
            raise TrainConfigError(f"trainer.{key}={t[key]!r} is invalid: must be an integer "
                                   f">= {lo}")
    if t.device not in ("auto", "cpu", "cuda") and not str(t.device).startswith("cuda:"):
        raise TrainConfigError(
            f"trainer.device={t.device!r} is invalid: allowed 'auto', 'cpu', 'cuda', 'cuda:N'")
    if t.num_threads is not None and t.num_threads < 1:
        raise TrainConfigError(f"trainer.num_threads={t.num_threads!r} is invalid: null or >= 1")
    if "_target_" not in cfg.model:
        raise TrainConfigError("model._target_ is missing (e.g. fcn_gnn.model.DeepGCN)")
    if "_target_" not in t.optimizer:
        raise TrainConfigError("trainer.optimizer._target_ is missing (e.g. torch.optim.Adam)")
    if t.scheduler and "_target_" not in t.scheduler:
        raise TrainConfigError(f"trainer.scheduler={_plain(t.scheduler)!r} has no _target_ "
                               "(e.g. torch.optim.lr_scheduler.CosineAnnealingLR); {} keeps the "
                               "learning rate constant")
    for b in cfg.baselines:
        if b not in BASELINES:
            raise TrainConfigError(f"baselines entry {b!r} is invalid: allowed {sorted(BASELINES)}")


def _plain(node):
    return OmegaConf.to_container(node, resolve=True) if isinstance(
        node, (DictConfig, ListConfig)) else node
