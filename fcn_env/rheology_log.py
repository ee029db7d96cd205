"""The per-step rheology log of a :class:`fcn_env.simulator.Simulator`.

One value a step of: ``strain`` and ``time`` after the step, the step's ``shear_rate`` (units of
:mod:`fcn_env.config`), the relative viscosity ``eta_r`` and the coordination numbers ``Z``
(all contacts) and ``Z_mu`` (frictional ones) of :func:`fcn_env.observables.coordination_numbers`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["RheologyLog"]


class RheologyLog:
    """Time series, one entry a step, since construction or the last clear."""

    #: the series, in the order :meth:`append` takes them
    NAMES = ("strain", "time", "shear_rate", "eta_r", "Z", "Z_mu")

    def __init__(self):
        self._series = {k: [] for k in self.NAMES}

    def append(self, strain, time, shear_rate, eta_r, z, z_mu) -> None:
        """Record one step."""
        for name, value in zip(self.NAMES, (strain, time, shear_rate, eta_r, z, z_mu),
                               strict=True):
            self._series[name].append(value)

    def series(self, clear=False) -> dict:
        """``{name: float64 array}`` of every series; ``clear`` empties the log afterwards."""
        out = {k: np.asarray(v, dtype=np.float64) for k, v in self._series.items()}
        if clear:
            for v in self._series.values():
                v.clear()
        return out
