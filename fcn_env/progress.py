"""Watching the steps of one ``Simulator.advance`` call: the step budget, stalls, progress bar.

:func:`advance_to` steps a simulator until the strain or the time reaches a goal;
:class:`Progress` takes the steps and raises :class:`~fcn_env.state.SimulationError` when
``max_steps`` steps did not reach the goal or :data:`STALL_STEPS` steps in a row left the
goal's variable (strain or time) unchanged; the message names the binding time-step limit
(:attr:`fcn_env.Simulator.last_step_limit`).
"""

from __future__ import annotations

from fcn_env.state import SimulationError

__all__ = ["STALL_STEPS", "Progress", "advance_to", "progress_bar"]

#: ``advance`` stops with SimulationError after this many steps in a row that leave its goal's
#: variable (strain or time) unchanged
STALL_STEPS = 1000


def advance_to(sim, amount, variable, goal, progress, stop_on_jam, max_steps):
    """Step ``sim`` until ``variable`` ("strain" or "time") reaches ``goal`` (``amount`` past
    the start), or until it jams when ``stop_on_jam``; a progress bar when ``progress``
    (:meth:`fcn_env.Simulator.advance`)."""
    bar = progress_bar(progress, amount, variable)
    watch = Progress(sim, f"{variable}={amount!r}", variable, max_steps, bar)
    last = getattr(sim, variable)
    if variable == "strain":
        while sim.strain < goal - 1e-12 * max(1.0, abs(goal)):
            watch.step(strain_goal=goal)
            if bar is not None:
                bar.update(max(0.0, min(sim.strain, goal) - last))
                last = min(sim.strain, goal)
            if sim.jammed and stop_on_jam:
                break
    else:
        while sim.time < goal - 1e-15 * max(1.0, goal):
            watch.step(dt_limit=goal - sim.time)
            if bar is not None:
                bar.update(sim.time - last)
                last = sim.time
            if sim.jammed and stop_on_jam:
                break
    if bar is not None:
        bar.close()


class Progress:
    """The steps of one ``Simulator.advance`` call, watched for progress (see there)."""

    def __init__(self, sim, request, variable, max_steps, bar=None):
        self.sim, self.request, self.variable, self.max_steps = sim, request, variable, max_steps
        self.bar = bar  # a progress bar to close when a step raises
        self.steps0 = sim.steps
        self.stalled = 0

    def step(self, **goal):
        """Take one step; raise SimulationError when the budget is spent or steps stall (the
        progress bar, if any, is closed when anything raises)."""
        try:
            self._step(goal)
        except BaseException:
            if self.bar is not None:
                self.bar.close()
            raise

    def _step(self, goal):
        sim = self.sim
        taken = sim.steps - self.steps0
        if self.max_steps is not None and taken >= self.max_steps:
            raise SimulationError(
                f"advance({self.request}) did not reach its goal in max_steps={self.max_steps} "
                f"steps (now at strain {sim.strain:.6g}, time {sim.time:.6g}; the step is "
                f"limited by {sim.last_step_limit}, shear rate {sim.shear_rate:.3g})")
        before = getattr(sim, self.variable)
        dt = sim.step(**goal)
        self.stalled = self.stalled + 1 if getattr(sim, self.variable) == before else 0
        if self.stalled >= STALL_STEPS:
            cause = ("dt = 0" if dt == 0 else
                     f"dt = {dt:.3g} is below the resolution of the {self.variable}" if
                     self.variable == "time" else
                     f"shear rate x dt = {sim.shear_rate * dt:.3g} is below the resolution of "
                     "the strain")
            raise SimulationError(
                f"advance({self.request}) stopped making progress at step {sim.steps}: the last "
                f"{STALL_STEPS} steps left the {self.variable} at {float(before):.6g} ({cause}; "
                f"the step is limited by {sim.last_step_limit}, kn={sim.kn:g}, "
                f"stress={sim.target_stress:g}, shear rate {sim.shear_rate:.3g}, "
                f"disp_max={sim.config.disp_max})")


def progress_bar(progress, total, unit):
    """A tqdm bar over ``total`` ``unit`` when ``progress`` is true, else None."""
    if not progress:
        return None
    # looked up when a bar is asked for (tests patch tqdm.auto.tqdm; most runs draw no bar)
    from tqdm.auto import tqdm

    return tqdm(total=total, unit=unit, bar_format="{l_bar}{bar}| {n:.3g}/{total:.3g} {unit} "
                "[{elapsed}<{remaining}]")
