"""Simulation configuration: one frozen, validated dataclass.

Units (code units, used everywhere inside :mod:`fcn_env`)
---------------------------------------------------------
* length: the small-particle radius ``a = 1``;
* viscous force: ``6 pi eta0 = 1`` (so ``eta0 = 1/(6 pi)``);
* force: ``F0 = 1`` (the Critical Load force) when ``critical_load > 0``.
  In the rate-independent limit (``critical_load = 0``) there is no physical force
  scale: forces are measured in the same unit (call it ``F*``), the imposed stress
  ``stress`` is in ``sigma* = F*/(6 pi a^2)`` and only the stiffness ratio
  ``kn / (stress * a)`` matters (the rheology is stress-independent for rigid particles);
* stress: reported as ``sigma / sigma0`` with ``sigma0 = F0 / (6 pi a^2)`` (LF-DEM's
  convention; the paper writes ``F0/a^2``, which differs by the factor ``6 pi``);
* shear rate: in units of ``F0 / (6 pi eta0 a^2)``; with these units two
  non-interacting particles under stress control shear at exactly
  ``shear_rate = stress`` and ``eta_r = 1``;
* time: ``1 / shear-rate unit``; strain is dimensionless.

The 2D monolayer counts as a slab of thickness ``a``: stresses are forces per ``a * L``.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import math
import numbers
import os
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["SimConfig", "ConfigError", "as_real", "as_int", "machine_memory_bytes"]


class ConfigError(ValueError):
    """A configuration value is outside what the simulator accepts."""


#: Highest area fraction the packing generator is asked to reach.  Random bidisperse
#: disks (size ratio 1.4) jam near phi_J ~ 0.84, the largest value the generator is asked for.
PHI_MAX = 0.84

#: Fields added after the first stored configs (run files of format 2, checkpoints), each with
#: the value under which the simulator behaves as it did before the field existed: a stored
#: config that lacks such a field was made with that value (:meth:`SimConfig.from_stored`).
LEGACY_VALUES = {"spring_dt_fraction": None, "springs": "explicit", "rolling_springs": "explicit",
                 # "auto" is qdldl below N = 1000 as before, bit for bit; above, CHOLMOD, whose
                 # results agree with qdldl's to solver_rtol (fcn_env.solver.CHOLMOD_MIN_ORDER)
                 "solver_backend": "auto",
                 # 0: a candidate arrest stops the run (the criterion alone, as before)
                 "jam_confirm_windows": 0}

#: contact laws of :mod:`fcn_env.contacts`
CONTACT_LAWS = ("lfdem", "unscaled")

#: largest stress, shear rate, critical load, friction coefficient and spring constant accepted.
#: Velocities and forces scale with these; their squares and sums over particles (norms, the
#: adaptive step's speed) must stay finite in double precision (max ~1.8e308): 1e50 leaves room
#: for products of six such quantities.  Beyond ~1e154 the squared speeds overflow and dt = 0.
MAX_SCALE = 1e50

#: a config whose steps cannot cover a unit strain (or, quiescent, a unit time) in fewer than
#: this many steps is refused (:meth:`SimConfig.min_steps_per_unit`): at ~1 ms per step that
#: is more than ten days of CPU for N = 400
MAX_STEPS_PER_UNIT = 1e9

#: a lower bound on the memory a simulation needs per particle (bytes): measured about 12 kB
#: per particle at N = 3200 -> 12800 (peak RSS, phi = 0.76, three steps); the bound is a third
#: of that, so only configs that cannot fit whatever the details are refused
MIN_BYTES_PER_PARTICLE = 4096


#: set while a config is made for disks in a given box (``Simulator.from_arrays``), whose box
#: the simulator checks itself: the config's box check is about the packing it would generate
_GIVEN_BOX = contextvars.ContextVar("fcn_env_given_box", default=False)


@contextlib.contextmanager
def given_box():
    """Within this block SimConfig skips its box-size check (the caller checks a real box)."""
    token = _GIVEN_BOX.set(True)
    try:
        yield
    finally:
        _GIVEN_BOX.reset(token)


def _bad(name, value, allowed):
    return ConfigError(f"SimConfig.{name}={value!r} is invalid: {allowed}")


def as_real(value):
    """A Python float for any real number (numpy scalars included); None for non-numbers.

    Booleans are not numbers here.  A single-precision numpy value becomes the float its decimal
    form names (``np.float32(0.7)`` -> ``0.7``, not ``0.699999988``), as the user wrote it.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return None
    if isinstance(value, np.floating) and np.dtype(type(value)).itemsize < 8:
        return float(str(value))
    return float(value)


