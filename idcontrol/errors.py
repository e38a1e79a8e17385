"""Exceptions raised by idcontrol, and the validators that raise them at the entry points.

This module is the one home of input validation: an option dataclass, a config, a
plant parameter or an estimator checks its inputs with the ``check_*`` functions
below, so every message has the same "expected ..., received ..." form.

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
* :class:`ExecutorError` (``RuntimeError``) -- a benchmark's executor did not start
  (Dask not installed, no scheduler at the address).
* :class:`SolverError` (``ValueError``) -- a numerical solver refused a problem when it
  was set up (the solver's own status in the message and in ``status``).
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


class ExecutorError(IdcontrolError, RuntimeError):
    """The executor a benchmark runs its cells on did not start."""


class SolverError(IdcontrolError, ValueError):
    """A numerical solver refused a problem when it was set up or its matrices were replaced.

    The message names the solver's own status first (``"daqp: infeasible (-1)"``), then
    what idcontrol's own checks of the problem found; :attr:`status` holds the first.
    """

    def __init__(self, message: str, status: str = ""):
        super().__init__(message)
        self.status = status


class ModelError(IdcontrolError, RuntimeError):
    """An identified model cannot be used as asked (for example its prediction blew up)."""


class ControllerWarning(UserWarning):
    """A controller used a fallback, a substitute terminal cost, or could not reach its target exactly."""


#: The numerical failures a model evaluation or a solve may raise, which a controller or an estimator
#: turns into a fallback or a refused update.  Programming errors (TypeError, AttributeError, ...) are
#: not among them: they propagate.
NUMERICAL_ERRORS: tuple[type[BaseException], ...] = (ArithmeticError, ValueError, RuntimeError,
                                                     np.linalg.LinAlgError)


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
        index = tuple(int(i) for i in bad)
        raise DataError(f"{name}: expected finite values, received {arr[tuple(bad)]} at index {index}")
    return arr


# --- scalar validators: one home for every option dataclass and entry point -----------------
# Each returns the normalised value or raises ``error`` (OptionError for keyword options, the
# default; DataError for values inside data or configs) naming ``where`` and ``name``.

def _is_number(value) -> bool:
    return isinstance(value, (int, float, np.integer, np.floating)) and not isinstance(value, (bool, np.bool_))


def check_bool(where: str, name: str, value, *, error: type[Exception] = OptionError) -> bool:
    """Return ``value`` as a bool; reject anything but True/False (1 and "yes" included)."""
    if not isinstance(value, (bool, np.bool_)):
        raise error(f"{where}: {name}: expected True or False, received {value!r}")
    return bool(value)


def check_positive(where: str, name: str, value, *, allow_zero: bool = False,
                   error: type[Exception] = OptionError) -> float:
    """Return ``value`` as a finite float > 0 (>= 0 with ``allow_zero``)."""
    ok = _is_number(value) and np.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        raise error(f"{where}: {name}: expected a finite number {'>=' if allow_zero else '>'} 0, "
                    f"received {value!r}")
    return float(value)


def check_finite(where: str, name: str, value, *, error: type[Exception] = OptionError) -> float:
    """Return ``value`` as a finite float of any sign (NaN, inf and bools rejected)."""
    if not (_is_number(value) and np.isfinite(value)):
        raise error(f"{where}: {name}: expected a finite number, received {value!r}")
    return float(value)


def check_int(where: str, name: str, value, minimum: int, *, error: type[Exception] = OptionError) -> int:
    """Return ``value`` as an int >= ``minimum`` (bools are not ints here)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, (int, np.integer)) or value < minimum:
        raise error(f"{where}: {name}: expected an int >= {minimum}, received {value!r}")
    return int(value)


def check_choice(where: str, name: str, value, choices, *, error: type[Exception] = OptionError):
    """Return ``value`` if it is one of ``choices``."""
    if value not in choices:
        raise error(f"{where}: {name}: expected one of {list(choices)}, received {value!r}")
    return value


def check_fraction(where: str, name: str, value, low: float, high: float, *, low_open: bool = True,
                   error: type[Exception] = OptionError) -> float:
    """Return ``value`` as a float in (low, high] (or [low, high] when ``low_open`` is False)."""
    ok = _is_number(value) and np.isfinite(value) and (value > low if low_open else value >= low) \
        and value <= high
    if not ok:
        raise error(f"{where}: {name}: expected a number in {'(' if low_open else '['}{low}, {high}], "
                    f"received {value!r}")
    return float(value)


def check_covariance(where: str, name: str, value, n: int, *, definite: bool = False) -> np.ndarray:
    """``value`` as an (n, n) symmetric positive semidefinite (``definite``: definite) matrix.

    A scalar or a vector of length ``n`` is taken as a diagonal.

    Raises
    ------
    ShapeError
        Not a scalar, a length-``n`` vector or an (n, n) matrix.
    DataError
        Not finite, not symmetric, or with a negative (``definite``: non-positive) eigenvalue.
    """
    label = f"{where}: {name}"
    arr = as_array(label, value)
    if arr.ndim == 0:
        arr = float(arr) * np.eye(n)
    elif arr.ndim == 1:
        if arr.shape != (n,):
            raise ShapeError(f"{label}: expected a scalar, a diagonal of length {n} or a matrix of shape ({n}, {n}), "
                             f"received shape {arr.shape}")
        arr = np.diag(arr)
    elif arr.shape != (n, n):
        raise ShapeError(f"{label}: expected a matrix of shape ({n}, {n}), received shape {arr.shape}")
    scale = max(1.0, float(np.max(np.abs(arr)))) if arr.size else 1.0
    if not np.allclose(arr, arr.T, rtol=0.0, atol=1e-10 * scale):
        i, j = np.unravel_index(int(np.argmax(np.abs(arr - arr.T))), arr.shape)
        raise DataError(f"{label}: expected a symmetric matrix, received [{i}, {j}] = {arr[i, j]!r} but "
                        f"[{j}, {i}] = {arr[j, i]!r}")
    arr = 0.5 * (arr + arr.T)
    low = float(np.linalg.eigvalsh(arr).min()) if n else 1.0
    if definite and low <= 0.0:
        raise DataError(f"{label}: expected a positive definite matrix, received smallest eigenvalue {low:.4g}")
    if low < -1e-12 * scale:
        raise DataError(f"{label}: expected a positive semidefinite matrix, received smallest eigenvalue {low:.4g}")
    return arr
