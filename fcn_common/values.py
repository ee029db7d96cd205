"""Numbers as users pass them: the project's one test of "is this a number".

A parameter may arrive as a Python number or as a numpy scalar (``np.float32(0.7)`` from an
array, ``np.int64(400)`` from ``np.arange``): both are numbers.  Booleans (``True``,
``np.True_``) are not, though Python counts ``bool`` as an ``int``.  :func:`as_real` and
:func:`as_int` return the plain Python number a value stands for (what a JSON config or a model's
hyperparameters can store), or None when it is not one, so that a caller raises its own error
naming the parameter, the value and what is allowed.
"""

from __future__ import annotations

import numbers

import numpy as np


def as_real(value) -> float | None:
    """A Python float for any real number (numpy scalars included); None for non-numbers.

    Booleans are not numbers here.  A single-precision numpy value becomes the float its decimal
    form names (``np.float32(0.7)`` -> ``0.7``, not ``0.699999988``), as the user wrote it.
    Non-finite values (nan, inf) are returned as they are: finiteness is the caller's range.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        return None
    if isinstance(value, np.floating) and np.dtype(type(value)).itemsize < 8:
        return float(str(value))
    return float(value)


def as_int(value) -> int | None:
    """A Python int for any integer (numpy integers included); None for non-integers or bools.
    A float is not an integer here, even ``2.0``: a count or an index written as a float is
    more often a slip than a choice."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        return None
    return int(value)


def is_real(value) -> bool:
    """True for a real number (int, float or a numpy scalar of either; not a bool)."""
    return as_real(value) is not None
