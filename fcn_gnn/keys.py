"""Stable content hashes: the cache keys of sampled data and the hashes of job configs.

One hash function, :func:`content_digest` (the first 16 hex digits of the SHA-256 of the
content as sorted-key JSON), serves the sampler's cache keys (``data/cache/<key>/``,
:func:`fcn_gnn.sample.sampling_key`) and the config hashes of the study and beyond jobs.  Its
inputs are canonical: an integer in a field typed float hashes as that float
(:func:`canonical_sim`, :func:`canonical_mode_kwargs`), and a simulation config enters a cache
key without the fields that cannot change its data (:func:`config_content`):

* fields at their legacy value (:data:`KEY_LEGACY_VALUES`): a SimConfig field added after
  dataset format 2 whose value reproduces the data made before the field existed, so those
  data keep their key;
* fields that are inert in that config (:data:`KEY_INERT_FIELDS`), e.g. the rolling springs
  at ``mu_r = 0``.

Changing anything here changes keys, which orphans cached data and makes finished jobs stale:
``tests/test_sampler.py`` pins digests (the default condition's key is ``744d52059b7fb95b``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import numbers
import typing

import numpy as np

from fcn_env.config import LEGACY_VALUES, SimConfig

__all__ = ["KEY_INERT_FIELDS", "KEY_LEGACY_VALUES", "canonical_mode_kwargs", "canonical_sim",
           "config_content", "content_digest", "float_fields", "same_config"]


def content_digest(content) -> str:
    """The 16-hex-digit SHA-256 of ``content`` as sorted-key JSON: the cache key of a dataset
    (:func:`fcn_gnn.sample.sampling_key`) and the hash of a job's config."""
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:16]


def float_fields(cls) -> frozenset:
    """Names of the dataclass fields of ``cls`` typed ``float`` or ``float | None``."""
    hints = typing.get_type_hints(cls)
    return frozenset(f.name for f in dataclasses.fields(cls)
                     if hints[f.name] is float or float in typing.get_args(hints[f.name]))


#: SimConfig fields typed float: hashed as floats (canonical_sim)
_SIM_FLOATS = float_fields(SimConfig)
#: sampling parameters typed float (fcn_gnn.sample.SamplingSpec's; listed here, not imported,
#: so that this module stays below the sampler; tests/test_sampler.py checks the two agree)
SPEC_FLOATS = frozenset({"warmup_strain", "frame_interval", "target_strain",
                         "rheology_interval", "steady_from", "max_strain"})


def _with_floats(d: dict, names: frozenset) -> dict:
    """``d`` with the integers (not booleans) of the keys ``names`` as Python floats."""
    return {k: float(v) if k in names and isinstance(v, numbers.Integral)
            and not isinstance(v, (bool, np.bool_)) else v for k, v in d.items()}


def canonical_sim(sim: dict) -> dict:
    """``sim`` (SimConfig fields) as the hashes see it: an integer in a field typed float is
    that float (``stress=10`` hashes as ``stress=10.0``; a float hashes as it always did)."""
    return _with_floats(sim, _SIM_FLOATS)


def canonical_mode_kwargs(mode_kwargs: dict) -> dict:
    """``mode_kwargs`` (sampling parameters) with the integers of float parameters as floats
    (``warmup_strain=1`` hashes as ``warmup_strain=1.0``)."""
    return _with_floats(mode_kwargs, SPEC_FLOATS)


#: SimConfig fields added after dataset format 2 with the value that reproduces the data
#: made before they existed (the simulator's :data:`fcn_env.config.LEGACY_VALUES`, with which
#: it reads old files): a config holding that value hashes as if the field did not exist, so
#: data sampled before the field was added keep their key.
KEY_LEGACY_VALUES: dict = dict(LEGACY_VALUES)

#: SimConfig fields that do nothing in some configs, with the test that says so: a config where
#: the field is inert hashes as if the field did not exist (no rolling springs at mu_r = 0)
KEY_INERT_FIELDS: dict = {"rolling_springs": lambda c: c["mu_r"] == 0.0,
                          # the arrest confirmation changes only runs that shear-jammed: the
                          # cache checks those against it when it reads them
                          # (fcn_gnn.sample's StaleRunError), so flowing runs keep their keys;
                          # a stored config that predates it reads as 0
                          # (fcn_env.config.LEGACY_VALUES)
                          "jam_confirm_windows": lambda c: True}


def config_content(cfg: SimConfig, keep_seed: bool = False) -> dict:
    """The config as the cache sees it (canonical floats), without its seed (unless
    ``keep_seed``) and without fields at their legacy value or inert here."""
    c = canonical_sim(cfg.to_dict())
    if not keep_seed:
        c.pop("seed")
    for name, legacy in KEY_LEGACY_VALUES.items():
        if name in c and c[name] == legacy:
            c.pop(name)
    for name, inert in KEY_INERT_FIELDS.items():
        if name in c and inert(c):
            c.pop(name)
    return c


def same_config(a: SimConfig, b: SimConfig) -> bool:
    """Equal as the cache sees them (seed included): a field inert here or at the legacy value
    of a file that predates it makes no difference."""
    return config_content(a, keep_seed=True) == config_content(b, keep_seed=True)
