"""The one condition spec: a simulated state point, how it is sampled and which starts it has.

A :class:`Condition` is what the studies (:mod:`fcn_gnn.studies`, :mod:`fcn_gnn.beyond_specs`)
list in their grids and what a training config's ``data.train`` / ``data.tests`` entries
become (:func:`build_conditions`): ``sim`` (:class:`fcn_env.SimConfig` fields but the seed),
``sampling`` (the arguments of :func:`fcn_gnn.sample.ensure_dataset`: ``mode``, ``n_frames``
and the mode's parameters) and ``seeds`` (the run seeds = packing seeds of its independent
starts).  The cache key of its data (:meth:`Condition.data_key`) follows from ``sim`` and
``sampling``; ``study``, ``role``, ``select``, ``noise_sigma``, ``param`` and ``value`` say how
the condition is used and labelled, and are not part of its data.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from omegaconf import DictConfig, ListConfig, OmegaConf

from fcn_common.values import as_int, is_real
from fcn_env.config import ConfigError, SimConfig
from fcn_gnn.sample import sampling_key

__all__ = ["MAPPING_KEYS", "TRAIN_MODES", "Condition", "DatasetConfigError", "build_conditions"]

#: sampler modes a training config's condition may use
TRAIN_MODES = ("steady", "transient", "episode")

#: the keys of a condition in a training config (``data.train``, ``data.tests[i]``), in order
MAPPING_KEYS = ("name", "sim", "mode", "n_frames", "seeds", "mode_kwargs", "noise_sigma",
                "param", "value")
_MAPPING_DEFAULTS = {"mode": "steady", "n_frames": 10, "seeds": [0], "mode_kwargs": {},
                     "noise_sigma": 0.0, "param": None, "value": None}


class DatasetConfigError(ValueError):
    """A data configuration value is invalid (names the key, value and what is allowed)."""


@dataclass(frozen=True)
class Condition:
    """One condition (module docstring).  ``study`` and ``role`` (``"train"`` | ``"test"``)
    place it in a study; ``select`` picks frames of its runs (``{}`` = all; strains mode:
    ``{"strain": x, "window": w}`` = frames with ``x - 1e-6 <= strain <= x + w + 1e-6``);
    ``noise_sigma`` is the positional noise of its graphs (units of a; a list: the graphs cycle
    through it); ``param`` / ``value`` label it in training tables (e.g. ``phi`` / ``0.80``)."""

    study: str
    role: str
    name: str
    sim: dict
    sampling: dict
    seeds: tuple
    select: dict = field(default_factory=dict)
    noise_sigma: float | list = 0.0
    param: str | None = None
    value: float | None = None

    # ------------------------------------------------------------------ the sampling
    @property
    def mode(self) -> str:
        return self.sampling["mode"]

    @property
    def n_frames(self) -> int:
        return self.sampling["n_frames"]

    @property
    def mode_kwargs(self) -> dict:
        """The mode's parameters (``sampling`` without ``mode`` and ``n_frames``)."""
        return {k: v for k, v in self.sampling.items() if k not in ("mode", "n_frames")}

    def sim_config(self, seed: int = 0) -> SimConfig:
        """The condition's :class:`SimConfig` with run seed ``seed``; a bad field raises
        :class:`DatasetConfigError` naming the condition."""
        sim = {k: v for k, v in self.sim.items() if k != "seed"}
        try:
            return SimConfig.from_dict({**sim, "seed": int(seed)})
        except ConfigError as e:
            raise DatasetConfigError(f"condition {self.name!r}: {e}") from e

    def data_key(self) -> str:
        """Cache key of the condition's data (:func:`fcn_gnn.sample.sampling_key`)."""
        return sampling_key(self.sim_config(), self.mode, self.n_frames, **self.mode_kwargs)

    # ------------------------------------------------------------------ its use
    @property
    def sigmas(self) -> list:
        """``noise_sigma`` as a list of floats."""
        ns = self.noise_sigma
        return [float(s) for s in ns] if isinstance(ns, (list, tuple)) else [float(ns)]

    @property
    def n_graphs(self) -> int:
        """Frames of the condition (steady: frames per start; transient: starts per run;
        strains: starts x frames per start at the selected strain)."""
        per = 1
        if self.sampling.get("mode") == "strains" and self.select:
            if self.select["strain"] >= self.sampling.get("steady_from", 1.0):
                per += int(self.sampling.get("frames_after", 0))
        return self.sampling["n_frames"] * len(self.seeds) * per

    def params(self, study_param: str) -> dict:
        """Every parameter of the condition as the study tables report it: ``phi``,
        ``stress``, ``mu_s``, ``mu_r`` always, ``strain`` in the strain study (the training
        frames' strain, or the test frames' selected strain), ``noise_sigma`` where set."""
        out = {k: float(self.sim[k]) for k in ("phi", "stress", "mu_s", "mu_r")}
        if study_param == "strain":
            out["strain"] = float(self.select["strain"] if self.select
                                  else self.sampling.get("target_strain"))
        if self.sampling.get("noise_sigma"):
            out["noise_sigma"] = float(self.sampling["noise_sigma"])
        return out

    @property
    def arrested(self) -> bool:
        """A condition of arrested starts (sampler mode ``arrest``): its frames are shear-jammed
        states, its rows ``state: "arrested"``."""
        return self.sampling.get("mode") == "arrest"

    # ------------------------------------------------------------------ from a config
    @classmethod
    def from_mapping(cls, d, where: str = "data", role: str = "") -> Condition:
        """A condition from a training config's entry (keys :data:`MAPPING_KEYS`; ``mode``,
        ``n_frames``, ``seeds``, ``mode_kwargs`` as :func:`fcn_gnn.sample.ensure_dataset`
        takes them), validated; errors name ``where``."""
        d = dict(d)
        unknown = sorted(set(d) - set(MAPPING_KEYS))
        if unknown:
            raise DatasetConfigError(f"{where}: unknown key(s) {unknown}; allowed: "
                                     f"{list(MAPPING_KEYS)}")
        if "name" not in d:
            raise DatasetConfigError(f"{where}: missing key 'name'")
        if "sim" not in d:
            raise DatasetConfigError(f"{where}: missing key 'sim'")
        d = {**_MAPPING_DEFAULTS, **d}
        _check_entry(d, where)
        return cls(study="", role=role, name=d["name"], sim=d["sim"],
                   sampling={"mode": d["mode"], "n_frames": d["n_frames"], **d["mode_kwargs"]},
                   seeds=d["seeds"], noise_sigma=d["noise_sigma"], param=d["param"],
                   value=d["value"])


