"""fcn_gnn: sample the fcn_env simulator into HDF5 datasets and learn frictional contact
networks with graph networks.

Modules: :mod:`fcn_gnn.io` (run files), :mod:`fcn_gnn.sample` (sampler and cache,
``python -m fcn_gnn.sample``), and the trainer (``python -m fcn_gnn.train``).
Importing the package is light (no torch); import the submodules you need.
"""

__all__ = ["io", "sample"]
