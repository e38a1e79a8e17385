"""Binary excitation: :class:`PRBS` (a random telegraph signal) and :class:`MLS` (a maximum-length sequence).

Both take exactly the two values ``offset - amplitude`` and ``offset + amplitude``: the
largest power for a given peak (a peak factor of 1).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import ClassVar

import numpy as np

from ..errors import DataError, check_fraction, check_int
from .base import OpenLoopSignal

__all__ = ["PRBS", "MLS"]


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
        where = type(self).__name__
        object.__setattr__(self, "min_hold", check_int(where, "min_hold", self.min_hold, 1, error=DataError))
        p = check_fraction(where, "switch_prob", self.switch_prob, 0.0, 1.0, error=DataError)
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
        where = type(self).__name__
        if self.nbits is not None:
            nbits = check_int(where, "nbits", self.nbits, 2, error=DataError)
            if nbits > 32:
                raise DataError(f"{where}: nbits: expected an int in [2, 32], received {nbits}")
            object.__setattr__(self, "nbits", nbits)
        object.__setattr__(self, "hold", check_int(where, "hold", self.hold, 1, error=DataError))

    def resolved_nbits(self, n_steps: int) -> int:
        """Register length used for a record of ``n_steps`` steps."""
        if self.nbits is not None:
            return self.nbits
        n_bits_needed = -(-check_int("MLS.resolved_nbits", "n_steps", n_steps, 1, error=DataError) // self.hold)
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
