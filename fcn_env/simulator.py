"""The 2D LF-DEM simulator: one state, its pieces, the step loop, jamming and the rheology log.

A :class:`Simulator` holds the current :class:`~fcn_env.state.SimState` (positions, angles,
strain, time, spring stretches, the step ladder, the jamming window) and the pieces it
assembles from its config, and it is the only one to replace that state:

* :class:`fcn_env.pairlist.PairList` — pairs within the lubrication range plus a skin,
  staleness and rebuild (spring transfer, sparse pattern, per-pair work buffers);
* :func:`fcn_env.evaluation.evaluate` with :class:`~fcn_env.evaluation.ForceModel` — springs
  (capped by Coulomb and the Critical Load Model), assembly of R and F_E, one solve with two
  right-hand sides ``R [U_H, U_C] = [F_E, F_contact + F_ext]``, stress control
  ``shear_rate = (sigma_target - sigma_C,xy) / sigma_H,xy`` (or the imposed rate);
* :mod:`fcn_env.integrators` — ``step(state, evaluate, policy) -> (state, evaluation)``, Euler
  or predictor–corrector, with the step rule :class:`fcn_env.timestep.StepPolicy`;
* :class:`fcn_env.solver.ResistanceSolver` — factor reuse and PCG;
* :class:`fcn_env.arrest.ArrestMonitor` — candidate arrests and their confirmation;
* :mod:`fcn_env.observation` — what :meth:`Simulator.observe` returns;
* :mod:`fcn_env.checkpoint` — :meth:`Simulator.save` / :meth:`Simulator.load`;
* :mod:`fcn_env.disk_checks` — the checks of given disks (:meth:`Simulator.from_arrays`) and of
  the box against the pair-list range;
* :class:`fcn_env.rheology_log.RheologyLog` — the per-step log of :meth:`Simulator.rheology`.

Units are those of :mod:`fcn_env.config`; stresses leave the simulator in sigma0 units.
"""

from __future__ import annotations

import json
import time as _time
from dataclasses import replace

import numpy as np

from fcn_env import checkpoint, observables
from fcn_env.arrest import ArrestMonitor
from fcn_env.checkpoint import check_array
from fcn_env.config import ConfigError, SimConfig, given_box
from fcn_env.disk_checks import check_box, given_disks
from fcn_env.evaluation import EvaluationError, ForceModel, evaluate
from fcn_env.geometry import bidisperse_radii, box_for, lees_edwards_shift, wrap_positions
from fcn_env.integrators import INTEGRATORS
from fcn_env.observation import Observation, observation
from fcn_env.packing import random_packing
from fcn_env.pairlist import PairList
from fcn_env.progress import advance_to
from fcn_env.rheology_log import RheologyLog
from fcn_env.solver import ResistanceSolver
from fcn_env.state import SimState, SimulationError
from fcn_env.timestep import StepPolicy

__all__ = ["Simulator"]

SIX_PI = observables.SIX_PI
#: phase timers (``Simulator.timings``) count CPU time of this thread, so a busy machine does not
#: inflate them; ``advance()`` reports wall time separately
_cpu = _time.thread_time


