"""What a :class:`fcn_env.config.SimConfig` accepts: its limits, :class:`ConfigError`, and the
checks its ``__post_init__`` runs (:func:`validate`).

Each check reads the config's fields (and its derived values: spring constants, time scales,
the pair-list range) and raises a :class:`ConfigError` naming the field, the value and what is
allowed.  Units are those of :mod:`fcn_env.config`.
"""

from __future__ import annotations

import math
import os
from dataclasses import fields

import numpy as np

from fcn_common.values import as_int, as_real
from fcn_env.geometry import bidisperse_radii, box_for

__all__ = ["ConfigError", "validate", "machine_memory_bytes", "PHI_MAX",
           "CONTACT_LAWS", "MAX_SCALE", "MAX_STEPS_PER_UNIT", "MIN_BYTES_PER_PARTICLE"]


class ConfigError(ValueError):
    """A configuration value is outside what the simulator accepts."""


#: Highest area fraction the packing generator is asked to reach.  Random bidisperse
#: disks (size ratio 1.4) jam near phi_J ~ 0.84, the largest value the generator is asked for.
PHI_MAX = 0.84

#: contact laws of :mod:`fcn_env.contacts`
CONTACT_LAWS = ("lfdem", "unscaled")

#: largest stress, shear rate, critical load, friction coefficient and spring constant accepted.
#: Velocities and forces scale with these; their squares and sums over particles (norms, the
#: adaptive step's speed) must stay finite in double precision (max ~1.8e308): 1e50 leaves room
#: for products of six such quantities.  Beyond ~1e154 the squared speeds overflow and dt = 0.
MAX_SCALE = 1e50

#: a config whose steps cannot cover a unit strain (or, quiescent, a unit time) in fewer than
#: this many steps is refused (:meth:`fcn_env.config.SimConfig.min_steps_per_unit`): at ~1 ms
#: per step that is more than ten days of CPU for N = 400
MAX_STEPS_PER_UNIT = 1e9

#: a lower bound on the memory a simulation needs per particle (bytes): measured about 12 kB
#: per particle at N = 3200 -> 12800 (peak RSS, phi = 0.76, three steps); the bound is a third
#: of that, so only configs that cannot fit whatever the details are refused
MIN_BYTES_PER_PARTICLE = 4096


def _bad(name, value, allowed):
    return ConfigError(f"SimConfig.{name}={value!r} is invalid: {allowed}")


def machine_memory_bytes() -> int | None:
    """Physical memory of this machine in bytes (``os.sysconf``); None where it is unknown."""
    try:
        pages, size = os.sysconf("SC_PHYS_PAGES"), os.sysconf("SC_PAGE_SIZE")
    except (AttributeError, ValueError, OSError):
        return None
    return int(pages) * int(size) if pages > 0 and size > 0 else None


def validate(cfg, box=True) -> None:
    """Validate every field of ``cfg`` (the first bad one raises a :class:`ConfigError` naming
    it, its value and what is allowed), then the derived quantities and, with ``box``, the box
    of the packing it would generate.  numpy scalars among the fields are first stored as the
    Python numbers they stand for."""
    _coerce_numpy_scalars(cfg)
    _check_physics(cfg)
    _check_numerics(cfg)
    _check_derived(cfg)
    if box:
        _check_box(cfg)


def _coerce_numpy_scalars(cfg):
    """numpy scalars are numbers: store them as the Python int / float they stand for, so
    to_dict() stays JSON-serialisable and hashes like the same value typed in Python."""
    for f in fields(cfg):
        v = getattr(cfg, f.name)
        if isinstance(v, np.generic) and not isinstance(v, np.bool_):
            x = as_int(v)
            if x is None:
                x = as_real(v)
            if x is not None:
                object.__setattr__(cfg, f.name, x)


def _num(cfg, name, lo=None, hi=None, lo_open=False, hi_open=False, allowed=None):
    """Field ``name`` must be a finite real number in [lo, hi] (open ends as flagged)."""
    v = getattr(cfg, name)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise _bad(name, v, allowed or "must be a real number")
    if not math.isfinite(v):
        raise _bad(name, v, "must be finite" + (f"; {allowed}" if allowed else ""))
    if lo is not None and (v < lo or (lo_open and v == lo)):
        raise _bad(name, v, allowed)
    if hi is not None and (v > hi or (hi_open and v == hi)):
        raise _bad(name, v, allowed)


