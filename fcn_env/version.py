"""The package version (also written into every checkpoint, fcn_env.checkpoint)."""

__version__ = "0.1.0"
