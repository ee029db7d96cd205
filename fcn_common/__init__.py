"""Helpers shared by :mod:`fcn_env` and :mod:`fcn_gnn` that belong to neither: durable files
(:mod:`fcn_common.fileio`: atomic writes, checksums, lock files).  Imports nothing of either
package, so both may import it."""
