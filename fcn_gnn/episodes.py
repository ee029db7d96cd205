"""Stress protocols and env episodes: the sampler's ``episode`` mode records episodes of
``fcn_env/ShearSuspension-v0``, so a dataset is the environment's own observations.

A :class:`Protocol` gives the target shear stress sigma/sigma0 (the env's action) as a function
of the strain since the episode's start.  Step ``k`` of an episode advances the strain from
``k * dg`` to ``(k + 1) * dg`` (``dg`` = the env's ``strain_per_step`` = the sampler's
``rheology_interval``) under the stress of the protocol at the step's start, ``k * dg``:

==============  =========================================================================
kind            target stress at strain ``g`` (parameters; ``stress`` defaults to the
                SimConfig's ``stress``)
==============  =========================================================================
``constant``    ``stress``
``step``        ``stress`` for ``g < step_strain``, ``stress_after`` from ``step_strain`` on
``ramp``        ``stress`` up to ``ramp_start`` (default 0), linear to ``stress_end`` at
                ``ramp_end``, ``stress_end`` after
``oscillation`` ``stress + amplitude * sin(2 pi g / period + phase)`` (``phase`` in radians,
                default 0; periodic in strain, not in time: the env advances by strain)
==============  =========================================================================

Strains are compared to 1e-9 (relative), so a step at ``step_strain = 3 * dg`` applies from step
3 on despite round-off in ``3 * dg``.  Every stress level must lie in the env's action range
(by default ``[stress/10, 10 stress]`` of the SimConfig's ``stress``,
:func:`fcn_env.env.default_action_bounds`: the automatic spring constant kn scales with that
``stress``, so overlaps stay small in this range); a level outside raises ``ValueError`` naming
the parameter, its value and the range.

Use it through the sampler (cached, checksummed, atomic and resumable like the other modes)::

    from fcn_gnn.episodes import Protocol
    from fcn_gnn.sample import ensure_dataset

    step = Protocol(kind="step", stress_after=50.0, step_strain=0.2)
    paths = ensure_dataset(cfg, "episode", n_frames=20, seeds=[0, 1], cache_dir="data/cache",
                           protocol=step, warmup_strain=0.1, frame_interval=0.02,
                           rheology_interval=0.01)

or ``python -m fcn_gnn.sample mode=episode protocol.kind=step protocol.stress_after=50
protocol.step_strain=0.2 ...``.  Run seed ``s`` resets the env with
``reset(seed=s, options={"packing_seed": s})``: the packing of ``SimConfig(seed=s)``, the one
the sampler's direct modes start run ``s`` from, so a protocol and a steady dataset with the
same seeds start from the same packings.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping

import gymnasium as gym
import numpy as np

import fcn_env  # noqa: F401  (registers ENV_ID)
from fcn_gnn.io import Frame, make_frame

__all__ = ["ENV_ID", "PARAMETERS", "Protocol", "frame_from_env", "make_env"]

#: the Gymnasium id the sampler records (``import fcn_env`` registers it)
ENV_ID = "fcn_env/ShearSuspension-v0"

#: parameters of each protocol kind (``stress``: the level before anything changes)
PARAMETERS: dict[str, tuple[str, ...]] = {
    "constant": ("stress",),
    "step": ("stress", "stress_after", "step_strain"),
    "ramp": ("stress", "stress_end", "ramp_start", "ramp_end"),
    "oscillation": ("stress", "amplitude", "period", "phase"),
}
_REQUIRED = {"constant": (), "step": ("stress_after", "step_strain"),
             "ramp": ("stress_end", "ramp_end"), "oscillation": ("amplitude", "period")}
_OPTIONAL_DEFAULTS = {"ramp_start": 0.0, "phase": 0.0}
#: what each parameter must be (checked in this order)
_RULES = {
    "stress": ("> 0 (sigma/sigma0)", lambda v: v > 0),
    "stress_after": ("> 0 (sigma/sigma0)", lambda v: v > 0),
    "stress_end": ("> 0 (sigma/sigma0)", lambda v: v > 0),
    "step_strain": ("> 0 (strain since the episode start)", lambda v: v > 0),
    "ramp_start": (">= 0 (strain since the episode start)", lambda v: v >= 0),
    "ramp_end": ("> 0 (strain since the episode start)", lambda v: v > 0),
    "amplitude": (">= 0 (sigma/sigma0)", lambda v: v >= 0),
    "period": ("> 0 (strain)", lambda v: v > 0),
    "phase": ("finite (radians)", lambda v: True),
}
_TOL = 1e-9


def _number(name, v):
    if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"protocol.{name}={v!r} is invalid: must be a number")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"protocol.{name}={v!r} is invalid: must be finite")
    return v


@dataclasses.dataclass(frozen=True)
class Protocol:
    """A target-stress protocol (see the module docstring); validated on construction.

    Stresses in sigma/sigma0 (the env's action unit), strains measured from the episode's
    start; unused parameters of a kind must stay ``None``.  Numpy scalars are accepted.
    """

    kind: str = "constant"
    stress: float | None = None  #: level at the start (None: the SimConfig's stress)
    stress_after: float | None = None  #: step: level from ``step_strain`` on
    step_strain: float | None = None  #: step: strain of the step (> 0)
    stress_end: float | None = None  #: ramp: level at and after ``ramp_end``
    ramp_start: float | None = None  #: ramp: strain where the ramp starts (default 0)
    ramp_end: float | None = None  #: ramp: strain where it ends (> ramp_start)
    amplitude: float | None = None  #: oscillation: amplitude (< stress)
    period: float | None = None  #: oscillation: period in strain (> 0)
    phase: float | None = None  #: oscillation: phase in radians (default 0)

    def __post_init__(self):
        if self.kind not in PARAMETERS:
            raise ValueError(f"protocol.kind={self.kind!r} is invalid; allowed: "
                             f"{list(PARAMETERS)}")
        own = PARAMETERS[self.kind]
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if f.name == "kind" or v is None:
                continue
            if f.name not in own:
                raise ValueError(f"protocol.{f.name}={v!r} is not a parameter of kind "
                                 f"{self.kind!r}; its parameters: {list(own)}")
            v = _number(f.name, v)
            what, ok = _RULES[f.name]
            if not ok(v):
                raise ValueError(f"protocol.{f.name}={v!r} is invalid: must be {what}")
            object.__setattr__(self, f.name, v)
        missing = [p for p in _REQUIRED[self.kind] if getattr(self, p) is None]
        if missing:
            raise ValueError(f"protocol kind {self.kind!r} needs {missing} (its parameters: "
                             f"{list(own)})")
        for name, default in _OPTIONAL_DEFAULTS.items():
            if name in own and getattr(self, name) is None:
                object.__setattr__(self, name, default)
        if self.kind == "ramp" and not self.ramp_end > self.ramp_start:
            raise ValueError(f"protocol.ramp_end={self.ramp_end!r} is invalid: must be > "
                             f"protocol.ramp_start={self.ramp_start!r}")
        if self.stress is not None:
            self._check_amplitude()

    def _check_amplitude(self):
        if self.kind == "oscillation" and not self.amplitude < self.stress:
            raise ValueError(f"protocol.amplitude={self.amplitude!r} is invalid: must lie in "
                             f"[0, stress={self.stress!r}) so the target stress stays > 0")

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_value(cls, value) -> Protocol:
        """A protocol from ``None`` (constant at the SimConfig's stress), a kind name, a
        mapping of fields (e.g. a config node) or a :class:`Protocol`."""
        if value is None:
            return cls()
        if isinstance(value, Protocol):
            return value
        if isinstance(value, str):
            return cls(kind=value)
        if isinstance(value, Mapping):
            d = dict(value)
            allowed = [f.name for f in dataclasses.fields(cls)]
            unknown = sorted(set(d) - set(allowed))
            if unknown:
                raise ValueError(f"protocol: unknown key(s) {unknown}; allowed: {allowed}")
            return cls(**d)
        raise ValueError(f"protocol={value!r} is invalid: give a Protocol, a mapping of its "
                         f"fields or a kind name {list(PARAMETERS)}")

    def to_dict(self) -> dict:
        """``kind`` and the kind's parameters (``None`` kept for a default ``stress``): the
        sampler hashes this into the cache key and stores it in the run's metadata."""
        return {"kind": self.kind, **{p: getattr(self, p) for p in PARAMETERS[self.kind]}}

    def resolve(self, stress: float) -> Protocol:
        """This protocol with ``stress=None`` replaced by ``stress`` (the SimConfig's)."""
        if self.stress is not None:
            return self
        return dataclasses.replace(self, stress=_number("stress", stress))

    # ------------------------------------------------------------------ evaluation
    def _base(self) -> float:
        if self.stress is None:
            raise ValueError("protocol.stress is None: call resolve(sim_config.stress) first")
        return self.stress

    def stress_at(self, strain) -> float | np.ndarray:
        """Target stress sigma/sigma0 at ``strain`` (a number or an array of strains since the
        episode's start)."""
        s0 = self._base()
        g = np.asarray(strain, dtype=np.float64)
        if self.kind == "constant":
            out = np.full_like(g, s0)
        elif self.kind == "step":
            after = g >= self.step_strain - _TOL * max(1.0, self.step_strain)
            out = np.where(after, self.stress_after, s0)
        elif self.kind == "ramp":
            t = np.clip((g - self.ramp_start) / (self.ramp_end - self.ramp_start), 0.0, 1.0)
            out = s0 + (self.stress_end - s0) * t
        else:  # oscillation
            out = s0 + self.amplitude * np.sin(2.0 * np.pi * g / self.period + self.phase)
        return float(out) if out.ndim == 0 else out

    def actions(self, n_steps: int, strain_per_step: float) -> np.ndarray:
        """(n_steps,) target stress of steps ``0..n_steps-1`` (each at its start strain)."""
        return np.asarray(self.stress_at(np.arange(int(n_steps)) * float(strain_per_step)),
                          dtype=np.float64).reshape(-1)

    def levels(self) -> list[tuple[str, float]]:
        """The extreme stress levels of the protocol as ``(parameter that sets it, level)``
        (``"amplitude"`` for both ``stress - amplitude`` and ``stress + amplitude``)."""
        s0 = self._base()
        if self.kind == "step":
            return [("stress", s0), ("stress_after", self.stress_after)]
        if self.kind == "ramp":
            return [("stress", s0), ("stress_end", self.stress_end)]
        if self.kind == "oscillation":
            return [("stress", s0), ("amplitude", s0 - self.amplitude),
                    ("amplitude", s0 + self.amplitude)]
        return [("stress", s0)]

    def check_range(self, low: float, high: float) -> None:
        """``ValueError`` naming the parameter when a level leaves ``[low, high]`` (the env's
        action range, sigma/sigma0); call on a resolved protocol."""
        for name, level in self.levels():
            if low * (1 - 1e-6) <= level <= high * (1 + 1e-6):
                continue
            reach = f" (the target stress reaches {level!r})" if name == "amplitude" else ""
            raise ValueError(
                f"protocol.{name}={getattr(self, name)!r} is outside the env's action range "
                f"[stress_low={low!r}, stress_high={high!r}]{reach}; the range is "
                "[stress/10, 10 stress] of the SimConfig's stress (the automatic kn scales "
                "with it): change sim.stress or the protocol")


# ---------------------------------------------------------------------------- the env
def make_env(sim_config, strain_per_step: float):
    """``gymnasium.make(ENV_ID, ...)`` with every field of ``sim_config`` (its seed aside: the
    packing comes from ``reset(seed=..., options={"packing_seed": ...})``) and
    ``strain_per_step``; the episode terminates when the sample shear-jams."""
    fields = sim_config.to_dict()
    fields.pop("seed")
    env = gym.make(ENV_ID, strain_per_step=float(strain_per_step), terminate_on_jam=True,
                   **fields)
    made = env.unwrapped.config.replace(seed=sim_config.seed)
    if made != sim_config:  # the env must simulate exactly this condition
        raise RuntimeError(f"{ENV_ID} built {made}, not {sim_config}")
    return env


def frame_from_env(env, info: dict) -> Frame:
    """A :class:`fcn_gnn.io.Frame` of the env's current step: contacts, forces, stress and
    labels from the step's ``info``, the configuration (positions, radii, angles, box,
    Lees-Edwards shift, strain, time) from the env's simulator state, which the observation
    graph is built from; ``packing_seed`` is the seed of the episode's packing."""
    sim = env.unwrapped.sim
    if sim is None:
        raise RuntimeError("frame_from_env: the env has not been reset")
    return make_frame(sim.state, info, packing_seed=int(sim.config.seed))