def _check_entry(d: dict, where: str) -> None:
    if d["mode"] not in TRAIN_MODES:
        raise DatasetConfigError(
            f"{where}.mode={d['mode']!r} is invalid: allowed {list(TRAIN_MODES)}")
    n = d["n_frames"]
    if as_int(n) is None or n < 1:
        raise DatasetConfigError(f"{where}.n_frames={n!r} is invalid: must be an integer >= 1")
    seeds = list(d["seeds"])
    if not seeds or any(as_int(s) is None or s < 0 for s in seeds):
        raise DatasetConfigError(
            f"{where}.seeds={d['seeds']!r} is invalid: a non-empty list of integers >= 0")
    if len(set(seeds)) != len(seeds):
        raise DatasetConfigError(f"{where}.seeds={d['seeds']!r} has duplicates")
    ns = d["noise_sigma"]
    for s in ns if isinstance(ns, (list, tuple)) else [ns]:
        if not is_real(s) or not s >= 0:
            raise DatasetConfigError(
                f"{where}.noise_sigma={ns!r} is invalid: numbers >= 0")


def _plain(node):
    return OmegaConf.to_container(node, resolve=True) if isinstance(
        node, (DictConfig, ListConfig)) else node


def build_conditions(cfg) -> tuple[Condition, list[Condition]]:
    """``(training condition, [test conditions])`` of a validated training config's ``data``
    node (its ``sim`` under each entry's, its ``sampling`` defaults under each entry's; test
    seeds default to the training seeds + ``data.test_seed_offset``)."""
    d = cfg.data
    base_sim = dict(_plain(d.sim) or {})
    sampling = dict(_plain(d.sampling))

    def make(entry, where, role):
        entry = {k: v for k, v in dict(_plain(entry) or {}).items() if v is not None}
        spec = dict(sampling)
        spec.update({k: v for k, v in entry.items() if k != "sim"})
        spec["sim"] = {**base_sim, **(entry.get("sim") or {})}
        spec.setdefault("name", where)
        if role == "test" and "seeds" not in entry:
            spec["seeds"] = [int(s) + int(d.test_seed_offset) for s in sampling["seeds"]]
        return Condition.from_mapping(spec, where, role=role)

    train = make(d.train, "data.train", "train")
    tests = [make(t, f"data.tests[{i}]", "test") for i, t in enumerate(d.tests or [])]
    names = [t.name for t in tests]
    if len(set(names)) != len(names) or "val" in names:
        raise DatasetConfigError(f"data.tests names must be unique and not 'val': {names}")
    return train, tests