def _check_physics(cfg):
    """The system and its force law: size, area fraction, control, friction, springs,
    lubrication, step size."""
    if isinstance(cfg.n_particles, bool) or not isinstance(cfg.n_particles, int):
        raise _bad("n_particles", cfg.n_particles, "must be an integer >= 2")
    if cfg.n_particles < 2:
        raise _bad("n_particles", cfg.n_particles, "must be an integer >= 2")
    _check_memory(cfg)
    _num(cfg, "phi", 0.0, PHI_MAX, lo_open=True,
        allowed=f"area fraction must lie in (0, {PHI_MAX}] (random bidisperse disks jam near 0.84)")
    _num(cfg, "size_ratio", 1.0, 10.0, allowed="large/small radius ratio must lie in [1, 10]")
    if cfg.control not in ("stress", "rate"):
        raise _bad("control", cfg.control, "must be 'stress' or 'rate'")
    big = f"<= MAX_SCALE = {MAX_SCALE:g}"
    _num(cfg, "stress", 0.0, MAX_SCALE, lo_open=True,
        allowed=f"imposed stress sigma/sigma0 must be > 0 and {big}")
    _num(cfg, "shear_rate", 0.0, MAX_SCALE,
        allowed=f"shear rate must be >= 0 (0 = quiescent fluid) and {big}")
    _num(cfg, "mu_s", 0.0, MAX_SCALE, allowed=f"sliding friction must be >= 0 and {big}")
    _num(cfg, "mu_r", 0.0, MAX_SCALE, allowed=f"rolling friction must be >= 0 and {big}")
    _num(cfg, "critical_load", 0.0, MAX_SCALE,
        allowed=f"critical load F0 must be >= 0 (0 = rate-independent) and {big}")
    if cfg.contact_law not in CONTACT_LAWS:
        raise _bad("contact_law", cfg.contact_law, f"must be one of {list(CONTACT_LAWS)}")
    if cfg.kn is not None:
        _num(cfg, "kn", 0.0, MAX_SCALE, lo_open=True,
            allowed=f"spring constant must be > 0 and {big} (or None for automatic)")
    _num(cfg, "kn_per_stress", 0.0, lo_open=True, allowed="must be > 0")
    _num(cfg, "kt_ratio", 0.0, lo_open=True, allowed="must be > 0")
    _num(cfg, "kr_ratio", 0.0, lo_open=True, allowed="must be > 0")
    _num(cfg, "lub_delta", 1.0 / MAX_SCALE, 1.0,
        allowed=f"regularisation must lie in [1/MAX_SCALE = {1.0 / MAX_SCALE:g}, 1] (the "
                "squeeze resistance of touching disks ~ 1/lub_delta is a force scale too)")
    _num(cfg, "lub_max_gap", 0.0, 5.0, lo_open=True, allowed="reduced gap cutoff must lie in (0, 5]")
    _num(cfg, "disp_max", 0.0, 0.1, lo_open=True, allowed="displacement per step must lie in (0, 0.1] a")
    if cfg.spring_dt_fraction is not None:
        _num(cfg, "spring_dt_fraction", 0.0, 2.0, lo_open=True,
            allowed="fraction of the spring relaxation time must lie in (0, 2] (None: no cap)")


