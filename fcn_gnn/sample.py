"""Sample the simulator into HDF5 run files, cached by a hash of the sampling config.

Modes
-----
``steady``
    One packing (seed = the config's ``seed``) sheared under the configured stress by
    ``warmup_strain``, then a frame every ``frame_interval`` of strain until ``n_frames``
    frames are written (frame 0 at ``warmup_strain``).
``transient``
    ``n_frames`` independent starts: start ``k`` builds a fresh packing with seed
    ``start_seed(config.seed, k)``, shears it from rest to ``target_strain`` and contributes
    one frame (the paper's training set at strain 0.04 is of this kind).
``strains``
    ``n_frames`` independent starts (seeds as in ``transient``), each sheared from rest
    through the sorted list ``strains`` (whole multiples of ``rheology_interval``), with a
    frame at every listed strain; at every listed strain >= ``steady_from`` also
    ``frames_after`` further frames spaced by ``frame_interval`` (the steady state changes
    slowly, so a few frames per start there are nearly independent samples and 80 test graphs
    need fewer starts).  A start that shear-jams stops there (``meta["jammed_starts"]``).
    Frames carry their strain, so a consumer selects the frames of one listed strain.
``episode``
    One episode of the Gymnasium env ``fcn_env/ShearSuspension-v0`` (:mod:`fcn_gnn.episodes`):
    ``reset(seed=s, options={"packing_seed": s})`` for run seed ``s`` (the packing of the other
    modes' run seed ``s``), then steps of ``strain_per_step = rheology_interval`` whose
    actions (the target stress sigma/sigma0) follow ``protocol`` (a
    :class:`fcn_gnn.episodes.Protocol`: constant, step, ramp or oscillation in strain); frames
    as in ``steady`` (the first at ``warmup_strain``, then every ``frame_interval``), built
    from the env's step ``info`` and the state its observation graph comes from.  With a
    constant protocol at the config's stress it writes the same frames as ``steady`` with the
    same seed (``tests/test_episodes.py``).  ``meta["frame_target_stress"]`` holds the
    target stress each frame was sheared under; the rheology adds ``target_stress``.
``arrest``
    The frictional contact network of a shear-jammed state (issue 19 section 2): one start per
    run (``n_frames = 1``), from the packing of the run seed, sheared under the config's stress
    until the arrest is *confirmed* (``Simulator.advance`` stops on it: a candidate window and
    ``jam_confirm_windows`` more, ``fcn_env.arrest``) or until ``max_strain``.  An arrested
    start writes ONE frame: the configuration at confirmed arrest, observed like any frame
    (:func:`frame_from_sim`).  A start still flowing (or with a candidate not yet confirmed) at
    ``max_strain`` writes no frame: it is a flowing start of the condition, recorded as such
    (``meta["arrest_starts"]``).  The arrested state is static (``tests/test_arrested_states.py``:
    shearing on for several windows moves no particle by more than 1e-6 a and changes no
    label), so nothing is gained by waiting longer.  Resumable like ``steady`` (``.simckpt``).

Every mode records per start, in ``meta["arrest_starts"]``, the arrest state at the start's end
(``state``: ``"flowing"``, ``"candidate"`` or ``"arrested"``), ``strain_at_arrest`` (None unless
arrested), ``strain_end``, ``packing_seed``, ``start`` (index in the run) and the slow episodes
that resumed (``n_resumed_episodes``, ``resumed_episodes`` as ``[start strain, end strain]``).

All record a rheology series every ``rheology_interval`` of strain: ``strain`` and ``time``
at the end of the interval, ``shear_rate`` (the interval mean, strain/time) and ``eta_r``
(stress over that mean), ``Z`` and ``Z_mu`` (at the end of the interval), ``substeps``;
transient runs add ``start`` (the start index).
``frame_interval`` and ``warmup_strain`` must be whole multiples of ``rheology_interval``.

Cache and resumption (:func:`ensure_dataset`)
---------------------------------------------
``cache_dir/<key>/seed_<k>.h5`` with ``key`` = :func:`sampling_key` (a hash of the full
config except its seed, the mode and its parameters, ``n_frames``, the ``fcn_env`` version
and the file format version; ``cache_dir/<key>/sampling.json`` holds the hashed content).
A complete file is reused after it has been read back and checked; an incomplete one (never
written by this sampler under the final name, but possible from other writers) is sampled
again; a corrupt one raises a
:class:`fcn_gnn.io.DatasetError` (or, with ``on_corrupt="regenerate"``, is moved aside to
``*.corrupt`` and sampled again).  While a run is sampled the sampler checkpoints every
``checkpoint_seconds`` into ``seed_<k>.h5.partial`` (the frames so far, ``complete=False``)
and, in steady and episode modes, ``seed_<k>.h5.simckpt`` (``Simulator.save``; an episode
resumes through the env's ``reset(options={"checkpoint": ...})``); an interrupted run
resumes from there and gives the same file as an uninterrupted one.  The final file is
written atomically; a lock file serialises concurrent samplers of the same run.

Command line (Hydra; ``conf/sample.yaml`` on the structured config :data:`SampleConfig`, whose
sampling keys and defaults are :class:`SamplingSpec`'s; presets in ``conf/sim/``)::

    python -m fcn_gnn.sample sim=phi_sigma sim.phi=0.76 n_frames=400 seeds=0
    python -m fcn_gnn.sample -m sim=strain mode=transient target_strain=0.04 seeds=0,1
    python -m fcn_gnn.sample -m hydra/launcher=joblib sim.phi=0.70,0.76,0.80
    python -m fcn_gnn.sample mode=episode protocol.kind=step protocol.stress_after=50 \
        protocol.step_strain=0.2 warmup_strain=0.1 frame_interval=0.02 n_frames=20
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import logging
import math
import numbers
import os
import time
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

import fcn_env
from fcn_env.config import LEGACY_VALUES, SimConfig
from fcn_env.fileio import atomic_write_text
from fcn_env.observables import interval_rheology
from fcn_gnn.episodes import Protocol
from fcn_gnn.io import (
    FORMAT_VERSION,
    DatasetError,
    Frame,
    IncompleteRunError,
    RunData,
    StaleRunError,
    make_frame,
    read_run,
    write_run,
)

__all__ = ["MODES", "SamplingSpec", "canonical_mode_kwargs", "canonical_sim", "content_digest",
           "ensure_dataset", "frame_from_sim", "run_path", "sample_run", "sampling_key",
           "start_seed"]

log = logging.getLogger(__name__)

MODES = ("steady", "transient", "strains", "episode", "arrest")
_MODE_KWARGS = {
    "steady": ("warmup_strain", "frame_interval", "rheology_interval"),
    "transient": ("target_strain", "rheology_interval"),
    "strains": ("strains", "frames_after", "steady_from", "frame_interval",
                "rheology_interval"),
    "episode": ("warmup_strain", "frame_interval", "rheology_interval", "protocol"),
    "arrest": ("max_strain", "rheology_interval"),
}
_RHEO_KEYS = ("strain", "time", "shear_rate", "eta_r", "Z", "Z_mu", "substeps")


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
        if isinstance(self.n_frames, bool) or not isinstance(self.n_frames, (int, np.integer)) \
                or self.n_frames < 1:
            raise ValueError(f"n_frames={self.n_frames!r} is invalid: must be an integer >= 1")
        for name, lo_open in (("rheology_interval", True), ("frame_interval", True),
                              ("target_strain", True), ("warmup_strain", False),
                              ("max_strain", True)):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) \
                    or v < 0 or (lo_open and v == 0):
                raise ValueError(f"{name}={v!r} is invalid: must be a finite number "
                                 f"{'> 0' if lo_open else '>= 0'}")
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
            st = tuple(float(x) for x in self.strains)
        except (TypeError, ValueError):
            raise ValueError(f"strains={self.strains!r} is invalid: a list of numbers") from None
        object.__setattr__(self, "strains", st)
        if not st or any(not math.isfinite(x) or x <= 0 for x in st) or list(st) != sorted(
                set(st)):
            raise ValueError(f"strains={list(self.strains)!r} is invalid: a non-empty, "
                             "increasing list of distinct finite strains > 0")
        fa = self.frames_after
        if isinstance(fa, bool) or not isinstance(fa, (int, np.integer)) or fa < 0:
            raise ValueError(f"frames_after={fa!r} is invalid: must be an integer >= 0")
        v = self.steady_from
        if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
            raise ValueError(f"steady_from={v!r} is invalid: must be a finite number")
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
        for k in _MODE_KWARGS[self.mode]:
            v = getattr(self, k)
            if k == "protocol":
                d[k] = v.to_dict()
                continue
            d[k] = ([float(x) for x in v] if k == "strains" else int(v) if k == "frames_after"
                    else float(v))
        return d


#: the sampling parameters besides mode and n_frames, with their defaults (SamplingSpec's)
_DEFAULTS = {f.name: f.default for f in dataclasses.fields(SamplingSpec)
             if f.name not in ("mode", "n_frames")}


def start_seed(seed: int, k: int) -> int:
    """Packing seed of transient start ``k`` of a run with config seed ``seed``."""
    return int(np.random.SeedSequence([int(seed), int(k)]).generate_state(1, dtype=np.uint32)[0])


def _spec(mode, n_frames, kwargs) -> SamplingSpec:
    unknown = sorted(set(kwargs) - set(_DEFAULTS))
    if unknown:
        raise TypeError(f"unknown sampling argument(s) {unknown}; allowed: {sorted(_DEFAULTS)}")
    return SamplingSpec(mode=mode, n_frames=int(n_frames), **{**_DEFAULTS, **kwargs})


def _float_fields(cls) -> frozenset:
    """Names of the dataclass fields of ``cls`` typed ``float`` or ``float | None``."""
    hints = typing.get_type_hints(cls)
    return frozenset(f.name for f in dataclasses.fields(cls)
                     if hints[f.name] is float or float in typing.get_args(hints[f.name]))


#: SimConfig fields and sampling parameters typed float: hashed as floats (canonical_sim)
_SIM_FLOATS = _float_fields(SimConfig)
_SPEC_FLOATS = _float_fields(SamplingSpec)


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
    return _with_floats(mode_kwargs, _SPEC_FLOATS)


def content_digest(content) -> str:
    """The 16-hex-digit SHA-256 of ``content`` as sorted-key JSON: the cache key of a dataset
    (:func:`sampling_key`) and the hash of a study job's config (``fcn_gnn.study``)."""
    return hashlib.sha256(json.dumps(content, sort_keys=True).encode()).hexdigest()[:16]


