"""The base of every excitation signal: :class:`Signal`, :class:`OpenLoopSignal` and their shared checks.

An open-loop signal is a pure function of time and a random generator: its sample at
row ``k`` is the input at ``t_k = k * dt``, held (zero-order hold) over
``[t_k, t_k + dt)``, and its randomness comes only from ``rng`` (``None``, an int seed or a
:class:`numpy.random.Generator`).  A signal that feeds back the state
(:mod:`idcontrol.signals.feedback`) is only a policy, ``policy(n_steps, dt, rng)(x, k)``,
which is how :func:`idcontrol.collect` uses every signal; asked for an open-loop sample it
raises :class:`NeedsStateError`.

The checks here are those of a signal's own fields (a value per input, saturation
bounds, a record's ``n_steps`` and ``dt``, the Nyquist frequency); scalar fields are
checked with the ``check_*`` validators of :mod:`idcontrol.errors`.
"""

from __future__ import annotations

import abc
import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..errors import DataError, IdcontrolError, ShapeError, as_array, check_int, check_positive

__all__ = ["Signal", "OpenLoopSignal", "NeedsStateError"]


class NeedsStateError(IdcontrolError, TypeError):
    """An excitation that feeds back the state was asked for an open-loop sample."""


# --------------------------------------------------------------------------------------
# argument checks (errors name the argument, what was expected and what was received)
# --------------------------------------------------------------------------------------

def _as_rng(rng: Any) -> np.random.Generator:
    """Return a :class:`numpy.random.Generator` from ``None``, an int seed or a Generator.

    ``None`` gives a freshly seeded (non-reproducible) generator; a Generator is
    returned as is (and consumed by the caller).
    """
    if isinstance(rng, np.random.Generator):
        return rng
    if rng is None or isinstance(rng, np.random.SeedSequence):
        return np.random.default_rng(rng)
    if isinstance(rng, (int, np.integer)) and not isinstance(rng, bool):
        if rng < 0:
            raise DataError(f"rng: expected a non-negative int seed, received {rng}")
        return np.random.default_rng(int(rng))
    raise DataError(
        "rng: expected None, a non-negative int seed or a numpy.random.Generator, "
        f"received {type(rng).__name__} ({rng!r})"
    )


def _per_input(name: str, value: Any, n_u: int, *, nonnegative: bool = False,
               allow_inf: bool = False) -> float | tuple[float, ...]:
    """Normalise a scalar-or-per-input value to a float or a tuple of ``n_u`` floats.

    Tuples (not arrays) keep the frozen dataclasses hashable and comparable.
    """
    arr = as_array(name, value, finite=False)
    if arr.ndim == 0:
        values = arr.reshape(1)
    elif arr.ndim == 1 and arr.shape[0] == n_u:
        values = arr
    else:
        raise ShapeError(f"{name}: expected a number or an array of shape ({n_u},) (one per input), "
                         f"received shape {arr.shape}")
    if np.any(np.isnan(values)) or (not allow_inf and not np.all(np.isfinite(values))):
        raise DataError(f"{name}: expected finite values, received {value!r}")
    if nonnegative and np.any(values < 0):
        raise DataError(f"{name}: expected values >= 0, received {value!r}")
    if arr.ndim == 0:
        return float(arr)
    return tuple(float(v) for v in values)


def _vector(value: float | tuple[float, ...] | None, n_u: int, fill: float = 0.0) -> np.ndarray:
    """Broadcast a normalised per-input value to shape ``(n_u,)``."""
    if value is None:
        return np.full(n_u, fill)
    return np.broadcast_to(np.asarray(value, dtype=float), (n_u,)).copy()


