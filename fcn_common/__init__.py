"""Helpers shared by :mod:`fcn_env` and :mod:`fcn_gnn` that belong to neither: durable files
(:mod:`fcn_common.fileio`: atomic writes, checksums, lock files) and numbers as users pass
them (:mod:`fcn_common.values`: numpy scalars are numbers, booleans are not).  Imports
nothing of either package, so both may import it."""
