"""Excitation signals: the inputs applied to a plant to collect identification data.

Every signal is a frozen dataclass and a :class:`Signal`.  An open-loop signal
(:class:`OpenLoopSignal` and its subclasses) is a pure function of time and a random
generator::

    u = PRBS(amplitude=2.0, min_hold=3).sample(n_steps=500, dt=0.02, rng=0)   # (500, 1)

The sample at row ``k`` is the input at time ``t_k = k * dt``, held (zero-order hold)
over ``[t_k, t_k + dt)``.  Randomness comes only from ``rng`` (``None``, an int seed or
a :class:`numpy.random.Generator`); the same seed gives the same sample.

:class:`ClosedLoopExcitation` is the exception: for plants that are unstable in open
loop it adds a dither signal to a stabilising state feedback, so its input depends on
the state and it can only be used as a policy (``policy(n_steps, dt, rng)(x, k)``),
which is how :func:`idcontrol.collect` uses every signal.

Common fields of the open-loop signals (all keyword-only):

``amplitude``
    Scale of the signal in input units, a float or one value per input.
``offset``
    Added to the signal, in input units (the operating point), float or per input.
``n_u``
    Number of input channels (columns of the sample).
``u_min``, ``u_max``
    Optional saturation bounds in input units: the sample is clipped to them.

Names for :func:`make_signal` are the keys of :data:`SIGNALS`.
"""

from __future__ import annotations

import abc
import dataclasses
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from idcontrol.errors import (
    DataError,
    IdcontrolError,
    IncompatibleError,
    OptionError,
    ShapeError,
    as_array,
    check_name,
    check_options,
)

__all__ = [
    "Signal",
    "OpenLoopSignal",
    "Step",
    "PRBS",
    "MLS",
    "ARMA",
    "Sine",
    "SumOfSines",
    "SchroederSweep",
    "SchroederNotes",
    "Chirp",
    "UniformRandom",
    "ClosedLoopExcitation",
    "EnergyPumping",
    "NeedsStateError",
    "SIGNALS",
    "make_signal",
    "stabilizing_gain",
    "peak_factor",
    "signal_power",
]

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


def _check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise DataError(f"{name}: expected an int >= {minimum}, received {type(value).__name__} ({value!r})")
    if value < minimum:
        raise DataError(f"{name}: expected an int >= {minimum}, received {value}")
    return int(value)


