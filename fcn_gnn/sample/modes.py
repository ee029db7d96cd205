"""The sampling modes (described in :mod:`fcn_gnn.sample`): each shears its starts interval by
interval (:func:`fcn_gnn.sample.record.advance_and_record`) and says which states are frames.

The modes share one sitting's bookkeeping (:class:`_Sitting`: resume from a checkpoint or start
afresh, CPU and wall seconds over all sittings, the progress bar, checkpoints); ``steady`` and
``episode`` share one loop (:func:`_shear_start`) over a start that is a simulator
(:class:`_SimStart`) or an env episode (:class:`_EnvStart`); ``transient`` and ``strains``
share the loop over fresh starts sheared from rest (:func:`_each_start`); ``arrest`` shears
one start until its arrest is confirmed.
"""

from __future__ import annotations

import logging
import time

import numpy as np
from tqdm.auto import tqdm

import fcn_env
from fcn_env.config import SimConfig
from fcn_env.env import default_action_bounds
from fcn_env.observables import interval_rheology
from fcn_env.simulator import Simulator
from fcn_gnn import episodes
from fcn_gnn.episodes import ENV_ID, Protocol, make_env
from fcn_gnn.io import RunData
from fcn_gnn.sample import record
from fcn_gnn.sample.record import Checkpointer, arrest_record, rheo_arrays
from fcn_gnn.sample.spec import SamplingSpec, make_spec, start_seed

__all__ = ["episode_protocol", "run_spec", "sample_run"]

log = logging.getLogger(__name__)


def sample_run(sim_config: SimConfig, mode: str, n_frames: int, progress: bool = True,
               **mode_kwargs) -> RunData:
    """Sample one run in memory (see :mod:`fcn_gnn.sample`); returns a :class:`RunData`
    whose ``attrs["meta"]`` describes the sampling (``write_run`` stores it).

    ``mode_kwargs`` are :class:`SamplingSpec` fields (``warmup_strain``, ``frame_interval``,
    ``target_strain``, ``rheology_interval``, ``strains``, ``frames_after``, ``steady_from``,
    ``protocol``, ``max_strain``); the others keep SamplingSpec's defaults.
    """
    if not isinstance(sim_config, SimConfig):
        raise TypeError(f"sim_config must be a fcn_env.SimConfig, got {type(sim_config).__name__}")
    return run_spec(sim_config, make_spec(mode, n_frames, mode_kwargs), progress, None)


def run_spec(sim_config, spec: SamplingSpec, progress, ckpt: Checkpointer | None) -> RunData:
    """Sample the run of ``spec`` (checkpointing into ``ckpt`` when given, resuming from it)."""
    run_mode = {"steady": _sample_steady, "transient": _sample_transient,
                "strains": _sample_strains, "episode": _sample_episode,
                "arrest": _sample_arrest}[spec.mode]
    frames, rheo, meta = run_mode(sim_config, spec, progress, ckpt)
    attrs = {"meta": meta, "complete": True, "fcn_env_version": fcn_env.__version__}
    return RunData(config=sim_config, attrs=attrs, frames=frames, rheology=rheo_arrays(rheo))


class _Sitting:
    """One sitting of a run: resumed from ``ckpt`` (``resumed``: frames, rheology lists, meta,
    simulator or None) or new; counts CPU and wall seconds on top of earlier sittings'."""

    def __init__(self, cfg, spec, ckpt):
        self.cfg, self.spec, self.ckpt = cfg, spec, ckpt
        self.cpu0, self.wall0 = time.process_time(), time.perf_counter()
        self.bar = None
        self.cpu_before = self.wall_before = 0.0

    def resume(self):
        """The checkpoint's ``(frames, rheo, meta, sim)``, or None."""
        return self.ckpt.load(self.cfg, self.spec) if self.ckpt is not None else None

    def fresh_meta(self, **extra) -> dict:
        """The metadata a new run starts from (``extra`` appended)."""
        return {"sampling": self.spec.relevant(), "seed": int(self.cfg.seed), "jammed": False,
                "cpu_time": 0.0, "wall_time": 0.0, "substeps": 0, **extra}

    def start(self, meta, total, desc, progress, initial=0):
        """Open the progress bar (``total`` units, ``initial`` done) after ``meta`` is set."""
        self.cpu_before, self.wall_before = meta["cpu_time"], meta["wall_time"]
        self.bar = tqdm(total=total, initial=initial, desc=f"{desc} seed={self.cfg.seed}",
                        disable=not progress, leave=False, dynamic_ncols=True)

    def elapsed(self) -> dict:
        """CPU and wall seconds of the run so far: those of earlier sittings plus this one's."""
        return dict(cpu_time=self.cpu_before + time.process_time() - self.cpu0,
                    wall_time=self.wall_before + time.perf_counter() - self.wall0)

    def checkpoint(self, more, frames, rheo, meta, sim=None, **update):
        """Checkpoint when one is due and ``more`` remains to be sampled (``update`` first goes
        into ``meta`` with the time so far)."""
        if self.ckpt is not None and self.ckpt.due() and more:
            meta.update(**update, **self.elapsed())
            self.ckpt.save(self.cfg, frames, rheo, meta, sim=sim)

    def close(self):
        if self.bar is not None:
            self.bar.close()


