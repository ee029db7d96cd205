"""The 2D LF-DEM simulator: state, one time step, jamming, rheology log, observe, checkpoints.

The method lives in its pieces, which the :class:`Simulator` assembles from its config:

* :class:`fcn_env.pairlist.PairList` — pairs within the lubrication range plus a skin, their
  spring stretches, staleness and rebuild (spring transfer, sparse pattern);
* :func:`fcn_env.evaluation.evaluate` — springs (explicit, capped by Coulomb and the Critical
  Load Model), assembly of R and F_E, one solve with two right-hand sides
  ``R [U_H, U_C] = [F_E, F_contact + F_ext]``, stress control
  ``shear_rate = (sigma_target - sigma_C,xy) / sigma_H,xy`` (or the imposed rate);
* :mod:`fcn_env.integrators` — Euler or predictor–corrector update of positions, angles, strain
  and stretches with the adaptive step of :meth:`Simulator._timestep`;
* :class:`fcn_env.solver.ResistanceSolver` — factor reuse and PCG;
* :mod:`fcn_env.observables` — eta_r, Z, Z_mu, stress parts and labels.

A checkpoint is the union of the pieces' ``state_dict()`` with a SHA-256 checksum.

Units are those of :mod:`fcn_env.config`; stresses leave the simulator in sigma0 units.
"""

from __future__ import annotations

import json
import time as _time
from dataclasses import dataclass, field

import numpy as np

from fcn_env import checkpoint, hydro, observables
from fcn_env.arrest import ArrestMonitor
from fcn_env.checkpoint import check_array
from fcn_env.config import ConfigError, SimConfig, given_box
from fcn_env.evaluation import EvaluationError, ForceModel, evaluate
from fcn_env.geometry import (
    bidisperse_radii,
    box_for,
    check_disks,
    lees_edwards_shift,
    wrap_positions,
)
from fcn_env.integrators import INTEGRATORS
from fcn_env.neighbors import find_pairs, pair_separations
from fcn_env.packing import random_packing
from fcn_env.pairlist import PairList
from fcn_env.solver import ResistanceSolver
from fcn_env.state import SimState, SimulationError
from fcn_env.timestep import StepPolicy

