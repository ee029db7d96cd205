"""Observables of a configuration: viscosity, coordination numbers, stress parts and FCN labels.

The one place these are computed; the simulator (per-step rheology and ``observe()``), the
Gymnasium env and the sampler (``fcn_gnn.sample``) call these functions.

Units: stresses in ``sigma0 = F0/(6 pi a^2)``, shear rates in ``F0/(6 pi eta0 a^2)`` (see
:mod:`fcn_env.config`), so the relative viscosity ``eta_r = sigma/(eta0 rate)`` is simply
``(sigma/sigma0) / rate``.  Contact states: 0 none, 1 frictionless, 2 sticking, 3 sliding;
"frictional" means state >= 2.
"""

from __future__ import annotations

import numpy as np

__all__ = ["SIX_PI", "eta_r", "interval_rheology", "coordination_numbers", "coordination",
           "edge_labels", "stress_parts"]

SIX_PI = 6.0 * np.pi


def eta_r(stress, shear_rate) -> float:
    """Relative viscosity ``(sigma/sigma0) / rate``; ``inf`` when the rate is 0 (a stopped or
    jammed sample under stress), ``nan`` when both are 0."""
    if shear_rate != 0:
        return stress / shear_rate
    return np.inf if stress != 0 else np.nan


def interval_rheology(stress, d_strain, d_time, rate_if_no_time=np.nan):
    """``(mean shear rate, eta_r)`` over an interval: rate = strain / time (the time average),
    eta_r = stress / that rate (``inf`` if the sample did not flow)."""
    rate = d_strain / d_time if d_time > 0 else float(rate_if_no_time)
    return rate, (stress / rate if rate > 0 else float("inf"))


def coordination_numbers(n, n_contacts, n_frictional):
    """``(Z, Z_mu) = (2 contacts / N, 2 frictional contacts / N)`` over all particles (LF-DEM)."""
    return 2.0 * n_contacts / n, 2.0 * n_frictional / n


def edge_labels(states) -> np.ndarray:
    """Edge label per contact: 1 where the pair is in frictional contact (state >= 2)."""
    return (np.asarray(states) >= 2).astype(np.int8)


def coordination(n, pairs, states) -> dict:
    """Coordination and labels of ``n`` particles with contacts ``pairs`` (M, 2) and ``states``.

    Returns ``Z, Z_mu`` (all particles), ``Z_nr, Z_mu_nr`` (over non-rattlers: particles with at
    least 2 frictional contacts, one pass), ``frictional_fraction`` (of contacts),
    ``node_labels`` (N,) int8 (at least one frictional contact) and ``edge_labels`` (M,) int8.
    """
    pairs = np.asarray(pairs).reshape(-1, 2)
    fric = np.asarray(states) >= 2
    zc = np.bincount(pairs.ravel(), minlength=n)
    zf = np.bincount(pairs[fric].ravel(), minlength=n)
    nonrattler = zf >= 2
    nnr = int(nonrattler.sum())
    Z, Z_mu = coordination_numbers(n, len(pairs), int(fric.sum()))
    return {
        "Z": Z, "Z_mu": Z_mu,
        "Z_nr": float(zc[nonrattler].sum() / nnr) if nnr else 0.0,
        "Z_mu_nr": float(zf[nonrattler].sum() / nnr) if nnr else 0.0,
        "frictional_fraction": float(fric.mean()) if len(pairs) else 0.0,
        "node_labels": (zf > 0).astype(np.int8),
        "edge_labels": fric.astype(np.int8),
    }


def stress_parts(shear_rate, volume, lubrication, contact_normal, contact_tangential) -> dict:
    """Stress contributions in sigma0 units from virials ``S = sum r_ij (x) f_i`` (2x2, code
    units times volume): each part is ``-6 pi sym(S) / V``; the solvent part is
    ``2 eta0 E = rate * [[0, 1], [1, 0]]`` in these units.  The total stress is their sum."""

    def part(S):
        S = -0.5 * (S + S.T) / volume
        return SIX_PI * S

    return {
        "solvent": shear_rate * np.array([[0.0, 1.0], [1.0, 0.0]]),
        "lubrication": part(lubrication),
        "contact_normal": part(contact_normal),
        "contact_tangential": part(contact_tangential),
    }