def machine_memory_bytes() -> int | None:
    """Physical memory of this machine in bytes (``os.sysconf``); None where it is unknown."""
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None
    return int(pages) * int(size) if pages > 0 and size > 0 else None


def as_int(value):
    """A Python int for any integer (numpy integers included); None for non-integers or bools."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        return None
    return int(value)


@dataclass(frozen=True)
class SimConfig:
    """Parameters of one 2D LF-DEM simulation (see module docstring for units).

    Every field is validated in ``__post_init__``; a bad value raises
    :class:`ConfigError` naming the field, the value and what is allowed.
    """

    #: number of disks N (bidisperse; N_small/N_large = size_ratio**2 for equal areas)
    n_particles: int = 400
    #: area fraction phi = sum(pi a_i^2) / (Lx Ly)
    phi: float = 0.76
    #: large/small radius ratio
    size_ratio: float = 1.4
    #: "stress" (imposed sigma_xy, the paper's setting) or "rate" (imposed shear rate)
    control: str = "stress"
    #: imposed shear stress sigma_xy / sigma0 (stress control)
    stress: float = 10.0
    #: imposed shear rate (rate control), units F0/(6 pi eta0 a^2); 0 = quiescent fluid
    shear_rate: float = 0.0
    #: sliding friction coefficient mu_s (0 disables tangential springs)
    mu_s: float = 0.5
    #: rolling friction coefficient mu_r (0 disables rolling springs)
    mu_r: float = 0.0
    #: Critical Load Model force F0 in force units (1 = the CLM; 0 = rate-independent)
    critical_load: float = 1.0
    #: contact law: "lfdem" (springs scale with the pair's mean radius abar = (a_i + a_j)/2,
    #: F_N = kn abar overlap, as in LF-DEM, whose data the paper uses) or "unscaled"
    #: (F_N = kn overlap); see :mod:`fcn_env.contacts`
    contact_law: str = "lfdem"
    #: normal spring constant; None = kn_per_stress * stress scale.  Units force/length**2
    #: under "lfdem" (F_N = kn abar overlap), force/length under "unscaled"
    kn: float | None = None
    #: automatic kn = kn_per_stress * max(stress, 1) under stress control (LF-DEM scales kn with
    #: the stress; with the default 1000 the mean overlap stays ~1e-3 a at phi <= 0.80), and
    #: kn_per_stress * max(shear_rate, 1) under rate control.  The latter is about eta_r-fold
    #: softer than the stress-control kn of the same flow (sigma/sigma0 = eta_r * shear_rate):
    #: set ``kn`` explicitly to compare the two controls at equal stiffness.
    kn_per_stress: float = 1000.0
    #: tangential (sliding) spring constant over kn
    kt_ratio: float = 0.5
    #: rolling spring constant over kn
    kr_ratio: float = 0.5
    #: lubrication regularisation delta (in units of the reduced gap xi = 2h/(a_i+a_j))
    lub_delta: float = 1e-3
    #: lubrication range: pairs with reduced gap xi < lub_max_gap interact
    lub_max_gap: float = 0.5
    #: maximum displacement per step (units of a) used by the adaptive time step.
    #: Measured (docs/benchmarks/simulator.md): 2e-3 biases eta_r ~20% low at phi = 0.76 while Z_mu
    #: moves ~1%; use <= 1e-3 for viscosities
    disp_max: float = 2e-3
    #: the step never exceeds this fraction of the shortest relaxation time of a sticking
    #: tangential (or rolling) spring, tau = zeta / (kt abar) (SimConfig.spring_step_cap).
    #: Explicit Euler is stable below 2 tau; without the cap (None) dense frictional samples
    #: run at that edge whatever disp_max is, and their eta_r is biased low and does not
    #: converge in disp_max (docs/convergence.md).  None is cheaper and keeps the contact
    #: statistics (Z, Z_mu, FCN fraction) that the learning studies sample.
    spring_dt_fraction: float | None = 1.0
    #: "implicit": the tangential springs of sticking contacts are integrated by linearised
    #: backward Euler inside the solve (evaluation.evaluate), stable at any step, so dt follows
    #: disp_max and spring_dt_fraction caps only the rolling springs; near jamming it reaches
    #: the capped explicit viscosity at 2.5-6x less CPU (docs/benchmarks/simulator.md).  Needs
    #: integrator="euler".  "explicit": forward Euler on every spring stretch.  "auto"
    #: (default): implicit with Euler, explicit with the predictor-corrector (``implicit_springs``)
    springs: str = "auto"
    #: the rolling springs of frictional contacts below their rolling cap: "implicit"
    #: (linearised backward Euler inside the solve, as the tangential springs; stable at any
    #: step, so spring_dt_fraction no longer caps the step for them), "explicit" (forward Euler,
    #: the step capped at spring_dt_fraction of their relaxation time), or "auto" (default:
    #: implicit where the tangential springs are, ``implicit_springs``).  Needs
    #: integrator="euler" when "implicit".  Irrelevant (and left out of dataset keys) at mu_r = 0
    rolling_springs: str = "auto"
    #: "euler" or "predictor_corrector"
    integrator: str = "euler"
    #: seed of the initial packing
    seed: int = 0
    #: box aspect ratio Ly / Lx
    aspect: float = 1.0
    #: Verlet skin of the neighbour list (units of a)
    skin: float = 0.4
    #: shear-jamming criterion (stress control): the mean shear rate over a time window
    #: stays below jam_rate * stress (eta_r above 1/jam_rate) ...
    jam_rate: float = 1e-4
    #: ... the window being the time it takes to shear by jam_strain at that threshold rate
    jam_strain: float = 0.02
    #: a window that meets the criterion is a candidate arrest, confirmed (``jammed``) only when
    #: this many further windows meet it too; a window that flows in between makes it a slow
    #: episode that resumed (fcn_env.arrest; 0: the criterion alone, the rule before 2026-12-17)
    jam_confirm_windows: int = 3
    #: a step whose largest overlap exceeds this (units of a) aborts with a diagnosis
    max_overlap_abort: float = 0.2
    #: linear solver: "auto" (factor reuse + preconditioned CG), "direct" (factor every step)
    solver: str = "auto"
    #: refactor the resistance matrix when preconditioned CG needs more iterations than this
    refactor_iters: int = 5
    #: relative residual of the preconditioned CG solves
    solver_rtol: float = 1e-6
    #: sparse factorisation: "qdldl", "cholmod" (supernodal, through cvxopt) or "auto" (by N:
    #: fcn_env.solver.CHOLMOD_MIN_ORDER); cost only, results agree to solver_rtol
    solver_backend: str = "auto"

    # ------------------------------------------------------------------ validation
    def __post_init__(self):
        """Validate every field (the first bad one raises a :class:`ConfigError` naming it, its
        value and what is allowed), then the derived quantities and the packing's box."""
        self._coerce_numpy_scalars()
        self._check_physics()
        self._check_numerics()
        self._check_derived()
        if not _GIVEN_BOX.get():
            self._check_box()

    def _coerce_numpy_scalars(self):
        """numpy scalars are numbers: store them as the Python int / float they stand for, so
        to_dict() stays JSON-serialisable and hashes like the same value typed in Python."""
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.generic) and not isinstance(v, np.bool_):
                x = as_int(v)
                if x is None:
                    x = as_real(v)
                if x is not None:
                    object.__setattr__(self, f.name, x)

    def _num(self, name, lo=None, hi=None, lo_open=False, hi_open=False, allowed=None):
        """Field ``name`` must be a finite real number in [lo, hi] (open ends as flagged)."""
        v = getattr(self, name)
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise _bad(name, v, allowed or "must be a real number")
        if not math.isfinite(v):
            raise _bad(name, v, "must be finite" + (f"; {allowed}" if allowed else ""))
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise _bad(name, v, allowed)
        if hi is not None and (v > hi or (hi_open and v == hi)):
            raise _bad(name, v, allowed)

    def _check_physics(self):
        """The system and its force law: size, area fraction, control, friction, springs,
        lubrication, step size."""
        if isinstance(self.n_particles, bool) or not isinstance(self.n_particles, int):
            raise _bad("n_particles", self.n_particles, "must be an integer >= 2")
        if self.n_particles < 2:
            raise _bad("n_particles", self.n_particles, "must be an integer >= 2")
        self._check_memory()
        self._num("phi", 0.0, PHI_MAX, lo_open=True,
            allowed=f"area fraction must lie in (0, {PHI_MAX}] (random bidisperse disks jam near 0.84)")
        self._num("size_ratio", 1.0, 10.0, allowed="large/small radius ratio must lie in [1, 10]")
        if self.control not in ("stress", "rate"):
            raise _bad("control", self.control, "must be 'stress' or 'rate'")
        big = f"<= MAX_SCALE = {MAX_SCALE:g}"
        self._num("stress", 0.0, MAX_SCALE, lo_open=True,
            allowed=f"imposed stress sigma/sigma0 must be > 0 and {big}")
        self._num("shear_rate", 0.0, MAX_SCALE,
            allowed=f"shear rate must be >= 0 (0 = quiescent fluid) and {big}")
        self._num("mu_s", 0.0, MAX_SCALE, allowed=f"sliding friction must be >= 0 and {big}")
        self._num("mu_r", 0.0, MAX_SCALE, allowed=f"rolling friction must be >= 0 and {big}")
        self._num("critical_load", 0.0, MAX_SCALE,
            allowed=f"critical load F0 must be >= 0 (0 = rate-independent) and {big}")
        if self.contact_law not in CONTACT_LAWS:
            raise _bad("contact_law", self.contact_law, f"must be one of {list(CONTACT_LAWS)}")
        if self.kn is not None:
            self._num("kn", 0.0, MAX_SCALE, lo_open=True,
                allowed=f"spring constant must be > 0 and {big} (or None for automatic)")
        self._num("kn_per_stress", 0.0, lo_open=True, allowed="must be > 0")
        self._num("kt_ratio", 0.0, lo_open=True, allowed="must be > 0")
        self._num("kr_ratio", 0.0, lo_open=True, allowed="must be > 0")
        self._num("lub_delta", 1.0 / MAX_SCALE, 1.0,
            allowed=f"regularisation must lie in [1/MAX_SCALE = {1.0 / MAX_SCALE:g}, 1] (the "
                    "squeeze resistance of touching disks ~ 1/lub_delta is a force scale too)")
        self._num("lub_max_gap", 0.0, 5.0, lo_open=True, allowed="reduced gap cutoff must lie in (0, 5]")
        self._num("disp_max", 0.0, 0.1, lo_open=True, allowed="displacement per step must lie in (0, 0.1] a")
        if self.spring_dt_fraction is not None:
            self._num("spring_dt_fraction", 0.0, 2.0, lo_open=True,
                allowed="fraction of the spring relaxation time must lie in (0, 2] (None: no cap)")

    def _check_numerics(self):
        """Integrator, spring treatment, seed, box, neighbour list, arrest, solver."""
        if self.integrator not in ("euler", "predictor_corrector"):
            raise _bad("integrator", self.integrator, "must be 'euler' or 'predictor_corrector'")
        if self.springs not in ("auto", "explicit", "implicit"):
            raise _bad("springs", self.springs, "must be 'auto', 'explicit' or 'implicit'")
        if self.springs == "implicit" and self.integrator != "euler":
            raise _bad("springs", self.springs,
                       f"'implicit' needs integrator='euler' (got {self.integrator!r})")
        if self.rolling_springs not in ("auto", "explicit", "implicit"):
            raise _bad("rolling_springs", self.rolling_springs,
                       "must be 'auto', 'explicit' or 'implicit'")
        if self.rolling_springs == "implicit" and self.integrator != "euler":
            raise _bad("rolling_springs", self.rolling_springs,
                       f"'implicit' needs integrator='euler' (got {self.integrator!r})")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise _bad("seed", self.seed, "must be a non-negative integer")
        self._num("aspect", 0.1, 10.0, allowed="Ly/Lx must lie in [0.1, 10]")
        self._num("skin", 0.0, 2.0, lo_open=True, allowed="neighbour skin must lie in (0, 2] a")
        self._num("jam_rate", 0.0, 1.0, lo_open=True, allowed="must lie in (0, 1]")
        self._num("jam_strain", 0.0, lo_open=True, allowed="must be > 0")
        if isinstance(self.jam_confirm_windows, bool) \
                or not isinstance(self.jam_confirm_windows, int) \
                or not 0 <= self.jam_confirm_windows <= 1000:
            raise _bad("jam_confirm_windows", self.jam_confirm_windows,
                       "must be an integer in [0, 1000] (criterion windows that confirm an arrest)")
        self._num("max_overlap_abort", 0.0, 1.0, lo_open=True, allowed="must lie in (0, 1] a")
        if self.solver not in ("auto", "direct"):
            raise _bad("solver", self.solver, "must be 'auto' or 'direct'")
        if isinstance(self.refactor_iters, bool) or not isinstance(self.refactor_iters, int) \
                or self.refactor_iters < 1:
            raise _bad("refactor_iters", self.refactor_iters, "must be an integer >= 1")
        self._num("solver_rtol", 0.0, 1e-3, lo_open=True, allowed="must lie in (0, 1e-3]")
        if self.solver_backend not in ("auto", "qdldl", "cholmod"):
            raise _bad("solver_backend", self.solver_backend,
                       "must be 'auto', 'qdldl' or 'cholmod'")

    def _check_memory(self):
        """Refuse an ``n_particles`` this machine cannot hold (:data:`MIN_BYTES_PER_PARTICLE`
        bytes each, a lower bound, against :func:`machine_memory_bytes`)."""
        mem = machine_memory_bytes()
        need = self.n_particles * MIN_BYTES_PER_PARTICLE
        if mem is not None and need > mem:
            raise _bad("n_particles", self.n_particles,
                       f"a simulation needs at least {MIN_BYTES_PER_PARTICLE} bytes per particle "
                       f"({need / 2**30:.3g} GiB in all), more than this machine's "
                       f"{mem / 2**30:.3g} GiB of memory; allowed: 2 <= n_particles <= "
                       f"{mem // MIN_BYTES_PER_PARTICLE}")

    def _check_derived(self):
        """Quantities derived from several fields: spring constants, time scales and the number
        of steps a unit strain takes must be finite and in range (a config that passes every
        field check can still overflow, or crawl so slowly that ``advance`` never returns)."""
        kn_from = ("kn" if self.kn is not None else
                   f"kn_per_stress * max({'stress' if self.control == 'stress' else 'shear_rate'}"
                   f", 1)")
        for name, value in (("kn", self.kn_value), ("kt", self.kt_value), ("kr", self.kr_value)):
            if not (math.isfinite(value) and 1.0 / MAX_SCALE <= value <= MAX_SCALE):
                how = kn_from if name == "kn" else f"{name}_ratio * kn"
                raise ConfigError(
                    f"SimConfig: the spring constant {name} = {how} = {value:.6g} (kn_per_stress="
                    f"{self.kn_per_stress!r}, stress={self.stress!r}, shear_rate="
                    f"{self.shear_rate!r}, kn={self.kn!r}, kt_ratio={self.kt_ratio!r}, "
                    f"kr_ratio={self.kr_ratio!r}) is out of range: allowed 1/MAX_SCALE = "
                    f"{1.0 / MAX_SCALE:g} <= {name} <= MAX_SCALE = {MAX_SCALE:g}")
        dt = self.normal_mode_step(1.0, max(1.0, self.size_ratio))
        if not (math.isfinite(dt) and dt > 0.0):
            raise ConfigError(
                f"SimConfig: the normal-mode time step {dt!r} (relaxation of a contact: dashpot "
                f"~ 1/lub_delta over kn; lub_delta={self.lub_delta!r}, kn={self.kn_value!r}) is "
                "not a finite positive time")
        steps, unit = self.min_steps_per_unit()
        if not steps <= MAX_STEPS_PER_UNIT:
            dt = self.largest_step()
            raise ConfigError(
                f"SimConfig: a unit {unit} would take at least {steps:.3g} steps (the step is at "
                f"most {dt:.3g} time units: normal-mode and spring limits of kn={self.kn_value:g}, "
                f"kt={self.kt_value:g}, kr={self.kr_value:g}; a step moves the strain by at most "
                f"min(rate * dt, disp_max={self.disp_max!r}) with rate ~ "
                f"{'stress' if self.control == 'stress' else 'shear_rate'}="
                f"{self.stress if self.control == 'stress' else self.shear_rate!r}); allowed: at "
                f"most MAX_STEPS_PER_UNIT = {MAX_STEPS_PER_UNIT:g} steps: raise the stress (or "
                "shear rate) or lower the spring constants")
        if self.control == "stress":
            rate_c = self.jam_rate * self.stress
            window = self.jam_strain / rate_c if rate_c > 0 else math.inf
            if not math.isfinite(window):
                raise ConfigError(
                    f"SimConfig: the jamming window jam_strain / (jam_rate * stress) = "
                    f"{self.jam_strain!r} / ({self.jam_rate!r} * {self.stress!r}) = {window!r} "
                    "is not finite: allowed a finite time (lower jam_strain, raise jam_rate or "
                    "stress)")

    def min_steps_per_unit(self) -> tuple[float, str]:
        """``(steps, unit)``: a lower bound on the steps a unit strain takes ("strain"), or a
        unit time for a quiescent fluid under rate control ("time").

        A step lasts at most :meth:`largest_step` and moves the strain by at most
        ``min(rate * dt, disp_max)`` (the adaptive step keeps ``rate * dt <= disp_max``) with
        ``rate`` the imposed rate, or the stress (the shear rate of free particles, eta_r = 1;
        contacts and lubrication only slow the flow).
        """
        dt = self.largest_step()
        rate = self.stress if self.control == "stress" else self.shear_rate
        if rate > 0:
            per_step = min(rate * dt, self.disp_max)
            return (1.0 / per_step if per_step > 0 else math.inf), "strain"
        return (1.0 / dt if dt > 0 else math.inf), "time"

    def largest_step(self) -> float:
        """Upper bound on one time step (time units) from the stiffness of the springs of a
        bidisperse system (radii 1 and ``size_ratio``): :meth:`normal_mode_step` and
        :meth:`spring_step_cap`."""
        a_max = max(1.0, self.size_ratio)
        return min(self.normal_mode_step(1.0, a_max), self.spring_step_cap(1.0, a_max))

    def normal_mode_step(self, a_min, a_max) -> float:
        """Largest step (time units) that explicit normal springs allow for radii in
        ``[a_min, a_max]``: half the shortest relaxation time ``tau = (dashpot + drag) / k``
        of a pair's normal mode (Euler is stable below 2 tau; half of tau keeps it monotone).

        The frozen dashpot of a pair is ``aeff**2 / (lub_delta * abar)`` with
        ``aeff = a_i a_j / (a_i + a_j)``; the extreme radii bound the pair types.
        """
        taus = []
        for ai, aj in ((a_min, a_min), (a_min, a_max), (a_max, a_max)):
            aeff, abar = ai * aj / (ai + aj), 0.5 * (ai + aj)
            taus.append((aeff**2 / (self.lub_delta * abar) + aeff)
                        / self.pair_stiffness(ai, aj))
        return 0.5 * min(taus)

    def spring_relaxation_times(self, a_min, a_max) -> tuple[float, float]:
        """Shortest relaxation times ``(tau_t, tau_r)`` (time units) of a sticking tangential
        and a rolling spring for radii in ``[a_min, a_max]`` (inf where that spring does not
        exist: mu_s = 0, mu_r = 0).

        A sticking tangential spring of stiffness ``kt * ks`` (``ks = abar`` under the LF-DEM
        law, 1 unscaled) relaxes through the frozen tangential lubrication and the drag of its
        particle, ``zeta_t = a_i (g_YA(lambda) log(1/delta) + 1)``, in
        ``tau_t = zeta_t / (kt ks)``; a rolling spring through
        ``zeta_r = 4/3 a_i^3 (g_YC(lambda) log(1/delta) + 1)`` with the rolling lever:
        ``tau_r = zeta_r / (kr ks a_ij l_i)``.
        """
        from fcn_env import hydro

        lfdem = self.contact_law == "lfdem"
        kt, kr = self.kt_value, self.kr_value
        log_d = np.log(1.0 / self.lub_delta)
        tau_t, tau_r = np.inf, np.inf
        for ai, aj in ((a_min, a_min), (a_min, a_max), (a_max, a_min), (a_max, a_max)):
            lam = aj / ai
            ks = 0.5 * (ai + aj) if lfdem else 1.0
            if self.mu_s > 0.0:
                tau_t = min(tau_t, ai * (hydro.g_ya(lam) * log_d + 1.0) / (kt * ks))
            if self.mu_r > 0.0:
                aij = 2.0 * ai * aj / (ai + aj)
                lever = ai if lfdem else aij
                tau_r = min(tau_r, 4.0 / 3.0 * ai**3 * (hydro.g_yc(lam) * log_d + 1.0)
                            / (kr * ks * aij * lever))
        return float(tau_t), float(tau_r)

    def spring_step_cap(self, a_min, a_max) -> float:
        """``spring_dt_fraction`` times the shortest relaxation time of an explicit spring
        (:meth:`spring_relaxation_times`; implicit tangential or rolling springs,
        :attr:`implicit_springs` / :attr:`implicit_rolling`, do not count).  Explicit Euler is
        stable for dt < 2 tau; at the edge the velocities of sticking contacts oscillate,
        dt = disp_max/v stays pinned there whatever disp_max is, and the spurious slip
        fluidises dense samples (docs/convergence.md).  Returns inf when the cap is off or no
        explicit spring exists.
        """
        if self.spring_dt_fraction is None:
            return np.inf
        tau_t, tau_r = self.spring_relaxation_times(a_min, a_max)
        if self.implicit_springs and self.mu_s > 0.0:
            tau_t = np.inf
        if self.implicit_rolling and self.mu_r > 0.0:
            tau_r = np.inf
        tau = min(tau_t, tau_r)
        return float(self.spring_dt_fraction * tau) if np.isfinite(tau) else np.inf

    def _check_box(self):
        """The box must be at least twice the pair-list range in x and y.

        The minimum image is only unique for pairs closer than half the box, and the neighbour
        list holds pairs up to ``r_list = 2 a_max (1 + lub_max_gap/2) + skin``.
        """
        from fcn_env.geometry import bidisperse_radii, box_for

        radii = bidisperse_radii(self.n_particles, self.size_ratio)
        Lx, Ly = (box_for(radii, self.phi, self.aspect) if self.phi * self.aspect > 0
                  else (math.inf, math.inf))
        self._check_cells(Lx, Ly)
        need = 2.0 * self.list_range
        if min(Lx, Ly) < need:
            raise ConfigError(
                f"SimConfig(n_particles={self.n_particles}, phi={self.phi}, "
                f"aspect={self.aspect}) gives a box {Lx:.4g} x {Ly:.4g} a, smaller than twice "
                f"the pair-list range 2 * {self.list_range:.4g} = {need:.4g} a (range = "
                f"2 * {self.size_ratio:g} * (1 + lub_max_gap/2) + skin with lub_max_gap="
                f"{self.lub_max_gap}, skin={self.skin}); use more particles, a lower phi, an "
                f"aspect nearer 1, or a smaller lub_max_gap / skin")

    def _check_cells(self, Lx, Ly):
        """The neighbour search bins the box into cells no smaller than a large disk's diameter
        (the packing generator's search): a dilute box of many cells must fit in memory
        (8 bytes a cell, besides :data:`MIN_BYTES_PER_PARTICLE` a particle)."""
        if not (math.isfinite(Lx) and math.isfinite(Ly)):
            raise _bad("phi", self.phi, f"the box of {self.n_particles} disks at this area "
                                        f"fraction (aspect={self.aspect}) is not finite")
        width = 2.0 * max(1.0, self.size_ratio)
        cells = math.floor(Lx / width) * math.floor(Ly / width)
        mem = machine_memory_bytes()
        need = 8 * cells + self.n_particles * MIN_BYTES_PER_PARTICLE
        if mem is not None and need > mem:
            raise _bad("phi", self.phi,
                       f"{self.n_particles} disks at this area fraction fill a box {Lx:.4g} x "
                       f"{Ly:.4g} a, whose {cells:.3g} neighbour cells need {need / 2**30:.3g} "
                       f"GiB, more than this machine's {mem / 2**30:.3g} GiB of memory; use a "
                       "larger phi")

    @property
    def list_range(self) -> float:
        """Largest centre distance the neighbour list holds, in units of a (the range of every
        pair interaction plus the skin): ``2 a_max (1 + lub_max_gap/2) + skin``."""
        return 2.0 * self.size_ratio * (1.0 + 0.5 * self.lub_max_gap) + self.skin

    # ------------------------------------------------------------------ derived values
    @property
    def kn_value(self) -> float:
        """The normal spring constant actually used (``F_N = kn * abar * overlap`` under the
        "lfdem" law, ``kn * overlap`` under "unscaled")."""
        if self.kn is not None:
            return float(self.kn)
        scale = self.stress if self.control == "stress" else self.shear_rate
        return float(self.kn_per_stress * max(scale, 1.0))

    def pair_stiffness(self, a_i, a_j):
        """Normal stiffness ``dF_N/d overlap`` of a pair of radii (arrays broadcast)."""
        if self.contact_law == "lfdem":
            return self.kn_value * 0.5 * (a_i + a_j)
        return self.kn_value + 0.0 * (a_i + a_j)

    @property
    def kt_value(self) -> float:
        return self.kt_ratio * self.kn_value

    @property
    def kr_value(self) -> float:
        return self.kr_ratio * self.kn_value

    def replace(self, **changes) -> SimConfig:
        """A copy with some fields changed (validated again)."""
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict:
        return {f.name: getattr(self, f.name) for f in fields(self)}

    @classmethod
    def from_dict(cls, d: dict) -> SimConfig:
        """Build from a mapping; unknown keys raise a ConfigError naming them."""
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise ConfigError(
                f"unknown SimConfig field(s) {unknown}; allowed: {sorted(names)}")
        return cls(**dict(d))

    @property
    def implicit_springs(self) -> bool:
        """Whether the sticking tangential springs are integrated implicitly (``springs``:
        "implicit", or "auto" with the Euler integrator)."""
        return self.springs == "implicit" or (self.springs == "auto"
                                               and self.integrator == "euler")

    @property
    def implicit_rolling(self) -> bool:
        """Whether the rolling springs below their cap are integrated implicitly
        (``rolling_springs``: "implicit", or "auto" where :attr:`implicit_springs` holds)."""
        return self.rolling_springs == "implicit" or (self.rolling_springs == "auto"
                                                       and self.implicit_springs)

    @classmethod
    def from_stored(cls, d: dict) -> SimConfig:
        """A config read back from a file: fields the file predates take their legacy value
        (:data:`LEGACY_VALUES`), not today's default; unknown keys raise as in from_dict."""
        return cls.from_dict({**{k: v for k, v in LEGACY_VALUES.items() if k not in d}, **d})