SIX_PI = observables.SIX_PI
#: phase timers (``Simulator.timings``) count CPU time of this thread, so a busy machine does not
#: inflate them; ``advance()`` reports wall time separately
_cpu = _time.thread_time
@dataclass
class Observation:
    """Contacts, stresses and labels of the current configuration (see docs/architecture.md)."""

    contact_pairs: np.ndarray
    contact_states: np.ndarray
    normal_forces: np.ndarray
    tangential_forces: np.ndarray
    rolling_forces: np.ndarray
    #: per contact: the rolling spring is at its cap mu_r (F_N - F0) (independent of the state,
    #: whose 3 means tangential sliding)
    rolling_at_cap: np.ndarray
    stress: np.ndarray
    stress_parts: dict
    shear_rate: float
    eta_r: float
    Z: float
    Z_mu: float
    Z_nr: float
    Z_mu_nr: float
    frictional_fraction: float
    node_labels: np.ndarray
    edge_labels: np.ndarray
    strain: float
    time: float
    jammed: bool
    max_overlap: float
    mean_overlap: float
    extra: dict = field(default_factory=dict)

    def __getitem__(self, key):  # mapping-style access for convenience
        return getattr(self, key)

    def keys(self):
        return [k for k in self.__dataclass_fields__]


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
        if _arrays is None:
            radii = bidisperse_radii(config.n_particles, config.size_ratio)
            box = box_for(radii, config.phi, config.aspect)
            rng = np.random.default_rng(config.seed)
            pos = random_packing(radii, box, rng)
            angles = np.zeros(len(radii))
        else:
            pos, radii, box, angles = _arrays
        self.n = len(radii)
        self.radii = np.ascontiguousarray(radii, dtype=np.float64)
        self.Lx, self.Ly = float(box[0]), float(box[1])
        self.pos = np.ascontiguousarray(pos, dtype=np.float64).copy()
        self.angles = np.ascontiguousarray(angles, dtype=np.float64).copy()
        wrap_positions(self.pos, self.Lx, self.Ly, 0.0)
        self.strain = 0.0
        self.time = 0.0
        self.volume = self.Lx * self.Ly  # monolayer = slab of thickness a = 1
        self._target_stress = float(config.stress)
        self.shear_rate = float(config.shear_rate) if config.control == "rate" else 0.0
        self.external_force = np.zeros((self.n, 3))
        self.kn = config.kn_value
        self.kt = config.kt_value
        self.kr = config.kr_value
        self.use_slide = config.mu_s > 0.0
        self.use_roll = config.mu_r > 0.0
        self.lfdem = config.contact_law == "lfdem"
        #: arrest classification of the criterion windows (fcn_env.arrest); ``jammed`` = arrested
        self.arrest = ArrestMonitor(config.jam_confirm_windows)
        self._jam_t0 = 0.0  # start (time, strain) of the current jamming window
        self._jam_g0 = 0.0
        self.steps = 0
        #: steps per binding time-step limit since construction (diagnostics, not checkpointed):
        #: "disp_max" (fastest particle or the shear rate), "disp_max_slip" (fastest sliding
        #: contact), "normal_mode" (explicit normal springs' stability), "spring_cap" (explicit
        #: tangential or rolling springs), "spring_h" (implicit springs: the step the solve
        #: assumed), "goal" (landing on a requested time or strain)
        self.step_limits: dict[str, int] = {}
        self._limit = "disp_max"
        self.timings = dict.fromkeys(
            ("neighbors", "contacts", "assembly", "solve", "stress", "integrate"), 0.0)
        self.solver = ResistanceSolver.from_config(config)
        self._X0 = np.zeros((2, 3 * self.n))
        self._rheo = {k: [] for k in ("strain", "time", "shear_rate", "eta_r", "Z", "Z_mu")}
        self.model = ForceModel.from_config(config, self.radii, (self.Lx, self.Ly))
        self.pairlist = PairList(self.radii, (self.Lx, self.Ly), config.lub_max_gap, config.skin)
        self.r_list = self.pairlist.r_list
        if min(self.Lx, self.Ly) < 2.0 * self.r_list:
            raise ConfigError(
                f"box {self.Lx:.4g} x {self.Ly:.4g} a is smaller than twice the pair-list range "
                f"2 * {self.r_list:.4g} = {2.0 * self.r_list:.4g} a (2 a_max (1 + lub_max_gap/2) "
                f"+ skin, a_max={self.radii.max():g}, lub_max_gap={config.lub_max_gap}, "
                f"skin={config.skin}): the minimum image would not be unique; use a larger box "
                f"(more particles or lower phi) or a smaller lub_max_gap / skin")
        self._integrate = INTEGRATORS[config.integrator]
        self._rebuild_list()
        self.last_eta_r = float("nan")
        #: the step rule (fcn_env.timestep): disp_max, the stability caps, the spring ladder
        self.policy = StepPolicy.from_config(config, self.radii, self.model, self.target_stress)
        # implicit springs: the step length h the next solve assumes (a step never exceeds it;
        # it follows the steps taken on the ladder of fcn_env.timestep.next_spring_h)
        self._spring_h = self.policy.spring_h_min

    def use_policy(self, policy: StepPolicy) -> None:
        """Step with another :class:`~fcn_env.timestep.StepPolicy` from now on (benchmark
        probes: e.g. ``dataclasses.replace(sim.policy, slip_limit=False)``); its floor follows
        :attr:`target_stress`."""
        self.policy = policy.at_stress(self.target_stress)

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_arrays(cls, config: SimConfig, positions, radii, box, angles=None,
                    strain=0.0) -> Simulator:
        """Start from given disks: positions (N, 2), radii (N,), box = (Lx, Ly).

        ``strain`` sets the initial accumulated strain, hence the Lees–Edwards offset
        ``strain * Ly mod Lx`` of the periodic images.
        """
        pos, rad, box = check_disks(positions, radii, box, error=ConfigError)
        if pos.shape[0] < 2:
            raise ConfigError(f"need at least 2 particles, got {pos.shape[0]}")
        if angles is None:
            angles = np.zeros(len(rad))
        if not np.isfinite(strain):
            raise ConfigError(f"strain={strain!r} must be finite")
        # positions outside the box re-enter through the sheared boundary with the offset of
        # this strain (the constructor wraps with the offset of strain 0)
        wrap_positions(pos, box[0], box[1], lees_edwards_shift(float(strain), box[0], box[1]))
        _check_overlaps(pos, rad, box, lees_edwards_shift(float(strain), box[0], box[1]),
                        config.max_overlap_abort)
        cfg = config
        if config.n_particles != len(rad):
            # the constructor checks the given box against the list range of the real radii;
            # the config's own box check (about a generated packing) does not apply here
            with given_box():
                cfg = config.replace(n_particles=len(rad))
        sim = cls(cfg, _arrays=(pos, rad, box, np.asarray(angles, dtype=np.float64)))
        if strain:
            sim.strain = float(strain)
            sim.pairlist.keys = np.zeros(0, dtype=np.int64)
            sim._rebuild_list()
        return sim

    # ------------------------------------------------------------------ state
    @property
    def box(self) -> tuple:
        return (self.Lx, self.Ly)

    @property
    def shift(self) -> float:
        """Lees–Edwards offset ``strain * Ly mod Lx`` of the image above the box."""
        return lees_edwards_shift(self.strain, self.Lx, self.Ly)

    def _shift_at(self, strain):
        return lees_edwards_shift(strain, self.Lx, self.Ly)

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

    @property
    def state(self) -> SimState:
        return SimState(self.pos.copy(), self.angles.copy(), self.radii.copy(), self.box,
                        float(self.strain), float(self.time), self.shift)

    # ------------------------------------------------------------------ pair list
    #: the pair list's arrays, by their historical names (read-only views of the pieces)
    pairs = property(lambda self: self.pairlist.pairs)
    keys = property(lambda self: self.pairlist.keys)
    xi = property(lambda self: self.pairlist.xi)
    psi = property(lambda self: self.pairlist.psi)
    _disp = property(lambda self: self.pairlist.disp)
    _strain_at_build = property(lambda self: self.pairlist.strain_at_build)
    indptr = property(lambda self: self.pairlist.indptr)
    indices = property(lambda self: self.pairlist.indices)
    cstate = property(lambda self: self.pairlist.buf.cstate)
    coef = property(lambda self: self.pairlist.buf.coef)
    data = property(lambda self: self.pairlist.buf.data)

    def _rebuild_list(self):
        t0 = _cpu()
        self.pairlist.rebuild(self.pos, self.strain, self.shift)
        self.solver.set_pattern(self.pairlist.indptr, self.pairlist.indices)
        self.timings["neighbors"] += _cpu() - t0

    def _list_stale(self):
        return self.pairlist.stale(self.strain)

    # ------------------------------------------------------------------ one evaluation
    def _evaluate_at(self, pos, strain, xi, psi, solver, X0, with_slip=True, spring_h=0.0):
        """:func:`fcn_env.evaluation.evaluate` at this simulator's pair list, force model,
        target and external force; a failure becomes a SimulationError with a diagnosis."""
        try:
            return evaluate(self.model, self.pairlist, pos, strain, self._shift_at(strain), xi,
                            psi, solver, X0, self.target_stress, self.shear_rate,
                            self.external_force, self.timings, with_slip=with_slip,
                            spring_h=spring_h)
        except EvaluationError as e:
            what, max_ov, gd = e.args
            raise SimulationError(self._diagnose(what, max_ov, gd)) from None

    def _diagnose(self, what, max_ov, gd):
        cfg = self.config
        return (f"simulation stopped at step {self.steps}, strain {self.strain:.5g}: {what} "
                f"(shear rate {gd!r}, kn={self.kn:g}, stress={self.target_stress:g}, "
                f"phi={cfg.phi}, disp_max={cfg.disp_max}). Stiffer springs (kn) or a smaller "
                f"disp_max usually cure this; phi near jamming may simply not flow.")

    # ------------------------------------------------------------------ stepping
    def step(self, dt_limit=None, strain_goal=None):
        """One time step.

        ``dt_limit`` caps dt (to land on a requested time); ``strain_goal`` caps dt so that the
        strain does not pass it with the shear rate of this step (exact for Euler).
        """
        if self._list_stale():
            self._rebuild_list()
        cfg = self.config
        ev, dt = self._integrate(self, dt_limit, strain_goal)
        self.steps += 1
        self.step_limits[self._limit] = self.step_limits.get(self._limit, 0) + 1
        self.shear_rate = ev.shear_rate
        # shear arrest: over a window of time long enough to shear by jam_strain at the
        # threshold rate jam_rate * stress, the mean shear rate stayed below that threshold
        # (a mean, not the instantaneous rate: contact chatter makes the latter fluctuate);
        # the monitor confirms a candidate over the next windows (fcn_env.arrest)
        if cfg.control == "stress":
            rate_c = cfg.jam_rate * self.target_stress
            span = self.time - self._jam_t0
            if span >= cfg.jam_strain / rate_c:
                dg = self.strain - self._jam_g0
                self.arrest.close_window(self.strain, self.time, dg, dg / span < rate_c)
                self._jam_t0, self._jam_g0 = self.time, self.strain
            eta = observables.eta_r(self.target_stress, ev.shear_rate)
        else:
            eta = observables.eta_r(SIX_PI * (ev.shear_rate * ev.sigma_H + ev.sigma_C),
                                    ev.shear_rate)
        self.last_eta_r = float(eta)
        nf = int(np.count_nonzero(self.cstate >= 2))
        z, z_mu = observables.coordination_numbers(self.n, ev.n_contact, nf)
        rh = self._rheo
        rh["strain"].append(self.strain)
        rh["time"].append(self.time)
        rh["shear_rate"].append(ev.shear_rate)
        rh["eta_r"].append(eta)
        rh["Z"].append(z)
        rh["Z_mu"].append(z_mu)
        return dt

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

        Raises :class:`SimulationError` when :data:`STALL_STEPS` steps in a row leave the strain
        (``strain=``) or the time (``time=``) unchanged (dt = 0, or below the resolution of the
        accumulated value), or when ``max_steps`` (an integer >= 1; None = no limit) steps did
        not reach the goal; the message names the binding step limit.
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
            goal = self.strain + strain
            bar = _bar(progress, strain, "strain")
            watch = _Progress(self, f"strain={strain!r}", "strain", max_steps, bar)
            last = self.strain
            while self.strain < goal - 1e-12 * max(1.0, abs(goal)):
                watch.step(strain_goal=goal)
                if bar is not None:
                    bar.update(max(0.0, min(self.strain, goal) - last))
                    last = min(self.strain, goal)
                if self.jammed and stop_on_jam:
                    break
        else:
            time = float(time)
            if not np.isfinite(time) or time < 0:
                raise ValueError(f"advance(time={time!r}): must be a finite value >= 0")
            goal = self.time + time
            bar = _bar(progress, time, "time")
            watch = _Progress(self, f"time={time!r}", "time", max_steps, bar)
            last = self.time
            while self.time < goal - 1e-15 * max(1.0, goal):
                watch.step(dt_limit=goal - self.time)
                if bar is not None:
                    bar.update(self.time - last)
                    last = self.time
                if self.jammed and stop_on_jam:
                    break
        if bar is not None:
            bar.close()
        return {"strain": self.strain, "time": self.time, "steps": self.steps - steps0,
                "jammed": self.jammed, "wall_time": _time.perf_counter() - w0,
                "shear_rate": self.shear_rate,
                "eta_r": float("nan") if self.jammed else self.last_eta_r,
                "arrest": self.arrest.summary(episodes_since=episodes0)}

    # ------------------------------------------------------------------ observables
    def rheology(self, clear=False) -> dict:
        """Per-step time series (strain, time, shear_rate, eta_r, Z, Z_mu) since the last clear."""
        out = {k: np.asarray(v, dtype=np.float64) for k, v in self._rheo.items()}
        if clear:
            for v in self._rheo.values():
                v.clear()
        return out

    def observe(self) -> Observation:
        """Contacts, forces, stresses and labels of the current configuration (no side effects
        on the trajectory: a fresh direct solve on copies of the stretches)."""
        if self._list_stale():
            self._rebuild_list()
        xi = self.xi.copy()
        psi = self.psi.copy()
        solver = ResistanceSolver("direct")
        solver.set_pattern(self.indptr, self.indices)
        saved_t = dict(self.timings)
        ev = self._evaluate_at(self.pos, self.strain, xi, psi, solver, None, with_slip=False)
        self.timings = saved_t
        b = self.pairlist.buf
        gd = ev.shear_rate
        S_lub = hydro.lubrication_forces(self.pairs, ev.dx, ev.dy, ev.r, b.coef, ev.U, gd,
                                         b.flub)
        idx = np.nonzero(b.cstate > 0)[0]
        pairs = self.pairs[idx]
        dxy = np.column_stack([ev.dx[idx], ev.dy[idx]])
        nvec = dxy / ev.r[idx, None]
        fn = b.fn[idx]
        ft = b.ft[idx]
        parts = observables.stress_parts(gd, self.volume, S_lub, dxy.T @ (fn[:, None] * nvec),
                                         dxy.T @ ft)
        stress = sum(parts.values())
        states = b.cstate[idx].astype(np.int8)
        coord = observables.coordination(self.n, pairs, states)
        ov = self.radii[pairs[:, 0]] + self.radii[pairs[:, 1]] - ev.r[idx]
        if self.config.control == "stress":
            eta = observables.eta_r(self.target_stress, gd)
        else:
            eta = observables.eta_r(stress[0, 1], gd)
        return Observation(
            contact_pairs=pairs.copy(), contact_states=states,
            normal_forces=fn.copy(), tangential_forces=ft.copy(),
            rolling_forces=b.fr[idx].copy(), rolling_at_cap=b.rcap[idx].astype(bool),
            stress=stress, stress_parts=parts, shear_rate=float(gd), eta_r=float(eta),
            Z=coord["Z"], Z_mu=coord["Z_mu"], Z_nr=coord["Z_nr"], Z_mu_nr=coord["Z_mu_nr"],
            frictional_fraction=coord["frictional_fraction"],
            node_labels=coord["node_labels"], edge_labels=coord["edge_labels"],
            strain=float(self.strain), time=float(self.time), jammed=bool(self.jammed),
            max_overlap=float(ov.max()) if len(ov) else 0.0,
            mean_overlap=float(ov.mean()) if len(ov) else 0.0,
            extra={"velocities": ev.U.reshape(self.n, 3).copy(), "sigma_H": ev.sigma_H,
                   "sigma_C": ev.sigma_C})

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        """The state of every piece, ``{piece: {name: array or Python scalar}}`` (copies).

        A checkpoint is the union of these (plus a checksum); :meth:`load_state_dict` restores
        them so that continuing is bit-identical.
        """
        return {
            "simulator": {
                "config": json.dumps(self.config.to_dict()),
                "positions": self.pos.copy(), "angles": self.angles.copy(),
                "radii": self.radii.copy(), "box": np.array([self.Lx, self.Ly]),
                "strain": float(self.strain), "time": float(self.time),
                "target_stress": float(self.target_stress),
                "shear_rate": float(self.shear_rate), "steps": int(self.steps),
                "jammed": bool(self.jammed), "jam_t0": float(self._jam_t0),
                "jam_g0": float(self._jam_g0), "last_eta_r": float(self.last_eta_r),
                **self.arrest.state_dict(),
                "external_force": np.array(self.external_force, dtype=np.float64),
                "warm_start": self._X0.copy(),
                "spring_h": float(self._spring_h),
            },
            "pairlist": self.pairlist.state_dict(),
            "solver": self.solver.state_dict(),
        }

    def load_state_dict(self, state: dict) -> None:
        """Restore :meth:`state_dict` output of a simulator of the same config and radii.

        Raises :class:`SimulationError` naming the piece and value when an array has the wrong
        shape, non-finite values or pair indices outside ``0 <= i < j < N``.
        """
        st, so = state["simulator"], state["solver"]
        n = self.n
        try:
            self.pairlist.load_state_dict(state["pairlist"])
        except ValueError as e:
            raise SimulationError(str(e)) from None
        for name, shape, arr in (("simulator.positions", (n, 2), st["positions"]),
                                 ("simulator.angles", (n,), st["angles"]),
                                 ("simulator.external_force", (n, 3), st["external_force"]),
                                 ("simulator.warm_start", (2, 3 * n), st["warm_start"])):
            check_array(name, arr, shape)
        self.pos[:] = st["positions"]
        self.angles[:] = st["angles"]
        for name, attr in (("strain", "strain"), ("time", "time"),
                           ("target_stress", "target_stress"), ("shear_rate", "shear_rate"),
                           ("jam_t0", "_jam_t0"), ("jam_g0", "_jam_g0"),
                           ("last_eta_r", "last_eta_r")):
            setattr(self, attr, float(st[name]))
        self.steps = int(st["steps"])
        try:
            self.arrest.load_state_dict(st, jammed=bool(st["jammed"]))
        except (ValueError, TypeError) as e:
            raise SimulationError(f"simulator.arrest: {e}") from None
        self.external_force = np.array(st["external_force"], dtype=np.float64)
        self.solver.set_pattern(self.pairlist.indptr, self.pairlist.indices)
        self._X0 = np.array(st["warm_start"], dtype=np.float64)
        # the step the next implicit solve assumes; a state saved with explicit springs (or
        # before implicit springs existed) starts from the initial value
        h = float(st.get("spring_h", 0.0))
        self._spring_h = h if (self.policy.implicit and h > 0.0) else self.policy.spring_h_min
        try:
            self.solver.load_state_dict(so)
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