class _SimStart:
    """The start of a steady run: a :class:`Simulator` sheared interval by interval."""

    def __init__(self, sim, rheo, dg):
        self.sim, self.rheo, self.dg = sim, rheo, dg

    @property
    def strain(self) -> float:
        return float(self.sim.state.strain)

    def step(self, done) -> tuple[int, bool]:
        """Shear one interval: ``(integrator steps, shear-jammed)``."""
        res = record.advance_and_record(self.rheo, self.sim, self.dg)
        return int(res["steps"]), bool(res["jammed"])

    def frame(self, meta):
        return record.frame_from_sim(self.sim)


class _EnvStart:
    """The start of an episode: env steps under the protocol's target stress."""

    def __init__(self, env, info, protocol, rheo, dg):
        self.env, self.info, self.protocol, self.rheo, self.dg = env, info, protocol, rheo, dg
        self.target = None

    @property
    def sim(self):
        return self.env.unwrapped.sim

    @property
    def strain(self) -> float:
        return float(self.info["strain"])

    def step(self, done) -> tuple[int, bool]:
        """One env step: ``(integrator steps, shear-jammed or terminated)``."""
        self.target, terminated, self.info = _episode_step(self.env, self.protocol, done,
                                                           self.dg, self.info, self.rheo)
        return int(self.info["substeps"]), bool(terminated or self.info["jammed"])

    def frame(self, meta):
        fr = episodes.frame_from_env(self.env, self.info)
        meta["frame_target_stress"].append(self.target)
        return fr


def _shear_start(sit, start, frames, meta, done):
    """The loop of the steady and episode modes: shear ``start`` one interval at a time from
    increment ``done``, a frame at ``warmup_strain`` and every ``frame_interval`` after, until
    ``n_frames`` frames or a shear jam; returns the increments done."""
    spec = sit.spec
    n_warm, per, total = spec.increments("warmup_strain"), spec.increments(
        "frame_interval"), _total_increments(spec)
    while done < total and len(frames) < spec.n_frames:
        steps, jammed = start.step(done)
        done += 1
        meta["substeps"] += steps
        sit.bar.update(1)
        if jammed:
            meta["jammed"] = True
            meta["jammed_at_strain"] = start.strain
            log.warning("seed %d shear-jammed at strain %.4g after %d of %d frames; the run "
                        "is stored with the frames so far", sit.cfg.seed, start.strain,
                        len(frames), spec.n_frames)
            break
        if done >= n_warm and (done - n_warm) % per == 0:
            frames.append(start.frame(meta))
            sit.bar.set_postfix(frames=len(frames))
            sit.checkpoint(len(frames) < spec.n_frames, frames, start.rheo, meta,
                           sim=start.sim, increments_done=done)
    return done


def _total_increments(spec) -> int:
    """Increments of a steady or episode run: the warm-up and the frames after the first."""
    return spec.increments("warmup_strain") + (spec.n_frames - 1) * spec.increments(
        "frame_interval")


def _sample_steady(cfg, spec, progress, ckpt):
    sit = _Sitting(cfg, spec, ckpt)
    resumed = sit.resume()
    if resumed is not None:
        frames, rheo, meta, sim = resumed
        done = int(meta["increments_done"])
        log.info("resuming %s at strain %.4g with %d frames", ckpt.partial, sim.state.strain,
                 len(frames))
    else:
        frames, rheo, meta, done = [], {}, sit.fresh_meta(), 0
        sim = Simulator(cfg)
        if spec.increments("warmup_strain") == 0:
            frames.append(record.frame_from_sim(sim))
    sit.start(meta, _total_increments(spec), "steady", progress, initial=done)
    try:
        done = _shear_start(sit, _SimStart(sim, rheo, spec.rheology_interval), frames, meta,
                            done)
    finally:
        sit.close()
    meta.update(increments_done=done, n_frames_written=len(frames), arrest_starts=[
        arrest_record(sim)], **sit.elapsed())
    return frames, rheo, meta