def sampling_key(sim_config: SimConfig, mode: str, n_frames: int, **mode_kwargs) -> str:
    """Hex hash identifying a dataset: the config without its seed, the sampling spec, the
    fcn_env version and the file format version (numbers of float fields as floats:
    :func:`canonical_sim`)."""
    return content_digest(_key_content(sim_config, _spec(mode, n_frames, mode_kwargs)))


#: SimConfig fields added after dataset format 2 with the value that reproduces the data
#: made before they existed (fcn_env.config.LEGACY_VALUES): a config holding that value hashes
#: as if the field did not exist, so data sampled before the field was added keep their key.
KEY_LEGACY_VALUES: dict = LEGACY_VALUES

#: SimConfig fields that do nothing in some configs, with the test that says so: a config where
#: the field is inert hashes as if the field did not exist (no rolling springs at mu_r = 0)
KEY_INERT_FIELDS: dict = {"rolling_springs": lambda c: c["mu_r"] == 0.0,
                          # the arrest confirmation changes only runs that shear-jammed: those
                          # are checked against it when read (_check_cached), so that flowing
                          # runs keep their keys (fcn_env.config.STORED_VALUES)
                          "jam_confirm_windows": lambda c: True}


def _config_content(cfg: SimConfig, keep_seed: bool = False) -> dict:
    """The config as the cache sees it: without fields at their legacy value or inert here."""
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


