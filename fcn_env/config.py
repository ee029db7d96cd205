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

What a config accepts (the limits, :class:`ConfigError`, the checks ``__post_init__`` runs) is in
:mod:`fcn_env.config_checks`.
"""

from __future__ import annotations

import contextlib
import contextvars
import dataclasses
import math
from dataclasses import dataclass, fields

import numpy as np

from fcn_env import hydro
from fcn_env.config_checks import ConfigError, validate

__all__ = ["SimConfig", "ConfigError", "LEGACY_VALUES", "given_box"]


#: Fields added after the first stored configs (run files of format 2, checkpoints), each with
#: the value under which the simulator behaves as it did before the field existed: a stored
#: config that lacks such a field was made with that value (:meth:`SimConfig.from_stored`).
LEGACY_VALUES = {"spring_dt_fraction": None, "springs": "explicit", "rolling_springs": "explicit",
                 # "auto" is qdldl below N = 1000 as before, bit for bit; above, CHOLMOD, whose
                 # results agree with qdldl's to solver_rtol (fcn_env.solver.CHOLMOD_MIN_ORDER)
                 "solver_backend": "auto",
                 # 0: a candidate arrest stops the run (the criterion alone, as before)
                 "jam_confirm_windows": 0}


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
    #: Measured (docs/benchmarks/simulator_seeds.md): 2e-3 biases eta_r ~20% low at phi = 0.76
    #: while Z_mu moves ~1%; use <= 1e-3 for viscosities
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
    #: the capped explicit viscosity at 2.5-6x less CPU
    #: (docs/benchmarks/simulator_implicit_springs_speed.md).  Needs integrator="euler".
    #: "explicit": forward Euler on every spring stretch.  "auto" (default): implicit with
    #: Euler, explicit with the predictor-corrector (``implicit_springs``)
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
        value and what is allowed), then the derived quantities and the packing's box
        (:func:`fcn_env.config_checks.validate`)."""
        validate(self, box=not _GIVEN_BOX.get())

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

