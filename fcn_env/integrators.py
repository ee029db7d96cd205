"""Time integrators of the overdamped dynamics: explicit Euler and a predictor–corrector (Heun).

An integrator maps a :class:`~fcn_env.state.SimState` to the next one,
``step(state, evaluate, policy, dt_limit=None, strain_goal=None) -> (state, evaluation)``:

* ``evaluate(positions, strain, xi, psi, spring_h=0.0, keep_warm_start=True)`` returns the
  :class:`~fcn_env.evaluation.Evaluation` at that configuration (the simulator binds its force
  model, pair list, solver and targets to it; the stretches passed in are capped in place);
* ``policy`` is the :class:`~fcn_env.timestep.StepPolicy`: the free step of the evaluation's
  velocities (disp_max and stability caps), the implicit springs' ladder, and which stretches
  advance; the step is then shortened to ``dt_limit`` and so that the strain does not pass
  ``strain_goal`` (exact for Euler, to O(dt^2) for the predictor–corrector).

Positions and angles move with the solved velocities plus the affine flow (``u_inf = rate *
y``, ``Omega_inf = -rate/2``), the spring stretches of frictional contacts with their slip and
rolling rates, the strain with the shear rate.  The input state is left as it was (the new
state has new arrays); the returned evaluation carries the step length ``dt``, the binding
limit ``limit`` (:attr:`fcn_env.Simulator.step_limits`) and the velocities ``U`` the
positions moved with (the pair list counts them as displacement).

Measured accuracy and the predictor–corrector's behaviour on stiff tangential springs:
docs/benchmarks/simulator_predictor_corrector.md.
"""

from __future__ import annotations

from fcn_env import contacts
from fcn_env.geometry import lees_edwards_shift, wrap_positions
from fcn_env.state import SimState
from fcn_env.timestep import limit_to_goal

__all__ = ["euler", "predictor_corrector", "INTEGRATORS", "move"]


def move(pos, ang, U, rate, y_affine, dt):
    """Advance positions (N, 2) and angles (N,) in place by ``dt`` with non-affine velocities U
    (3N) plus the affine flow evaluated at heights ``y_affine``."""
    pos[:, 0] += (U[0::3] + rate * y_affine) * dt
    pos[:, 1] += U[1::3] * dt
    ang += (U[2::3] - 0.5 * rate) * dt


def _next(state, pos, ang, xi, psi, strain, time, rate, spring_h):
    """The state after a step: positions wrapped with the new strain's Lees–Edwards offset."""
    Lx, Ly = state.box
    shift = lees_edwards_shift(strain, Lx, Ly)
    wrap_positions(pos, Lx, Ly, shift)
    return SimState(pos, ang, state.radii, state.box, strain, time, shift, xi, psi, rate,
                    spring_h, state.jam_t0, state.jam_g0)


def euler(state, evaluate, policy, dt_limit=None, strain_goal=None):
    """One Euler step: explicit, or with the sticking tangential (and rolling) springs implicit
    (the solve assumes the step ``state.spring_h`` and dt never exceeds it; see
    :func:`fcn_env.evaluation.evaluate`)."""
    xi, psi = state.xi.copy(), state.psi.copy()
    ev = evaluate(state.positions, state.strain, xi, psi, spring_h=state.spring_h)
    b = ev.buf
    dt_free, limit = policy.free_step(ev, b.cstate, b.rcap, psi)
    h = state.spring_h
    if policy.implicit:  # never step further than the solve assumed
        dt_free, h, binds = policy.ladder(dt_free, h)
        if binds:
            limit = "spring_h"
    dt = limit_to_goal(dt_free, ev.shear_rate, state.strain, dt_limit, strain_goal)
    if dt < dt_free:
        limit = "goal"
    contacts.advance_springs(b.cstate, xi, psi, b.slip, b.roll, dt, policy.use_slide,
                             policy.use_roll)
    pos, ang = state.positions.copy(), state.angles.copy()
    move(pos, ang, ev.U, ev.shear_rate, state.positions[:, 1], dt)
    ev.dt, ev.limit = dt, limit
    return _next(state, pos, ang, xi, psi, state.strain + ev.shear_rate * dt,
                 state.time + dt, ev.shear_rate, h), ev


def predictor_corrector(state, evaluate, policy, dt_limit=None, strain_goal=None):
    """One predictor–corrector (Heun) step: an Euler predictor, a second evaluation at the
    predicted state, then positions, angles, stretches and strain advance with the mean of the
    two rates.  Springs that are frictional at the start keep accumulating; the corrector's
    stretch rate counts only where the contact is still frictional at the predicted state."""
    pos0, ang0 = state.positions, state.angles
    xi0, psi0 = state.xi.copy(), state.psi.copy()
    ev0 = evaluate(pos0, state.strain, xi0, psi0)
    b = ev0.buf
    # the corrected shear rate is not known yet: the goal is met to O(dt^2) only
    dt_free, limit = policy.free_step(ev0, b.cstate, b.rcap, psi0)
    dt = limit_to_goal(dt_free, ev0.shear_rate, state.strain, dt_limit, strain_goal)
    fr0 = b.cstate >= 2
    slip0 = b.slip.copy()
    roll0 = b.roll.copy()
    # predictor
    pos1 = pos0.copy()
    ang1 = ang0.copy()
    move(pos1, ang1, ev0.U, ev0.shear_rate, pos0[:, 1], dt)
    xi1 = xi0 + slip0 * dt * fr0[:, None]
    psi1 = psi0 + roll0 * dt * fr0[:, None]
    strain1 = state.strain + ev0.shear_rate * dt
    ev1 = evaluate(pos1, strain1, xi1, psi1, keep_warm_start=False)
    fr1 = (b.cstate >= 2)[:, None]
    # corrector: trapezoidal average of the two velocity evaluations
    pos, ang = pos0.copy(), ang0.copy()
    move(pos, ang, ev0.U, ev0.shear_rate, pos0[:, 1], 0.5 * dt)
    move(pos, ang, ev1.U, ev1.shear_rate, pos1[:, 1], 0.5 * dt)
    keep = fr0[:, None]
    xi = xi0 + 0.5 * dt * (slip0 * keep + b.slip * fr1 * keep)
    psi = psi0 + 0.5 * dt * (roll0 * keep + b.roll * fr1 * keep)
    gd = 0.5 * (ev0.shear_rate + ev1.shear_rate)
    # the step reports the shear rate and the velocities used on average
    ev1.shear_rate = gd
    ev1.U = 0.5 * (ev0.U + ev1.U)
    ev1.dt, ev1.limit = dt, limit
    return _next(state, pos, ang, xi, psi, state.strain + gd * dt, state.time + dt, gd,
                 state.spring_h), ev1


INTEGRATORS = {"euler": euler, "predictor_corrector": predictor_corrector}
