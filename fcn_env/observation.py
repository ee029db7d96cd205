"""What ``Simulator.observe()`` returns: contacts, forces, stresses and labels of one state.

:func:`observation` turns an :class:`~fcn_env.evaluation.Evaluation` (made without the stretch
rates, on copies of the stretches) into an :class:`Observation`: the contact pairs (overlapping
pairs, i < j) with their states (1 frictionless, 2 sticking, 3 sliding), forces, the stress and
its parts (sigma0 units), eta_r, the coordination numbers and the labels
(:mod:`fcn_env.observables`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fcn_env import hydro, observables

__all__ = ["Observation", "observation"]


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


def observation(ev, pairs, state, volume, stress_control, target_stress, jammed) -> Observation:
    """The observation of ``state`` from its evaluation ``ev`` on the pair list's ``pairs``:
    ``volume`` of the monolayer (Lx Ly), ``target_stress`` (sigma/sigma0: eta_r under stress
    control; under rate control eta_r comes from the stress computed here)."""
    b = ev.buf
    gd = ev.shear_rate
    n = len(state.radii)
    S_lub = hydro.lubrication_forces(pairs, ev.dx, ev.dy, ev.r, b.coef, ev.U, gd, b.flub)
    idx = np.nonzero(b.cstate > 0)[0]
    cpairs = pairs[idx]
    dxy = np.column_stack([ev.dx[idx], ev.dy[idx]])
    nvec = dxy / ev.r[idx, None]
    fn = b.fn[idx]
    ft = b.ft[idx]
    parts = observables.stress_parts(gd, volume, S_lub, dxy.T @ (fn[:, None] * nvec), dxy.T @ ft)
    stress = sum(parts.values())
    states = b.cstate[idx].astype(np.int8)
    coord = observables.coordination(n, cpairs, states)
    radii = state.radii
    ov = radii[cpairs[:, 0]] + radii[cpairs[:, 1]] - ev.r[idx]
    if stress_control:
        eta = observables.eta_r(target_stress, gd)
    else:
        eta = observables.eta_r(stress[0, 1], gd)
    return Observation(
        contact_pairs=cpairs.copy(), contact_states=states,
        normal_forces=fn.copy(), tangential_forces=ft.copy(),
        rolling_forces=b.fr[idx].copy(), rolling_at_cap=b.rcap[idx].astype(bool),
        stress=stress, stress_parts=parts, shear_rate=float(gd), eta_r=float(eta),
        Z=coord["Z"], Z_mu=coord["Z_mu"], Z_nr=coord["Z_nr"], Z_mu_nr=coord["Z_mu_nr"],
        frictional_fraction=coord["frictional_fraction"],
        node_labels=coord["node_labels"], edge_labels=coord["edge_labels"],
        strain=float(state.strain), time=float(state.time), jammed=bool(jammed),
        max_overlap=float(ov.max()) if len(ov) else 0.0,
        mean_overlap=float(ov.mean()) if len(ov) else 0.0,
        extra={"velocities": ev.U.reshape(n, 3).copy(), "sigma_H": ev.sigma_H,
               "sigma_C": ev.sigma_C})