def _same_config(a: SimConfig, b: SimConfig) -> bool:
    """Equal as the cache sees them (seed included): a field inert here or at the legacy value
    of a file that predates it makes no difference."""
    return _config_content(a, keep_seed=True) == _config_content(b, keep_seed=True)


def _key_content(cfg: SimConfig, spec: SamplingSpec) -> dict:
    return {"config": _config_content(cfg), "sampling": spec.relevant(),
            "fcn_env_version": fcn_env.__version__, "format_version": FORMAT_VERSION}


def run_path(cache_dir, sim_config: SimConfig, mode: str, n_frames: int, seed: int,
             **mode_kwargs) -> Path:
    """Where :func:`ensure_dataset` keeps the run of ``seed``."""
    key = sampling_key(sim_config, mode, n_frames, **mode_kwargs)
    return Path(cache_dir) / key / f"seed_{int(seed)}.h5"


# ---------------------------------------------------------------------------- sampling
class _Checkpointer:
    """Periodic checkpoints of an unfinished run (``.partial`` + ``.simckpt``)."""

    def __init__(self, path: Path, every_s: float):
        self.partial = path.with_name(path.name + ".partial")
        self.simckpt = path.with_name(path.name + ".simckpt")
        self.every_s = float(every_s)
        self._last = time.monotonic()

    def due(self) -> bool:
        return time.monotonic() - self._last >= self.every_s

    def save(self, cfg, frames, rheo, meta, sim=None):
        if sim is not None:
            sim.save(self.simckpt)  # atomic (fcn_env.fileio.atomic_write)
            meta = {**meta, "sim_strain": float(sim.state.strain)}
        write_run(self.partial, cfg, frames, _rheo_arrays(rheo), meta, complete=False)
        self._last = time.monotonic()

    def load(self, cfg, spec):
        """``(frames, rheo lists, meta, sim or None)`` of a usable checkpoint, else None."""
        if not self.partial.exists():
            return None
        try:
            run = read_run(self.partial, allow_incomplete=True)
        except DatasetError as e:
            log.warning("ignoring unusable checkpoint: %s", e)
            return None
        meta = run.attrs["meta"]
        if not _same_config(run.config, cfg) or meta.get("sampling") != spec.relevant():
            log.warning("%s: checkpoint of another config; starting afresh", self.partial)
            return None
        sim = None
        if spec.mode in ("steady", "episode", "arrest"):
            if not self.simckpt.exists():
                return None
            from fcn_env.simulator import Simulator

            try:
                sim = Simulator.load(self.simckpt)
            except Exception as e:  # noqa: BLE001 - a broken checkpoint only costs a restart
                log.warning("%s: unreadable simulator checkpoint (%s); starting afresh",
                            self.simckpt, e)
                return None
            if float(sim.state.strain) != meta.get("sim_strain"):
                log.warning("%s and %s disagree (interrupted while checkpointing); starting "
                            "afresh", self.partial, self.simckpt)
                return None
        rheo = {k: list(np.asarray(v)) for k, v in run.rheology.items()}
        return run.frames, rheo, meta, sim

    def clear(self):
        for p in (self.partial, self.simckpt):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()


