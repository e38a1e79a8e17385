"""Deterministic open-loop waveforms: :class:`Step`, :class:`Sine` and :class:`Chirp`.

Each ignores ``rng`` and gives every input channel the same waveform (scaled by its
own amplitude), so for identifying a plant with several inputs use a random signal
(:mod:`idcontrol.signals.binary`, :mod:`idcontrol.signals.noise`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import DataError, check_finite, check_name, check_positive
from .base import OpenLoopSignal, _check_nyquist

__all__ = ["Step", "Sine", "Chirp"]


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
        object.__setattr__(self, "step_time", check_positive(type(self).__name__, "step_time", self.step_time,
                                                             allow_zero=True, error=DataError))

    def _shape(self, n_steps, dt, rng):
        # tolerance so that e.g. step_time = 0.3, dt = 0.1 steps at k = 3 despite rounding
        k_step = math.ceil(self.step_time / dt - 1e-9)
        w = np.zeros((n_steps, self.n_u))
        w[k_step:] = 1.0
        return w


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
        where = type(self).__name__
        object.__setattr__(self, "frequency", check_positive(where, "frequency", self.frequency, allow_zero=True,
                                                             error=DataError))
        object.__setattr__(self, "phase", check_finite(where, "phase", self.phase, error=DataError))

    def _shape(self, n_steps, dt, rng):
        _check_nyquist("frequency", self.frequency, dt)
        t = np.arange(n_steps) * dt
        w = np.sin(2.0 * np.pi * self.frequency * t + self.phase)
        return np.repeat(w[:, None], self.n_u, axis=1)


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
        where = type(self).__name__
        zero_ok = self.method not in ("logarithmic", "hyperbolic")
        for field in ("f0", "f1"):
            object.__setattr__(self, field, check_positive(where, field, getattr(self, field), allow_zero=zero_ok,
                                                           error=DataError))
        if self.duration is not None:
            object.__setattr__(self, "duration", check_positive(where, "duration", self.duration, error=DataError))

    def _shape(self, n_steps, dt, rng):
        from scipy.signal import chirp

        _check_nyquist("f0" if self.f0 >= self.f1 else "f1", max(self.f0, self.f1), dt)
        duration = n_steps * dt if self.duration is None else self.duration
        t = np.arange(n_steps) * dt
        w = chirp(np.mod(t, duration), f0=self.f0, t1=duration, f1=self.f1, method=self.method)
        return np.repeat(w[:, None], self.n_u, axis=1)
