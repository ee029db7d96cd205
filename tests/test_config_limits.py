"""Configs that would hang or overflow are refused, and advance() cannot loop without progress.

Issue 21, item 9: SimConfig validates the quantities derived from several fields (spring
constants, time scales, the steps a unit strain takes, the jamming window) and the memory N
particles need; Simulator.advance raises SimulationError when its steps stop moving the strain
(or time), or when a max_steps budget is spent.  Also advance(progress=True): the bar is shown,
closed when a step raises, and does not change the result.
"""

import dataclasses
import io
import re

import numpy as np
import pytest

from fcn_env import SimConfig, SimulationError, Simulator
from fcn_env.config_checks import MAX_SCALE, MAX_STEPS_PER_UNIT, ConfigError, machine_memory_bytes
from fcn_env.progress import STALL_STEPS

SMALL = dict(n_particles=24, phi=0.7, seed=1)


@pytest.mark.parametrize("changes, match", [
    # kn = kn_per_stress * max(stress, 1) = inf: each field is valid, their product is not
    (dict(kn_per_stress=1e308, stress=1e3), r"spring constant kn = kn_per_stress \* max\(stress"
                                            r", 1\) = inf .*kn_per_stress=1e\+308"),
    (dict(kn_per_stress=1e300, stress=10.0), r"kn = .* = 1e\+301 .*allowed 1/MAX_SCALE = 1e-50 <= kn <= MAX_SCALE"),
    (dict(kt_ratio=1e300), r"kt = kt_ratio \* kn = 1e\+304"),
    (dict(kn=1e-310), r"kn = kn = 1e-310 .*allowed 1/MAX_SCALE = 1e-50 <= kn"),
    (dict(kn=1e-40, kr_ratio=1e-20), r"kr = kr_ratio \* kn = 1e-60"),
    (dict(lub_delta=5e-324), r"SimConfig\.lub_delta=5e-324 is invalid: .*\[1/MAX_SCALE"),
    # squared speeds overflow beyond ~1e154 (dt = 0): stresses above MAX_SCALE are refused
    (dict(stress=1e300), r"SimConfig\.stress=1e\+300 is invalid: .*<= MAX_SCALE = 1e\+50"),
    (dict(control="rate", shear_rate=1e60), r"SimConfig\.shear_rate=1e\+60 .*MAX_SCALE"),
    (dict(mu_s=1e300), r"SimConfig\.mu_s=1e\+300 .*MAX_SCALE"),
    # a crawl: each step moves the strain by at most stress * dt
    (dict(stress=1e-300), r"a unit strain would take at least 8\.4\de\+30\d steps"),
    (dict(stress=1e-12), r"at least 8\.4\de\+12 steps .*MAX_STEPS_PER_UNIT = 1e\+09"),
    (dict(control="rate", shear_rate=1e-15), r"a unit strain would take at least .* steps"),
    (dict(control="rate", shear_rate=0.0, kn=1e40), r"a unit time would take at least"),
    (dict(jam_strain=1e308, jam_rate=1e-4, stress=1e-3),
     r"jamming window jam_strain / \(jam_rate \* stress\) = .* = inf"),
    (dict(stress=5e-324), r"a unit strain would take at least inf steps"),  # was ZeroDivision
    # a dilute box: its neighbour cells (8 bytes each) would not fit in memory (was a raw
    # "array is too big" ValueError), or its side is not finite (an OverflowError)
    (dict(phi=1e-30), r"SimConfig\.phi=1e-30 is invalid: .*box 9\.976e\+15 .*neighbour cells"),
    (dict(phi=5e-324), r"SimConfig\.phi=5e-324 is invalid: the box .* is not finite"),
])
def test_derived_quantities_out_of_range_are_refused(changes, match):
    with pytest.raises(ConfigError, match=match):
        SimConfig(**{**SMALL, **changes})


def test_limits_leave_ordinary_and_extreme_physical_configs_alone():
    """Consistency check of the thresholds: the project's ranges (stress 1e-3 .. 1e5, kn up to
    1e8, stiff springs, slow rates) stay far inside them."""
    for changes in (dict(stress=1e-3), dict(stress=1e5), dict(kn=1e8), dict(kt_ratio=10.0),
                    dict(control="rate", shear_rate=1e-4), dict(critical_load=0.0, stress=1e-4),
                    dict(mu_s=10.0, mu_r=10.0)):
        cfg = SimConfig(**{**SMALL, **changes})
        steps, unit = cfg.min_steps_per_unit()
        assert unit == "strain" and steps < MAX_STEPS_PER_UNIT / 10, changes
    assert SimConfig(stress=MAX_SCALE, kn=MAX_SCALE).kn_value == MAX_SCALE  # the boundary
    with pytest.raises(ConfigError, match="stress"):
        SimConfig(stress=MAX_SCALE * 1.01, kn=MAX_SCALE)


def test_min_steps_bound_is_below_the_steps_a_run_takes():
    """The refusal rests on a lower bound: a real run takes more steps per unit strain (measured
    5.4e5 against the bound 8.4e3 at stress 1e-3; 2000 against 500 at stress 10: lubrication
    and contacts slow the flow, non-affine speeds and the implicit springs shorten the step)."""
    for stress, strain in ((1e-3, 2e-4), (10.0, 2e-2)):
        cfg = SimConfig(**SMALL, stress=stress)
        r = Simulator(cfg).advance(strain=strain)
        assert r["steps"] / strain > cfg.min_steps_per_unit()[0], stress