def _rheo_arrays(rheo: dict) -> dict:
    out = {}
    for k, v in rheo.items():
        out[k] = np.asarray(v, dtype=np.int64 if k in ("substeps", "start") else np.float64)
    return out


def arrest_record(sim, start: int = 0) -> dict:
    """The arrest classification of one start at its end (module docstring): state, strain at
    arrest (None unless arrested), strain reached, packing seed, and every slow episode that
    resumed (``[start, end]`` strains) from ``sim.arrest`` (:class:`fcn_env.arrest.ArrestMonitor`,
    checkpointed with the simulator, so a resumed run gives the same record)."""
    a = sim.arrest
    eps = [[float(e.start_strain), float(e.end_strain)] for e in a.episodes]
    return {"start": int(start), "packing_seed": int(sim.config.seed), "state": a.state,
            "strain_at_arrest": float(a.arrest_strain) if a.arrested else None,
            "strain_end": float(sim.state.strain), "n_resumed_episodes": len(eps),
            "resumed_episodes": eps}


def frame_from_sim(sim) -> Frame:
    """Observe a :class:`fcn_env.Simulator` (``sim.observe()``) and snapshot it into a
    :class:`fcn_gnn.io.Frame` (packing seed = the simulator config's seed)."""
    return make_frame(sim.state, sim.observe(), packing_seed=int(sim.config.seed))


def _interval_contacts(sim, series) -> tuple[float, float]:
    """(Z, Z_mu) of a rheology record: those of the interval's last step (its contacts at the
    start of that step), or of an observation when the interval took no step."""
    if len(series["Z"]):
        return float(series["Z"][-1]), float(series["Z_mu"][-1])
    o = sim.observe()
    return float(o.Z), float(o.Z_mu)


def _advance_and_record(rheo, sim, d, start=None):
    """Advance the strain by ``d`` and append one rheology record; returns advance's dict."""
    s0, t0 = float(sim.state.strain), float(sim.state.time)
    sim.rheology(clear=True)
    res = sim.advance(strain=d)
    series = sim.rheology(clear=True)  # per-step series of the interval
    st = sim.state
    dt = float(st.time) - t0
    # interval means: shear rate = strain / time, eta_r = stress / that (stress control)
    rate, eta = interval_rheology(float(sim.target_stress), float(st.strain) - s0, dt,
                                  res["shear_rate"])
    z, zmu = _interval_contacts(sim, series)
    rheo.setdefault("strain", []).append(float(st.strain))
    rheo.setdefault("time", []).append(float(st.time))
    rheo.setdefault("shear_rate", []).append(rate)
    rheo.setdefault("eta_r", []).append(eta)
    rheo.setdefault("Z", []).append(z)
    rheo.setdefault("Z_mu", []).append(zmu)
    rheo.setdefault("substeps", []).append(int(res["steps"]))
    if start is not None:
        rheo.setdefault("start", []).append(int(start))
    return res


def sample_run(sim_config: SimConfig, mode: str, n_frames: int, progress: bool = True,
               _checkpoint: _Checkpointer | None = None, **mode_kwargs) -> RunData:
    """Sample one run in memory (see the module docstring); returns a :class:`RunData`
    whose ``attrs["meta"]`` describes the sampling (``write_run`` stores it).

    ``mode_kwargs`` are :class:`SamplingSpec` fields (``warmup_strain``, ``frame_interval``,
    ``target_strain``, ``rheology_interval``, ``strains``, ``frames_after``, ``steady_from``,
    ``protocol``); the others keep SamplingSpec's defaults.
    """
    if not isinstance(sim_config, SimConfig):
        raise TypeError(f"sim_config must be a fcn_env.SimConfig, got {type(sim_config).__name__}")
    return _sample(sim_config, _spec(mode, n_frames, mode_kwargs), progress, _checkpoint)


def _sample(sim_config, spec, progress, ckpt) -> RunData:
    run_mode = {"steady": _sample_steady, "transient": _sample_transient,
                "strains": _sample_strains, "episode": _sample_episode,
                "arrest": _sample_arrest}[spec.mode]
    frames, rheo, meta = run_mode(sim_config, spec, progress, ckpt)
    attrs = {"meta": meta, "complete": True, "fcn_env_version": fcn_env.__version__}
    return RunData(config=sim_config, attrs=attrs, frames=frames, rheology=_rheo_arrays(rheo))


def _base_meta(cfg, spec):
    return {"sampling": spec.relevant(), "seed": int(cfg.seed), "jammed": False,
            "cpu_time": 0.0, "wall_time": 0.0, "substeps": 0}


