"""The env's reset options: their validation and the simulators they start from.

:func:`checked_options` validates the ``options`` of ``ShearSuspensionEnv.reset`` (known keys,
at most one starting point, values of the right kind); :func:`load_checkpoint` resumes a
:meth:`fcn_env.Simulator.save` file, refusing another physics
(:func:`fcn_env.checkpoint.physics_differences`) unless the env adopts its config;
:func:`from_state` starts from given disks (spring stretches restart at zero).  Errors are
ValueError naming the option, its value and what is allowed.
"""

from __future__ import annotations

import math
import os

import numpy as np

from fcn_common.values import as_real
from fcn_env.checkpoint import physics_differences
from fcn_env.config_checks import ConfigError
from fcn_env.simulator import Simulator

__all__ = ["RESET_OPTIONS", "checked_options", "from_state", "load_checkpoint", "real_value"]

RESET_OPTIONS = ("checkpoint", "adopt_config", "state", "stress", "packing_seed")


def real_value(label, value, allowed, above=None, or_equal=False) -> float:
    """``value`` as a finite Python float (numpy scalars included) greater than ``above`` (or
    equal to it with ``or_equal``; None: any); else ValueError naming ``label``, the value and
    what is ``allowed``."""
    x = as_real(value)
    if (x is None or not math.isfinite(x)
            or (above is not None and not (x > above or (or_equal and x == above)))):
        raise ValueError(f"{label}={value!r} is invalid: {allowed}")
    return x


def checked_options(options) -> dict:
    """The reset options, validated: known keys, at most one starting point, and values of
    the right kind (ValueError naming the option, its value and what is allowed)."""
    if options is not None and not isinstance(options, dict):
        raise ValueError(f"reset options={options!r} is invalid: must be None or a dict")
    options = dict(options or {})
    unknown = sorted(set(options) - set(RESET_OPTIONS))
    if unknown:
        raise ValueError(f"reset options {unknown} are not supported; allowed: "
                         f"{sorted(RESET_OPTIONS)}")
    given = [k for k in ("checkpoint", "state", "packing_seed") if k in options]
    if len(given) > 1:
        raise ValueError(f"reset options: give at most one of 'checkpoint', 'state' and "
                         f"'packing_seed', got {given}")
    if "checkpoint" in options:
        path = options["checkpoint"]
        if not isinstance(path, (str, os.PathLike)):
            raise ValueError(f"reset option checkpoint={path!r} is invalid: must be a path "
                             "(str or os.PathLike) to a Simulator.save() file")
        options["checkpoint"] = os.fspath(path)
    if "adopt_config" in options:
        flag = options["adopt_config"]
        if not isinstance(flag, (bool, np.bool_)):
            raise ValueError(f"reset option adopt_config={flag!r} is invalid: must be True "
                             "or False")
        if "checkpoint" not in options:
            raise ValueError("reset option adopt_config needs the option checkpoint (it "
                             "takes the checkpoint's SimConfig)")
        options["adopt_config"] = bool(flag)
    if "packing_seed" in options:
        k = options["packing_seed"]
        if isinstance(k, (bool, np.bool_)) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ValueError(f"reset option packing_seed={k!r} is invalid: must be an "
                             "integer >= 0")
    if "stress" in options:
        options["stress"] = real_value("reset option stress", options["stress"],
                                       "must be a finite number, the initial target stress "
                                       "sigma/sigma0, inside the action space")
    return options


def load_checkpoint(path, config, adopt) -> Simulator:
    """:meth:`fcn_env.Simulator.load` of ``path``; unless ``adopt``, ValueError naming every
    SimConfig field (outside :data:`fcn_env.checkpoint.CHECKPOINT_FREE_FIELDS`) in which the
    checkpoint's config differs from the env's."""
    if not os.path.exists(path):
        raise FileNotFoundError(f"reset option checkpoint={path!r}: no such file")
    sim = Simulator.load(path)
    if adopt:
        return sim
    differ = physics_differences(config, sim.config)
    if differ:
        raise ValueError(
            f"reset option checkpoint={path!r} holds a simulation of another physics than "
            f"this env's config: {'; '.join(differ)}.  Make the env with these values, or "
            "pass options={'checkpoint': path, 'adopt_config': True} to take the "
            "checkpoint's config (and its action space)")
    return sim


def from_state(cfg, state) -> Simulator:
    """A simulator of ``cfg`` from the reset option ``state``: an object or mapping with
    ``positions``, ``radii``, ``box`` and optional ``angles`` and ``strain`` (or ``shift``);
    ValueError / ConfigError naming what is wrong."""
    def get(name, default=None):
        if isinstance(state, dict):
            return state.get(name, default)
        return getattr(state, name, default)

    missing = [k for k in ("positions", "radii", "box") if get(k) is None]
    if missing:
        raise ValueError(f"reset option state lacks {missing}; needs positions, radii, box "
                         "(and optionally angles)")
    # the Lees-Edwards images depend on shift = strain * Ly (mod Lx): restart with the
    # state's strain (or a strain that reproduces its shift); spring stretches restart at 0
    box = tuple(np.asarray(get("box"), np.float64))
    strain = get("strain")
    if strain is None:
        strain = float(get("shift", 0.0) or 0.0) / box[1]
    positions = np.asarray(get("positions"), dtype=np.float64)
    if positions.shape != (cfg.n_particles, 2):
        raise ValueError(f"reset option state has positions of shape {positions.shape}; "
                         f"the env needs ({cfg.n_particles}, 2)")
    try:
        return Simulator.from_arrays(cfg, positions, np.asarray(get("radii"), np.float64),
                                     box, angles=get("angles"), strain=float(strain))
    except ConfigError as e:
        raise ConfigError(f"reset option state: {e}") from None