def _check_bounds(n_u: int, u_min: Any, u_max: Any) -> tuple[Any, Any]:
    u_min = None if u_min is None else _per_input("u_min", u_min, n_u, allow_inf=True)
    u_max = None if u_max is None else _per_input("u_max", u_max, n_u, allow_inf=True)
    if u_min is not None and u_max is not None:
        lo, hi = _vector(u_min, n_u), _vector(u_max, n_u)
        if np.any(lo > hi):
            raise DataError(f"u_min, u_max: expected u_min <= u_max, received u_min={u_min!r}, u_max={u_max!r}")
    return u_min, u_max


def _check_record(where: str, n_steps: Any, dt: Any) -> tuple[int, float]:
    """``n_steps`` as an int >= 1 and ``dt`` as a float > 0 (s), or a :class:`DataError` naming ``where``."""
    return (check_int(where, "n_steps", n_steps, 1, error=DataError),
            check_positive(where, "dt", dt, error=DataError))


def _check_nyquist(name: str, frequency: float, dt: float) -> None:
    """Reject a frequency at or above Nyquist, where sampling aliases it."""
    nyquist = 0.5 / dt
    if frequency >= nyquist:
        raise DataError(f"{name}: expected a frequency below the Nyquist frequency 1/(2 dt) = {nyquist:g} Hz "
                        f"for dt = {dt:g} s, received {frequency:g} Hz")


def _clip(u: np.ndarray, u_min: Any, u_max: Any) -> np.ndarray:
    if u_min is None and u_max is None:
        return u
    return np.clip(u, -np.inf if u_min is None else np.asarray(u_min),
                   np.inf if u_max is None else np.asarray(u_max))


def _intersect(old: Any, new: Any, n_u: int, pick: Callable) -> Any:
    if new is None:
        return old
    new = _per_input("bound", new, n_u, allow_inf=True)
    if old is None:
        return new
    if isinstance(old, float) and isinstance(new, float):
        return float(pick(old, new))
    return tuple(float(v) for v in pick(_vector(old, n_u), _vector(new, n_u)))


# --------------------------------------------------------------------------------------
# the policy of an open-loop signal: what collect calls at each step
# --------------------------------------------------------------------------------------

class _SequencePolicy:
    """Open-loop policy: returns row ``k`` of a pre-sampled input sequence, ignores ``x``."""

    def __init__(self, u: np.ndarray):
        self.u = u
        self.n_steps = u.shape[0]

    def _row(self, k: Any) -> int:
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or not 0 <= k < self.n_steps:
            raise DataError(f"k: expected an int step index in [0, {self.n_steps}), received {k!r}")
        return int(k)

    def __call__(self, x: Any, k: int) -> np.ndarray:
        return self.u[self._row(k)].copy()


# --------------------------------------------------------------------------------------
# base classes
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class Signal(abc.ABC):
    """Base of every excitation: something :func:`idcontrol.collect` can turn into a policy.

    Subclasses are frozen dataclasses with fields ``n_u`` (or a property of that name),
    ``u_min`` and ``u_max``.
    """

    name: ClassVar[str] = ""

    @abc.abstractmethod
    def sample(self, n_steps: int, dt: float, rng: Any = None) -> np.ndarray:
        """Return the input sequence, shape ``(n_steps, n_u)``, in input units."""

    def policy(self, n_steps: int, dt: float, rng: Any = None) -> Callable[[Any, int], np.ndarray]:
        """Sample the whole sequence once and return ``policy(x, k) -> u``, shape ``(n_u,)``.

        Parameters
        ----------
        n_steps : int
            Number of steps the policy will be asked for (``k`` in ``[0, n_steps)``).
        dt : float
            Sampling period, s.
        rng : None, int or numpy.random.Generator
            Source of randomness for the sample.

        Returns
        -------
        callable
            ``policy(x, k)`` returns row ``k`` of the sample (a copy); ``x`` is ignored
            by open-loop signals.  The sampled sequence is the attribute ``policy.u``.
        """
        return _SequencePolicy(self.sample(n_steps, dt, rng))

    def with_bounds(self, u_min: Any = None, u_max: Any = None) -> Signal:
        """Return a copy saturated to ``[u_min, u_max]`` as well as to its own bounds.

        The new bounds are the intersection of the current ones and the given ones, so
        a signal the user limited to a narrower range than the plant's action bounds
        stays limited when :func:`idcontrol.collect` applies the plant's bounds.
        ``None`` leaves that side unchanged.

        Parameters
        ----------
        u_min, u_max : float, array-like of shape (n_u,) or None
            Lower and upper saturation bounds, input units; ``-inf``/``inf`` allowed.

        Returns
        -------
        Signal
            A new signal of the same class (``dataclasses.replace``).
        """
        n_u = self.n_u
        lo = _intersect(self.u_min, u_min, n_u, np.maximum)
        hi = _intersect(self.u_max, u_max, n_u, np.minimum)
        return dataclasses.replace(self, u_min=lo, u_max=hi)


