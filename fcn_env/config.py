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
from dataclasses import dataclass, fields

import numpy as np

__all__ = ["SimConfig", "ConfigError"]


class ConfigError(ValueError):
    """A configuration value is outside what the simulator accepts."""


#: Highest area fraction the packing generator is asked to reach.  Random bidisperse
#: disks (size ratio 1.4) jam near phi_J ~ 0.84, the largest value the generator is asked for.
PHI_MAX = 0.84

#: Fields added after dataset format 2 (fcn_gnn.io), each with the value under which the
#: simulator behaves as it did before the field existed.  A stored config that lacks such a
#: field was made with that value (:meth:`SimConfig.from_stored`), and a config holding it
#: hashes as if the field did not exist (fcn_gnn.sample cache keys).
LEGACY_VALUES = {"spring_dt_fraction": None, "springs": "explicit", "rolling_springs": "explicit"}

#: contact laws of :mod:`fcn_env.contacts`
CONTACT_LAWS = ("lfdem", "unscaled")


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


def _as_real(value):
    """A Python float for any real number (numpy scalars included); None for non-numbers.

    Booleans are not numbers here.  A single-precision numpy value becomes the float its decimal
    form names (``np.float32(0.7)`` -> ``0.7``, not ``0.699999988``), as the user wrote it.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return None
    if isinstance(value, np.floating) and np.dtype(type(value)).itemsize < 8:
        return float(str(value))
    return float(value)


def _as_int(value):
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
    #: Measured (docs/benchmarks.md): 2e-3 biases eta_r ~20% low at phi = 0.76 while Z_mu
    #: moves ~1%; use <= 1e-3 for viscosities
    disp_max: float = 2e-3
    #: the step never exceeds this fraction of the shortest relaxation time of a sticking
    #: tangential (or rolling) spring, tau = zeta / (kt abar) (Simulator._spring_time_cap).
    #: Explicit Euler is stable below 2 tau; without the cap (None) dense frictional samples
    #: run at that edge whatever disp_max is, and their eta_r is biased low and does not
    #: converge in disp_max (docs/convergence.md).  None is cheaper and keeps the contact
    #: statistics (Z, Z_mu, FCN fraction) that the learning studies sample.
    spring_dt_fraction: float | None = 1.0
    #: "implicit": the tangential springs of sticking contacts are integrated by linearised
    #: backward Euler inside the solve (evaluation.evaluate), stable at any step, so dt follows
    #: disp_max and spring_dt_fraction caps only the rolling springs; near jamming it reaches
    #: the capped explicit viscosity at 2.5-6x less CPU (docs/benchmarks.md).  Needs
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
    #: a step whose largest overlap exceeds this (units of a) aborts with a diagnosis
    max_overlap_abort: float = 0.2
    #: linear solver: "auto" (factor reuse + preconditioned CG), "direct" (factor every step)
    solver: str = "auto"
    #: refactor the resistance matrix when preconditioned CG needs more iterations than this
    refactor_iters: int = 5
    #: relative residual of the preconditioned CG solves
    solver_rtol: float = 1e-6

    # ------------------------------------------------------------------ validation
    def __post_init__(self):
        # numpy scalars are numbers: store them as the Python int / float they stand for, so
        # to_dict() stays JSON-serialisable and hashes like the same value typed in Python
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.generic) and not isinstance(v, np.bool_):
                x = _as_int(v)
                if x is None:
                    x = _as_real(v)
                if x is not None:
                    object.__setattr__(self, f.name, x)

        def num(name, lo=None, hi=None, lo_open=False, hi_open=False, allowed=None):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise _bad(name, v, allowed or "must be a real number")
            if not math.isfinite(v):
                raise _bad(name, v, "must be finite" + (f"; {allowed}" if allowed else ""))
            if lo is not None and (v < lo or (lo_open and v == lo)):
                raise _bad(name, v, allowed)
            if hi is not None and (v > hi or (hi_open and v == hi)):
                raise _bad(name, v, allowed)

        if isinstance(self.n_particles, bool) or not isinstance(self.n_particles, int):
            raise _bad("n_particles", self.n_particles, "must be an integer >= 2")
        if self.n_particles < 2:
            raise _bad("n_particles", self.n_particles, "must be an integer >= 2")
        num("phi", 0.0, PHI_MAX, lo_open=True,
            allowed=f"area fraction must lie in (0, {PHI_MAX}] (random bidisperse disks jam near 0.84)")
        num("size_ratio", 1.0, 10.0, allowed="large/small radius ratio must lie in [1, 10]")
        if self.control not in ("stress", "rate"):
            raise _bad("control", self.control, "must be 'stress' or 'rate'")
        num("stress", 0.0, lo_open=True, allowed="imposed stress sigma/sigma0 must be > 0")
        num("shear_rate", 0.0, allowed="shear rate must be >= 0 (0 = quiescent fluid)")
        num("mu_s", 0.0, allowed="sliding friction must be >= 0")
        num("mu_r", 0.0, allowed="rolling friction must be >= 0")
        num("critical_load", 0.0, allowed="critical load F0 must be >= 0 (0 = rate-independent)")
        if self.contact_law not in CONTACT_LAWS:
            raise _bad("contact_law", self.contact_law, f"must be one of {list(CONTACT_LAWS)}")
        if self.kn is not None:
            num("kn", 0.0, lo_open=True, allowed="spring constant must be > 0 (or None for automatic)")
        num("kn_per_stress", 0.0, lo_open=True, allowed="must be > 0")
        num("kt_ratio", 0.0, lo_open=True, allowed="must be > 0")
        num("kr_ratio", 0.0, lo_open=True, allowed="must be > 0")
        num("lub_delta", 0.0, 1.0, lo_open=True, allowed="regularisation must lie in (0, 1]")
        num("lub_max_gap", 0.0, 5.0, lo_open=True, allowed="reduced gap cutoff must lie in (0, 5]")
        num("disp_max", 0.0, 0.1, lo_open=True, allowed="displacement per step must lie in (0, 0.1] a")
        if self.spring_dt_fraction is not None:
            num("spring_dt_fraction", 0.0, 2.0, lo_open=True,
                allowed="fraction of the spring relaxation time must lie in (0, 2] (None: no cap)")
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
        num("aspect", 0.1, 10.0, allowed="Ly/Lx must lie in [0.1, 10]")
        num("skin", 0.0, 2.0, lo_open=True, allowed="neighbour skin must lie in (0, 2] a")
        num("jam_rate", 0.0, 1.0, lo_open=True, allowed="must lie in (0, 1]")
        num("jam_strain", 0.0, lo_open=True, allowed="must be > 0")
        num("max_overlap_abort", 0.0, 1.0, lo_open=True, allowed="must lie in (0, 1] a")
        if self.solver not in ("auto", "direct"):
            raise _bad("solver", self.solver, "must be 'auto' or 'direct'")
        if isinstance(self.refactor_iters, bool) or not isinstance(self.refactor_iters, int) \
                or self.refactor_iters < 1:
            raise _bad("refactor_iters", self.refactor_iters, "must be an integer >= 1")
        num("solver_rtol", 0.0, 1e-3, lo_open=True, allowed="must lie in (0, 1e-3]")
        if not _GIVEN_BOX.get():
            self._check_box()

    def _check_box(self):
        """The box must be at least twice the pair-list range in x and y.

        The minimum image is only unique for pairs closer than half the box, and the neighbour
        list holds pairs up to ``r_list = 2 a_max (1 + lub_max_gap/2) + skin``.
        """
        from fcn_env.geometry import bidisperse_radii, box_for

        radii = bidisperse_radii(self.n_particles, self.size_ratio)
        Lx, Ly = box_for(radii, self.phi, self.aspect)
        need = 2.0 * self.list_range
        if min(Lx, Ly) < need:
            raise ConfigError(
                f"SimConfig(n_particles={self.n_particles}, phi={self.phi}, "
                f"aspect={self.aspect}) gives a box {Lx:.4g} x {Ly:.4g} a, smaller than twice "
                f"the pair-list range 2 * {self.list_range:.4g} = {need:.4g} a (range = "
                f"2 * {self.size_ratio:g} * (1 + lub_max_gap/2) + skin with lub_max_gap="
                f"{self.lub_max_gap}, skin={self.skin}); use more particles, a lower phi, an "
                f"aspect nearer 1, or a smaller lub_max_gap / skin")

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

