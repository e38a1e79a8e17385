"""Conditions a real system has, applied to the plant of a closed-loop run.

* :class:`Disturbance` -- a process disturbance on the input or the state (a step, an
  impulse, white noise), seeded by the run's seed;
* :class:`ParameterChange` -- an idcontrol plant whose physical parameters change at a
  given step of every episode;
* :class:`ReferenceSchedule` -- a piecewise-constant reference handed to the controller
  when it changes, the cost taken about the reference in force at each step.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from ..errors import DataError, ShapeError, as_array, check_int, check_options

__all__ = ["Disturbance", "ParameterChange", "ReferenceSchedule"]


@dataclass(frozen=True)
class Disturbance:
    """A process disturbance, seeded by the run's seed.

    Attributes
    ----------
    kind : {"step", "impulse", "white"}
        ``step``: ``magnitude`` from ``start`` on; ``impulse``: ``magnitude`` during the
        single step at ``start``; ``white``: Gaussian with standard deviation
        ``magnitude`` at every step from ``start`` on.
    magnitude : float or array-like
        Size, in the units of the target (N for an input, state units for a state).
    start : float
        Time at which the disturbance begins, s.
    target : {"input", "state"}
        ``input``: added to the applied input before the plant's own limits (a push on
        the cart, works on any plant); ``state``: added to the state after the step
        (idcontrol plants only).
    index : int or None
        Which input/state component; ``None`` for all.
    """

    kind: str = "step"
    magnitude: Any = 1.0
    start: float = 0.0
    target: str = "input"
    index: int | None = None

    def __post_init__(self):
        if self.kind not in ("step", "impulse", "white"):
            raise DataError(f"Disturbance.kind: expected 'step', 'impulse' or 'white', received {self.kind!r}")
        if self.target not in ("input", "state"):
            raise DataError(f"Disturbance.target: expected 'input' or 'state', received {self.target!r}")
        as_array("Disturbance.magnitude", self.magnitude)

    def value(self, k: int, dt: float, n: int, rng: np.random.Generator) -> np.ndarray:
        t = k * dt
        mag = np.broadcast_to(np.asarray(self.magnitude, dtype=float), (n,)).copy()
        if self.index is not None:
            mask = np.zeros(n)
            mask[self.index] = 1.0
            mag = mag * mask
        if self.kind == "white":
            return mag * rng.standard_normal(n) if t >= self.start - 1e-12 else np.zeros(n)
        if self.kind == "impulse":
            return mag if abs(t - self.start) < dt / 2 else np.zeros(n)
        return mag if t >= self.start - 1e-12 else np.zeros(n)


class ParameterChange(gym.Wrapper):
    """An idcontrol plant whose parameters change at step ``at_step`` of every episode.

    The transition from step ``at_step`` to ``at_step + 1`` is the first made with the
    new parameters; :meth:`reset` restores the original ones.

    Parameters
    ----------
    env : idcontrol plant (``make_env``)
    at_step : int
        Step index of the change (``t = at_step * dt``).
    changes : dict
        Parameter name -> new value, e.g. ``{"masspole": 0.2, "length": 1.5}``.
    """

    def __init__(self, env, at_step: int, changes: dict):
        super().__init__(env)
        plant = env.unwrapped
        if not hasattr(plant, "params") or not dataclasses.is_dataclass(plant.params):
            raise DataError(f"ParameterChange: expected an idcontrol plant (make_env) with a params dataclass, "
                            f"received {type(plant).__name__}")
        at_step = check_int("ParameterChange", "at_step", at_step, 0, error=DataError)
        check_options("ParameterChange", changes, [f.name for f in dataclasses.fields(plant.params)])
        self.at_step = int(at_step)
        self.before = plant.params
        self.after = dataclasses.replace(plant.params, **changes)   # validated by the params class
        self.changes = dict(changes)
        self._k = 0

    @property
    def dt(self) -> float:
        return float(self.env.unwrapped.dt)

    def reset(self, **kwargs):
        self.env.unwrapped.params = self.before
        self._k = 0
        return self.env.reset(**kwargs)

    def step(self, action):
        if self._k == self.at_step:
            self.env.unwrapped.params = self.after
        self._k += 1
        return self.env.step(action)


@dataclass(frozen=True)
class ReferenceSchedule:
    """A piecewise-constant reference: ``refs[i]`` from ``times[i]`` (s) on.

    Passed to :func:`run_closed_loop` as ``reference=``: the controller is given the new
    reference (``set_reference``) at each switch, and the cost is taken about the
    reference in force at each step.

    Attributes
    ----------
    times : tuple of float
        Switching times, s, increasing, ``times[0] == 0``.
    refs : tuple of tuple
        One reference state per switching time.
    """

    times: tuple
    refs: tuple

    def __post_init__(self):
        times = tuple(float(t) for t in self.times)
        refs = tuple(tuple(float(v) for v in r) for r in self.refs)
        if not times or times[0] != 0.0 or any(b <= a for a, b in zip(times, times[1:])):
            raise DataError(f"ReferenceSchedule.times: expected increasing times starting at 0, received {times}")
        if len(refs) != len(times) or len({len(r) for r in refs}) != 1:
            raise ShapeError(f"ReferenceSchedule.refs: expected {len(times)} references of one length, "
                             f"received {len(refs)} of lengths {sorted({len(r) for r in refs})}")
        object.__setattr__(self, "times", times)
        object.__setattr__(self, "refs", refs)

    @classmethod
    def shuttle(cls, x_a, x_b, period: float, t_end: float) -> "ReferenceSchedule":
        """Alternate between ``x_a`` and ``x_b`` every ``period`` seconds until ``t_end``."""
        n = max(1, int(np.ceil(t_end / period)))
        return cls(times=tuple(i * period for i in range(n)), refs=tuple(x_a if i % 2 == 0 else x_b for i in range(n)))

    def at(self, t: float) -> np.ndarray:
        """The reference in force at time ``t`` (s), shape (n_x,)."""
        i = int(np.searchsorted(self.times, t + 1e-9, side="right")) - 1
        return np.array(self.refs[max(i, 0)])
