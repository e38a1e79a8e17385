"""Swing-up of the cart-pole: the same physics as ``pendulum``, started hanging down.

Near upright the cart-pole is nearly linear and every identified model controls it
about equally well; a swing-up from hanging down crosses the whole nonlinearity of
the pole (the angle covers the circle), so it is the task where the identification
method decides between success and failure.

This file holds the plant (:class:`SwingUpEnv`), its parameters, the success rule of a
swing-up (:class:`UprightRule`, carried by the task preset as ``success_rule`` so that
:func:`idcontrol.closed_loop.compute_metrics` needs no knowledge of the plant) and the
task preset :func:`swingup_task`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import DataError, as_array
from ..task import Task, task_preset
from .pendulum import PendulumEnv, PendulumParams
from .registry import PlantSpec

__all__ = ["SwingUpParams", "SwingUpEnv", "UprightRule", "RuledTask", "swingup_task", "wrap_angle", "PLANT"]


@dataclass(frozen=True)
class SwingUpParams(PendulumParams):
    """Parameters of the swing-up cart-pole: :class:`PendulumParams` with other defaults.

    The physics (``dt``, masses, ``length``, ``gravity``, ``force_max``) and the track
    (``x_threshold``) are those of ``pendulum``.  ``theta_threshold`` is kept for a
    common parameter set but is never a reason to terminate here.

    Attributes
    ----------
    reset_noise : float
        Reset draws every state uniformly from ``[-reset_noise, reset_noise]`` about the
        hanging rest state ``(0, 0, pi, 0)`` (default 0.01).
    max_steps : int
        Episode length, steps (default 500 = 10 s).
    """

    reset_noise: float = 0.01
    max_steps: int = 500


def wrap_angle(theta):
    """Angle wrapped to ``[-pi, pi)``: the distance to upright on the circle, rad."""
    return (np.asarray(theta, dtype=float) + math.pi) % (2.0 * math.pi) - math.pi


class SwingUpEnv(PendulumEnv):
    """Cart-pole to be swung up from hanging down, pushed by a continuous force.

    ## Action Space
    ``Box(-force_max, force_max, (1,), float64)``: horizontal force on the cart, N.

    ## Observation Space
    ``Box(-inf, inf, (4,), float64)``: cart position (m), cart velocity (m/s), pole
    angle (rad, 0 = upright, pi = hanging; **continuous**, not wrapped: a pole that
    went over the top once reads 2 pi when upright again), pole angular velocity (rad/s).

    ## Dynamics
    Those of ``pendulum`` (:func:`~idcontrol.envs.pendulum.pendulum_dynamics`, explicit
    Euler, dt = 0.02 s); the oracle ``identify("true", plant="pendulum_swingup")`` is
    the same function.

    ## Reward
    ``cos(theta)``: +1 upright, -1 hanging.

    ## Starting State
    Hanging at rest, ``(0, 0, pi, 0)``, plus a seeded perturbation uniform in
    ``[-reset_noise, reset_noise]`` (0.01) on every state; or
    ``reset(options={"state": [...]})``.

    ## Episode End
    Terminated only when the cart leaves the track, ``|x| > x_threshold`` (3 m); the
    angle never terminates.  Truncated after ``max_steps`` (500) steps.
    """

    params_class = SwingUpParams
    plant_name = "pendulum_swingup"

    def _reset_state(self, rng):
        a = self.params.reset_noise
        return np.array([0.0, 0.0, math.pi, 0.0]) + rng.uniform(-a, a, size=4)

    def _terminated(self, x):
        return bool(abs(x[0]) > self.params.x_threshold)

    def _reward(self, x, u):
        return float(math.cos(x[2]))


# --- the success rule of a swing-up ---------------------------------------------------------------

@dataclass(frozen=True)
class UprightRule:
    """Success of a swing-up: the pole upright by ``deadline`` and staying up to the end.

    Upright at step k means ``|wrap(x_k[angle_index])| <= angle_tol`` (the angle
    wrapped to ``[-pi, pi)``, so 2 pi counts as upright) and
    ``|x_k[rate_index]| <= rate_tol``.  The *time to upright* is the first time from
    which every later recorded state (to the end of the run) is upright.

    Attributes
    ----------
    angle_index, rate_index : int
        Components of the state that are the pole angle (rad, 0 upright) and its rate.
    angle_tol : float
        rad (default 0.1).
    rate_tol : float
        rad/s (default 0.5).
    deadline : float
        The time to upright must be at most this, s.
    """

    angle_index: int = 2
    rate_index: int = 3
    angle_tol: float = 0.1
    rate_tol: float = 0.5
    deadline: float = 5.0

    def __post_init__(self):
        for name in ("angle_index", "rate_index"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 0:
                raise DataError(f"UprightRule.{name}: expected an int >= 0, received {v!r}")
        for name in ("angle_tol", "rate_tol", "deadline"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not np.isfinite(v) or v <= 0:
                raise DataError(f"UprightRule.{name}: expected a finite number > 0, received {v!r}")

    def upright(self, x) -> np.ndarray:
        """Boolean mask, shape (n,), of the states ``x`` (n, n_x) that are upright."""
        x = as_array("x", x, ndim=2)
        n_x = x.shape[1]
        if max(self.angle_index, self.rate_index) >= n_x:
            raise DataError(f"UprightRule: angle_index={self.angle_index}, rate_index={self.rate_index}: expected "
                            f"indices < n_x = {n_x}, received states of shape {x.shape}")
        return ((np.abs(wrap_angle(x[:, self.angle_index])) <= self.angle_tol)
                & (np.abs(x[:, self.rate_index]) <= self.rate_tol))

    def time_to_upright(self, x, dt: float) -> float | None:
        """First time (s) from which every state of ``x`` (n, n_x), row k at ``k * dt``, is upright.

        None when the last state is not upright (the pole is down, or fell again).
        """
        up = self.upright(x)
        if up.size == 0 or not up[-1]:
            return None
        down = np.flatnonzero(~up)
        return float((down[-1] + 1) * dt) if down.size else 0.0

    def passed(self, x, dt: float) -> bool:
        """True when :meth:`time_to_upright` exists and is at most ``deadline``."""
        t = self.time_to_upright(x, dt)
        return t is not None and t <= self.deadline + 1e-9


@dataclass(frozen=True, eq=False)
class RuledTask(Task):
    """A :class:`~idcontrol.task.Task` that also states when a run has succeeded.

    Attributes
    ----------
    success_rule : UprightRule or None
        Read by :func:`idcontrol.closed_loop.compute_metrics`: a run succeeds only if
        the rule passes, and the metrics report its ``time_to_upright``.  Any object
        with ``time_to_upright(x, dt)`` and ``passed(x, dt)`` works.
    """

    success_rule: Any = None

    def __post_init__(self):
        super().__post_init__()
        rule = self.success_rule
        if rule is not None and not (callable(getattr(rule, "time_to_upright", None))
                                     and callable(getattr(rule, "passed", None))):
            raise DataError(f"Task.success_rule: expected None or an object with time_to_upright(x, dt) and "
                            f"passed(x, dt) (e.g. UprightRule), received {type(rule).__name__}")


# --- task preset -----------------------------------------------------------------------------------

@task_preset
def swingup_task(*, x_limit: float = 3.0, margin: float = 0.8, max_force: float = 10.0, horizon: int = 120,
                 deadline: float = 5.0, angle_tol: float = 0.1, rate_tol: float = 0.5, Q=None, R=None) -> RuledTask:
    """Swing the pole up from hanging at rest and balance it upright with the cart at 0.

    * Start (``x0``): hanging at rest, ``(0, 0, pi, 0)``.
    * Reference: upright at rest at ``x = 0``.  The cost is on the continuous angle, so
      from pi either way round is equally far.
    * Bounds: ``|force| <= max_force`` (10 N); the cart within ``margin`` (80 %) of the
      3 m track limit (2.4 m, soft), so the termination limit is never the constraint.
    * Weights: ``Q = diag(1, 0.1, 10, 0.1)``, ``R = 0.01``: the angle dominates; the
      cart returns to 0 once the pole is up.
    * Success (:class:`UprightRule`): upright (wrapped angle within 0.1 rad, angular
      velocity within 0.5 rad/s) within ``deadline`` (5 s) and staying up to the end
      of the run (run it for 7 s, 350 steps, so that staying up means something);
      ``metrics.time_to_upright`` is when it got there.
    * Horizon: in steps of the controller's model.  The 10 N force on the 1.1 kg
      cart-pole needs about two swings to bring the 2 m pole up; NMPC must see about
      2.4 s ahead: 120 steps at the plant's 0.02 s (the default), or 60 steps of a
      model composed over 2 plant steps (:func:`idcontrol.models.composed.compose`).
      Measured with NMPC on the true model (IPOPT, ``max_iter=1000`` -- the cold first
      solve from hanging takes about 200 iterations, then 1-2 a step), seeds 0-2:
      upright after 3.2 s (120 x 0.02 s), 3.3 s (60 x 0.04 s), 3.45 s (40 x 0.06 s),
      3.8 s (30 x 0.08 s); 30 x 0.1 s does not swing up.
    """
    if not (0 < margin <= 1):
        raise DataError(f"swingup_task: margin: expected 0 < margin <= 1, received {margin!r}")
    x_hi = margin * x_limit
    return RuledTask(
        x_ref=[0.0, 0.0, 0.0, 0.0],
        Q=np.diag([1.0, 0.1, 10.0, 0.1]) if Q is None else Q,
        R=np.array([[0.01]]) if R is None else R,
        u_min=[-max_force], u_max=[max_force],
        x_min=[-x_hi, -np.inf, -np.inf, -np.inf], x_max=[x_hi, np.inf, np.inf, np.inf],
        horizon=horizon, name="pendulum_swingup", x0=[0.0, 0.0, math.pi, 0.0],
        success_rule=UprightRule(angle_tol=angle_tol, rate_tol=rate_tol, deadline=deadline),
    )


#: the swing-up cart-pole's registry entry (registered in :mod:`idcontrol.envs`)
PLANT = PlantSpec(
    name="pendulum_swingup", env_class=SwingUpEnv, gym_id="idcontrol/CartPoleSwingUp-v0",
    description="cart-pole swing-up from hanging down, continuous angle, dt = 0.02 s",
    tasks={"pendulum_swingup": swingup_task}, default_task="pendulum_swingup",
    # the half-range a task allows, per state (the angle covers the circle)
    state_scales=(2.4, 3.0, math.pi, 6.0),
    # stable about hanging, so excitation is applied in open loop; a PRBS only shakes the pole about
    # hanging (and lets the cart drift), signals.EnergyPumping covers the circle
    signal_options={"prbs": {"amplitude": 2.0, "min_hold": 5}}, closed_loop_excitation=False,
)
