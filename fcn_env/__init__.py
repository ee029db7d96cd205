"""fcn_env: a 2D LF-DEM simulator of dense frictional suspensions, and its Gymnasium env.

``import fcn_env`` registers ``fcn_env/ShearSuspension-v0``.
"""

from fcn_env.config import ConfigError, SimConfig
from fcn_env.observation import Observation
from fcn_env.simulator import Simulator
from fcn_env.state import SimState, SimulationError
from fcn_env.version import __version__

__all__ = [
    "ConfigError",
    "Observation",
    "SimConfig",
    "SimState",
    "SimulationError",
    "Simulator",
    "ShearSuspensionEnv",
    "__version__",
]


def __getattr__(name):
    # the env imports gymnasium; keep ``import fcn_env`` light for simulator-only users
    if name == "ShearSuspensionEnv":
        from fcn_env.env import ShearSuspensionEnv

        return ShearSuspensionEnv
    raise AttributeError(name)


def _register():
    from gymnasium.envs.registration import register, registry

    if "fcn_env/ShearSuspension-v0" not in registry:
        register(id="fcn_env/ShearSuspension-v0", entry_point="fcn_env.env:ShearSuspensionEnv")


_register()
