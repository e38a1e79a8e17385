"""Measures of an input sequence: :func:`signal_power` and :func:`peak_factor`."""

from __future__ import annotations

from typing import Any

import numpy as np

from ..errors import DataError, ShapeError, as_array

__all__ = ["signal_power", "peak_factor"]


def _columns(name: str, u: Any) -> np.ndarray:
    arr = as_array(name, u)
    if arr.ndim not in (1, 2) or arr.shape[0] == 0:
        raise ShapeError(f"{name}: expected shape (n_steps,) or (n_steps, n_u) with n_steps >= 1, "
                         f"received shape {arr.shape}")
    return arr.reshape(arr.shape[0], -1)


def _per_column(values: np.ndarray) -> float | np.ndarray:
    return float(values[0]) if values.size == 1 else values


def signal_power(u: Any) -> float | np.ndarray:
    """Power (mean square) of each input, ``mean(u**2)``, input units squared.

    Parameters
    ----------
    u : array-like of shape (n_steps,) or (n_steps, n_u)

    Returns
    -------
    float or numpy.ndarray of shape (n_u,)
        A float for a single input.
    """
    return _per_column(np.mean(_columns("u", u) ** 2, axis=0))


def peak_factor(u: Any) -> float | np.ndarray:
    """Peak (crest) factor of each input, ``max|u| / rms(u)``, dimensionless.

    ``u`` is used as given; subtract the offset first to measure the excitation alone.
    A sinusoid has ``sqrt(2)``, a binary signal ``1``.

    Parameters
    ----------
    u : array-like of shape (n_steps,) or (n_steps, n_u)

    Returns
    -------
    float or numpy.ndarray of shape (n_u,)
        A float for a single input.
    """
    cols = _columns("u", u)
    rms = np.sqrt(np.mean(cols**2, axis=0))
    if np.any(rms == 0):
        raise DataError(f"u: expected every column to have a nonzero rms, received zero rms in column(s) "
                        f"{np.flatnonzero(rms == 0).tolist()}")
    return _per_column(np.max(np.abs(cols), axis=0) / rms)
