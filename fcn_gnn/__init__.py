"""fcn_gnn: sample the fcn_env simulator into HDF5 datasets and learn frictional contact
networks with graph networks.

Modules: :mod:`fcn_gnn.io` (run files), :mod:`fcn_gnn.sample` (sampler and cache,
``python -m fcn_gnn.sample``), the trainer (``python -m fcn_gnn.train``) and the predictor
(:class:`FCNPredictor`, ``python -m fcn_gnn.predict``: apply a trained model folder).
Importing the package is light (torch is looked up, not imported) and fails with the command
that installs the ``gnn`` extra when the learning stack is missing; import the submodules you need.
``fcn_gnn.FCNPredictor`` is imported on first access.
"""

from importlib.util import find_spec
from pathlib import Path

__all__ = ["io", "sample", "FCNPredictor", "CONF_DIR"]

#: the Hydra configs of ``python -m fcn_gnn.train`` / ``sample`` and of the studies' trainer
#: (``train.yaml``, ``sample.yaml``, ``exp/``, ``model/``, ...), shipped inside the package
CONF_DIR = Path(__file__).resolve().parent / "conf"

#: top-level modules of the ``gnn`` extra that fcn_gnn needs (looked up, not imported)
_LEARNING_STACK = ("torch", "torch_geometric", "hydra")


def _missing(names):
    """The names among ``names`` that cannot be imported (found by lookup, none imported)."""
    out = []
    for name in names:
        try:
            if find_spec(name) is None:
                out.append(name)
        except (ImportError, ValueError):
            out.append(name)
    return out


_MISSING = _missing(_LEARNING_STACK)
if _MISSING:
    raise ImportError(
        f"fcn_gnn needs the learning stack, missing here: {', '.join(_MISSING)}; install it "
        "with pip install 'fcn[gnn]' (from a checkout: pip install -e '.[gnn]'); the simulator "
        "and the environment (fcn_env) work without it")


def __getattr__(name):
    if name == "FCNPredictor":
        from fcn_gnn.predict import FCNPredictor

        return FCNPredictor
    raise AttributeError(f"module 'fcn_gnn' has no attribute {name!r}")
