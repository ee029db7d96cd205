"""What a run records while it is sampled: frames, the rheology series, the arrest state of
each start, and checkpoints of an unfinished run.

Rheology records (one per ``rheology_interval`` of strain, :func:`advance_and_record`):
``strain`` and ``time`` at the end of the interval, ``shear_rate`` (the interval mean,
strain/time) and ``eta_r`` (stress over that mean), ``Z`` and ``Z_mu`` (contacts per particle
at the end of the interval), ``substeps`` (integrator steps); multi-start modes add ``start``.
"""

from __future__ import annotations

import contextlib
import logging
import time
from pathlib import Path

import numpy as np

from fcn_env.observables import interval_rheology
from fcn_env.simulator import Simulator
from fcn_gnn.io import DatasetError, Frame, make_frame, read_run, write_run
from fcn_gnn.keys import same_config

__all__ = ["Checkpointer", "advance_and_record", "arrest_record", "frame_from_sim",
           "rheo_arrays"]

log = logging.getLogger(__name__)


def rheo_arrays(rheo: dict) -> dict:
    """The rheology lists as arrays (``substeps`` and ``start`` int64, the rest float64)."""
    out = {}
    for k, v in rheo.items():
        out[k] = np.asarray(v, dtype=np.int64 if k in ("substeps", "start") else np.float64)
    return out


def arrest_record(sim, start: int = 0) -> dict:
    """The arrest classification of one start at its end (:mod:`fcn_gnn.sample`): state, strain
    at arrest (None unless arrested), strain reached, packing seed, and every slow episode that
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


def advance_and_record(rheo, sim, d, start=None):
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


class Checkpointer:
    """Periodic checkpoints of an unfinished run: ``<run>.partial`` (the frames so far,
    ``complete=False``) and, for modes that resume mid-start, ``<run>.simckpt``
    (``Simulator.save``)."""

    def __init__(self, path: Path, every_s: float):
        self.partial = path.with_name(path.name + ".partial")
        self.simckpt = path.with_name(path.name + ".simckpt")
        self.every_s = float(every_s)
        self._last = time.monotonic()

    def due(self) -> bool:
        """Whether ``every_s`` wall seconds have passed since the last checkpoint."""
        return time.monotonic() - self._last >= self.every_s

    def save(self, cfg, frames, rheo, meta, sim=None):
        if sim is not None:
            sim.save(self.simckpt)  # atomic (fcn_common.fileio.atomic_write)
            meta = {**meta, "sim_strain": float(sim.state.strain)}
        write_run(self.partial, cfg, frames, rheo_arrays(rheo), meta, complete=False)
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
        if not same_config(run.config, cfg) or meta.get("sampling") != spec.relevant():
            log.warning("%s: checkpoint of another config; starting afresh", self.partial)
            return None
        sim = None
        if spec.mode in ("steady", "episode", "arrest"):
            sim = self._load_sim(meta)
            if sim is None:
                return None
        rheo = {k: list(np.asarray(v)) for k, v in run.rheology.items()}
        return run.frames, rheo, meta, sim

    def _load_sim(self, meta):
        if not self.simckpt.exists():
            return None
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
        return sim

    def clear(self):
        for p in (self.partial, self.simckpt):
            with contextlib.suppress(FileNotFoundError):
                p.unlink()