def _check_float(name: str, value: Any, *, minimum: float | None = None, strict: bool = False,
                 maximum: float | None = None) -> float:
    """Return ``value`` as a finite float, optionally bounded below (``strict``: ``>``)."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise DataError(f"{name}: expected a finite number, received {type(value).__name__} ({value!r})")
    value = float(value)
    if not math.isfinite(value):
        raise DataError(f"{name}: expected a finite number, received {value}")
    if minimum is not None and (value <= minimum if strict else value < minimum):
        raise DataError(f"{name}: expected a number {'>' if strict else '>='} {minimum}, received {value}")
    if maximum is not None and value > maximum:
        raise DataError(f"{name}: expected a number <= {maximum}, received {value}")
    return value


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


def _check_record(n_steps: Any, dt: Any) -> tuple[int, float]:
    return _check_int("n_steps", n_steps, 1), _check_float("dt", dt, minimum=0.0, strict=True)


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
# policies: what collect calls at each step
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


class _FeedbackPolicy(_SequencePolicy):
    """u = u_eq - K (x - x_eq) + dither_k, clipped to [u_min, u_max]."""

    def __init__(self, dither: np.ndarray, gain: np.ndarray, x_eq: np.ndarray, u_eq: np.ndarray,
                 u_min: Any, u_max: Any):
        super().__init__(dither)
        self.gain, self.x_eq, self.u_eq = gain, x_eq, u_eq
        self.lo = -np.inf if u_min is None else np.asarray(u_min, dtype=float)
        self.hi = np.inf if u_max is None else np.asarray(u_max, dtype=float)

    def __call__(self, x: Any, k: int) -> np.ndarray:
        row = self._row(k)
        x = np.asarray(x, dtype=float)
        if x.size != self.x_eq.size:
            raise ShapeError(f"x: expected shape {self.x_eq.shape}, received shape {x.shape}")
        x = x.reshape(self.x_eq.shape)
        u = self.u_eq - self.gain @ (x - self.x_eq) + self.u[row]
        return np.clip(u, self.lo, self.hi)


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
        n_u = _check_int("n_u", self.n_u, 1)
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
        n_steps, dt = _check_record(n_steps, dt)
        generator = _as_rng(rng)
        w = self._shape(n_steps, dt, generator)
        u = _vector(self.offset, self.n_u) + self._gain() * w
        return _clip(u, self.u_min, self.u_max)


# --------------------------------------------------------------------------------------
# open-loop signals
# --------------------------------------------------------------------------------------

@dataclass(frozen=True, kw_only=True)
class Step(OpenLoopSignal):
    """Step of height ``amplitude`` at time ``step_time``.

    ``u(t) = offset`` for ``t < step_time`` and ``offset + amplitude`` for
    ``t >= step_time``.  Deterministic (``rng`` is ignored).

    Parameters
    ----------
    step_time : float
        Time of the step, s, ``>= 0``.  The step happens at the first sample time
        ``t_k >= step_time``.
    amplitude, offset, n_u, u_min, u_max
        See :class:`OpenLoopSignal`; ``amplitude`` is the step height.
    """

    name: ClassVar[str] = "step"
    step_time: float = 0.0

    def _validate(self) -> None:
        object.__setattr__(self, "step_time", _check_float("step_time", self.step_time, minimum=0.0))

    def _shape(self, n_steps, dt, rng):
        # tolerance so that e.g. step_time = 0.3, dt = 0.1 steps at k = 3 despite rounding
        k_step = math.ceil(self.step_time / dt - 1e-9)
        w = np.zeros((n_steps, self.n_u))
        w[k_step:] = 1.0
        return w


@dataclass(frozen=True, kw_only=True)
class PRBS(OpenLoopSignal):
    """Pseudo-random binary sequence (random telegraph signal with a minimum hold).

    The values are exactly ``offset - amplitude`` and ``offset + amplitude``.  The
    record is cut into blocks of ``min_hold`` steps; the first level is drawn at random
    and after each block the level switches with probability ``switch_prob``, so every
    level is held a multiple of ``min_hold`` steps (only the last run can be cut short
    by the end of the record).  Each input channel is independent.

    The mean hold time is ``min_hold / switch_prob`` steps; the input spectrum is
    roughly flat up to about ``switch_prob / (min_hold * dt)`` Hz, so ``min_hold``
    should be of the order of the plant's fastest time constant over ``dt``.

    Parameters
    ----------
    min_hold : int
        Minimum number of steps a level is held, ``>= 1``.
    switch_prob : float
        Probability of switching after each block, in ``(0, 1]``.
    amplitude, offset, n_u, u_min, u_max
        See :class:`OpenLoopSignal`; ``amplitude`` is half the peak-to-peak value.
    """

    name: ClassVar[str] = "prbs"
    min_hold: int = 1
    switch_prob: float = 0.5

    def _validate(self) -> None:
        object.__setattr__(self, "min_hold", _check_int("min_hold", self.min_hold, 1))
        p = _check_float("switch_prob", self.switch_prob, minimum=0.0, strict=True, maximum=1.0)
        object.__setattr__(self, "switch_prob", p)

    def _shape(self, n_steps, dt, rng):
        n_blocks = -(-n_steps // self.min_hold)
        first = 2.0 * rng.integers(0, 2, size=(1, self.n_u)) - 1.0
        switches = rng.random((n_blocks - 1, self.n_u)) < self.switch_prob
        n_switched = np.concatenate([np.zeros((1, self.n_u), dtype=int), np.cumsum(switches, axis=0)])
        levels = np.where(n_switched % 2 == 0, first, -first)
        return np.repeat(levels, self.min_hold, axis=0)[:n_steps]


@dataclass(frozen=True, kw_only=True)
class MLS(OpenLoopSignal):
    """Maximum-length sequence (``scipy.signal.max_len_seq``) mapped to ``offset ± amplitude``.

    An MLS of ``nbits`` bits has period ``L = 2**nbits - 1`` bits, ``2**(nbits-1)`` ones
    and ``2**(nbits-1) - 1`` zeros, and a circular autocorrelation (of the ±1 sequence)
    equal to ``L`` at lag 0 and ``-1`` at every other lag: a nearly white, exactly
    periodic binary input.  Each bit is held ``hold`` steps, so the period is
    ``L * hold`` steps; a record longer than a period repeats the sequence.
    Deterministic (``rng`` is ignored).  Input channel ``j`` is the sequence shifted
    circularly by ``j * L // n_u`` bits, which makes the channels nearly uncorrelated.

    Parameters
    ----------
    nbits : int or None
        Register length, 2 .. 32.  Default: the smallest one whose period
        ``(2**nbits - 1) * hold`` covers ``n_steps``.
    hold : int
        Steps each bit is held, ``>= 1``.
    amplitude, offset, n_u, u_min, u_max
        See :class:`OpenLoopSignal`; ``amplitude`` is half the peak-to-peak value.
    """

    name: ClassVar[str] = "mls"
    nbits: int | None = None
    hold: int = 1

    def _validate(self) -> None:
        if self.nbits is not None:
            nbits = _check_int("nbits", self.nbits, 2)
            if nbits > 32:
                raise DataError(f"nbits: expected an int in [2, 32], received {nbits}")
            object.__setattr__(self, "nbits", nbits)
        object.__setattr__(self, "hold", _check_int("hold", self.hold, 1))

    def resolved_nbits(self, n_steps: int) -> int:
        """Register length used for a record of ``n_steps`` steps."""
        if self.nbits is not None:
            return self.nbits
        n_bits_needed = -(-_check_int("n_steps", n_steps, 1) // self.hold)
        return min(32, max(2, math.ceil(math.log2(n_bits_needed + 1))))

    def _shape(self, n_steps, dt, rng):
        from scipy.signal import max_len_seq

        bits, _ = max_len_seq(self.resolved_nbits(n_steps))
        period = bits.size
        n_bits = -(-n_steps // self.hold)
        columns = []
        for j in range(self.n_u):
            shifted = np.roll(bits, -(j * period // self.n_u))
            columns.append(np.resize(shifted, n_bits))
        levels = 2.0 * np.stack(columns, axis=1) - 1.0
        return np.repeat(levels, self.hold, axis=0)[:n_steps]


@dataclass(frozen=True, kw_only=True)
class ARMA(OpenLoopSignal):
    """Coloured Gaussian noise: white noise through a stable ARMA filter.

    ``y_k = sum_i ar[i] y_{k-1-i} + e_k + sum_j ma[j] e_{k-1-j}``, ``e_k ~ N(0, 1)``
    (``scipy.signal.lfilter`` with ``b = [1, *ma]``, ``a = [1, *(-ar)]``), scaled so that
    the stationary standard deviation of the process is ``amplitude``.  The filter is
    run through a burn-in long enough for its initial transient to decay, so the sample
    is stationary from ``k = 0``; its sample standard deviation is ``amplitude`` up to
    sampling error.  Each input channel is independent.

    Parameters
    ----------
    ar : sequence of float
        Autoregressive coefficients ``a_1 .. a_p``; every root of
        ``z**p - a_1 z**(p-1) - ... - a_p`` must lie strictly inside the unit circle.
        ``ar = (0.9,)`` is a low-pass with time constant about ``10 * dt``.
    ma : sequence of float
        Moving-average coefficients ``c_1 .. c_q``.
    amplitude, offset, n_u, u_min, u_max
        See :class:`OpenLoopSignal`; ``amplitude`` is the standard deviation.
    """

    name: ClassVar[str] = "arma"
    ar: tuple[float, ...] = (0.9,)
    ma: tuple[float, ...] = ()

    def _validate(self) -> None:
        for field in ("ar", "ma"):
            value = as_array(field, getattr(self, field))
            if value.ndim > 1:
                raise ShapeError(f"{field}: expected a sequence of coefficients, received shape {value.shape}")
            object.__setattr__(self, field, tuple(float(c) for c in value.reshape(-1)))
        radius = self._pole_radius()
        if radius >= 1.0:
            raise DataError(f"ar: expected a stable AR polynomial (all roots of z^p - a_1 z^(p-1) - ... - a_p "
                            f"strictly inside the unit circle), received ar={self.ar} with a root of modulus "
                            f"{radius:.6g}")

    def _pole_radius(self) -> float:
        if not self.ar:
            return 0.0
        roots = np.roots(np.concatenate([[1.0], -np.asarray(self.ar)]))
        return float(np.max(np.abs(roots))) if roots.size else 0.0

    def _filter(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate([[1.0], self.ma]), np.concatenate([[1.0], -np.asarray(self.ar)])

    def _transient_steps(self) -> int:
        """Steps after which the impulse response has decayed below 1e-10 (capped at 1e6)."""
        radius = self._pole_radius()
        n = len(self.ar) + len(self.ma) + 1
        if radius > 0.0:
            n += math.ceil(math.log(1e-10) / math.log(radius))
        return min(n, 10**6)

    def stationary_std(self) -> float:
        """Standard deviation of the unscaled filter output for unit-variance white noise."""
        from scipy.signal import lfilter

        b, a = self._filter()
        impulse = np.zeros(self._transient_steps() + 1)
        impulse[0] = 1.0
        return float(np.sqrt(np.sum(lfilter(b, a, impulse) ** 2)))

    def _shape(self, n_steps, dt, rng):
        from scipy.signal import lfilter

        burn = self._transient_steps()
        b, a = self._filter()
        e = rng.standard_normal((burn + n_steps, self.n_u))
        return lfilter(b, a, e, axis=0)[burn:] / self.stationary_std()


def _phase_row(t: np.ndarray, frequencies: np.ndarray, phases: np.ndarray) -> np.ndarray:
    """``2 pi f_i t + phi_ij``, shape ``(n_steps, n_components, n_u)``."""
    return 2.0 * np.pi * t[:, None, None] * frequencies[None, :, None] + phases[None, :, :]


@dataclass(frozen=True, kw_only=True)
class Sine(OpenLoopSignal):
    """Sinusoid ``u(t) = offset + amplitude * sin(2 pi frequency t + phase)``.

    Deterministic; every input channel gets the same waveform (scaled by its own
    amplitude), so for identifying a plant with several inputs use a random signal.

    Parameters
    ----------
    frequency : float
        Frequency, Hz, ``>= 0`` and below the Nyquist frequency ``1/(2 dt)``.
    phase : float
        Phase at ``t = 0``, rad.
    amplitude, offset, n_u, u_min, u_max
        See :class:`OpenLoopSignal`; ``amplitude`` is the peak.
    """

    name: ClassVar[str] = "sine"
    frequency: float = 1.0
    phase: float = 0.0

    def _validate(self) -> None:
        object.__setattr__(self, "frequency", _check_float("frequency", self.frequency, minimum=0.0))
        object.__setattr__(self, "phase", _check_float("phase", self.phase))

    def _shape(self, n_steps, dt, rng):
        _check_nyquist("frequency", self.frequency, dt)
        t = np.arange(n_steps) * dt
        w = np.sin(2.0 * np.pi * self.frequency * t + self.phase)
        return np.repeat(w[:, None], self.n_u, axis=1)


@dataclass(frozen=True, kw_only=True)
class SumOfSines(OpenLoopSignal):
    """Sum of sinusoids of equal amplitude, peak bounded by ``amplitude``.

    ``u(t) = offset + (amplitude / m) * sum_i sin(2 pi f_i t + phi_i)`` with
    ``m = len(frequencies)``, so ``|u - offset| <= amplitude`` always.

    Parameters
    ----------
    frequencies : sequence of float
        Component frequencies, Hz, each ``> 0`` and below Nyquist ``1/(2 dt)``.
    phases : sequence of float or None
        Component phases, rad, one per frequency (the same for every input).  ``None``
        draws them uniformly in ``[0, 2 pi)`` from ``rng``, independently per input.
    amplitude, offset, n_u, u_min, u_max
        See :class:`OpenLoopSignal`; ``amplitude`` bounds the peak.
    """

    name: ClassVar[str] = "sum_of_sines"
    frequencies: tuple[float, ...] = (0.5, 1.0, 2.0)
    phases: tuple[float, ...] | None = None

    def _validate(self) -> None:
        freqs = as_array("frequencies", self.frequencies)
        if freqs.ndim != 1 or freqs.size == 0:
            raise ShapeError(f"frequencies: expected a non-empty sequence of frequencies (Hz), "
                             f"received shape {freqs.shape}")
        if np.any(freqs <= 0):
            raise DataError(f"frequencies: expected frequencies > 0 Hz, received {tuple(freqs.tolist())}")
        object.__setattr__(self, "frequencies", tuple(float(f) for f in freqs))
        if self.phases is not None:
            phases = as_array("phases", self.phases, shape=(freqs.size,))
            object.__setattr__(self, "phases", tuple(float(p) for p in phases))

    def _shape(self, n_steps, dt, rng):
        freqs = np.asarray(self.frequencies)
        _check_nyquist("frequencies", float(freqs.max()), dt)
        if self.phases is None:
            phases = rng.uniform(0.0, 2.0 * np.pi, size=(freqs.size, self.n_u))
        else:
            phases = np.repeat(np.asarray(self.phases)[:, None], self.n_u, axis=1)
        t = np.arange(n_steps) * dt
        return np.sin(_phase_row(t, freqs, phases)).sum(axis=1) / freqs.size


_SCHROEDER_VARIANTS = ("schroeder", "notes")


@dataclass(frozen=True, kw_only=True)
class SchroederSweep(OpenLoopSignal):
    """Schroeder multisine: ``M`` harmonics of equal amplitude with low-peak-factor phases.

    ``u(t) = offset + sum_{k=1..M} A cos(2 pi k t / T + phi_k)`` over the fundamental
    period ``T``.  The excited frequencies are exactly ``k / T`` Hz, ``k = 1 .. M``.

    ``variant="schroeder"`` (default, the correct one)
        ``A = sqrt(2 P / M)``, so the power (mean square over whole periods) is
        exactly ``P = power``, and Schroeder's phases ``phi_k = -pi k (k-1) / M``.
    ``variant="notes"`` (for comparison only; also the registry name ``"schroeder_notes"``)
        The course notes' version: ``A = sqrt(P / M)`` and ``phi_1 = 0``,
        ``phi_k = phi_{k-1} - pi k**2 / N`` with ``N = T / dt`` the number of time steps
        in a period (the record length by default).  Its power is ``P / 2``, not ``P``
        (a cosine of amplitude ``A`` has power ``A**2 / 2``), and with ``N`` the number
        of steps instead of ``M`` its phases are nearly equal, so its peak factor is
        much higher.

    Peak factors ``max|u| / rms(u)`` measured with this implementation for ``M = 5``
    harmonics over one period of 600 samples: Schroeder 1.79; notes' version 3.16
    (2.29 if ``N = M`` were used in the phase recursion); random phases 2.23 median
    (10 000 draws, 5-95 % range 1.82-2.84).  The theoretical minimum for a single
    sinusoid is ``sqrt(2) = 1.41``.

    The scale is set by ``power``, not by ``amplitude``: ``amplitude`` must be left
    ``None`` (passing a value raises :class:`~idcontrol.errors.OptionError`, rather than
    ignoring it silently).

    With several inputs, input ``j`` is the same multisine delayed by ``j T / n_u``
    (phases ``phi_k - 2 pi k j / n_u``): same power and peak factor, different signals.

    Parameters
    ----------
    n_harmonics : int
        Number of harmonics ``M``, ``>= 1``; ``M / T`` must be below Nyquist
        ``1 / (2 dt)``, i.e. ``M < T / (2 dt)``.
    power : float or array-like of shape (n_u,)
        Power ``P`` (mean square of ``u - offset``), input units squared, ``>= 0``.
    period : float or None
        Fundamental period ``T``, s.  Default: the record length ``n_steps * dt``.
    frequency : float or None
        Fundamental frequency ``1 / T``, Hz; an alternative to ``period`` (not both).
    variant : {"schroeder", "notes"}
        Amplitude and phase rule, see above.
    offset, n_u, u_min, u_max
        See :class:`OpenLoopSignal`.
    """

    name: ClassVar[str] = "schroeder"
    amplitude: None = None
    n_harmonics: int = 5
    power: Any = 1.0
    period: float | None = None
    frequency: float | None = None
    variant: str = "schroeder"

    def _check_amplitude(self) -> None:
        if self.amplitude is not None:
            raise OptionError(f"{type(self).__name__}() is scaled by 'power' (mean square, input units "
                              f"squared), not by 'amplitude'; expected amplitude=None, received "
                              f"amplitude={self.amplitude!r}")

    def _validate(self) -> None:
        object.__setattr__(self, "n_harmonics", _check_int("n_harmonics", self.n_harmonics, 1))
        object.__setattr__(self, "power", _per_input("power", self.power, self.n_u, nonnegative=True))
        if self.period is not None and self.frequency is not None:
            raise IncompatibleError(f"period, frequency: give at most one of them (T = 1 / frequency), received "
                                    f"period={self.period!r}, frequency={self.frequency!r}")
        if self.period is not None:
            object.__setattr__(self, "period", _check_float("period", self.period, minimum=0.0, strict=True))
        if self.frequency is not None:
            object.__setattr__(self, "frequency",
                               _check_float("frequency", self.frequency, minimum=0.0, strict=True))
        check_name("Schroeder variant", self.variant, _SCHROEDER_VARIANTS)

    def fundamental_period(self, n_steps: int, dt: float) -> float:
        """Fundamental period ``T``, s, for a record of ``n_steps`` samples of ``dt`` s."""
        if self.period is not None:
            return self.period
        if self.frequency is not None:
            return 1.0 / self.frequency
        return n_steps * dt

    def harmonic_amplitude(self) -> np.ndarray:
        """Amplitude ``A`` of each harmonic, per input, shape ``(n_u,)``, input units."""
        power = _vector(self.power, self.n_u)
        factor = 2.0 if self.variant == "schroeder" else 1.0
        return np.sqrt(factor * power / self.n_harmonics)

    def phases(self, n_steps: int, dt: float) -> np.ndarray:
        """Phases ``phi_k``, rad, ``k = 1 .. M``, shape ``(M,)`` (input 0)."""
        k = np.arange(1, self.n_harmonics + 1)
        if self.variant == "schroeder":
            return -np.pi * k * (k - 1) / self.n_harmonics
        n_per_period = self.fundamental_period(n_steps, dt) / dt
        steps = np.concatenate([[0.0], -np.pi * k[1:] ** 2 / n_per_period])
        return np.cumsum(steps)

    def _gain(self) -> np.ndarray:
        return self.harmonic_amplitude()

    def _shape(self, n_steps, dt, rng):
        period = self.fundamental_period(n_steps, dt)
        _check_nyquist("n_harmonics / period", self.n_harmonics / period, dt)
        k = np.arange(1, self.n_harmonics + 1)
        delay = np.arange(self.n_u) / self.n_u
        phases = self.phases(n_steps, dt)[:, None] - 2.0 * np.pi * k[:, None] * delay[None, :]
        t = np.arange(n_steps) * dt
        return np.cos(_phase_row(t, k / period, phases)).sum(axis=1)


@dataclass(frozen=True, kw_only=True)
class SchroederNotes(SchroederSweep):
    """The course notes' multisine, :class:`SchroederSweep` with ``variant="notes"``.

    Kept for comparison only (power ``P / 2`` and a high peak factor); registry name
    ``"schroeder_notes"``.  See :class:`SchroederSweep`.
    """

    name: ClassVar[str] = "schroeder_notes"
    variant: str = dataclasses.field(default="notes", init=False)


_CHIRP_METHODS = ("linear", "quadratic", "logarithmic", "hyperbolic")


@dataclass(frozen=True, kw_only=True)
class Chirp(OpenLoopSignal):
    """Frequency sweep from ``f0`` to ``f1`` (``scipy.signal.chirp``), a cosine.

    ``u(t) = offset + amplitude * cos(phase(t))`` with instantaneous frequency going
    from ``f0`` at ``t = 0`` to ``f1`` at ``t = duration`` following ``method``.  A record
    longer than ``duration`` repeats the sweep.  Deterministic; every input channel gets
    the same waveform.

    Parameters
    ----------
    f0, f1 : float
        Start and end frequency, Hz, ``>= 0`` (``> 0`` for the logarithmic and
        hyperbolic sweeps), below Nyquist ``1 / (2 dt)``.
    method : {"linear", "quadratic", "logarithmic", "hyperbolic"}
        Frequency law, as in ``scipy.signal.chirp``.
    duration : float or None
        Sweep duration, s.  Default: the record length ``n_steps * dt``.
    amplitude, offset, n_u, u_min, u_max
        See :class:`OpenLoopSignal`; ``amplitude`` is the peak.
    """

    name: ClassVar[str] = "chirp"
    f0: float = 0.1
    f1: float = 5.0
    method: str = "linear"
    duration: float | None = None

    def _validate(self) -> None:
        check_name("chirp method", self.method, _CHIRP_METHODS)
        strict = self.method in ("logarithmic", "hyperbolic")
        for field in ("f0", "f1"):
            object.__setattr__(self, field, _check_float(field, getattr(self, field), minimum=0.0, strict=strict))
        if self.duration is not None:
            object.__setattr__(self, "duration", _check_float("duration", self.duration, minimum=0.0, strict=True))

    def _shape(self, n_steps, dt, rng):
        from scipy.signal import chirp

        _check_nyquist("f0" if self.f0 >= self.f1 else "f1", max(self.f0, self.f1), dt)
        duration = n_steps * dt if self.duration is None else self.duration
        t = np.arange(n_steps) * dt
        w = chirp(np.mod(t, duration), f0=self.f0, t1=duration, f1=self.f1, method=self.method)
        return np.repeat(w[:, None], self.n_u, axis=1)


@dataclass(frozen=True, kw_only=True)
class UniformRandom(OpenLoopSignal):
    """Piecewise-constant uniform noise in ``[offset - amplitude, offset + amplitude]``.

    A new value is drawn every ``hold`` steps, independently per input channel.

    Parameters
    ----------
    hold : int
        Steps each value is held, ``>= 1``.
    amplitude, offset, n_u, u_min, u_max
        See :class:`OpenLoopSignal`; ``amplitude`` is the half width.
    """

    name: ClassVar[str] = "uniform"
    hold: int = 1

    def _validate(self) -> None:
        object.__setattr__(self, "hold", _check_int("hold", self.hold, 1))

    def _shape(self, n_steps, dt, rng):
        n_blocks = -(-n_steps // self.hold)
        values = rng.uniform(-1.0, 1.0, size=(n_blocks, self.n_u))
        return np.repeat(values, self.hold, axis=0)[:n_steps]


# --------------------------------------------------------------------------------------
# closed-loop excitation
# --------------------------------------------------------------------------------------

@dataclass(frozen=True)
class ClosedLoopExcitation(Signal):
    """Dither added to a stabilising state feedback, for plants unstable in open loop.

    ``u_k = clip(u_eq - gain @ (x_k - x_eq) + d_k, u_min, u_max)`` where ``d`` is a sample
    of the open-loop ``dither`` signal.  The input depends on the state, so there is no
    open-loop :meth:`sample` (it raises :class:`NeedsStateError`); use
    :meth:`policy` or pass the excitation to :func:`idcontrol.collect`.

    Data collected in closed loop has an input correlated with the state; the dither
    is what keeps it informative, so make it large enough compared with the feedback
    term ``gain @ (x - x_eq)``.

    Parameters
    ----------
    gain : array-like of shape (n_u, n_x)
        State-feedback gain ``K`` (for example from :func:`stabilizing_gain`).
    dither : OpenLoopSignal
        Excitation added to the feedback, with ``dither.n_u == n_u``.
    x_eq : array-like of shape (n_x,) or None
        Equilibrium state the feedback regulates to, state units.  Default zeros.
    u_eq : array-like of shape (n_u,) or None
        Equilibrium input, input units.  Default zeros.
    u_min, u_max : float, array-like of shape (n_u,) or None
        Saturation bounds on the total input, input units.
    """

    name: ClassVar[str] = "closed_loop"
    gain: Any
    dither: OpenLoopSignal
    x_eq: Any = dataclasses.field(default=None, kw_only=True)
    u_eq: Any = dataclasses.field(default=None, kw_only=True)
    u_min: Any = dataclasses.field(default=None, kw_only=True)
    u_max: Any = dataclasses.field(default=None, kw_only=True)

    def __post_init__(self) -> None:
        gain = as_array("gain", self.gain)
        if gain.ndim != 2 or 0 in gain.shape:
            raise ShapeError(f"gain: expected shape (n_u, n_x), received shape {gain.shape}")
        n_u, n_x = gain.shape
        object.__setattr__(self, "gain", tuple(tuple(float(v) for v in row) for row in gain))
        if not isinstance(self.dither, OpenLoopSignal):
            raise DataError(f"dither: expected an open-loop Signal such as PRBS(...), received "
                            f"{type(self.dither).__name__}")
        if self.dither.n_u != n_u:
            raise IncompatibleError(f"dither: expected n_u = {n_u} (rows of gain), received a dither with "
                                    f"n_u = {self.dither.n_u}")
        x_eq = np.zeros(n_x) if self.x_eq is None else as_array("x_eq", self.x_eq, shape=(n_x,))
        u_eq = np.zeros(n_u) if self.u_eq is None else as_array("u_eq", self.u_eq, shape=(n_u,))
        object.__setattr__(self, "x_eq", tuple(map(float, x_eq)))
        object.__setattr__(self, "u_eq", tuple(map(float, u_eq)))
        u_min, u_max = _check_bounds(n_u, self.u_min, self.u_max)
        object.__setattr__(self, "u_min", u_min)
        object.__setattr__(self, "u_max", u_max)

    @property
    def n_u(self) -> int:
        """Number of inputs (rows of ``gain``)."""
        return len(self.gain)

    @property
    def n_x(self) -> int:
        """Number of states (columns of ``gain``)."""
        return len(self.gain[0])

    def sample(self, n_steps: int, dt: float, rng: Any = None) -> np.ndarray:
        """Not available: the input depends on the state.  Raises :class:`NeedsStateError`."""
        raise NeedsStateError("ClosedLoopExcitation.sample(): the input u = u_eq - gain @ (x - x_eq) + dither "
                              "depends on the state x, so it has no open-loop sample; use "
                              "policy(n_steps, dt, rng)(x, k), or pass the excitation to idcontrol.collect")

    def policy(self, n_steps: int, dt: float, rng: Any = None) -> Callable[[Any, int], np.ndarray]:
        """Sample the dither once and return the feedback policy ``policy(x, k) -> u``.

        Parameters
        ----------
        n_steps : int
            Number of steps (``k`` in ``[0, n_steps)``).
        dt : float
            Sampling period, s.
        rng : None, int or numpy.random.Generator
            Source of randomness for the dither.

        Returns
        -------
        callable
            ``policy(x, k)`` with ``x`` of shape ``(n_x,)`` returns ``u`` of shape
            ``(n_u,)``; the dither sequence is the attribute ``policy.u``.
        """
        dither = self.dither.sample(n_steps, dt, rng)
        return _FeedbackPolicy(dither, np.asarray(self.gain), np.asarray(self.x_eq), np.asarray(self.u_eq),
                               self.u_min, self.u_max)


# --------------------------------------------------------------------------------------
# energy pumping (cart-pole): data from the whole circle
# --------------------------------------------------------------------------------------

class _EnergyPolicy(_SequencePolicy):
    """The policy of :class:`EnergyPumping`; ``u`` is the dither, ``levels`` the targets."""

    def __init__(self, sig: "EnergyPumping", dither: np.ndarray, levels: np.ndarray):
        super().__init__(dither)
        self.sig, self.levels = sig, levels
        self.lo = -np.inf if sig.u_min is None else float(np.min(sig.u_min))
        self.hi = np.inf if sig.u_max is None else float(np.max(sig.u_max))

    def __call__(self, x: Any, k: int) -> np.ndarray:
        row = self._row(k)
        x = np.asarray(x, dtype=float).reshape(-1)
        if x.size != 4:
            raise ShapeError(f"x: expected the cart-pole state [x, x_dot, theta, theta_dot] of shape (4,), "
                             f"received shape {x.shape}")
        s = self.sig
        pos, vel, theta, omega = x
        # dE/dt = -m l a cos(theta) theta_dot: pushing against sign(theta_dot cos theta) pumps energy in
        error = self.levels[row] - s.energy_level(x)
        push = -s.amplitude * np.clip(s.pump_gain * error, -1.0, 1.0) * np.sign(omega * np.cos(theta))
        u = push - s.position_gain * pos - s.velocity_gain * vel + self.u[row, 0]
        return np.array([np.clip(u, self.lo, self.hi)])


@dataclass(frozen=True, kw_only=True)
class EnergyPumping(Signal):
    """Energy-pumping excitation of a cart-pole: swings the pole over the whole circle.

    A swing-up needs data from large angles, which excitation about the hanging
    equilibrium never reaches.  This policy pumps the pole's energy toward a target
    level (Astrom and Furuta 2000): ``u = -amplitude * clip(pump_gain * (level_k -
    level(x)), -1, 1) * sign(theta_dot cos theta) - position_gain * x - velocity_gain *
    x_dot + d_k``, clipped to ``[u_min, u_max]``.  The energy level is the pole's energy
    in the cart's frame scaled so that 0 is hanging at rest and 1 is upright at rest::

        level(x) = 1 + ((2 / 3) length theta_dot^2 / gravity + cos(theta) - 1) / 2

    (the pole a uniform rod of half-length ``length``, pivot inertia ``4/3 m length^2``).
    The target ``level_k`` is drawn uniformly from ``[level_min, level_max]`` every
    ``segment`` seconds, so a record holds small swings, swings up to horizontal,
    near-upright passes and (above 1) full turns over the top; the PD term on the
    cart keeps it on the track and the dither ``d`` (default a PRBS of 20 % of
    ``amplitude``) decorrelates the input from the state and starts the swing from rest.

    The state is the cart-pole's ``[x, x_dot, theta, theta_dot]`` (theta = 0 upright).
    Like :class:`ClosedLoopExcitation` it feeds back the state: there is no open-loop
    :meth:`sample`; pass it to :func:`idcontrol.collect`.

    Parameters
    ----------
    amplitude : float
        Largest pumping force, N (default 10).
    level_min, level_max : float
        Range of the target energy levels (default 0.3 and 1.3: from 70-degree swings
        to turns over the top).
    segment : float
        Seconds between new target levels (default 4).
    pump_gain : float
        Force per level error, in units of ``amplitude`` (default 4: saturated until
        within 0.25 of the target).
    position_gain, velocity_gain : float
        PD gains keeping the cart near 0, N/m and N s/m (default 3 and 6: on ``pendulum_swingup``
        the cart stays within 1.9 m of 0 over 8 seeds x 40 s).
    length, gravity : float
        The pole's half-length (m) and gravity (m/s^2) the energy is computed with
        (default those of ``pendulum``, 1 m and 9.81); :meth:`for_plant` takes them
        from an idcontrol cart-pole.
    dither : OpenLoopSignal or None
        Added to the input; default ``PRBS(amplitude=0.2 * amplitude, min_hold=5)``.
    u_min, u_max : float or None
        Saturation of the total input, N (``collect`` sets the plant's bounds).
    """

    name: ClassVar[str] = "energy_pumping"
    amplitude: float = 10.0
    level_min: float = 0.3
    level_max: float = 1.3
    segment: float = 4.0
    pump_gain: float = 4.0
    position_gain: float = 3.0
    velocity_gain: float = 6.0
    length: float = 1.0
    gravity: float = 9.81
    dither: Any = None
    u_min: Any = None
    u_max: Any = None

    def __post_init__(self) -> None:
        for name in ("amplitude", "segment", "pump_gain", "length", "gravity"):
            object.__setattr__(self, name, _check_float(name, getattr(self, name), minimum=0.0, strict=True))
        for name in ("position_gain", "velocity_gain"):
            object.__setattr__(self, name, _check_float(name, getattr(self, name), minimum=0.0))
        lo = _check_float("level_min", self.level_min, minimum=0.0)
        hi = _check_float("level_max", self.level_max, minimum=lo)
        object.__setattr__(self, "level_min", lo)
        object.__setattr__(self, "level_max", hi)
        if self.dither is None:
            object.__setattr__(self, "dither", PRBS(amplitude=0.2 * self.amplitude, min_hold=5))
        if not isinstance(self.dither, OpenLoopSignal) or self.dither.n_u != 1:
            raise DataError(f"dither: expected an open-loop Signal with n_u = 1 such as PRBS(...), received "
                            f"{self.dither!r}")
        u_min, u_max = _check_bounds(1, self.u_min, self.u_max)
        object.__setattr__(self, "u_min", u_min)
        object.__setattr__(self, "u_max", u_max)

    @property
    def n_u(self) -> int:
        """One input: the force on the cart."""
        return 1

    @classmethod
    def for_plant(cls, env: Any, **options: Any) -> "EnergyPumping":
        """The excitation with the pole's ``length`` and ``gravity`` (and force bound) of a cart-pole env."""
        p = getattr(getattr(env, "unwrapped", env), "params", None)
        if p is None or not all(hasattr(p, k) for k in ("length", "gravity", "force_max")):
            raise DataError(f"EnergyPumping.for_plant: expected an idcontrol cart-pole (params with length, "
                            f"gravity, force_max), received {type(getattr(env, 'unwrapped', env)).__name__}")
        options.setdefault("amplitude", float(p.force_max))
        return cls(length=float(p.length), gravity=float(p.gravity), **options)

    def energy_level(self, x: Any) -> float | np.ndarray:
        """The pole's energy level of states ``x`` (..., 4): 0 hanging at rest, 1 upright at rest."""
        x = as_array("x", x)
        theta, omega = x[..., 2], x[..., 3]
        level = 1.0 + 0.5 * ((2.0 / 3.0) * self.length * omega**2 / self.gravity + np.cos(theta) - 1.0)
        return float(level) if np.ndim(level) == 0 else level

    def sample(self, n_steps: int, dt: float, rng: Any = None) -> np.ndarray:
        """Not available: the input depends on the state.  Raises :class:`NeedsStateError`."""
        raise NeedsStateError("EnergyPumping.sample(): the input depends on the pole's energy, hence on the state "
                              "x; use policy(n_steps, dt, rng)(x, k), or pass the excitation to idcontrol.collect")

    def policy(self, n_steps: int, dt: float, rng: Any = None) -> Callable[[Any, int], np.ndarray]:
        """Draw the target levels and the dither once; return ``policy(x, k) -> u`` of shape (1,).

        ``policy.u`` is the dither sequence (n_steps, 1), ``policy.levels`` the target
        level in force at each step (n_steps,).
        """
        n_steps, dt = _check_record(n_steps, dt)
        generator = _as_rng(rng)
        hold = max(1, int(round(self.segment / dt)))
        n_seg = -(-n_steps // hold)
        levels = np.repeat(generator.uniform(self.level_min, self.level_max, size=n_seg), hold)[:n_steps]
        dither = self.dither.sample(n_steps, dt, generator)
        return _EnergyPolicy(self, dither, levels)


def stabilizing_gain(A: Any, B: Any, Q: Any = None, R: Any = None) -> np.ndarray:
    """Discrete-time LQR gain ``K`` (``u = -K x``) from ``control.dlqr``.

    Parameters
    ----------
    A : array-like of shape (n_x, n_x)
        Discrete-time state matrix (for example a linearisation of the plant).
    B : array-like of shape (n_x, n_u)
        Discrete-time input matrix.
    Q : array-like of shape (n_x, n_x) or None
        State weight, default identity.
    R : array-like of shape (n_u, n_u) or None
        Input weight, default identity.

    Returns
    -------
    numpy.ndarray, shape (n_u, n_x)
        The gain; ``A - B K`` has all eigenvalues inside the unit circle.
    """
    A = as_array("A", A, ndim=2)
    n_x = A.shape[0]
    A = as_array("A", A, shape=(n_x, n_x))
    B = as_array("B", B, ndim=2)
    B = as_array("B", B, shape=(n_x, None))
    n_u = B.shape[1]
    Q = np.eye(n_x) if Q is None else as_array("Q", Q, shape=(n_x, n_x))
    R = np.eye(n_u) if R is None else as_array("R", R, shape=(n_u, n_u))
    import control

    K, _, _ = control.dlqr(A, B, Q, R)
    return np.asarray(K, dtype=float).reshape(n_u, n_x)


def closed_loop_excitation(env: Any, dither: Any = None, *, x_eq: Any = None, u_eq: Any = None,
                           Q: Any = None, R: Any = None, eps: float = 1e-6) -> "ClosedLoopExcitation":
    """Closed-loop excitation for an idcontrol plant: LQR on its nominal physics plus a dither.

    The stabilising gain comes from a finite-difference linearisation of the plant's
    own noise-free step (``env.unwrapped.dynamics``) at ``(x_eq, u_eq)`` -- the role a
    rough first-principles model plays on a real rig.  It only has to keep the plant
    near the operating point while the dither excites it; the identified model does
    not inherit it.

    Parameters
    ----------
    env : idcontrol plant (``make_env``)
    dither : OpenLoopSignal, optional
        Default ``PRBS(amplitude=0.3 * u_max, min_hold=3)``.
    x_eq, u_eq : array-like, optional
        Operating point, default zeros.
    Q, R : array-like, optional
        LQR weights, default identity.
    """
    plant = getattr(env, "unwrapped", env)
    if not hasattr(plant, "dynamics"):
        raise DataError(f"env: expected an idcontrol plant with a `dynamics(x, u)` method, received "
                        f"{type(plant).__name__}; build ClosedLoopExcitation(gain=..., dither=...) yourself")
    n_x, n_u = plant.n_x, plant.n_u
    x0 = np.zeros(n_x) if x_eq is None else as_array("x_eq", x_eq, shape=(n_x,))
    u0 = np.zeros(n_u) if u_eq is None else as_array("u_eq", u_eq, shape=(n_u,))
    f0 = plant.dynamics(x0, u0)
    A = np.column_stack([(plant.dynamics(x0 + eps * e, u0) - f0) / eps for e in np.eye(n_x)])
    B = np.column_stack([(plant.dynamics(x0, u0 + eps * e) - f0) / eps for e in np.eye(n_u)])
    if dither is None:
        dither = PRBS(amplitude=float(0.3 * np.max(plant.u_max)), min_hold=3)
    return ClosedLoopExcitation(gain=stabilizing_gain(A, B, Q, R), dither=dither, x_eq=x0, u_eq=u0)


# --------------------------------------------------------------------------------------
# utilities
# --------------------------------------------------------------------------------------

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


# --------------------------------------------------------------------------------------
# registry
# --------------------------------------------------------------------------------------

SIGNALS: dict[str, type[Signal]] = {
    cls.name: cls
    for cls in (Step, PRBS, MLS, ARMA, Sine, SumOfSines, SchroederSweep, SchroederNotes, Chirp,
                UniformRandom, ClosedLoopExcitation, EnergyPumping)
}


def make_signal(name: str, **options: Any) -> Signal:
    """Build a signal from its registry name and options.

    Parameters
    ----------
    name : str
        One of the keys of :data:`SIGNALS`.
    **options
        Fields of that signal class.

    Returns
    -------
    Signal

    Raises
    ------
    UnknownNameError
        For an unknown ``name``; the message lists the valid ones.
    OptionError
        For an option that is not a field of the class; the message names it.
    """
    check_name("signal", name, SIGNALS)
    cls = SIGNALS[name]
    check_options(cls.__name__, options, (f.name for f in dataclasses.fields(cls) if f.init))
    return cls(**options)