def _check_overlaps(pos, radii, box, shift, limit):
    """Refuse given disks (ConfigError naming the particles) of which a pair overlaps by more
    than ``limit`` (units of a; ``max_overlap_abort``, where a step would abort) or whose centres
    coincide (no contact normal exists)."""
    pairs = find_pairs(pos, radii, box, shift, 0.0)  # r < a_i + a_j
    r = pair_separations(pos, pairs, float(box[0]), float(box[1]), float(shift))[2]
    overlap = radii[pairs[:, 0]] + radii[pairs[:, 1]] - r
    bad = np.nonzero((overlap > limit) | (r == 0.0))[0]
    if len(bad):
        k = bad[np.argmax(overlap[bad])]
        i, j = (int(x) for x in pairs[k])
        what = "their centres coincide" if r[k] == 0.0 else f"centres {r[k]:.4g} a apart"
        raise ConfigError(
            f"positions: particles {i} and {j} overlap by {overlap[k]:.4g} a ({what}), more than "
            f"max_overlap_abort={limit} a; {len(bad)} pair(s) overlap that much. Allowed: "
            f"overlaps <= max_overlap_abort (separate the disks, or raise max_overlap_abort)")


#: ``advance`` stops with SimulationError after this many steps in a row that leave its goal's
#: variable (strain or time) unchanged
STALL_STEPS = 1000


