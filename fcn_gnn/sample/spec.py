"""What to sample, besides the simulation config: the sampling modes and their parameters.

:class:`SamplingSpec` is the one place of the sampling parameters and their defaults (the
modes are described in :mod:`fcn_gnn.sample`); :func:`make_spec` builds one from the keyword
arguments of :func:`fcn_gnn.sample.ensure_dataset`.  Strains are in strain units; every
strain parameter of a mode is a whole multiple of ``rheology_interval``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from fcn_common.values import as_int, as_real
from fcn_gnn.episodes import Protocol
from fcn_gnn.keys import SPEC_FLOATS, float_fields

__all__ = ["DEFAULTS", "MODES", "MODE_KWARGS", "SamplingSpec", "make_spec", "start_seed"]

MODES = ("steady", "transient", "strains", "episode", "arrest")
#: the parameters of each mode (besides mode and n_frames): what its cache key holds
MODE_KWARGS = {
    "steady": ("warmup_strain", "frame_interval", "rheology_interval"),
    "transient": ("target_strain", "rheology_interval"),
    "strains": ("strains", "frames_after", "steady_from", "frame_interval",
                "rheology_interval"),
    "episode": ("warmup_strain", "frame_interval", "rheology_interval", "protocol"),
    "arrest": ("max_strain", "rheology_interval"),
}


@dataclass(frozen=True)
class SamplingSpec:
    """What to sample (everything but the simulation config); validated.

    The one place of the sampling parameters and their defaults: :func:`sample_run`,
    :func:`ensure_dataset` and the command line's schema (:class:`SampleConfig`) take theirs
    from these fields.
    """

    mode: str
    n_frames: int
    warmup_strain: float = 1.0
    frame_interval: float = 0.05
    target_strain: float = 0.04
    rheology_interval: float = 0.01
    strains: tuple = ()
    frames_after: int = 0
    steady_from: float = 1.0
    #: episode mode: a :class:`fcn_gnn.episodes.Protocol` (or a mapping of its fields, or None
    #: for a constant stress at the config's); stored as a Protocol
    protocol: Any = None
    #: arrest mode: strain after which a start that has not arrested counts as flowing
    max_strain: float = 3.0

    def __post_init__(self):
        if self.mode not in MODES:
            raise ValueError(f"mode={self.mode!r} is not supported; allowed: {list(MODES)}")
        n = as_int(self.n_frames)
        if n is None or n < 1:
            raise ValueError(f"n_frames={self.n_frames!r} is invalid: must be an integer >= 1")
        object.__setattr__(self, "n_frames", n)
        for name, lo_open in (("rheology_interval", True), ("frame_interval", True),
                              ("target_strain", True), ("warmup_strain", False),
                              ("max_strain", True)):
            v = getattr(self, name)
            x = as_real(v)
            if x is None or not math.isfinite(x) or x < 0 or (lo_open and x == 0):
                raise ValueError(f"{name}={v!r} is invalid: must be a finite number "
                                 f"{'> 0' if lo_open else '>= 0'}")
            object.__setattr__(self, name, x)
        if self.mode in ("steady", "episode"):
            self.increments("frame_interval")
            self.increments("warmup_strain")
        if self.mode == "strains":
            self._check_strains()
        if self.mode == "arrest":
            self.increments("max_strain")
            if self.n_frames != 1:
                raise ValueError(f"n_frames={self.n_frames!r} is invalid for mode='arrest': one "
                                 "start per run (the packing of the run seed) writes at most "
                                 "one frame; allowed: 1 (more starts = more seeds)")
        if self.mode == "episode":
            object.__setattr__(self, "protocol", Protocol.from_value(self.protocol))
        elif self.protocol is not None:
            raise ValueError(f"protocol={self.protocol!r} is only used by mode='episode' "
                             f"(mode={self.mode!r})")

    def _check_strains(self):
        try:
            st = tuple(as_real(x) for x in self.strains)
        except TypeError:
            st = (None,)
        if None in st:
            raise ValueError(f"strains={self.strains!r} is invalid: a list of numbers")
        object.__setattr__(self, "strains", st)
        if not st or any(not math.isfinite(x) or x <= 0 for x in st) or list(st) != sorted(
                set(st)):
            raise ValueError(f"strains={list(self.strains)!r} is invalid: a non-empty, "
                             "increasing list of distinct finite strains > 0")
        fa = as_int(self.frames_after)
        if fa is None or fa < 0:
            raise ValueError(f"frames_after={self.frames_after!r} is invalid: must be an "
                             "integer >= 0")
        v = as_real(self.steady_from)
        if v is None or not math.isfinite(v):
            raise ValueError(f"steady_from={self.steady_from!r} is invalid: must be a finite "
                             "number")
        object.__setattr__(self, "frames_after", fa)
        object.__setattr__(self, "steady_from", v)
        self.strain_increments()
        if fa:
            self.increments("frame_interval")

    def strain_increments(self) -> list[int]:
        """strains mode: each listed strain as a whole number of rheology intervals."""
        out = []
        for x in self.strains:
            k = round(x / self.rheology_interval)
            if k < 1 or abs(k * self.rheology_interval - x) > 1e-9 * max(1.0, x):
                raise ValueError(f"strains entry {x!r} must be a whole multiple (>= 1) of "
                                 f"rheology_interval={self.rheology_interval!r}")
            out.append(int(k))
        return out

    def record_increments(self) -> list[tuple[int, float]]:
        """strains mode: (increment, listed strain it belongs to) of every frame of a start."""
        out = []
        per = self.increments("frame_interval") if self.frames_after else 0
        for k, x in zip(self.strain_increments(), self.strains, strict=True):
            out.append((k, x))
            if x >= self.steady_from:
                out.extend((k + j * per, x) for j in range(1, int(self.frames_after) + 1))
        return sorted(out)

    def increments(self, name) -> int:
        """``name`` (a strain) as a whole number of rheology intervals; error otherwise."""
        v = getattr(self, name)
        k = round(v / self.rheology_interval)
        if abs(k * self.rheology_interval - v) > 1e-9 * max(1.0, v) or (name != "warmup_strain"
                                                                       and k < 1):
            raise ValueError(
                f"{name}={v!r} must be a whole multiple (>= 1) of rheology_interval="
                f"{self.rheology_interval!r}")
        return int(k)

    def relevant(self) -> dict:
        """The parameters that determine the data of this mode (hashed into the cache key)."""
        d = {"mode": self.mode, "n_frames": int(self.n_frames)}
        for k in MODE_KWARGS[self.mode]:
            v = getattr(self, k)
            if k == "protocol":
                d[k] = v.to_dict()
                continue
            d[k] = ([float(x) for x in v] if k == "strains" else int(v) if k == "frames_after"
                    else float(v))
        return d


#: the sampling parameters besides mode and n_frames, with their defaults (SamplingSpec's)
DEFAULTS = {f.name: f.default for f in dataclasses.fields(SamplingSpec)
             if f.name not in ("mode", "n_frames")}


def start_seed(seed: int, k: int) -> int:
    """Packing seed of transient start ``k`` of a run with config seed ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(k)]).generate_state(1, dtype=np.uint32)[0])


def make_spec(mode, n_frames, kwargs) -> SamplingSpec:
    """The validated :class:`SamplingSpec` of ``mode``, ``n_frames`` and the mode's parameters
    ``kwargs`` (the others at their defaults); TypeError names an unknown parameter."""
    unknown = sorted(set(kwargs) - set(DEFAULTS))
    if unknown:
        raise TypeError(f"unknown sampling argument(s) {unknown}; allowed: {sorted(DEFAULTS)}")
    return SamplingSpec(mode=mode, n_frames=int(n_frames), **{**DEFAULTS, **kwargs})


# the cache keys canonicalise these parameters (fcn_gnn.keys.canonical_mode_kwargs)
if float_fields(SamplingSpec) != SPEC_FLOATS:  # pragma: no cover - a new float parameter
    raise RuntimeError(f"fcn_gnn.keys.SPEC_FLOATS={sorted(SPEC_FLOATS)} must list the float "
                       f"parameters of SamplingSpec: {sorted(float_fields(SamplingSpec))}")