def _check_numerics(cfg):
    """Integrator, spring treatment, seed, box, neighbour list, arrest, solver."""
    if cfg.integrator not in ("euler", "predictor_corrector"):
        raise _bad("integrator", cfg.integrator, "must be 'euler' or 'predictor_corrector'")
    if cfg.springs not in ("auto", "explicit", "implicit"):
        raise _bad("springs", cfg.springs, "must be 'auto', 'explicit' or 'implicit'")
    if cfg.springs == "implicit" and cfg.integrator != "euler":
        raise _bad("springs", cfg.springs,
                   f"'implicit' needs integrator='euler' (got {cfg.integrator!r})")
    if cfg.rolling_springs not in ("auto", "explicit", "implicit"):
        raise _bad("rolling_springs", cfg.rolling_springs,
                   "must be 'auto', 'explicit' or 'implicit'")
    if cfg.rolling_springs == "implicit" and cfg.integrator != "euler":
        raise _bad("rolling_springs", cfg.rolling_springs,
                   f"'implicit' needs integrator='euler' (got {cfg.integrator!r})")
    if isinstance(cfg.seed, bool) or not isinstance(cfg.seed, int) or cfg.seed < 0:
        raise _bad("seed", cfg.seed, "must be a non-negative integer")
    _num(cfg, "aspect", 0.1, 10.0, allowed="Ly/Lx must lie in [0.1, 10]")
    _num(cfg, "skin", 0.0, 2.0, lo_open=True, allowed="neighbour skin must lie in (0, 2] a")
    _num(cfg, "jam_rate", 0.0, 1.0, lo_open=True, allowed="must lie in (0, 1]")
    _num(cfg, "jam_strain", 0.0, lo_open=True, allowed="must be > 0")
    if isinstance(cfg.jam_confirm_windows, bool) \
            or not isinstance(cfg.jam_confirm_windows, int) \
            or not 0 <= cfg.jam_confirm_windows <= 1000:
        raise _bad("jam_confirm_windows", cfg.jam_confirm_windows,
                   "must be an integer in [0, 1000] (criterion windows that confirm an arrest)")
    _num(cfg, "max_overlap_abort", 0.0, 1.0, lo_open=True, allowed="must lie in (0, 1] a")
    if cfg.solver not in ("auto", "direct"):
        raise _bad("solver", cfg.solver, "must be 'auto' or 'direct'")
    if isinstance(cfg.refactor_iters, bool) or not isinstance(cfg.refactor_iters, int) \
            or cfg.refactor_iters < 1:
        raise _bad("refactor_iters", cfg.refactor_iters, "must be an integer >= 1")
    _num(cfg, "solver_rtol", 0.0, 1e-3, lo_open=True, allowed="must lie in (0, 1e-3]")
    if cfg.solver_backend not in ("auto", "qdldl", "cholmod"):
        raise _bad("solver_backend", cfg.solver_backend,
                   "must be 'auto', 'qdldl' or 'cholmod'")


def _check_memory(cfg):
    """Refuse an ``n_particles`` this machine cannot hold (:data:`MIN_BYTES_PER_PARTICLE`
    bytes each, a lower bound, against :func:`machine_memory_bytes`)."""
    mem = machine_memory_bytes()
    need = cfg.n_particles * MIN_BYTES_PER_PARTICLE
    if mem is not None and need > mem:
        raise _bad("n_particles", cfg.n_particles,
                   f"a simulation needs at least {MIN_BYTES_PER_PARTICLE} bytes per particle "
                   f"({need / 2**30:.3g} GiB in all), more than this machine's "
                   f"{mem / 2**30:.3g} GiB of memory; allowed: 2 <= n_particles <= "
                   f"{mem // MIN_BYTES_PER_PARTICLE}")