def _sample_transient(cfg, spec, progress, ckpt):
    sit = _Sitting(cfg, spec, ckpt)
    resumed = sit.resume()
    if resumed is not None:
        frames, rheo, meta, _ = resumed
        log.info("resuming %s with %d of %d starts done", ckpt.partial, len(frames), spec.n_frames)
    else:
        frames, rheo, meta = [], {}, sit.fresh_meta(jammed_starts=[], arrest_starts=[])
    sit.start(meta, spec.n_frames, "transient", progress, initial=len(frames))

    def shear(sim, k):
        _shear_to_target(sim, spec, rheo, meta, k)
        frames.append(record.frame_from_sim(sim))

    try:
        _each_start(sit, len(frames), frames, rheo, meta, shear)
    finally:
        sit.close()
    meta["jammed"] = bool(meta["jammed_starts"])
    meta.update(n_frames_written=len(frames), **sit.elapsed())
    return frames, rheo, meta


def _each_start(sit, first, frames, rheo, meta, shear, count_starts=False):
    """The loop of the transient and strains modes: starts ``first`` ... ``n_frames - 1``, each
    a fresh packing (:func:`start_seed`) sheared from rest by ``shear(sim, k)``; records its
    arrest state (and ``starts_done`` when ``count_starts``) and checkpoints between starts."""
    cfg, n = sit.cfg, sit.spec.n_frames
    for k in range(first, n):
        sim = Simulator(cfg.replace(seed=start_seed(cfg.seed, k)))
        shear(sim, k)
        meta.setdefault("arrest_starts", []).append(arrest_record(sim, k))
        if count_starts:
            meta["starts_done"] = k + 1
        sit.bar.update(1)
        sit.checkpoint(k + 1 < n, frames, rheo, meta)


def _shear_to_target(sim, spec, rheo, meta, k):
    """Transient start ``k``: shear from rest to ``target_strain`` (the last interval shorter
    if it does not divide), or until it shear-jams."""
    remaining = spec.target_strain
    while remaining > 1e-12:
        d = min(spec.rheology_interval, remaining)
        if remaining - d < 1e-9 * spec.target_strain:
            d = remaining
        res = record.advance_and_record(rheo, sim, d, start=k)
        remaining -= d
        meta["substeps"] += int(res["steps"])
        if res["jammed"]:
            meta["jammed_starts"].append(k)
            log.warning("start %d (seed %d) shear-jammed at strain %.4g before the target "
                        "%.4g; its frame is the jammed state", k, sim.config.seed,
                        sim.state.strain, spec.target_strain)
            return


def _sample_strains(cfg, spec, progress, ckpt):
    plan = spec.record_increments()
    sit = _Sitting(cfg, spec, ckpt)
    resumed = sit.resume()
    if resumed is not None:
        frames, rheo, meta, _ = resumed
        first = int(meta["starts_done"])
        log.info("resuming %s with %d of %d starts done", ckpt.partial, first, spec.n_frames)
    else:
        frames, rheo, meta, first = [], {}, sit.fresh_meta(
            jammed_starts=[], frame_strains=[], frame_starts=[], arrest_starts=[]), 0
    sit.start(meta, spec.n_frames, "strains", progress, initial=first)
    try:
        _each_start(sit, first, frames, rheo, meta, count_starts=True, shear=lambda sim, k:
                    _shear_through_strains(sim, spec, plan, frames, rheo, meta, k))
    finally:
        sit.close()
    meta["jammed"] = bool(meta["jammed_starts"])
    meta.update(n_frames_written=len(frames), **sit.elapsed())
    return frames, rheo, meta


def _shear_through_strains(sim, spec, plan, frames, rheo, meta, k):
    """strains start ``k``: shear from rest through the increments of ``plan`` (``(increment,
    listed strain)``), a frame at each, or until it shear-jams."""
    todo = list(plan)
    done = 0
    while done < plan[-1][0]:
        res = record.advance_and_record(rheo, sim, spec.rheology_interval, start=k)
        done += 1
        meta["substeps"] += int(res["steps"])
        if res["jammed"]:
            meta["jammed_starts"].append(k)
            log.warning("start %d (seed %d) shear-jammed at strain %.4g; its frames stop there",
                        k, sim.config.seed, sim.state.strain)
            return
        while todo and todo[0][0] == done:
            frames.append(record.frame_from_sim(sim))
            meta["frame_strains"].append(todo.pop(0)[1])
            meta["frame_starts"].append(k)


