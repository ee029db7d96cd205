"""fcn_gnn: sample the fcn_env simulator into HDF5 datasets and learn frictional contact
networks with graph networks.

Modules: :mod:`fcn_gnn.io` (run files), :mod:`fcn_gnn.sample` (sampler and cache,
``python -m fcn_gnn.sample``), the trainer (``python -m fcn_gnn.train``) and the predictor
(:class:`FCNPredictor`, ``python -m fcn_gnn.predict``: apply a trained model folder).
Importing the package is light (no torch); import the submodules you need.
``fcn_gnn.FCNPredictor`` is imported on first access.
"""

__all__ = ["io", "sample", "FCNPredictor"]


def __getattr__(name):
    if name == "FCNPredictor":
        from fcn_gnn.predict import FCNPredictor

        return FCNPredictor
    raise AttributeError(f"module 'fcn_gnn' has no attribute {name!r}")