def _check_derived(cfg):
    """Quantities derived from several fields: spring constants, time scales and the number
    of steps a unit strain takes must be finite and in range (a config that passes every
    field check can still overflow, or crawl so slowly that ``advance`` never returns)."""
    kn_from = ("kn" if cfg.kn is not None else
               f"kn_per_stress * max({'stress' if cfg.control == 'stress' else 'shear_rate'}"
               f", 1)")
    for name, value in (("kn", cfg.kn_value), ("kt", cfg.kt_value), ("kr", cfg.kr_value)):
        if not (math.isfinite(value) and 1.0 / MAX_SCALE <= value <= MAX_SCALE):
            how = kn_from if name == "kn" else f"{name}_ratio * kn"
            raise ConfigError(
                f"SimConfig: the spring constant {name} = {how} = {value:.6g} (kn_per_stress="
                f"{cfg.kn_per_stress!r}, stress={cfg.stress!r}, shear_rate="
                f"{cfg.shear_rate!r}, kn={cfg.kn!r}, kt_ratio={cfg.kt_ratio!r}, "
                f"kr_ratio={cfg.kr_ratio!r}) is out of range: allowed 1/MAX_SCALE = "
                f"{1.0 / MAX_SCALE:g} <= {name} <= MAX_SCALE = {MAX_SCALE:g}")
    dt = cfg.normal_mode_step(1.0, max(1.0, cfg.size_ratio))
    if not (math.isfinite(dt) and dt > 0.0):
        raise ConfigError(
            f"SimConfig: the normal-mode time step {dt!r} (relaxation of a contact: dashpot "
            f"~ 1/lub_delta over kn; lub_delta={cfg.lub_delta!r}, kn={cfg.kn_value!r}) is "
            "not a finite positive time")
    steps, unit = cfg.min_steps_per_unit()
    if not steps <= MAX_STEPS_PER_UNIT:
        dt = cfg.largest_step()
        raise ConfigError(
            f"SimConfig: a unit {unit} would take at least {steps:.3g} steps (the step is at "
            f"most {dt:.3g} time units: normal-mode and spring limits of kn={cfg.kn_value:g}, "
            f"kt={cfg.kt_value:g}, kr={cfg.kr_value:g}; a step moves the strain by at most "
            f"min(rate * dt, disp_max={cfg.disp_max!r}) with rate ~ "
            f"{'stress' if cfg.control == 'stress' else 'shear_rate'}="
            f"{cfg.stress if cfg.control == 'stress' else cfg.shear_rate!r}); allowed: at "
            f"most MAX_STEPS_PER_UNIT = {MAX_STEPS_PER_UNIT:g} steps: raise the stress (or "
            "shear rate) or lower the spring constants")
    if cfg.control == "stress":
        rate_c = cfg.jam_rate * cfg.stress
        window = cfg.jam_strain / rate_c if rate_c > 0 else math.inf
        if not math.isfinite(window):
            raise ConfigError(
                f"SimConfig: the jamming window jam_strain / (jam_rate * stress) = "
                f"{cfg.jam_strain!r} / ({cfg.jam_rate!r} * {cfg.stress!r}) = {window!r} "
                "is not finite: allowed a finite time (lower jam_strain, raise jam_rate or "
                "stress)")


def _check_box(cfg):
    """The box must be at least twice the pair-list range in x and y.

    The minimum image is only unique for pairs closer than half the box, and the neighbour
    list holds pairs up to ``r_list = 2 a_max (1 + lub_max_gap/2) + skin``.
    """
    radii = bidisperse_radii(cfg.n_particles, cfg.size_ratio)
    Lx, Ly = (box_for(radii, cfg.phi, cfg.aspect) if cfg.phi * cfg.aspect > 0
              else (math.inf, math.inf))
    _check_cells(cfg, Lx, Ly)
    need = 2.0 * cfg.list_range
    if min(Lx, Ly) < need:
        raise ConfigError(
            f"SimConfig(n_particles={cfg.n_particles}, phi={cfg.phi}, "
            f"aspect={cfg.aspect}) gives a box {Lx:.4g} x {Ly:.4g} a, smaller than twice "
            f"the pair-list range 2 * {cfg.list_range:.4g} = {need:.4g} a (range = "
            f"2 * {cfg.size_ratio:g} * (1 + lub_max_gap/2) + skin with lub_max_gap="
            f"{cfg.lub_max_gap}, skin={cfg.skin}); use more particles, a lower phi, an "
            f"aspect nearer 1, or a smaller lub_max_gap / skin")


def _check_cells(cfg, Lx, Ly):
    """The neighbour search bins the box into cells no smaller than a large disk's diameter
    (the packing generator's search): a dilute box of many cells must fit in memory
    (8 bytes a cell, besides :data:`MIN_BYTES_PER_PARTICLE` a particle)."""
    if not (math.isfinite(Lx) and math.isfinite(Ly)):
        raise _bad("phi", cfg.phi, f"the box of {cfg.n_particles} disks at this area "
                                    f"fraction (aspect={cfg.aspect}) is not finite")
    width = 2.0 * max(1.0, cfg.size_ratio)
    cells = math.floor(Lx / width) * math.floor(Ly / width)
    mem = machine_memory_bytes()
    need = 8 * cells + cfg.n_particles * MIN_BYTES_PER_PARTICLE
    if mem is not None and need > mem:
        raise _bad("phi", cfg.phi,
                   f"{cfg.n_particles} disks at this area fraction fill a box {Lx:.4g} x "
                   f"{Ly:.4g} a, whose {cells:.3g} neighbour cells need {need / 2**30:.3g} "
                   f"GiB, more than this machine's {mem / 2**30:.3g} GiB of memory; use a "
                   "larger phi")
