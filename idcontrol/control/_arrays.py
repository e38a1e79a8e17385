"""Two array checks of the controllers' hot path: finiteness in one reduction, and frozen float copies."""

from __future__ import annotations

import math

import numpy as np


def all_finite(a: np.ndarray) -> bool:
    """True when every entry of the float array ``a`` is finite.

    A sum is finite when every term is, unless it overflows: one reduction decides the
    common case, ``isfinite`` the rest (a third of the time on the small arrays of a step)."""
    return math.isfinite(a.sum()) or bool(np.isfinite(a).all())


def readonly(a):
    """``a`` as a float array that cannot be written (None stays None); no copy when it already is one."""
    if a is None:
        return None
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and not a.flags.writeable:
        return a
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a
