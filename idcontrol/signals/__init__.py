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

The package holds one concept per module: :mod:`.base` (:class:`Signal`,
:class:`OpenLoopSignal` and their checks), :mod:`.waveforms` (step, sine, chirp),
:mod:`.binary` (PRBS, MLS), :mod:`.multisine` (sum of sines, Schroeder), :mod:`.noise`
(ARMA, uniform), :mod:`.feedback` (closed-loop excitation, energy pumping, the
stabilising gain) and :mod:`.metrics` (power, peak factor); this module holds the
registry.
"""

from __future__ import annotations

import dataclasses
from typing import Any

from ..errors import check_name, check_options
from .base import NeedsStateError, OpenLoopSignal, Signal
from .binary import MLS, PRBS
from .feedback import (
    ClosedLoopExcitation,
    DifferenceObserver,
    EnergyPumping,
    LinearObserver,
    OutputFeedback,
    closed_loop_excitation,
    stabilizing_gain,
)
from .metrics import peak_factor, signal_power
from .multisine import SchroederNotes, SchroederSweep, SumOfSines
from .noise import ARMA, UniformRandom
from .waveforms import Chirp, Sine, Step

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
    "OutputFeedback",
    "LinearObserver",
    "DifferenceObserver",
    "EnergyPumping",
    "NeedsStateError",
    "SIGNALS",
    "make_signal",
    "stabilizing_gain",
    "closed_loop_excitation",
    "peak_factor",
    "signal_power",
]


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
