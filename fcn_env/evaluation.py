"""One force/velocity evaluation: springs, resistance matrix, solve, stress control.

:func:`evaluate` takes a configuration (positions, strain, spring stretches) on a
:class:`~fcn_env.pairlist.PairList` and returns an :class:`Evaluation`: the shear rate chosen by
stress control (or imposed), the non-affine velocities and the per-pair results.  Per-pair
arrays live in the pair list's work buffers (reused every step, so a later evaluation on the same
list overwrites them); the stretches passed in are capped in place (Coulomb, Critical Load).

Stress control (DESIGN §2.4): every force is either proportional to the shear rate
(hydrodynamic) or independent of it (springs, external forces), so one solve with two
right-hand sides ``R [U_H, U_C] = [F_E, F_C + F_ext]`` gives the stresses ``sigma_H`` (rate 1)
and ``sigma_C``; ``rate = (sigma_target - sigma_C) / sigma_H`` makes the total equal the target.
Stresses inside are in code units (``sigma0 = 1/(6 pi)``).
"""

from __future__ import annotations

import time as _time
from dataclasses import dataclass

import numpy as np

from fcn_env import contacts, hydro
from fcn_env.neighbors import pair_separations
from fcn_env.observables import SIX_PI

__all__ = ["ForceModel", "Evaluation", "evaluate"]

_cpu = _time.thread_time


@dataclass(frozen=True)
class ForceModel:
    """The constants of the force law of one simulation (from its SimConfig and radii)."""

    radii: np.ndarray
    Lx: float
    Ly: float
    volume: float
    kn: float
    kt: float
    kr: float
    mu_s: float
    mu_r: float
    critical_load: float
    use_slide: bool
    use_roll: bool
    lfdem: bool
    lub_delta: float
    lub_max_gap: float
    stress_control: bool
    max_overlap_abort: float
    #: which springs an evaluation with ``spring_h`` > 0 treats implicitly
    implicit_slide: bool = False
    implicit_roll: bool = False

    @classmethod
    def from_config(cls, config, radii, box):
        Lx, Ly = float(box[0]), float(box[1])
        return cls(radii=radii, Lx=Lx, Ly=Ly, volume=Lx * Ly, kn=config.kn_value,
                   kt=config.kt_value, kr=config.kr_value, mu_s=config.mu_s, mu_r=config.mu_r,
                   critical_load=config.critical_load, use_slide=config.mu_s > 0.0,
                   use_roll=config.mu_r > 0.0, lfdem=config.contact_law == "lfdem",
                   lub_delta=config.lub_delta, lub_max_gap=config.lub_max_gap,
                   stress_control=config.control == "stress",
                   max_overlap_abort=config.max_overlap_abort,
                   implicit_slide=config.implicit_springs and config.mu_s > 0.0,
                   implicit_roll=config.implicit_rolling and config.mu_r > 0.0)


@dataclass
class Evaluation:
    """Result of :func:`evaluate` (per-pair arrays are the pair list's buffers)."""

    shear_rate: float
    U: np.ndarray
    U_H: np.ndarray
    U_C: np.ndarray
    dx: np.ndarray
    dy: np.ndarray
    r: np.ndarray
    n_contact: int
    max_overlap: float
    sigma_H: float
    sigma_C: float
    #: largest tangential slip speed of sliding contacts (0 when slip was not computed)
    vslip: float = 0.0
    #: the pair list's work buffers holding this evaluation's per-pair results
    #: (:class:`fcn_env.pairlist.PairBuffers`: contact states, forces, stretch rates, ...)
    buf: object = None
    #: set by an integrator (fcn_env.integrators): the step taken with this evaluation and
    #: the limit that bound it (fcn_env.timestep)
    dt: float = 0.0
    limit: str = ""


class EvaluationError(RuntimeError):
    """Raised by :func:`evaluate` with ``(what, max_overlap, shear_rate)`` for the caller to
    turn into a diagnosis."""


def evaluate(model: ForceModel, pl, pos, strain, shift, xi, psi, solver, X0, target_stress,
             shear_rate, external_force, timings, with_slip=True,
             spring_h=0.0) -> Evaluation:
    """Forces, velocities and stress control at (pos, strain, springs) on pair list ``pl``.

    ``target_stress`` in sigma0 units (stress control); ``shear_rate`` imposed under rate
    control.  ``with_slip`` also computes the stretch rates of frictional contacts
    (``pl.buf.slip``, ``pl.buf.roll``) and ``Evaluation.vslip``.  ``timings`` (dict) gets CPU
    seconds added under contacts / assembly / solve / stress.  Raises :class:`EvaluationError`
    on non-finite velocities or an overlap above ``max_overlap_abort``.

    ``spring_h`` > 0 treats the tangential springs of sticking contacts implicitly over a step
    of that length (linearised backward Euler, :func:`fcn_env.contacts.
    implicit_tangential_stiffness`): their force is ``-k (xi + h v_t)`` with the slip rate v_t
    of the solved velocities, in the solve and in both stresses, so stress control still meets
    the target.  0 (default) is the explicit force ``-k xi``.  Likewise the rolling springs below
    their cap (``model.implicit_roll``; :func:`fcn_env.contacts.implicit_rolling_stiffness`):
    torques only, so they enter the velocities and no stress term (the increment uses the
    pair's mean lever on both particles: a symmetric approximate Jacobian, see the contacts
    module).
    """
    b = pl.buf
    t0 = _cpu()
    dx, dy, r, S_c, n_contact, max_ov = _contacts(model, pl, pos, shift, xi, psi)
    t1 = _cpu()
    implicit = _assemble(model, pl, dx, dy, r, psi, spring_h)
    t2 = _cpu()
    B = np.empty((2, 3 * len(model.radii)))
    B[0] = b.F_E
    B[1] = b.F_C
    B[1] += external_force.reshape(-1)
    X = solver.solve(b.data, B, X0)
    t3 = _cpu()
    U_H, U_C = X[0], X[1]
    sig_H, sig_C = _stresses(model, pl, dx, dy, r, S_c, U_H, U_C, spring_h if implicit else 0.0)
    if model.stress_control:
        gd = (target_stress / SIX_PI - sig_C) / sig_H
    else:
        gd = shear_rate
    U = gd * U_H + U_C
    timings["contacts"] += t1 - t0
    timings["assembly"] += t2 - t1
    timings["solve"] += t3 - t2
    timings["stress"] += _cpu() - t3
    if not (np.isfinite(gd) and np.all(np.isfinite(U))):
        raise EvaluationError("non-finite velocities", max_ov, gd)
    if max_ov > model.max_overlap_abort:
        raise EvaluationError(
            f"overlap {max_ov:.3g} a exceeds max_overlap_abort={model.max_overlap_abort}",
            max_ov, gd)
    ev = Evaluation(gd, U, U_H, U_C, dx, dy, r, n_contact, max_ov, sig_H, sig_C, buf=b)
    if with_slip:
        ev.vslip = contacts.contact_velocities(
            model.radii, pl.pairs, dx, dy, r, b.cstate, U, gd, model.use_slide,
            model.use_roll, b.slip, b.roll)
    return ev