def _bar(total, desc, progress, initial=0):
    from tqdm.auto import tqdm

    return tqdm(total=total, initial=initial, desc=desc, disable=not progress, leave=False,
                dynamic_ncols=True)


def _elapsed(cpu_before, cpu0, wall_before, wall0) -> dict:
    """CPU and wall seconds of a run so far: those of earlier sittings plus this one's."""
    return dict(cpu_time=cpu_before + time.process_time() - cpu0,
                wall_time=wall_before + time.perf_counter() - wall0)


def _sample_steady(cfg, spec, progress, ckpt):
    from fcn_env.simulator import Simulator

    n_warm = spec.increments("warmup_strain")
    per = spec.increments("frame_interval")
    total = n_warm + (spec.n_frames - 1) * per
    cpu0, wall0 = time.process_time(), time.perf_counter()
    resumed = ckpt.load(cfg, spec) if ckpt is not None else None
    if resumed is not None:
        frames, rheo, meta, sim = resumed
        done = int(meta["increments_done"])
        log.info("resuming %s at strain %.4g with %d frames", ckpt.partial, sim.state.strain,
                 len(frames))
    else:
        frames, rheo, meta, done = [], {}, _base_meta(cfg, spec), 0
        sim = Simulator(cfg)
        if n_warm == 0:
            frames.append(frame_from_sim(sim))
    cpu_before, wall_before = meta["cpu_time"], meta["wall_time"]
    bar = _bar(total, f"steady seed={cfg.seed}", progress, initial=done)
    try:
        while done < total and len(frames) < spec.n_frames:
            res = _advance_and_record(rheo, sim, spec.rheology_interval)
            done += 1
            meta["substeps"] += int(res["steps"])
            bar.update(1)
            if res["jammed"]:
                meta["jammed"] = True
                meta["jammed_at_strain"] = float(sim.state.strain)
                log.warning("seed %d shear-jammed at strain %.4g after %d of %d frames; the run "
                            "is stored with the frames so far", cfg.seed, sim.state.strain,
                            len(frames), spec.n_frames)
                break
            if done >= n_warm and (done - n_warm) % per == 0:
                frames.append(frame_from_sim(sim))
                bar.set_postfix(frames=len(frames))
                if ckpt is not None and ckpt.due() and len(frames) < spec.n_frames:
                    meta.update(increments_done=done,
                                **_elapsed(cpu_before, cpu0, wall_before, wall0))
                    ckpt.save(cfg, frames, rheo, meta, sim=sim)
    finally:
        bar.close()
    meta.update(increments_done=done, n_frames_written=len(frames), arrest_starts=[
        arrest_record(sim)], **_elapsed(cpu_before, cpu0, wall_before, wall0))
    return frames, rheo, meta


def _sample_transient(cfg, spec, progress, ckpt):
    from fcn_env.simulator import Simulator

    cpu0, wall0 = time.process_time(), time.perf_counter()
    resumed = ckpt.load(cfg, spec) if ckpt is not None else None
    if resumed is not None:
        frames, rheo, meta, _ = resumed
        log.info("resuming %s with %d of %d starts done", ckpt.partial, len(frames), spec.n_frames)
    else:
        frames, rheo, meta = [], {}, _base_meta(cfg, spec)
        meta.update(jammed_starts=[], arrest_starts=[])
    cpu_before, wall_before = meta["cpu_time"], meta["wall_time"]
    bar = _bar(spec.n_frames, f"transient seed={cfg.seed}", progress, initial=len(frames))
    try:
        for k in range(len(frames), spec.n_frames):
            sim = Simulator(cfg.replace(seed=start_seed(cfg.seed, k)))
            remaining = spec.target_strain
            while remaining > 1e-12:
                d = min(spec.rheology_interval, remaining)
                if remaining - d < 1e-9 * spec.target_strain:
                    d = remaining
                res = _advance_and_record(rheo, sim, d, start=k)
                remaining -= d
                meta["substeps"] += int(res["steps"])
                if res["jammed"]:
                    meta["jammed_starts"].append(k)
                    log.warning("start %d (seed %d) shear-jammed at strain %.4g before the "
                                "target %.4g; its frame is the jammed state", k, sim.config.seed,
                                sim.state.strain, spec.target_strain)
                    break
            frames.append(frame_from_sim(sim))
            meta.setdefault("arrest_starts", []).append(arrest_record(sim, k))
            bar.update(1)
            if ckpt is not None and ckpt.due() and len(frames) < spec.n_frames:
                meta.update(**_elapsed(cpu_before, cpu0, wall_before, wall0))
                ckpt.save(cfg, frames, rheo, meta)
    finally:
        bar.close()
    meta["jammed"] = bool(meta["jammed_starts"])
    meta.update(n_frames_written=len(frames), **_elapsed(cpu_before, cpu0, wall_before, wall0))
    return frames, rheo, meta


