"""The adaptive time step: disp_max, the stability caps, the implicit springs' ladder, goals.

One step of the overdamped dynamics is as long as the fastest motion allows (DESIGN §2.5):

* **disp_max**: ``dt = disp_max / max(v_max, v_slip, |rate|, floor)`` with ``v_max`` the
  largest non-affine speed, ``v_slip`` the largest sliding speed of a contact and ``floor`` the
  jamming threshold rate (``jam_rate * sigma`` under stress control, ``jam_rate *
  max(shear_rate, 1)`` under rate control), so an arrested sample still steps;
* **normal_mode**: half the relaxation time of the least damped normal spring
  (:meth:`fcn_env.config.SimConfig.normal_mode_step`);
* **spring_cap**: ``spring_dt_fraction`` times the relaxation time of an explicit tangential or
  rolling spring (:meth:`fcn_env.config.SimConfig.spring_step_cap`); with implicit tangential and
  explicit rolling springs it binds only while some rolling spring sticks below its cap;
* **spring_h**: implicit springs: the solve assumed a step ``h`` and dt never exceeds it; ``h``
  moves on a ladder of ratio :data:`SPRING_H_RATIO` (:func:`next_spring_h`);
* **goal**: landing on a requested time (``dt_limit``) or strain (``strain_goal``).

Times are in units of ``6 pi eta0 a^2 / F0`` (the simulator's time unit), speeds in a per time.
:class:`StepPolicy` holds the constants of one simulation; its methods are pure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

__all__ = ["SPRING_H_RATIO", "StepPolicy", "limit_to_goal", "next_spring_h",
           "rolling_spring_sticks"]

#: implicit springs: the step h that the solve assumes moves on a ladder of this ratio, one rung
#: up when the free step (disp_max and stability caps) allows h * ratio, down to the rung just
#: above it when it falls below h / ratio; between, h stays fixed, so the matrix R + h K keeps
#: its factor (a changing h forces a refactorisation almost every step: measured 379 factors in
#: 643 steps against 35 in 3772 for explicit springs at phi = 0.80)
SPRING_H_RATIO = 2.0 ** 0.25


def next_spring_h(h, dt_free, h_min):
    """The step the next implicit solve assumes, from this one's ``h`` and the free step
    ``dt_free`` that the velocities allow (rung spacing :data:`SPRING_H_RATIO`, rungs at
    ``h_min * ratio**k``)."""
    q = SPRING_H_RATIO
    if dt_free >= h * q:
        return h * q
    if dt_free < h / q:
        k = math.ceil(math.log(max(dt_free, 1e-300) / h_min) / math.log(q) - 1e-9)
        return h_min * q ** k
    return h


def limit_to_goal(dt, rate, strain, dt_limit=None, strain_goal=None):
    """``dt`` shortened to ``dt_limit`` and so that ``strain + rate * dt`` does not pass
    ``strain_goal`` (None: no such limit; a rate <= 0 never reaches a strain goal)."""
    if dt_limit is not None:
        dt = min(dt, dt_limit)
    if strain_goal is not None and rate > 0:
        dt = min(dt, max(strain_goal - strain, 0.0) / rate)
    return dt


def rolling_spring_sticks(cstate, rcap, psi) -> bool:
    """Whether some frictional contact's rolling spring is stretched and below its Coulomb
    cap: a stiff mode that explicit rolling springs must resolve.  A spring at its cap
    exerts a constant torque, and a new one (zero stretch) is judged after its first step,
    so an inert mu_r (every stretched spring at its cap) leaves the step alone."""
    stretched = (psi[:, 0] != 0.0) | (psi[:, 1] != 0.0)
    return bool(np.any((cstate >= 2) & (rcap == 0) & stretched))


@dataclass(frozen=True)
class StepPolicy:
    """The step rule of one simulation (see the module docstring); build it with
    :meth:`from_config`.

    ``floor``: the rate below which disp_max no longer lengthens the step (``jam_rate`` times
    the target stress, or times ``max(shear_rate, 1)`` under rate control); ``dt_stable`` and
    ``dt_spring``: the normal-mode and explicit-spring caps (inf when off); ``rolling_cap_only``:
    the spring cap guards explicit rolling springs only (implicit tangential springs);
    ``implicit``: some springs are implicit, so dt follows the ladder from ``spring_h_min``;
    ``spring_taus``: shortest relaxation times (tau_t, tau_r) of a sticking tangential and a
    rolling spring; ``use_slide`` / ``use_roll``: which spring stretches a step advances;
    ``slip_limit``: the sliding speed counts in the disp_max rule (False only in benchmark
    probes).
    """

    disp_max: float
    jam_rate: float
    stress_control: bool
    floor: float
    dt_stable: float
    dt_spring: float
    rolling_cap_only: bool
    implicit: bool
    spring_h_min: float
    spring_taus: tuple
    use_slide: bool
    use_roll: bool
    slip_limit: bool = True

    @classmethod
    def from_config(cls, config, radii, model, target_stress=None) -> StepPolicy:
        """The policy of ``config`` for disks of ``radii`` under force ``model``
        (:class:`fcn_env.evaluation.ForceModel`), at ``target_stress`` (sigma/sigma0; default
        ``config.stress``)."""
        a_min, a_max = float(radii.min()), float(radii.max())
        # explicit normal springs: when the flow is slow, disp_max alone would let dt grow past
        # the stability limit of a contact's normal mode
        dt_stable = config.normal_mode_step(a_min, a_max)
        dt_spring = config.spring_step_cap(a_min, a_max)
        implicit = model.implicit_slide or model.implicit_roll
        taus = config.spring_relaxation_times(a_min, a_max)
        h_min = 0.0
        if implicit:  # the first implicit solve assumes the shortest implicit relaxation time
            tau = min(taus[0] if model.implicit_slide else np.inf,
                      taus[1] if model.implicit_roll else np.inf)
            h_min = min(tau, dt_stable)
        stress_control = config.control == "stress"
        if stress_control:
            floor_scale = config.stress if target_stress is None else target_stress
        else:
            floor_scale = max(config.shear_rate, 1.0)
        return cls(disp_max=config.disp_max, jam_rate=config.jam_rate,
                   stress_control=stress_control, floor=config.jam_rate * floor_scale,
                   dt_stable=dt_stable, dt_spring=dt_spring,
                   rolling_cap_only=(model.implicit_slide and model.use_roll
                                     and not model.implicit_roll and bool(np.isfinite(dt_spring))),
                   implicit=implicit, spring_h_min=h_min, spring_taus=taus,
                   use_slide=model.use_slide, use_roll=model.use_roll)

    def at_stress(self, target_stress) -> StepPolicy:
        """This policy at another target stress (the floor follows it under stress control)."""
        if not self.stress_control:
            return self
        return replace(self, floor=self.jam_rate * target_stress)

    def free_step(self, ev, cstate, rcap, psi) -> tuple[float, str]:
        """The step the velocities of evaluation ``ev`` allow, before the ladder and the goals,
        and the binding limit ("disp_max", "disp_max_slip", "normal_mode", "spring_cap").
        ``cstate``, ``rcap``, ``psi``: the evaluation's contact states, rolling-cap flags and
        (capped) rolling stretches, read only when the spring cap guards rolling springs."""
        U = ev.U
        ux = U[0::3]
        uy = U[1::3]
        vmax = np.sqrt((ux * ux + uy * uy).max())
        vslip = ev.vslip if self.slip_limit else 0.0
        scale = max(vmax, vslip, abs(ev.shear_rate))
        floor = self.floor
        cap = self.dt_spring
        if self.rolling_cap_only and not rolling_spring_sticks(cstate, rcap, psi):
            cap = np.inf  # every rolling spring at its cap: a constant torque, no stiff mode
        dt = min(self.disp_max / max(scale, floor), self.dt_stable, cap)
        if dt == cap:
            return dt, "spring_cap"
        if dt == self.dt_stable:
            return dt, "normal_mode"
        if scale == vslip and vslip > max(vmax, floor):
            return dt, "disp_max_slip"
        return dt, "disp_max"

    def ladder(self, dt_free, h) -> tuple[float, float, bool]:
        """Implicit springs: ``(dt, h_next, binds)``: the step (never beyond the ``h`` the
        solve assumed), the next rung, and whether ``h`` was the binding limit."""
        return min(dt_free, h), next_spring_h(h, dt_free, self.spring_h_min), h < dt_free