def test_huge_n_is_refused_with_the_memory_it_needs():
    mem = machine_memory_bytes()
    assert mem is not None and mem > 2**28  # a POSIX machine with some memory
    with pytest.raises(ConfigError, match=r"n_particles=1000000000000 .*GiB .*memory; allowed: "
                                          r"2 <= n_particles <= \d+"):
        SimConfig(n_particles=10**12)
    limit = int(re.search(r"<= (\d+)", _message(dict(n_particles=10**12))).group(1))
    with pytest.raises(ConfigError, match="memory"):
        SimConfig(n_particles=limit + 1)


def _message(changes):
    try:
        SimConfig(**changes)
    except ConfigError as e:
        return str(e)
    raise AssertionError(f"SimConfig({changes}) was accepted")


def _guard_steps(monkeypatch, sim, limit):
    """Fail (instead of hanging) if advance keeps stepping past ``limit`` steps."""
    real = sim.step
    calls = []

    def step(**kw):
        calls.append(1)
        if len(calls) > limit:
            pytest.fail(f"advance kept stepping without progress ({limit} steps)")
        return real(**kw)

    monkeypatch.setattr(sim, "step", step)
    return calls


def test_advance_stops_when_dt_is_zero(monkeypatch):
    """A step of length 0 (here: the normal-mode limit forced to 0, as kn = inf gives) moves
    neither strain nor time; advance raises after STALL_STEPS such steps instead of looping with
    a growing rheology list."""
    sim = Simulator(SimConfig(**SMALL))
    sim.use_policy(dataclasses.replace(sim.policy, dt_stable=0.0))
    calls = _guard_steps(monkeypatch, sim, 3 * STALL_STEPS)
    with pytest.raises(SimulationError, match=rf"advance\(strain=0\.001\) stopped making progress"
                                              rf".*last {STALL_STEPS} steps left the strain at "
                                              r"0 \(dt = 0; the step is limited by normal_mode"):
        sim.advance(strain=1e-3)
    assert len(calls) == STALL_STEPS
    sim2 = Simulator(SimConfig(**SMALL))
    sim2.use_policy(dataclasses.replace(sim2.policy, dt_stable=0.0))
    _guard_steps(monkeypatch, sim2, 3 * STALL_STEPS)
    with pytest.raises(SimulationError, match=r"advance\(time=0\.5\) stopped .* the time at 0 \(dt = 0"):
        sim2.advance(time=0.5)


def test_advance_stops_when_strain_increments_are_below_its_resolution(monkeypatch):
    """At strain 1e14 one step's rate * dt (~1e-4) is below half an ulp (0.008): the strain
    never changes although the goal 1e14 + 1000 lies beyond advance's tolerance (1e-12
    relative, 100 here)."""
    st = Simulator(SimConfig(**SMALL)).state
    sim = Simulator.from_arrays(SimConfig(**SMALL), st.positions, st.radii, st.box, strain=1e14)
    _guard_steps(monkeypatch, sim, 3 * STALL_STEPS)
    with pytest.raises(SimulationError, match=r"stopped making progress.*strain at 1e\+14 "
                                              r"\(shear rate x dt = .* below the resolution"):
        sim.advance(strain=1000.0)


def test_advance_max_steps():
    sim = Simulator(SimConfig(**SMALL))
    with pytest.raises(SimulationError, match=r"advance\(strain=1\.0\) did not reach its goal "
                                              r"in max_steps=5 steps"):
        sim.advance(strain=1.0, max_steps=5)
    assert sim.steps == 5 and 0 < sim.strain < 1.0
    r = sim.advance(strain=1e-4, max_steps=10_000)  # reached within the budget: a summary
    assert r["strain"] == pytest.approx(sim.strain) and r["steps"] >= 1
    for bad in (0, -1, 2.5, True, "10"):
        with pytest.raises(ValueError, match=rf"max_steps={bad!r}"):
            sim.advance(strain=1e-3, max_steps=bad)


def test_advance_progress_bar_is_shown_and_changes_nothing(capsys):
    runs = []
    for progress in (False, True):
        sim = Simulator(SimConfig(**SMALL))
        runs.append(sim.advance(strain=2e-3, progress=progress))
        runs[-1]["pos"] = sim.pos.copy()
    err = capsys.readouterr().err
    assert re.search(r"100%\|.*\| 0\.002/0\.002 strain", err), err
    a, b = runs
    np.testing.assert_array_equal(a.pop("pos"), b.pop("pos"))
    a.pop("wall_time"), b.pop("wall_time")
    assert a == b and a["steps"] > 1


def test_advance_progress_bar_is_closed_when_a_step_raises(monkeypatch):
    from tqdm import tqdm

    sim = Simulator(SimConfig(**SMALL))
    real = sim.step
    calls = []

    def failing(**kw):
        calls.append(1)
        if len(calls) == 3:
            raise SimulationError("blow-up (test)")
        return real(**kw)

    monkeypatch.setattr(sim, "step", failing)
    bars = []
    monkeypatch.setattr("tqdm.auto.tqdm", lambda **kw: bars.append(tqdm(file=io.StringIO(), **kw))
                        or bars[-1])
    with pytest.raises(SimulationError, match="blow-up"):
        sim.advance(strain=1.0, progress=True)
    assert len(bars) == 1 and bars[0].n > 0
    assert bars[0] not in tqdm._instances, "the progress bar was left open"
