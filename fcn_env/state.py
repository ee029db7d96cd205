"""The state of a simulation as a value, and the error raised when no next state exists."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["SimState", "SimulationError"]


class SimulationError(RuntimeError):
    """The simulation cannot continue (blow-up, absurd overlap); the message says why."""


@dataclass
class SimState:
    """Snapshot of the configuration (copies; editing them does not change the simulator)."""

    positions: np.ndarray
    angles: np.ndarray
    radii: np.ndarray
    box: tuple
    strain: float
    time: float
    shift: float