def _contacts(model: ForceModel, pl, pos, shift, xi, psi):
    """Pair separations and contact forces (into ``pl.buf``; the stretches capped in place):
    ``(dx, dy, r, contact virial S_c, contacts, largest overlap)``."""
    b = pl.buf
    dx, dy, r, _k = pair_separations(pos, pl.pairs, model.Lx, model.Ly, shift)
    S_c = np.zeros((2, 2))
    n_contact, max_ov = contacts.contact_forces(
        model.radii, pl.pairs, dx, dy, r, xi, psi, model.kn, model.kt, model.kr,
        model.mu_s, model.mu_r, model.critical_load, model.use_slide, model.use_roll,
        model.lfdem, b.F_C, b.fn, b.ft, b.fr, b.cstate, b.rcap, S_c)
    return dx, dy, r, S_c, n_contact, max_ov


def _assemble(model: ForceModel, pl, dx, dy, r, psi, spring_h: float) -> bool:
    """The resistance matrix and ``F_E`` into ``pl.buf``, with the implicit sticking springs'
    and rolling springs' stiffness over a step ``spring_h`` where the model has them; returns
    whether the sticking springs are implicit in this evaluation."""
    b, radii, pairs = pl.buf, model.radii, pl.pairs
    hydro.assemble(radii, pairs, dx, dy, r, model.lub_delta, model.lub_max_gap,
                   pl.indptr, pl.loc_ii, pl.loc_ij, pl.loc_ji, b.data, b.F_E, b.coef)
    implicit = spring_h > 0.0 and model.implicit_slide
    if implicit:
        contacts.implicit_tangential_stiffness(
            radii, pairs, dx, dy, r, b.cstate, model.kt, model.lfdem, spring_h, pl.indptr,
            pl.loc_ii, pl.loc_ij, pl.loc_ji, b.data, b.F_E)
    if spring_h > 0.0 and model.implicit_roll:
        contacts.implicit_rolling_stiffness(
            radii, pairs, b.cstate, b.rcap, psi, model.kr, model.lfdem, spring_h, pl.indptr,
            pl.loc_ii, pl.loc_ij, pl.loc_ji, b.data)
    return implicit


def _stresses(model: ForceModel, pl, dx, dy, r, S_c, U_H, U_C, implicit_h: float):
    """``(sigma_H, sigma_C)``: the xy stress per unit shear rate (solvent 2 eta0 E, eta0 =
    1/(6 pi), and lubrication of ``U_H``) and at zero rate (lubrication of ``U_C``, contacts),
    in code units; ``implicit_h`` > 0 adds the implicit part of the sticking springs' forces
    over a step of that length."""
    b, pairs = pl.buf, pl.pairs
    S_H = hydro.lubrication_forces(pairs, dx, dy, r, b.coef, U_H, 1.0, b.flub)
    S_C = hydro.lubrication_forces(pairs, dx, dy, r, b.coef, U_C, 0.0, b.flub)
    V = model.volume
    # xy components of -sym(virial)/V in code units; solvent 2 eta0 E: eta0 = 1/(6 pi)
    sig_H = 1.0 / SIX_PI - 0.5 * (S_H[0, 1] + S_H[1, 0]) / V
    sig_C = -0.5 * (S_C[0, 1] + S_C[1, 0] + S_c[0, 1] + S_c[1, 0]) / V
    if implicit_h > 0.0:  # the implicit sticking springs' forces, per unit rate and at 0
        args = (model.radii, pairs, dx, dy, r, b.cstate, model.kt, model.lfdem, implicit_h)
        S_kH = contacts.implicit_tangential_virial(*args, U_H, 1.0)
        S_kC = contacts.implicit_tangential_virial(*args, U_C, 0.0)
        sig_H -= 0.5 * (S_kH[0, 1] + S_kH[1, 0]) / V
        sig_C -= 0.5 * (S_kC[0, 1] + S_kC[1, 0]) / V
    return sig_H, sig_C