def _sample_strains(cfg, spec, progress, ckpt):
    from fcn_env.simulator import Simulator

    record = spec.record_increments()
    last = record[-1][0]
    cpu0, wall0 = time.process_time(), time.perf_counter()
    resumed = ckpt.load(cfg, spec) if ckpt is not None else None
    if resumed is not None:
        frames, rheo, meta, _ = resumed
        first = int(meta["starts_done"])
        log.info("resuming %s with %d of %d starts done", ckpt.partial, first, spec.n_frames)
    else:
        frames, rheo, meta, first = [], {}, _base_meta(cfg, spec), 0
        meta.update(jammed_starts=[], frame_strains=[], frame_starts=[], arrest_starts=[])
    cpu_before, wall_before = meta["cpu_time"], meta["wall_time"]
    bar = _bar(spec.n_frames, f"strains seed={cfg.seed}", progress, initial=first)
    try:
        for k in range(first, spec.n_frames):
            sim = Simulator(cfg.replace(seed=start_seed(cfg.seed, k)))
            todo = list(record)
            done = 0
            while done < last:
                res = _advance_and_record(rheo, sim, spec.rheology_interval, start=k)
                done += 1
                meta["substeps"] += int(res["steps"])
                if res["jammed"]:
                    meta["jammed_starts"].append(k)
                    log.warning("start %d (seed %d) shear-jammed at strain %.4g; its frames "
                                "stop there", k, sim.config.seed, sim.state.strain)
                    break
                while todo and todo[0][0] == done:
                    frames.append(frame_from_sim(sim))
                    meta["frame_strains"].append(todo.pop(0)[1])
                    meta["frame_starts"].append(k)
            meta.setdefault("arrest_starts", []).append(arrest_record(sim, k))
            meta["starts_done"] = k + 1
            bar.update(1)
            if ckpt is not None and ckpt.due() and k + 1 < spec.n_frames:
                meta.update(**_elapsed(cpu_before, cpu0, wall_before, wall0))
                ckpt.save(cfg, frames, rheo, meta)
    finally:
        bar.close()
    meta["jammed"] = bool(meta["jammed_starts"])
    meta.update(n_frames_written=len(frames), **_elapsed(cpu_before, cpu0, wall_before, wall0))
    return frames, rheo, meta


def _episode_protocol(cfg, spec) -> Protocol:
    """The run's protocol with ``stress=None`` taken from ``cfg``, checked against the env's
    default action range (``ValueError`` naming the parameter)."""
    from fcn_env.env import default_action_bounds

    protocol = spec.protocol.resolve(cfg.stress)
    protocol.check_range(*default_action_bounds(cfg.stress))
    return protocol


def _sample_episode(cfg, spec, progress, ckpt):
    from fcn_gnn.episodes import ENV_ID, frame_from_env, make_env

    protocol = _episode_protocol(cfg, spec)
    dg = spec.rheology_interval
    n_warm = spec.increments("warmup_strain")
    per = spec.increments("frame_interval")
    total = n_warm + (spec.n_frames - 1) * per
    cpu0, wall0 = time.process_time(), time.perf_counter()
    env = make_env(cfg, dg)
    resumed = ckpt.load(cfg, spec) if ckpt is not None else None
    if resumed is not None:
        frames, rheo, meta, _ = resumed
        done = int(meta["increments_done"])
        _, info = env.reset(seed=int(cfg.seed), options={"checkpoint": str(ckpt.simckpt)})
        log.info("resuming %s at strain %.4g with %d frames", ckpt.partial, info["strain"],
                 len(frames))
    else:
        frames, rheo, meta, done = [], {}, _base_meta(cfg, spec), 0
        _, info = env.reset(seed=int(cfg.seed), options={"packing_seed": int(cfg.seed)})
        meta.update(env_id=ENV_ID, packing_seed=int(env.unwrapped.packing_seed),
                    protocol=protocol.to_dict(), frame_target_stress=[])
        if n_warm == 0:
            frames.append(frame_from_env(env, info))
            meta["frame_target_stress"].append(float(info["target_stress"]))
    cpu_before, wall_before = meta["cpu_time"], meta["wall_time"]
    bar = _bar(total, f"episode seed={cfg.seed}", progress, initial=done)
    try:
        while done < total and len(frames) < spec.n_frames:
            target = float(protocol.stress_at(done * dg))
            s0, t0 = info["strain"], info["time"]
            _, _, terminated, _, info = env.step(np.array([target], dtype=np.float64))
            done += 1
            rate, eta = interval_rheology(target, info["strain"] - s0, info["time"] - t0,
                                          info["shear_rate"])
            for k, v in (("strain", info["strain"]), ("time", info["time"]),
                         ("shear_rate", rate), ("eta_r", eta),
                         # as the direct path records them: the interval's last step
                         ("Z", info["step_Z"]), ("Z_mu", info["step_Z_mu"]),
                         ("substeps", info["substeps"]),
                         ("target_stress", target)):
                rheo.setdefault(k, []).append(v)
            meta["substeps"] += int(info["substeps"])
            bar.update(1)
            if terminated or info["jammed"]:
                meta["jammed"] = True
                meta["jammed_at_strain"] = float(info["strain"])
                log.warning("seed %d shear-jammed at strain %.4g after %d of %d frames; the run "
                            "is stored with the frames so far", cfg.seed, info["strain"],
                            len(frames), spec.n_frames)
                break
            if done >= n_warm and (done - n_warm) % per == 0:
                frames.append(frame_from_env(env, info))
                meta["frame_target_stress"].append(target)
                bar.set_postfix(frames=len(frames))
                if ckpt is not None and ckpt.due() and len(frames) < spec.n_frames:
                    meta.update(increments_done=done,
                                **_elapsed(cpu_before, cpu0, wall_before, wall0))
                    ckpt.save(cfg, frames, rheo, meta, sim=env.unwrapped.sim)
        meta["arrest_starts"] = [arrest_record(env.unwrapped.sim)]
    finally:
        bar.close()
        env.close()
    meta.update(increments_done=done, n_frames_written=len(frames),
                **_elapsed(cpu_before, cpu0, wall_before, wall0))
    return frames, rheo, meta


