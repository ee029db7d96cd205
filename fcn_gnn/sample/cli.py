"""The sampler's command line: ``python -m fcn_gnn.sample [overrides]`` (Hydra).

``fcn_gnn/conf/sample.yaml`` starts from the structured config :data:`SampleConfig` (registered as
``sample_schema``), whose sampling keys and defaults are
:class:`fcn_gnn.sample.spec.SamplingSpec`'s; presets in ``fcn_gnn/conf/sim/``::

    python -m fcn_gnn.sample sim=phi_sigma sim.phi=0.76 n_frames=400 seeds=0
    python -m fcn_gnn.sample -m sim=strain mode=transient target_strain=0.04 seeds=0,1
    python -m fcn_gnn.sample -m hydra/launcher=joblib sim.phi=0.70,0.76,0.80
    python -m fcn_gnn.sample mode=episode protocol.kind=step protocol.stress_after=50 \
        protocol.step_strain=0.2 warmup_strain=0.1 frame_interval=0.02 n_frames=20
"""

from __future__ import annotations

import dataclasses
import typing
from typing import Any

import hydra
from hydra.core.config_store import ConfigStore
from hydra.utils import to_absolute_path
from omegaconf import OmegaConf

from fcn_env.config import SimConfig
from fcn_gnn import CONF_DIR
from fcn_gnn.episodes import Protocol
from fcn_gnn.sample.cache import ensure_dataset
from fcn_gnn.sample.spec import DEFAULTS, SamplingSpec

__all__ = ["ProtocolConfig", "SampleConfig", "main", "register", "run"]


def _schema_class(name: str, spec: list, doc: str):
    cls = dataclasses.make_dataclass(name, spec)
    cls.__module__, cls.__qualname__, cls.__doc__ = __name__, name, doc  # picklable by name
    return cls


def _fields_of(cls, types=None, factories=None) -> list:
    """``(name, type, field)`` of every field of ``cls`` with its default (``types`` and
    ``factories`` replace some), for a mutable copy Hydra can override."""
    hints = typing.get_type_hints(cls)
    types, factories = dict(types or {}), dict(factories or {})
    out = []
    for f in dataclasses.fields(cls):
        if f.name in factories:
            out.append((f.name, types.get(f.name, hints[f.name]),
                        dataclasses.field(default_factory=factories[f.name])))
        elif f.default is not dataclasses.MISSING:
            out.append((f.name, types.get(f.name, hints[f.name]),
                        dataclasses.field(default=f.default)))
    return out


#: schema of the command line's ``protocol`` node: the fields of
#: :class:`fcn_gnn.episodes.Protocol` with its defaults (a mutable copy: Protocol is frozen)
ProtocolConfig = _schema_class("ProtocolConfig", _fields_of(Protocol),
                               "The fields of fcn_gnn.episodes.Protocol, overridable by Hydra.")

_MISSING = "???"  # omegaconf.MISSING: the value comes from fcn_gnn/conf/sample.yaml
#: the structured config of ``python -m fcn_gnn.sample`` (``fcn_gnn/conf/sample.yaml`` starts from it,
#: registered as ``sample_schema``): the command line's own keys (values in the YAML), then
#: every :class:`SamplingSpec` parameter with SamplingSpec's default (the only place of
#: those), then ``protocol``; Hydra checks keys and types while it composes.
SampleConfig = _schema_class("SampleConfig", [
    ("sim", dict[str, Any], dataclasses.field(default_factory=dict)),
    ("mode", str, dataclasses.field(default=_MISSING)),
    ("n_frames", int, dataclasses.field(default=_MISSING)),
    ("seeds", Any, dataclasses.field(default=_MISSING)),
    ("cache_dir", str, dataclasses.field(default=_MISSING)),
    ("progress", bool, dataclasses.field(default=_MISSING)),
    ("on_corrupt", str, dataclasses.field(default=_MISSING)),
    ("verify", str, dataclasses.field(default=_MISSING)),
    ("checkpoint_seconds", float, dataclasses.field(default=_MISSING)),
    *_fields_of(SamplingSpec, types={"strains": list[float], "protocol": ProtocolConfig},
                factories={"strains": list, "protocol": ProtocolConfig}),
], "Structured config of python -m fcn_gnn.sample (see the module comment above).")


def register() -> None:
    """Register :data:`SampleConfig` with Hydra's ConfigStore as ``sample_schema``."""
    ConfigStore.instance().store(name="sample_schema", node=SampleConfig)


register()


def run(cfg) -> list[str]:
    """Sample what the composed config ``cfg`` asks for; print and return the run paths."""
    sim = OmegaConf.to_container(cfg.sim, resolve=True)
    sim_config = SimConfig.from_dict(sim)
    seeds = OmegaConf.to_container(cfg.seeds) if OmegaConf.is_list(cfg.seeds) else cfg.seeds
    kw = {k: OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k])
          else cfg[k] for k in DEFAULTS}
    kw["protocol"] = {k: v for k, v in kw["protocol"].items() if v is not None}
    if cfg.mode != "episode":
        if kw["protocol"] != {"kind": "constant"}:
            raise ValueError(f"protocol={kw['protocol']} is only used with mode=episode "
                             f"(mode={cfg.mode})")
        kw["protocol"] = None
    paths = ensure_dataset(
        sim_config, cfg.mode, cfg.n_frames, seeds, to_absolute_path(str(cfg.cache_dir)),
        progress=bool(cfg.progress), on_corrupt=cfg.on_corrupt, verify=cfg.verify,
        checkpoint_seconds=float(cfg.checkpoint_seconds), **kw)
    for p in paths:
        print(p)
    return [str(p) for p in paths]


def main():
    """``python -m fcn_gnn.sample [overrides]``: Hydra composes ``fcn_gnn/conf/sample.yaml``."""
    conf_dir = str(CONF_DIR)
    hydra.main(version_base="1.3", config_path=conf_dir, config_name="sample")(run)()
