"""Exceptions raised by idcontrol, and small helpers that raise them at the entry points.

The hierarchy is small on purpose and every class subclasses a builtin, so that code
written against ``ValueError``/``TypeError`` keeps working:

* :class:`IdcontrolError` -- base of everything idcontrol raises on purpose.
* :class:`DataError` (``ValueError``) -- a Trajectory or data set is malformed
  (NaN/inf, inconsistent shapes, bad ``dt``, too few samples, non-informative input).
* :class:`ShapeError` (``DataError``) -- an array has the wrong shape.
* :class:`UnknownNameError` (``ValueError``) -- an unknown plant, signal, identifier
  or controller name; the message lists the valid ones.
* :class:`OptionError` (``TypeError``) -- an unknown keyword option.
* :class:`ConfigError` (``ValueError``) -- a malformed scenario or benchmark config.
* :class:`IncompatibleError` (``ValueError``) -- a combination that does not make
  sense (for example ``koopman_mpc`` on a SINDYc model).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np


class IdcontrolError(Exception):
    """Base class of the exceptions idcontrol raises on purpose."""


class DataError(IdcontrolError, ValueError):
    """Data (a Trajectory, an array, a data set) is not what idcontrol needs."""


class ShapeError(DataError):
    """An array has the wrong shape."""


class UnknownNameError(IdcontrolError, ValueError):
    """A name (plant, signal, identifier, controller, ...) is not registered."""


class OptionError(IdcontrolError, TypeError):
    """A keyword option is not accepted by the function it was given to."""


class ConfigError(IdcontrolError, ValueError):
    """A scenario or benchmark configuration is malformed."""


class IncompatibleError(IdcontrolError, ValueError):
    """Two valid choices that do not work together."""


class ModelError(IdcontrolError, RuntimeError):
    """An identified model cannot be used as asked (for example its prediction blew up)."""


class ControllerWarning(UserWarning):
    """A controller used a fallback, a substitute terminal cost, or could not reach its target exactly."""


def check_name(kind: str, name: Any, valid: Iterable[str]) -> str:
    """Return ``name`` if it is one of ``valid``, else raise :class:`UnknownNameError`."""
    valid = sorted(valid)
    if not isinstance(name, str) or name not in valid:
        raise UnknownNameError(f"unknown {kind} {name!r}; expected one of: {', '.join(valid)}")
    return name


def check_options(where: str, options: Mapping[str, Any], valid: Iterable[str]) -> None:
    """Raise :class:`OptionError` naming every key of ``options`` not in ``valid``."""
    valid = set(valid)
    unknown = sorted(set(options) - valid)
    if unknown:
        names = ", ".join(repr(k) for k in unknown)
        allowed = ", ".join(sorted(valid)) or "(none)"
        call = where if where.endswith(")") else f"{where}()"
        raise OptionError(f"{call} got unknown option(s) {names}; valid options: {allowed}")


def as_array(name: str, value: Any, *, ndim: int | None = None, shape: tuple | None = None,
             finite: bool = True, dtype=float) -> np.ndarray:
    """Convert ``value`` to a float array and check its dimension, shape and finiteness.

    ``shape`` may contain ``None`` for a free axis.  Errors name ``name``, what was
    expected and what was received.
    """
    try:
        arr = np.asarray(value, dtype=dtype)
    except (TypeError, ValueError) as exc:
        raise DataError(f"{name}: expected a numeric array, received {type(value).__name__} ({exc})") from None
    if ndim is not None and arr.ndim != ndim:
        raise ShapeError(f"{name}: expected a {ndim}-D array, received shape {arr.shape}")
    if shape is not None:
        if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
            want = "(" + ", ".join("any" if s is None else str(s) for s in shape) + ")"
            raise ShapeError(f"{name}: expected shape {want}, received shape {arr.shape}")
    if finite and arr.size and not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise DataError(f"{name}: expected finite values, received {arr[tuple(bad)]} at index {tuple(int(i) for i in bad)}")
    return arr
