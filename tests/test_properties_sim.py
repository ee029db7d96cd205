"""Property-based: any SimConfig is refused clearly or gives a simulator whose first step
returns or stops with a diagnosis, within a bounded number of steps (issue 21).

Every field of :class:`fcn_env.SimConfig` is drawn from a mix of its default, ordinary and
boundary values, absurd magnitudes (1e-300, 1e300), NaN, +-inf, negatives, numpy scalars and
wrong types.  The outcome must be one of: ``ConfigError`` at construction; ``PackingError`` from
the packing generator (a valid config whose random packing cannot be made, e.g. phi = 0.84 at
small N: a clear error naming phi); or ``advance(strain=0.001, max_steps=...)`` returning a
summary or raising ``SimulationError`` (or, for a quiescent fluid under rate control, the
ValueError that says it never shears).  Anything else (a raw TypeError, ZeroDivisionError,
MemoryError, a hang) fails.  N is drawn small so that each example takes milliseconds.

A few examples by default (CI); ``HYPOTHESIS_PROFILE=thorough`` runs many more.
"""

import math
import os
import time
from dataclasses import MISSING, fields

import numpy as np
from hypothesis import HealthCheck, event, example, given, settings
from hypothesis import strategies as st

from fcn_env import SimConfig, SimulationError, Simulator
from fcn_env.config import ConfigError
from fcn_env.packing import PackingError

THOROUGH = os.environ.get("HYPOTHESIS_PROFILE") == "thorough"
SETTINGS = settings(max_examples=300 if THOROUGH else 25, deadline=None, database=None,
                    suppress_health_check=[HealthCheck.too_slow])
#: steps the first advance may take before it must stop (a summary or a SimulationError)
MAX_STEPS = 400
#: wall-clock bound of one example (construction, packing and the first advance), seconds
MAX_SECONDS = 20.0

_NUMBERS = [0.0, -1.0, 1e-300, 1e300, math.nan, math.inf, -math.inf, 0.5, 1.0, 2.0, 10.0,
            1e3, 1e-3, np.float32(0.3), np.int64(3), 5e-324]
_WRONG = ["x", None, True, [1.0], b"1"]
_CHOICES = {"control": ["stress", "rate"], "contact_law": ["lfdem", "unscaled"],
            "springs": ["auto", "explicit", "implicit"],
            "rolling_springs": ["auto", "explicit", "implicit"],
            "integrator": ["euler", "predictor_corrector"], "solver": ["auto", "direct"]}


def _field_values(f):
    """Values drawn for one field: half the time its default or a value meant for it (ordinary,
    boundary, too large or small), half the time one of the generic pools above."""
    default = f.default if f.default is not MISSING else None
    extra = list(_CHOICES.get(f.name, []))
    if f.name == "n_particles":  # small N only (the time bound), plus absurd ones
        extra = [2, 16, 24, 32, 32, 40, -3, 0, 1, 10**12, 2.5, np.int32(24)]
    elif f.name in ("seed", "refactor_iters"):
        extra = [0, 1, 7, -1, 2**40, np.int64(2), 1.5]
    elif f.name == "phi":
        extra = [0.3, 0.6, 0.7, 0.76, 0.8, 0.84, 0.85]
    elif f.name in ("stress", "shear_rate"):
        extra = [1e-12, 1e-6, 0.1, 100.0, 1e8, 1e50, 1e60]
    elif f.name in ("kn", "kn_per_stress"):
        extra = [None, 1.0, 1e5, 1e40, 1e300, 1e308]
    elif f.name == "spring_dt_fraction":
        extra = [None, 0.1, 2.0, 2.5]
    elif f.name in ("kt_ratio", "kr_ratio"):
        extra = [0.1, 10.0, 1e40]
    elif f.name in ("mu_s", "mu_r"):
        extra = [0.0, 1.0, 10.0, 1e50, 1e60]
    elif f.name == "disp_max":
        extra = [1e-3, 0.1, 0.2]
    return st.one_of(st.sampled_from([default, *extra]), st.sampled_from(_NUMBERS + _WRONG))


FIELDS = [f for f in fields(SimConfig)]


@st.composite
def config_changes(draw):
    """A few fields changed from their defaults; n_particles always small unless absurd."""
    names = draw(st.lists(st.sampled_from([f.name for f in FIELDS]), max_size=3, unique=True))
    changes = {f.name: draw(_field_values(f)) for f in FIELDS if f.name in names}
    changes.setdefault("n_particles", draw(st.sampled_from([16, 24, 32, 40])))
    changes.setdefault("phi", draw(st.sampled_from([0.5, 0.7, 0.78])))
    return changes


@SETTINGS
@given(config_changes())
# the configs of issue 21 and those that gave raw errors before it (each also drawn at random)
@example({"stress": 1e300})
@example({"kn_per_stress": 1e308, "stress": 1e3})
@example({"stress": 1e-300})
@example({"stress": 5e-324, "n_particles": 16})
@example({"phi": 5e-324, "n_particles": 16})
@example({"phi": 1e-30, "n_particles": 16})
@example({"lub_delta": 5e-324, "n_particles": 16, "phi": 0.5})
@example({"n_particles": 10**12})
def test_any_config_is_refused_or_runs_its_first_advance(changes):
    t0 = time.perf_counter()
    try:
        cfg = SimConfig(**changes)
    except ConfigError as e:
        assert "SimConfig" in str(e)  # names the config (and the field)
        event("ConfigError")
        return
    try:
        sim = Simulator(cfg)
    except PackingError as e:
        assert "phi" in str(e)
        event("PackingError")
        return
    try:
        r = sim.advance(strain=0.001, max_steps=MAX_STEPS)
    except SimulationError as e:
        assert str(e)
        event("SimulationError")
    except ValueError as e:  # a quiescent fluid (rate control at rate 0) never shears
        assert cfg.control == "rate" and cfg.shear_rate == 0 and "use advance(time=" in str(e)
    else:
        assert r["steps"] <= MAX_STEPS
        assert np.isfinite(r["strain"]) and np.all(np.isfinite(sim.pos))
        assert r["jammed"] or r["strain"] >= 0.001 * (1 - 1e-9)
        event("advanced")
    assert time.perf_counter() - t0 < MAX_SECONDS