def episode_protocol(cfg, spec) -> Protocol:
    """The run's protocol with ``stress=None`` taken from ``cfg``, checked against the env's
    default action range (``ValueError`` naming the parameter)."""
    protocol = spec.protocol.resolve(cfg.stress)
    protocol.check_range(*default_action_bounds(cfg.stress))
    return protocol


def _episode_step(env, protocol, done, dg, info, rheo):
    """One env step of an episode at increment ``done``: ``(target, terminated, info)``, its
    rheology record appended as the direct modes record theirs."""
    target = float(protocol.stress_at(done * dg))
    s0, t0 = info["strain"], info["time"]
    _, _, terminated, _, info = env.step(np.array([target], dtype=np.float64))
    rate, eta = interval_rheology(target, info["strain"] - s0, info["time"] - t0,
                                  info["shear_rate"])
    for k, v in (("strain", info["strain"]), ("time", info["time"]),
                 ("shear_rate", rate), ("eta_r", eta),
                 # as the direct path records them: the interval's last step
                 ("Z", info["step_Z"]), ("Z_mu", info["step_Z_mu"]),
                 ("substeps", info["substeps"]),
                 ("target_stress", target)):
        rheo.setdefault(k, []).append(v)
    return target, terminated, info


def _sample_episode(cfg, spec, progress, ckpt):
    protocol = episode_protocol(cfg, spec)
    sit = _Sitting(cfg, spec, ckpt)
    env = make_env(cfg, spec.rheology_interval)
    resumed = sit.resume()
    if resumed is not None:
        frames, rheo, meta, _ = resumed
        done = int(meta["increments_done"])
        _, info = env.reset(seed=int(cfg.seed), options={"checkpoint": str(ckpt.simckpt)})
        log.info("resuming %s at strain %.4g with %d frames", ckpt.partial, info["strain"],
                 len(frames))
    else:
        frames, rheo, meta, done = [], {}, sit.fresh_meta(), 0
        _, info = env.reset(seed=int(cfg.seed), options={"packing_seed": int(cfg.seed)})
        meta.update(env_id=ENV_ID, packing_seed=int(env.unwrapped.packing_seed),
                    protocol=protocol.to_dict(), frame_target_stress=[])
        if spec.increments("warmup_strain") == 0:
            frames.append(episodes.frame_from_env(env, info))
            meta["frame_target_stress"].append(float(info["target_stress"]))
    sit.start(meta, _total_increments(spec), "episode", progress, initial=done)
    try:
        start = _EnvStart(env, info, protocol, rheo, spec.rheology_interval)
        done = _shear_start(sit, start, frames, meta, done)
        meta["arrest_starts"] = [arrest_record(env.unwrapped.sim)]
    finally:
        sit.close()
        env.close()
    meta.update(increments_done=done, n_frames_written=len(frames), **sit.elapsed())
    return frames, rheo, meta


def _sample_arrest(cfg, spec, progress, ckpt):
    """arrest mode (:mod:`fcn_gnn.sample`): shear the packing of ``cfg.seed`` until confirmed
    arrest or ``max_strain``; one frame at confirmed arrest, none for a start that flows."""
    total = spec.increments("max_strain")
    sit = _Sitting(cfg, spec, ckpt)
    resumed = sit.resume()
    if resumed is not None:
        frames, rheo, meta, sim = resumed
        done = int(meta["increments_done"])
        log.info("resuming %s at strain %.4g", ckpt.partial, sim.state.strain)
    else:
        frames, rheo, meta, done = [], {}, sit.fresh_meta(), 0
        sim = Simulator(cfg)
    sit.start(meta, total, "arrest", progress, initial=done)
    try:
        while done < total and not sim.jammed:
            res = record.advance_and_record(rheo, sim, spec.rheology_interval)
            done += 1
            meta["substeps"] += int(res["steps"])
            sit.bar.update(1)
            sit.checkpoint(not sim.jammed, frames, rheo, meta, sim=sim, increments_done=done)
    finally:
        sit.close()
    if sim.jammed:  # the configuration at confirmed arrest
        frames = [record.frame_from_sim(sim)]
        meta.update(jammed=True, jammed_at_strain=float(sim.state.strain))
    else:
        log.info("seed %d still %s at max_strain %.4g: a flowing start, no frame", cfg.seed,
                 sim.arrest.state, spec.max_strain)
    meta.update(increments_done=done, n_frames_written=len(frames),
                arrest_starts=[arrest_record(sim)], **sit.elapsed())
    return frames, rheo, meta