def _sample_arrest(cfg, spec, progress, ckpt):
    """arrest mode (module docstring): shear the packing of ``cfg.seed`` until confirmed arrest
    or ``max_strain``; one frame at confirmed arrest, none for a start that flows."""
    from fcn_env.simulator import Simulator

    total = spec.increments("max_strain")
    cpu0, wall0 = time.process_time(), time.perf_counter()
    resumed = ckpt.load(cfg, spec) if ckpt is not None else None
    if resumed is not None:
        frames, rheo, meta, sim = resumed
        done = int(meta["increments_done"])
        log.info("resuming %s at strain %.4g", ckpt.partial, sim.state.strain)
    else:
        frames, rheo, meta, done = [], {}, _base_meta(cfg, spec), 0
        sim = Simulator(cfg)
    cpu_before, wall_before = meta["cpu_time"], meta["wall_time"]
    bar = _bar(total, f"arrest seed={cfg.seed}", progress, initial=done)
    try:
        while done < total and not sim.jammed:
            res = _advance_and_record(rheo, sim, spec.rheology_interval)
            done += 1
            meta["substeps"] += int(res["steps"])
            bar.update(1)
            if not sim.jammed and ckpt is not None and ckpt.due():
                meta.update(increments_done=done,
                            **_elapsed(cpu_before, cpu0, wall_before, wall0))
                ckpt.save(cfg, frames, rheo, meta, sim=sim)
    finally:
        bar.close()
    if sim.jammed:  # the configuration at confirmed arrest
        frames = [frame_from_sim(sim)]
        meta.update(jammed=True, jammed_at_strain=float(sim.state.strain))
    else:
        log.info("seed %d still %s at max_strain %.4g: a flowing start, no frame", cfg.seed,
                 sim.arrest.state, spec.max_strain)
    meta.update(increments_done=done, n_frames_written=len(frames),
                arrest_starts=[arrest_record(sim)],
                **_elapsed(cpu_before, cpu0, wall_before, wall0))
    return frames, rheo, meta


