"""Time integrators of the overdamped dynamics: explicit Euler and a predictor–corrector (Heun).

Each advances a :class:`~fcn_env.simulator.Simulator` by one adaptive step and returns
``(evaluation, dt)``: positions and angles move with the solved velocities plus the affine flow
(``u_inf = rate * y``, ``Omega_inf = -rate/2``), spring stretches of frictional contacts with
their slip and rolling rates, the strain with the shear rate.  The step is
``sim._timestep(...)`` (disp_max and stability caps) limited by ``dt_limit`` and so that the
strain does not pass ``strain_goal`` (exact for Euler, to O(dt^2) for the predictor–corrector).

Measured accuracy and the predictor–corrector's behaviour on stiff tangential springs:
docs/benchmarks.md ("Predictor–corrector").
"""

from __future__ import annotations

import time as _time

from fcn_env import contacts
from fcn_env.geometry import wrap_positions
from fcn_env.timestep import limit_to_goal

__all__ = ["euler", "predictor_corrector", "INTEGRATORS", "move"]

_cpu = _time.thread_time


def move(pos, ang, U, rate, y_affine, dt):
    """Advance positions (N, 2) and angles (N,) in place by ``dt`` with non-affine velocities U
    (3N) plus the affine flow evaluated at heights ``y_affine``."""
    pos[:, 0] += (U[0::3] + rate * y_affine) * dt
    pos[:, 1] += U[1::3] * dt
    ang += (U[2::3] - 0.5 * rate) * dt


def _limit_dt(sim, dt, gd, dt_limit, strain_goal):
    return limit_to_goal(dt, gd, sim.strain, dt_limit, strain_goal)


def euler(sim, dt_limit=None, strain_goal=None):
    """One Euler step of ``sim``: explicit, or with the sticking tangential springs implicit
    (``springs="implicit"``: the solve assumes the step ``sim._spring_h`` and dt never exceeds
    it; see :func:`fcn_env.evaluation.evaluate`)."""
    pl = sim.pairlist
    ev = sim._evaluate_at(sim.pos, sim.strain, pl.xi, pl.psi, sim.solver, sim._X0,
                          spring_h=sim._spring_h)
    t0 = _cpu()
    sim._X0[0] = ev.U_H
    sim._X0[1] = ev.U_C
    policy = sim.policy
    b = pl.buf
    dt_free, sim._limit = policy.free_step(ev, b.cstate, b.rcap, pl.psi)
    if policy.implicit:  # never step further than the solve assumed
        dt_free, sim._spring_h, binds = policy.ladder(dt_free, sim._spring_h)
        if binds:
            sim._limit = "spring_h"
    dt = _limit_dt(sim, dt_free, ev.shear_rate, dt_limit, strain_goal)
    if dt < dt_free:
        sim._limit = "goal"
    contacts.advance_springs(b.cstate, pl.xi, pl.psi, b.slip, b.roll, dt, policy.use_slide,
                             policy.use_roll)
    move(sim.pos, sim.angles, ev.U, ev.shear_rate, sim.pos[:, 1].copy(), dt)
    pl.add_displacement(ev.U, dt)
    sim.strain += ev.shear_rate * dt
    sim.time += dt
    wrap_positions(sim.pos, sim.Lx, sim.Ly, sim.shift)
    sim.timings["integrate"] += _cpu() - t0
    return ev, dt


def predictor_corrector(sim, dt_limit=None, strain_goal=None):
    """One predictor–corrector (Heun) step: an Euler predictor, a second evaluation at the
    predicted state, then positions, angles, stretches and strain advance with the mean of the
    two rates.  Springs that are frictional at the start keep accumulating; the corrector's
    stretch rate counts only where the contact is still frictional at the predicted state."""
    pl = sim.pairlist
    pos0 = sim.pos.copy()
    ang0 = sim.angles.copy()
    ev0 = sim._evaluate_at(sim.pos, sim.strain, pl.xi, pl.psi, sim.solver, sim._X0)
    b = pl.buf
    sim._X0[0] = ev0.U_H
    sim._X0[1] = ev0.U_C
    # the corrected shear rate is not known yet: the goal is met to O(dt^2) only
    dt_free, sim._limit = sim.policy.free_step(ev0, b.cstate, b.rcap, pl.psi)
    dt = _limit_dt(sim, dt_free, ev0.shear_rate, dt_limit, strain_goal)
    fr0 = b.cstate >= 2
    slip0 = b.slip.copy()
    roll0 = b.roll.copy()
    xi0 = pl.xi.copy()
    psi0 = pl.psi.copy()
    # predictor
    pos1 = pos0.copy()
    ang1 = ang0.copy()
    move(pos1, ang1, ev0.U, ev0.shear_rate, pos0[:, 1], dt)
    xi1 = xi0 + slip0 * dt * fr0[:, None]
    psi1 = psi0 + roll0 * dt * fr0[:, None]
    strain1 = sim.strain + ev0.shear_rate * dt
    ev1 = sim._evaluate_at(pos1, strain1, xi1, psi1, sim.solver, sim._X0)
    t0 = _cpu()
    fr1 = (b.cstate >= 2)[:, None]
    # corrector: trapezoidal average of the two velocity evaluations
    sim.pos[:] = pos0
    sim.angles[:] = ang0
    move(sim.pos, sim.angles, ev0.U, ev0.shear_rate, pos0[:, 1], 0.5 * dt)
    move(sim.pos, sim.angles, ev1.U, ev1.shear_rate, pos1[:, 1], 0.5 * dt)
    keep = fr0[:, None]
    pl.xi[:] = xi0 + 0.5 * dt * (slip0 * keep + b.slip * fr1 * keep)
    pl.psi[:] = psi0 + 0.5 * dt * (roll0 * keep + b.roll * fr1 * keep)
    Ua = 0.5 * (ev0.U + ev1.U)
    pl.add_displacement(Ua, dt)
    gd = 0.5 * (ev0.shear_rate + ev1.shear_rate)
    sim.strain += gd * dt
    sim.time += dt
    wrap_positions(sim.pos, sim.Lx, sim.Ly, sim.shift)
    # the shear rate reported for this step is the one used on average
    ev1.shear_rate = gd
    ev1.U = Ua
    sim.timings["integrate"] += _cpu() - t0
    return ev1, dt


INTEGRATORS = {"euler": euler, "predictor_corrector": predictor_corrector}