class Simulator:
    """2D LF-DEM simulation of a sheared bidisperse suspension (see module docstring).

    Parameters
    ----------
    config:
        A :class:`SimConfig`.  The packing is drawn from ``config.seed``.
    """

    def __init__(self, config: SimConfig, *, _arrays=None):
        if not isinstance(config, SimConfig):
            raise ConfigError(f"config must be a SimConfig, got {type(config).__name__}")
        self.config = config
        strain = 0.0
        if _arrays is None:
            radii = bidisperse_radii(config.n_particles, config.size_ratio)
            box = box_for(radii, config.phi, config.aspect)
            pos = random_packing(radii, box, np.random.default_rng(config.seed))
            angles = np.zeros(len(radii))
        else:  # from_arrays and load: given disks (and from_arrays' initial strain)
            pos, radii, box, angles, *rest = _arrays
            strain = float(rest[0]) if rest else 0.0
        radii = np.ascontiguousarray(radii, dtype=np.float64)
        box = (float(box[0]), float(box[1]))
        pos = np.ascontiguousarray(pos, dtype=np.float64).copy()
        wrap_positions(pos, box[0], box[1], 0.0)
        #: the pieces built from the config (fcn_env.evaluation, .pairlist, .solver, .arrest)
        self.model = ForceModel.from_config(config, radii, box)
        self.pairlist = PairList(radii, box, config.lub_max_gap, config.skin)
        self.solver = ResistanceSolver.from_config(config)
        #: arrest classification of the criterion windows (fcn_env.arrest); ``jammed`` = arrested
        self.arrest = ArrestMonitor(config.jam_confirm_windows)
        check_box(box, radii, self.pairlist.r_list, config.lub_max_gap, config.skin)
        self._integrate = INTEGRATORS[config.integrator]
        self._target_stress = float(config.stress)
        #: the step rule (fcn_env.timestep): disp_max, the stability caps, the spring ladder
        self.policy = StepPolicy.from_config(config, radii, self.model, self._target_stress)
        #: external forces and torques (N, 3): (Fx, Fy, Tz), zero by default; writable
        self.external_force = np.zeros((len(radii), 3))
        self.steps = 0
        self.last_eta_r = float("nan")
        #: steps per binding time-step limit since construction (diagnostics, not checkpointed):
        #: "disp_max" (fastest particle or the shear rate), "disp_max_slip" (fastest sliding
        #: contact), "normal_mode" (explicit normal springs' stability), "spring_cap" (explicit
        #: tangential or rolling springs), "spring_h" (implicit springs: the step the solve
        #: assumed), "goal" (landing on a requested time or strain)
        self.step_limits: dict[str, int] = {}
        self.last_step_limit = "disp_max"
        self.timings = dict.fromkeys(
            ("neighbors", "contacts", "assembly", "solve", "stress", "integrate"), 0.0)
        self._warm_start = np.zeros((2, 3 * len(radii)))
        self._eval_cpu = 0.0
        self._rheo = RheologyLog()
        rate = float(config.shear_rate) if config.control == "rate" else 0.0
        self._state = SimState(pos, np.ascontiguousarray(angles, dtype=np.float64).copy(),
                               radii, box, strain, 0.0, lees_edwards_shift(strain, *box),
                               shear_rate=rate, spring_h=self.policy.spring_h_min)
        self._rebuild_list()

    @classmethod
    def from_arrays(cls, config: SimConfig, positions, radii, box, angles=None,
                    strain=0.0) -> Simulator:
        """Start from given disks: positions (N, 2), radii (N,), box = (Lx, Ly).

        ``strain`` sets the initial accumulated strain, hence the Lees–Edwards offset
        ``strain * Ly mod Lx`` of the periodic images.  The disks are checked by
        :func:`fcn_env.disk_checks.given_disks` (ConfigError naming what is wrong).
        """
        pos, rad, box, angles, strain = given_disks(positions, radii, box, angles, strain,
                                                    config.max_overlap_abort)
        cfg = config
        if config.n_particles != len(rad):
            # the constructor checks the given box against the list range of the real radii;
            # the config's own box check (about a generated packing) does not apply here
            with given_box():
                cfg = config.replace(n_particles=len(rad))
        return cls(cfg, _arrays=(pos, rad, box, np.asarray(angles, dtype=np.float64), strain))

    # ------------------------------------------------------------------ state (read-only)
    @property
    def state(self) -> SimState:
        """The current state (a copy: editing it does not change the simulator)."""
        return self._state.copy()

    n = property(lambda self: len(self._state.radii), doc="number of particles")
    radii = property(lambda self: self._state.radii, doc="radii (N,), units of a")
    box = property(lambda self: self._state.box, doc="(Lx, Ly), units of a")
    Lx = property(lambda self: self._state.box[0])
    Ly = property(lambda self: self._state.box[1])
    volume = property(lambda self: self.Lx * self.Ly,
                      doc="Lx Ly: the monolayer counts as a slab of thickness a = 1")
    pos = property(lambda self: self._state.positions, doc="positions (N, 2); do not edit")
    angles = property(lambda self: self._state.angles, doc="angles (N,); do not edit")
    strain = property(lambda self: self._state.strain)
    time = property(lambda self: self._state.time)
    shift = property(lambda self: self._state.shift,
                     doc="Lees–Edwards offset ``strain * Ly mod Lx`` of the image above the box")
    shear_rate = property(lambda self: self._state.shear_rate, doc="shear rate of the last step")
    kn = property(lambda self: self.model.kn, doc="normal spring constant (F0/a)")
    kt = property(lambda self: self.model.kt, doc="tangential spring constant (F0/a)")
    kr = property(lambda self: self.model.kr, doc="rolling spring constant (F0/a)")

    @property
    def target_stress(self) -> float:
        """The imposed shear stress sigma/sigma0 (stress control); writable (the env's action)."""
        return self._target_stress

    @target_stress.setter
    def target_stress(self, value) -> None:
        self._target_stress = float(value)
        self.policy = self.policy.at_stress(self._target_stress)

    @property
    def jammed(self) -> bool:
        """Shear-arrested: a candidate arrest confirmed by ``jam_confirm_windows`` further
        criterion windows (:attr:`arrest`, fcn_env.arrest)."""
        return self.arrest.arrested

    @jammed.setter
    def jammed(self, value: bool) -> None:
        # forcing the state (tools and tests): arrested at the current strain, or flowing
        if value and not self.arrest.arrested:
            self.arrest.state = "arrested"
            self.arrest.arrest_strain, self.arrest.arrest_time = self.strain, self.time
        elif not value:
            self.arrest.state = "flowing"
            self.arrest.arrest_strain = self.arrest.arrest_time = float("nan")
            self.arrest.window_strains = []

    def use_policy(self, policy: StepPolicy) -> None:
        """Step with another :class:`~fcn_env.timestep.StepPolicy` from now on (benchmark
        probes: e.g. ``dataclasses.replace(sim.policy, slip_limit=False)``); its floor follows
        :attr:`target_stress`."""
        self.policy = policy.at_stress(self._target_stress)

    def reconfigured(self, **changes) -> Simulator:
        """A simulator of ``config.replace(**changes)`` continuing from this state with a fresh
        solver (benchmarks: another solver mode or term on one warmed state)."""
        st = self._state
        sim = type(self)(self.config.replace(**changes),
                         _arrays=(st.positions, st.radii, st.box, st.angles))
        state = self.state_dict()
        del state["solver"]
        sim.load_state_dict(state)
        return sim

    # ------------------------------------------------------------------ evaluation
    def _rebuild_list(self):
        t0 = _cpu()
        st = self._state
        pos = st.positions.copy()
        xi, psi = self.pairlist.rebuild(pos, st.strain, st.shift, st.xi, st.psi)
        self._state = replace(st, positions=pos, xi=xi, psi=psi)
        self.solver.set_pattern(self.pairlist.indptr, self.pairlist.indices)
        self.timings["neighbors"] += _cpu() - t0

    def _evaluate(self, pos, strain, xi, psi, solver, warm_start, timings, with_slip=True,
                  spring_h=0.0):
        """:func:`fcn_env.evaluation.evaluate` with this simulator's pair list, force model,
        targets and external force; a failure becomes a SimulationError with a diagnosis."""
        try:
            return evaluate(self.model, self.pairlist, pos, strain,
                            lees_edwards_shift(strain, self.Lx, self.Ly), xi, psi, solver,
                            warm_start, self._target_stress, self._state.shear_rate,
                            self.external_force, timings, with_slip=with_slip,
                            spring_h=spring_h)
        except EvaluationError as e:
            what, max_ov, gd = e.args
            cfg = self.config
            raise SimulationError(
                f"simulation stopped at step {self.steps}, strain {self.strain:.5g}: {what} "
                f"(shear rate {gd!r}, kn={self.kn:g}, stress={self._target_stress:g}, "
                f"phi={cfg.phi}, disp_max={cfg.disp_max}). Stiffer springs (kn) or a smaller "
                f"disp_max usually cure this; phi near jamming may simply not flow.") from None

    def _step_evaluate(self, pos, strain, xi, psi, spring_h=0.0, keep_warm_start=True):
        """The ``evaluate`` an integrator calls: the run's solver, warm-started from the last
        kept solution (``keep_warm_start`` keeps this one's)."""
        t0 = _cpu()
        ev = self._evaluate(pos, strain, xi, psi, self.solver, self._warm_start, self.timings,
                            spring_h=spring_h)
        if keep_warm_start:
            self._warm_start[0] = ev.U_H
            self._warm_start[1] = ev.U_C
        self._eval_cpu += _cpu() - t0
        return ev

    def evaluate(self, xi=None, psi=None, solver=None, spring_h=0.0, with_slip=True):
        """The :class:`~fcn_env.evaluation.Evaluation` at the current positions and strain with
        stretches ``xi``, ``psi`` (default: copies of the state's; capped in place) and
        ``solver`` (default: a fresh direct solver on the current pattern).  Leaves the
        trajectory alone; the pair list's work buffers (``ev.buf``) hold its per-pair results
        until the next evaluation."""
        st = self._state
        if solver is None:
            solver = ResistanceSolver("direct")
            solver.set_pattern(self.pairlist.indptr, self.pairlist.indices)
        return self._evaluate(st.positions, st.strain,
                              st.xi.copy() if xi is None else xi,
                              st.psi.copy() if psi is None else psi, solver, None,
                              dict.fromkeys(self.timings, 0.0), with_slip=with_slip,
                              spring_h=spring_h)

    # ------------------------------------------------------------------ stepping
    def step(self, dt_limit=None, strain_goal=None):
        """One time step; returns its length dt.

        ``dt_limit`` caps dt (to land on a requested time); ``strain_goal`` caps dt so that the
        strain does not pass it with the shear rate of this step (exact for Euler).
        """
        if self.pairlist.stale(self._state.strain):
            self._rebuild_list()
        t0, self._eval_cpu = _cpu(), 0.0
        state, ev = self._integrate(self._state, self._step_evaluate, self.policy,
                                    dt_limit=dt_limit, strain_goal=strain_goal)
        self.pairlist.add_displacement(ev.U, ev.dt)
        self.timings["integrate"] += _cpu() - t0 - self._eval_cpu
        self._state = state
        self.steps += 1
        self.last_step_limit = ev.limit
        self.step_limits[ev.limit] = self.step_limits.get(ev.limit, 0) + 1
        cfg = self.config
        if cfg.control == "stress":
            self._close_jam_window(cfg)
            eta = observables.eta_r(self._target_stress, ev.shear_rate)
        else:
            eta = observables.eta_r(SIX_PI * (ev.shear_rate * ev.sigma_H + ev.sigma_C),
                                    ev.shear_rate)
        self.last_eta_r = float(eta)
        nf = int(np.count_nonzero(ev.buf.cstate >= 2))
        z, z_mu = observables.coordination_numbers(self.n, ev.n_contact, nf)
        self._rheo.append(state.strain, state.time, ev.shear_rate, eta, z, z_mu)
        return ev.dt

    def _close_jam_window(self, cfg):
        """Shear arrest: over a window of time long enough to shear by jam_strain at the
        threshold rate jam_rate * stress, the mean shear rate stayed below that threshold (a
        mean, not the instantaneous rate: contact chatter makes the latter fluctuate); the
        monitor confirms a candidate over the next windows (fcn_env.arrest)."""
        st = self._state
        rate_c = cfg.jam_rate * self._target_stress
        span = st.time - st.jam_t0
        if span >= cfg.jam_strain / rate_c:
            dg = st.strain - st.jam_g0
            self.arrest.close_window(st.strain, st.time, dg, dg / span < rate_c)
            self._state = replace(st, jam_t0=st.time, jam_g0=st.strain)

    def advance(self, strain=None, time=None, progress=False, stop_on_jam=True, max_steps=None):
        """Advance by a strain increment or a time increment (exactly one of them).

        Returns ``{strain, time, steps, jammed, wall_time, shear_rate, eta_r, arrest}``.  Under
        stress control a shear-arrested sample stops early with ``jammed=True`` (unless
        stop_on_jam=False): a candidate arrest confirmed by ``jam_confirm_windows`` further
        criterion windows (fcn_env.arrest).  A candidate still being confirmed when the goal is
        reached carries over to the next call.  ``arrest`` is
        :meth:`fcn_env.arrest.ArrestMonitor.summary`: ``state`` ("flowing", "candidate",
        "arrested"), ``strain_at_arrest``, the candidate's window strains, and the slow episodes
        that resumed during this call (``n_resumed_episodes``, ``resumed_episodes``).  A jammed
        sample has no steady viscosity, and its ``eta_r`` is NaN (the key stays).

        Raises :class:`SimulationError` when :data:`fcn_env.progress.STALL_STEPS` steps in a row
        leave the strain (``strain=``) or the time (``time=``) unchanged (dt = 0, or below the
        resolution of the accumulated value), or when ``max_steps`` (an integer >= 1; None = no
        limit) steps did not reach the goal; the message names the binding step limit.
        """
        if (strain is None) == (time is None):
            raise ValueError("advance() needs exactly one of strain= or time=")
        if max_steps is not None and (isinstance(max_steps, (bool, np.bool_))
                                      or not isinstance(max_steps, (int, np.integer))
                                      or max_steps < 1):
            raise ValueError(f"advance(max_steps={max_steps!r}): must be None or an integer >= 1")
        w0 = _time.perf_counter()  # wall clock for the summary
        steps0 = self.steps
        episodes0 = len(self.arrest.episodes)
        if strain is not None:
            strain = float(strain)
            if not np.isfinite(strain) or strain < 0:
                raise ValueError(f"advance(strain={strain!r}): must be a finite value >= 0")
            if self.config.control == "rate" and self.shear_rate == 0 and strain > 0:
                raise ValueError("advance(strain=...) with shear_rate=0 never gets there; "
                                 "use advance(time=...)")
            advance_to(self, strain, "strain", self.strain + strain, progress, stop_on_jam,
                       max_steps)
        else:
            time = float(time)
            if not np.isfinite(time) or time < 0:
                raise ValueError(f"advance(time={time!r}): must be a finite value >= 0")
            advance_to(self, time, "time", self.time + time, progress, stop_on_jam, max_steps)
        return {"strain": self.strain, "time": self.time, "steps": self.steps - steps0,
                "jammed": self.jammed, "wall_time": _time.perf_counter() - w0,
                "shear_rate": self.shear_rate,
                "eta_r": float("nan") if self.jammed else self.last_eta_r,
                "arrest": self.arrest.summary(episodes_since=episodes0)}

    # ------------------------------------------------------------------ observables
    def rheology(self, clear=False) -> dict:
        """Per-step time series (strain, time, shear_rate, eta_r, Z, Z_mu) since the last clear
        (:class:`fcn_env.rheology_log.RheologyLog`)."""
        return self._rheo.series(clear)

    def observe(self) -> Observation:
        """Contacts, forces, stresses and labels of the current configuration (no side effects
        on the trajectory: a fresh direct solve on copies of the stretches)."""
        if self.pairlist.stale(self._state.strain):
            self._rebuild_list()
        ev = self.evaluate(with_slip=False)
        return observation(ev, self.pairlist.pairs, self._state, self.volume,
                           self.config.control == "stress", self._target_stress, self.jammed)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        """The state of every piece, ``{piece: {name: array or Python scalar}}`` (copies).

        A checkpoint is the union of these (plus a checksum); :meth:`load_state_dict` restores
        them so that continuing is bit-identical.
        """
        st = self._state
        return {
            "simulator": {
                "config": json.dumps(self.config.to_dict()),
                "positions": st.positions.copy(), "angles": st.angles.copy(),
                "radii": st.radii.copy(), "box": np.array(st.box),
                "strain": float(st.strain), "time": float(st.time),
                "target_stress": float(self._target_stress),
                "shear_rate": float(st.shear_rate), "steps": int(self.steps),
                "jammed": bool(self.jammed), "jam_t0": float(st.jam_t0),
                "jam_g0": float(st.jam_g0), "last_eta_r": float(self.last_eta_r),
                **self.arrest.state_dict(),
                "external_force": np.array(self.external_force, dtype=np.float64),
                "warm_start": self._warm_start.copy(),
                "spring_h": float(st.spring_h),
            },
            "pairlist": self.pairlist.state_dict(st.xi, st.psi),
            "solver": self.solver.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output of a simulator of the same config and radii (a
        missing ``solver`` piece keeps this simulator's solver, on the restored pattern).

        Raises :class:`SimulationError` naming the piece and value when an array has the wrong
        shape, non-finite values or pair indices outside ``0 <= i < j < N``.
        """
        st = state["simulator"]
        n = self.n
        try:
            xi, psi = self.pairlist.load_state_dict(state["pairlist"])
        except ValueError as e:
            raise SimulationError(str(e)) from None
        for name, shape in (("positions", (n, 2)), ("angles", (n,)),
                            ("external_force", (n, 3)), ("warm_start", (2, 3 * n))):
            check_array(f"simulator.{name}", st[name], shape)
        self.steps = int(st["steps"])
        self.last_eta_r = float(st["last_eta_r"])
        try:
            self.arrest.load_state_dict(st, jammed=bool(st["jammed"]))
        except (ValueError, TypeError) as e:
            raise SimulationError(f"simulator.arrest: {e}") from None
        self.external_force = np.array(st["external_force"], dtype=np.float64)
        self.solver.set_pattern(self.pairlist.indptr, self.pairlist.indices)
        self._warm_start = np.array(st["warm_start"], dtype=np.float64)
        self.target_stress = float(st["target_stress"])
        # the step the next implicit solve assumes; a state saved with explicit springs (or
        # before implicit springs existed) starts from the initial value
        h = float(st.get("spring_h", 0.0))
        old = self._state
        self._state = SimState(
            np.array(st["positions"], dtype=np.float64), np.array(st["angles"], dtype=np.float64),
            old.radii, old.box, float(st["strain"]), float(st["time"]),
            lees_edwards_shift(float(st["strain"]), *old.box), xi, psi,
            float(st["shear_rate"]),
            h if (self.policy.implicit and h > 0.0) else self.policy.spring_h_min,
            float(st["jam_t0"]), float(st["jam_g0"]))
        if "solver" in state:
            try:
                self.solver.load_state_dict(state["solver"])
            except ValueError as e:
                raise SimulationError(f"solver: {e}") from e

    def save(self, path):
        """Write an HDF5 checkpoint atomically (:func:`fcn_env.checkpoint.save`): one group per
        piece of :meth:`state_dict` and a SHA-256 checksum of all of it."""
        checkpoint.save(path, self.state_dict())

    @classmethod
    def load(cls, path) -> Simulator:
        """Restore a checkpoint written by :meth:`save`; continuing is bit-identical.

        Any problem (not HDF5, incomplete, another format, a missing dataset, a checksum
        mismatch, inconsistent arrays) raises :class:`SimulationError` naming the file.
        """
        return checkpoint.load(path, cls._from_checkpoint)

    @classmethod
    def _from_checkpoint(cls, cfg, state) -> Simulator:
        st = state["simulator"]
        box = np.asarray(st["box"])
        sim = cls(cfg, _arrays=(st["positions"], np.asarray(st["radii"]), (box[0], box[1]),
                                st["angles"]))
        sim.load_state_dict(state)
        return sim