@dataclass(frozen=True, kw_only=True)
class OpenLoopSignal(Signal):
    """A signal that is a function of time and ``rng`` only (not of the state).

    Subclasses implement ``_shape(n_steps, dt, rng)`` returning the waveform, shape
    ``(n_steps, n_u)``, in units of ``amplitude``; :meth:`sample` scales it, adds
    ``offset`` and clips it to the bounds.

    Parameters
    ----------
    amplitude : float or array-like of shape (n_u,)
        Scale in input units, ``>= 0``; its meaning (peak, standard deviation) is given
        by each subclass.
    offset : float or array-like of shape (n_u,)
        Added to the signal, input units.
    n_u : int
        Number of inputs (columns of the sample), ``>= 1``.
    u_min, u_max : float, array-like of shape (n_u,) or None
        Saturation bounds, input units; the sample is clipped to them.
    """

    amplitude: Any = 1.0
    offset: Any = 0.0
    n_u: int = 1
    u_min: Any = None
    u_max: Any = None

    def __post_init__(self) -> None:
        n_u = check_int(type(self).__name__, "n_u", self.n_u, 1, error=DataError)
        object.__setattr__(self, "n_u", n_u)
        object.__setattr__(self, "offset", _per_input("offset", self.offset, n_u))
        u_min, u_max = _check_bounds(n_u, self.u_min, self.u_max)
        object.__setattr__(self, "u_min", u_min)
        object.__setattr__(self, "u_max", u_max)
        self._check_amplitude()
        self._validate()

    def _check_amplitude(self) -> None:
        object.__setattr__(self, "amplitude", _per_input("amplitude", self.amplitude, self.n_u, nonnegative=True))

    def _validate(self) -> None:
        """Check and normalise the subclass's own fields (hook)."""

    def _gain(self) -> np.ndarray:
        """Per-input multiplier of the waveform returned by ``_shape``."""
        return _vector(self.amplitude, self.n_u)

    @abc.abstractmethod
    def _shape(self, n_steps: int, dt: float, rng: np.random.Generator) -> np.ndarray:
        """Waveform of shape ``(n_steps, n_u)`` in units of ``_gain()``."""

    def sample(self, n_steps: int, dt: float, rng: Any = None) -> np.ndarray:
        """Sample the signal at ``t_k = k * dt``, ``k = 0 .. n_steps-1``.

        Parameters
        ----------
        n_steps : int
            Number of samples, ``>= 1``.
        dt : float
            Sampling period, s, ``> 0``.  Each sample is held over ``[t_k, t_k + dt)``.
        rng : None, int or numpy.random.Generator
            Source of randomness (ignored by deterministic signals); the same seed gives
            the same sample.

        Returns
        -------
        numpy.ndarray, shape (n_steps, n_u)
            The input sequence in input units, clipped to ``[u_min, u_max]``.
        """
        n_steps, dt = _check_record(f"{type(self).__name__}.sample", n_steps, dt)
        generator = _as_rng(rng)
        w = self._shape(n_steps, dt, generator)
        u = _vector(self.offset, self.n_u) + self._gain() * w
        return _clip(u, self.u_min, self.u_max)
