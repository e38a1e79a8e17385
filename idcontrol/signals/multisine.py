"""Multisines: :class:`SumOfSines` and the low-peak-factor :class:`SchroederSweep` (with :class:`SchroederNotes`).

A multisine excites exactly the frequencies it lists, with a power set per frequency;
the phases decide its peak factor (:func:`idcontrol.signals.peak_factor`).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..errors import (
    DataError,
    IncompatibleError,
    OptionError,
    ShapeError,
    as_array,
    check_int,
    check_name,
    check_positive,
)
from .base import OpenLoopSignal, _check_nyquist, _per_input, _vector

__all__ = ["SumOfSines", "SchroederSweep", "SchroederNotes"]


def _phase_row(t: np.ndarray, frequencies: np.ndarray, phases: np.ndarray) -> np.ndarray:
    """``2 pi f_i t + phi_ij``, shape ``(n_steps, n_components, n_u)``."""
    return 2.0 * np.pi * t[:, None, None] * frequencies[None, :, None] + phases[None, :, :]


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
        where = type(self).__name__
        object.__setattr__(self, "n_harmonics", check_int(where, "n_harmonics", self.n_harmonics, 1, error=DataError))
        object.__setattr__(self, "power", _per_input("power", self.power, self.n_u, nonnegative=True))
        if self.period is not None and self.frequency is not None:
            raise IncompatibleError(f"period, frequency: give at most one of them (T = 1 / frequency), received "
                                    f"period={self.period!r}, frequency={self.frequency!r}")
        if self.period is not None:
            object.__setattr__(self, "period", check_positive(where, "period", self.period, error=DataError))
        if self.frequency is not None:
            object.__setattr__(self, "frequency", check_positive(where, "frequency", self.frequency, error=DataError))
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