# ---------------------------------------------------------------------------- cache
@contextlib.contextmanager
def _locked(path: Path):
    import fcntl

    lock = path.with_name(path.name + ".lock")
    with open(lock, "a+") as fh:
        fcntl.flock(fh.fileno(), fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def _check_cached(path: Path, cfg: SimConfig, spec: SamplingSpec, verify: str) -> None:
    run = read_run(path, frames=(verify == "full"))
    meta = run.attrs.get("meta", {})
    if not _same_config(run.config, cfg):  # e.g. rolling_springs at mu_r = 0 is inert
        raise DatasetError(f"{path}: holds config {run.config}, expected {cfg} (a foreign file "
                           "in the cache directory?)")
    if meta.get("sampling") != spec.relevant():
        raise DatasetError(f"{path}: sampled with {meta.get('sampling')}, expected "
                           f"{spec.relevant()}")
    # a start with a slow episode that resumed would have stopped there under another
    # confirmation (the criterion alone), so it is as stale as one that jammed
    resumed = any(r.get("n_resumed_episodes") for r in meta.get("arrest_starts", []))
    if (meta.get("jammed") or meta.get("jammed_starts") or resumed) \
            and run.config.jam_confirm_windows != cfg.jam_confirm_windows:
        # a start that stopped on a candidate arrest might have flowed on: sample it again
        raise StaleRunError(f"{path}: shear-jammed under jam_confirm_windows="
                            f"{run.config.jam_confirm_windows} (this config confirms an arrest "
                            f"over {cfg.jam_confirm_windows} windows)")


def ensure_dataset(sim_config: SimConfig, mode: str, n_frames: int, seeds, cache_dir,
                   progress: bool = True, on_corrupt: str = "raise", verify: str = "full",
                   checkpoint_seconds: float = 60.0, **mode_kwargs) -> list[Path]:
    """Make sure ``cache_dir/<key>/seed_<s>.h5`` exists and is complete for every seed;
    return the paths (in the order of ``seeds``).

    Args:
        sim_config: the condition; its ``seed`` is replaced by each of ``seeds``.
        mode, n_frames, **mode_kwargs: see :func:`sample_run`.
        on_corrupt: ``"raise"`` (default): an existing unreadable/inconsistent file raises
            :class:`DatasetError` naming it; ``"regenerate"``: it is renamed ``*.corrupt``
            and sampled again.
        verify: ``"full"`` reads every cached file back completely (checksums included);
            ``"header"`` only its attributes.
        checkpoint_seconds: wall time between checkpoints of a run being sampled.
    """
    if not isinstance(sim_config, SimConfig):
        raise TypeError(f"sim_config must be a fcn_env.SimConfig, got {type(sim_config).__name__}")
    if on_corrupt not in ("raise", "regenerate"):
        raise ValueError(f"on_corrupt={on_corrupt!r} is not supported; allowed: "
                         "['raise', 'regenerate']")
    if verify not in ("full", "header"):
        raise ValueError(f"verify={verify!r} is not supported; allowed: ['full', 'header']")
    spec = _spec(mode, n_frames, mode_kwargs)
    if spec.mode == "episode":
        _episode_protocol(sim_config, spec)  # a bad protocol fails before anything is sampled
    if isinstance(seeds, (int, np.integer)):
        seeds = [int(seeds)]
    seeds = [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds) or min(seeds) < 0:
        raise ValueError(f"seeds={seeds!r} must be a non-empty list of distinct integers >= 0")
    content = _key_content(sim_config, spec)
    key = content_digest(content)
    d = Path(cache_dir) / key
    d.mkdir(parents=True, exist_ok=True)
    info = d / "sampling.json"
    if not info.exists():
        atomic_write_text(info, json.dumps(content, indent=2, sort_keys=True))
    paths = []
    for s in seeds:
        cfg = sim_config.replace(seed=s)
        path = d / f"seed_{s}.h5"
        with _locked(path):
            if path.exists():
                try:
                    _check_cached(path, cfg, spec, verify)
                    log.info("reusing %s", path)
                    paths.append(path)
                    continue
                except (IncompleteRunError, StaleRunError) as e:
                    log.warning("%s; sampling it again", e)
                    path.unlink()
                except DatasetError as e:
                    if on_corrupt == "raise":
                        raise DatasetError(
                            f"cached run is unusable: {e}. Delete the file, or have it moved "
                            "aside and sampled again: on_corrupt='regenerate' (command lines: "
                            "python -m fcn_gnn.sample ... on_corrupt=regenerate; python -m "
                            "fcn_gnn.train or python -m fcn_gnn.study NAME ... "
                            "data.on_corrupt=regenerate)") from e
                    bad = path.with_name(path.name + ".corrupt")
                    log.warning("%s; moving it to %s and sampling again", e, bad)
                    os.replace(path, bad)
            ckpt = _Checkpointer(path, checkpoint_seconds)
            run = _sample(cfg, spec, progress, ckpt)
            meta = dict(run.attrs["meta"], sampling_key=key)
            write_run(path, cfg, run.frames, run.rheology, meta, complete=True)
            ckpt.clear()
            log.info("wrote %s (%d frames, %.1f CPU s)", path, len(run.frames), meta["cpu_time"])
        paths.append(path)
    return paths


# ---------------------------------------------------------------------------- CLI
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

_MISSING = "???"  # omegaconf.MISSING: the value comes from conf/sample.yaml
#: the structured config of ``python -m fcn_gnn.sample`` (``conf/sample.yaml`` starts from it,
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
    from hydra.core.config_store import ConfigStore

    ConfigStore.instance().store(name="sample_schema", node=SampleConfig)


register()


def _main(cfg) -> list[str]:
    from omegaconf import OmegaConf

    try:
        from hydra.utils import to_absolute_path
    except ImportError:  # pragma: no cover
        to_absolute_path = os.path.abspath
    sim = OmegaConf.to_container(cfg.sim, resolve=True)
    sim_config = SimConfig.from_dict(sim)
    seeds = OmegaConf.to_container(cfg.seeds) if OmegaConf.is_list(cfg.seeds) else cfg.seeds
    kw = {k: OmegaConf.to_container(cfg[k], resolve=True) if OmegaConf.is_config(cfg[k])
          else cfg[k] for k in _DEFAULTS}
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


def _hydra_entry():
    import hydra

    conf_dir = str(Path(__file__).resolve().parent.parent / "conf")
    main = hydra.main(version_base="1.3", config_path=conf_dir, config_name="sample")(_main)
    main()


if __name__ == "__main__":
    _hydra_entry()
