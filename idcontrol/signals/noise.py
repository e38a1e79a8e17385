"""Random open-loop signals: coloured Gaussian noise (:class:`ARMA`) and held uniform noise (:class:`UniformRandom`).

Their randomness comes only from ``rng``; every input channel is drawn independently.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import DataError, ShapeError, as_array, check_int
from .base import OpenLoopSignal

__all__ = ["ARMA", "UniformRandom"]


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
        object.__setattr__(self, "hold", check_int(type(self).__name__, "hold", self.hold, 1, error=DataError))

    def _shape(self, n_steps, dt, rng):
        n_blocks = -(-n_steps // self.hold)
        values = rng.uniform(-1.0, 1.0, size=(n_blocks, self.n_u))
        return np.repeat(values, self.hold, axis=0)[:n_steps]
