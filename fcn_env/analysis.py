"""Analysis of rheology time series: steady-state means with block-average standard errors.

``Simulator.rheology()`` returns one sample per time step; steps are not uniform in strain, so
averages are weighted by the strain increment of each step (a time average at constant rate).
Successive samples are strongly correlated, so the standard error comes from block averages
(Flyvbjerg & Petersen 1989): split the strain window into ``n_blocks`` equal parts, average
each, and take the standard error of the block means.  Blocks must be longer than the
correlation strain (~0.1–0.5 in dense suspensions) for the error to be honest.
"""

from __future__ import annotations

import numpy as np

__all__ = ["block_average", "steady_state"]


def block_average(strain, values, n_blocks: int = 10):
    """Strain-weighted block averages of ``values`` sampled at ``strain``.

    Returns ``(mean, standard_error, block_means)``; the error is NaN with fewer than 2
    non-empty blocks.  Non-finite values (e.g. eta_r = inf while jammed) are skipped.
    """
    strain = np.asarray(strain, dtype=np.float64)
    values = np.asarray(values, dtype=np.float64)
    if strain.shape != values.shape or strain.ndim != 1:
        raise ValueError(f"strain {strain.shape} and values {values.shape} must be equal 1D shapes")
    if n_blocks < 1:
        raise ValueError(f"n_blocks={n_blocks!r} must be >= 1")
    if len(strain) == 0:
        return float("nan"), float("nan"), np.zeros(0)
    ds = np.diff(strain, prepend=strain[0])
    edges = np.linspace(strain[0], strain[-1], n_blocks + 1)
    means = []
    for a, b in zip(edges[:-1], edges[1:], strict=True):
        m = (strain > a) & (strain <= b) & np.isfinite(values)
        w = ds[m].sum()
        if w > 0:
            means.append(float(np.sum(values[m] * ds[m]) / w))
    means = np.array(means)
    if len(means) == 0:
        return float("nan"), float("nan"), means
    if len(means) < 2:
        return float(means[0]), float("nan"), means
    return float(means.mean()), float(means.std(ddof=1) / np.sqrt(len(means))), means


def steady_state(rheology: dict, start_strain: float = 1.0, n_blocks: int = 10) -> dict:
    """Mean and standard error of every series in ``rheology`` after ``start_strain``.

    ``rheology`` is what :meth:`fcn_env.Simulator.rheology` returns (keys strain, time,
    shear_rate, eta_r, Z, Z_mu).  Returns ``{name: (mean, standard_error)}``.
    """
    strain = np.asarray(rheology["strain"], dtype=np.float64)
    keep = strain >= start_strain
    if keep.sum() < 2:
        raise ValueError(f"no samples after start_strain={start_strain} "
                         f"(the series ends at strain {strain.max() if len(strain) else 0:.3g})")
    out = {}
    for name, series in rheology.items():
        if name in ("strain", "time"):
            continue
        mean, se, _ = block_average(strain[keep], np.asarray(series)[keep], n_blocks)
        out[name] = (mean, se)
    return out
