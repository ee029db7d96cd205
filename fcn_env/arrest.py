"""Shear arrest under imposed stress, as a measured state: criterion, confirmation, episodes.

The criterion (``SimConfig.jam_rate``, ``jam_strain``): over a time window long enough to shear
by ``jam_strain`` at the threshold rate ``rate_c = jam_rate * sigma`` (sigma the imposed stress in
sigma0 units), the mean shear rate stayed below ``rate_c``.  A window that meets it is a
*candidate* arrest.  Near jamming the shear rate of a small system is intermittent: a slow
episode meets the criterion once and then flows again.  So a candidate is *confirmed* only when
the ``jam_confirm_windows`` windows that follow (same length, same stress) meet the criterion too:

* **arrested**: every confirmation window stays below ``rate_c`` (in a truly arrested packing the
  strain per window keeps falling, e.g. 1e-4 -> 1e-7 -> 1e-10: the creep of a static network
  relaxing onto its springs);
* **resumed**: a confirmation window shears faster; the candidate was a slow episode, it is
  logged (:class:`Episode`) and the run goes on.

``jam_confirm_windows = 0`` is the criterion alone (the first candidate counts as arrested).  The
strain at arrest is the strain at the end of the candidate window.  An arrested sample whose
later windows flow again (e.g. the stress was raised) goes back to flowing; its arrest is logged
as an episode with ``confirmed=True``.

The monitor is a small value (:meth:`ArrestMonitor.state_dict`) that the simulator checkpoints,
so the classification does not depend on how a run is cut into ``advance`` calls or restarts.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["ARREST_STATES", "ArrestMonitor", "Episode"]

#: states of :class:`ArrestMonitor`, in the order of their checkpoint codes
ARREST_STATES = ("flowing", "candidate", "arrested")


@dataclass(frozen=True)
class Episode:
    """A candidate arrest that did not last: strains and times (units of 1 and 6 pi eta0 a^2/F0)
    of the candidate window's end (``start_*``) and of the window that flowed again (``end_*``),
    the number of windows below the threshold, the smallest strain increment of one of those
    windows, and whether it had been confirmed (an arrest that later flowed again)."""

    start_strain: float
    start_time: float
    end_strain: float
    end_time: float
    windows_below: int
    min_window_strain: float
    confirmed: bool = False

    def as_row(self) -> list:
        return [self.start_strain, self.start_time, self.end_strain, self.end_time,
                float(self.windows_below), self.min_window_strain, float(self.confirmed)]


@dataclass
class ArrestMonitor:
    """Classifies closed criterion windows (see the module docstring).

    ``confirm_windows``: windows after a candidate that must stay below the threshold.
    ``state``: one of :data:`ARREST_STATES`; ``arrest_strain`` / ``arrest_time``: end of the
    candidate window of the current candidate or arrest (NaN when flowing); ``window_strains``:
    strain increment of every window below the threshold since the candidate (the decay that
    proves an arrest); ``episodes``: every candidate that resumed, in order.
    """

    confirm_windows: int = 3
    state: str = "flowing"
    arrest_strain: float = float("nan")
    arrest_time: float = float("nan")
    window_strains: list = field(default_factory=list)
    episodes: list = field(default_factory=list)

    @property
    def arrested(self) -> bool:
        return self.state == "arrested"

    def close_window(self, strain: float, time: float, window_strain: float,
                     below: bool) -> str:
        """Classify the window that just closed at (``strain``, ``time``) with strain increment
        ``window_strain``; ``below``: its mean rate stayed below the threshold.  Returns the event:
        ``"flowing"``, ``"candidate"``, ``"confirming"``, ``"arrested"``, ``"resumed"`` or
        ``"still_arrested"``."""
        if below:
            if self.state == "flowing":
                self.state = "candidate"
                self.arrest_strain, self.arrest_time = float(strain), float(time)
                self.window_strains = [float(window_strain)]
                if self.confirm_windows == 0:
                    self.state = "arrested"
                    return "arrested"
                return "candidate"
            self.window_strains.append(float(window_strain))
            if self.state == "arrested":
                return "still_arrested"
            if len(self.window_strains) > self.confirm_windows:
                self.state = "arrested"
                return "arrested"
            return "confirming"
        if self.state == "flowing":
            return "flowing"
        self.episodes.append(Episode(self.arrest_strain, self.arrest_time, float(strain),
                                     float(time), len(self.window_strains),
                                     float(min(self.window_strains)),
                                     confirmed=self.state == "arrested"))
        self.state = "flowing"
        self.arrest_strain = self.arrest_time = float("nan")
        self.window_strains = []
        return "resumed"

    def summary(self, episodes_since: int = 0) -> dict:
        """``state``, ``strain_at_arrest`` (None unless arrested), the windows' strain increments
        since the candidate, and the episodes logged from index ``episodes_since`` on."""
        new = self.episodes[episodes_since:]
        return {"state": self.state,
                "strain_at_arrest": float(self.arrest_strain) if self.arrested else None,
                "window_strains": list(self.window_strains),
                "n_resumed_episodes": len(new), "resumed_episodes": [asdict(e) for e in new]}

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict:
        """Arrays and scalars for a checkpoint (``arrest_*`` names of the simulator piece)."""
        rows = np.array([e.as_row() for e in self.episodes], dtype=np.float64).reshape(-1, 7)
        return {"arrest_state": ARREST_STATES.index(self.state),
                "arrest_strain": float(self.arrest_strain), "arrest_time": float(self.arrest_time),
                "arrest_windows": np.array(self.window_strains, dtype=np.float64),
                "arrest_episodes": rows}

    def load_state_dict(self, st: dict, jammed: bool) -> None:
        """Restore :meth:`state_dict`; a checkpoint written before the monitor existed holds
        only ``jammed`` (the criterion alone): arrested if it was set, flowing otherwise."""
        if "arrest_state" not in st:
            self.state = "arrested" if jammed else "flowing"
            self.arrest_strain = self.arrest_time = float("nan")
            self.window_strains, self.episodes = [], []
            return
        code = int(st["arrest_state"])
        if not 0 <= code < len(ARREST_STATES):
            raise ValueError(f"arrest_state={code} is invalid: allowed 0..{len(ARREST_STATES) - 1}")
        self.state = ARREST_STATES[code]
        self.arrest_strain, self.arrest_time = float(st["arrest_strain"]), float(st["arrest_time"])
        self.window_strains = [float(x) for x in np.asarray(st["arrest_windows"]).ravel()]
        rows = np.asarray(st["arrest_episodes"], dtype=np.float64).reshape(-1, 7)
        self.episodes = [Episode(*r[:4], int(r[4]), float(r[5]), bool(r[6])) for r in rows]