class _Progress:
    """The steps of one ``Simulator.advance`` call, watched for progress (see there)."""

    def __init__(self, sim, request, variable, max_steps, bar=None):
        self.sim, self.request, self.variable, self.max_steps = sim, request, variable, max_steps
        self.bar = bar  # a progress bar to close when a step raises
        self.steps0 = sim.steps
        self.stalled = 0

    def step(self, **goal):
        """Take one step; raise SimulationError when the budget is spent or steps stall (the
        progress bar, if any, is closed when anything raises)."""
        try:
            self._step(goal)
        except BaseException:
            if self.bar is not None:
                self.bar.close()
            raise

    def _step(self, goal):
        sim = self.sim
        taken = sim.steps - self.steps0
        if self.max_steps is not None and taken >= self.max_steps:
            raise SimulationError(
                f"advance({self.request}) did not reach its goal in max_steps={self.max_steps} "
                f"steps (now at strain {sim.strain:.6g}, time {sim.time:.6g}; the step is "
                f"limited by {sim._limit}, shear rate {sim.shear_rate:.3g})")
        before = getattr(sim, self.variable)
        dt = sim.step(**goal)
        self.stalled = self.stalled + 1 if getattr(sim, self.variable) == before else 0
        if self.stalled >= STALL_STEPS:
            cause = ("dt = 0" if dt == 0 else
                     f"dt = {dt:.3g} is below the resolution of the {self.variable}" if
                     self.variable == "time" else
                     f"shear rate x dt = {sim.shear_rate * dt:.3g} is below the resolution of "
                     "the strain")
            raise SimulationError(
                f"advance({self.request}) stopped making progress at step {sim.steps}: the last "
                f"{STALL_STEPS} steps left the {self.variable} at {float(before):.6g} ({cause}; "
                f"the step is limited by {sim._limit}, kn={sim.kn:g}, stress={sim.target_stress:g}, "
                f"shear rate {sim.shear_rate:.3g}, disp_max={sim.config.disp_max})")


def _bar(progress, total, unit):
    if not progress:
        return None
    from tqdm.auto import tqdm

    return tqdm(total=total, unit=unit, bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} {unit} "
                "[{elapsed}<{remaining}]")
