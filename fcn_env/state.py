"""The state of a simulation as one frozen value, and the error raised when no next state exists.

A :class:`SimState` holds everything that changes along a trajectory: positions, angles,
strain, time, the Lees–Edwards offset, the spring stretches of the pair list's pairs, the shear
rate of the last step, the step the next implicit solve assumes (the ladder of
:mod:`fcn_env.timestep`) and the start of the current jamming window.  An integrator
(:mod:`fcn_env.integrators`) maps a state to the next one, ``step(state, evaluate, policy) ->
(state, evaluation)``, in the manner of jax-md's ``init_fn, apply_fn``; the
:class:`~fcn_env.simulator.Simulator` holds the current state and is the only one to replace it.

The value is frozen (its fields cannot be reassigned) and the arrays of a state the simulator
has stepped from are never changed afterwards; :attr:`fcn_env.Simulator.state` hands out a copy,
so editing it does not change the simulation.  Units: lengths in a (the small radius), angles
in radians, time in ``6 pi eta0 a^2 / F0`` (the shear rate in its inverse).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

__all__ = ["SimState", "SimulationError"]


class SimulationError(RuntimeError):
    """The simulation cannot continue (blow-up, absurd overlap); the message says why."""


def _no_pairs():
    return np.zeros((0, 2))


@dataclass(frozen=True)
class SimState:
    """One configuration of a simulation (see the module docstring).

    ``positions`` (N, 2) in ``[0, Lx) x [0, Ly)``, ``angles`` (N,), ``radii`` (N,), ``box``
    ``(Lx, Ly)``, ``strain``, ``time``, ``shift = strain * Ly mod Lx`` (the image above the box
    is displaced by ``+shift`` in x); ``xi``, ``psi`` (m, 2): tangential and rolling spring
    stretches of the pair list's pairs (units of a); ``shear_rate``: the rate of the last step
    (the imposed rate under rate control); ``spring_h``: the step the next implicit solve
    assumes (0 for explicit springs); ``jam_t0``, ``jam_g0``: time and strain at the start of
    the current jamming window (:mod:`fcn_env.arrest`).
    """

    positions: np.ndarray
    angles: np.ndarray
    radii: np.ndarray
    box: tuple
    strain: float
    time: float
    shift: float
    xi: np.ndarray = field(default_factory=_no_pairs)
    psi: np.ndarray = field(default_factory=_no_pairs)
    shear_rate: float = 0.0
    spring_h: float = 0.0
    jam_t0: float = 0.0
    jam_g0: float = 0.0

    def copy(self) -> SimState:
        """This state with copies of its arrays."""
        return replace(self, positions=self.positions.copy(), angles=self.angles.copy(),
                       radii=self.radii.copy(), xi=self.xi.copy(), psi=self.psi.copy())
