"""The cart of the course notes: a frictionless double integrator between two walls."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from ..errors import DataError
from ..reference import Reference
from ..task import Task, task_preset
from .base import PlantEnv, make_params
from .registry import PlantSpec


@dataclass(frozen=True)
class CartParams:
    """Parameters of the cart.

    Attributes
    ----------
    dt : float
        Sampling period, s (the input is held constant over it).
    mass : float
        Cart mass, kg (the notes' cart has 1, so the acceleration equals the force).
    max_force : float
        The force is clipped to [-max_force, max_force], N.
    max_speed : float
        The velocity is clipped to [-max_speed, max_speed], m/s.
    max_position : float
        Walls at +-max_position, m: the position is clipped there and the velocity set to 0.
    goal_position : float
        Target position of the cart task, m.
    max_steps : int
        Episode length; the episode is truncated after it.
    """

    dt: float = 1.0 / 30.0
    mass: float = 1.0
    max_force: float = 10.0
    max_speed: float = 10.0
    max_position: float = 30.0
    goal_position: float = 29.0
    max_steps: int = 500

    def __post_init__(self):
        for name in ("dt", "mass", "max_force", "max_speed", "max_position"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"CartParams.{name}: expected a finite number > 0, received {v!r}")
        if not abs(self.goal_position) <= self.max_position:
            raise ValueError(f"CartParams.goal_position: expected |goal| <= max_position={self.max_position}, "
                             f"received {self.goal_position!r}")
        if not (isinstance(self.max_steps, int) and self.max_steps > 0):
            raise ValueError(f"CartParams.max_steps: expected an int > 0, received {self.max_steps!r}")


def cart_dynamics(x, u, p: CartParams):
    """One step of the true cart, batched over leading axes.

    The double integrator is discretised exactly under zero-order hold
    (position += v dt + a dt^2 / 2, v += a dt), then the speed limit and the walls
    are applied.

    Returns
    -------
    x_next : ndarray, shape (..., 2)
    flags : dict of bool arrays
        ``force``, ``speed`` and ``wall``: which limit was active in this step.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    force = np.clip(u[..., 0], -p.max_force, p.max_force)
    a = force / p.mass
    pos, vel = x[..., 0], x[..., 1]
    pos_next = pos + vel * p.dt + 0.5 * a * p.dt**2
    vel_next = vel + a * p.dt
    speed_hit = np.abs(vel_next) > p.max_speed
    vel_next = np.clip(vel_next, -p.max_speed, p.max_speed)
    wall_hit = np.abs(pos_next) > p.max_position
    pos_next = np.clip(pos_next, -p.max_position, p.max_position)
    vel_next = np.where(wall_hit, 0.0, vel_next)
    flags = {"force": np.abs(u[..., 0]) > p.max_force, "speed": speed_hit, "wall": wall_hit}
    return np.stack([pos_next, vel_next], axis=-1), flags


def cart_dynamics_casadi(x, u, p: CartParams, saturate: bool = True):
    """The same step as a CasADi expression of symbolic ``x`` (2,) and ``u`` (1,).

    With ``saturate=False`` the force clip, speed limit and walls are left out (the
    smooth dynamics that a controller with the task's bounds sees).
    """
    import casadi as ca
    force = u[0]
    if saturate:
        force = ca.fmin(ca.fmax(force, -p.max_force), p.max_force)
    a = force / p.mass
    pos_next = x[0] + x[1] * p.dt + 0.5 * a * p.dt**2
    vel_next = x[1] + a * p.dt
    if saturate:
        vel_next = ca.fmin(ca.fmax(vel_next, -p.max_speed), p.max_speed)
        wall = ca.fabs(pos_next) > p.max_position
        pos_next = ca.fmin(ca.fmax(pos_next, -p.max_position), p.max_position)
        vel_next = ca.if_else(wall, 0.0, vel_next)
    return ca.vertcat(pos_next, vel_next)


class CartEnv(PlantEnv):
    """Cart on a frictionless track: a double integrator with force and speed limits.

    ## Action Space
    ``Box(-max_force, max_force, (1,), float64)``: the force on the cart, N.  Larger
    values are clipped (reported in ``info["clipped"]["force"]``).

    ## Observation Space
    ``Box(-inf, inf, (2,), float64)``:

    | index | observation | unit |
    |-------|-------------|------|
    | 0     | position    | m    |
    | 1     | velocity    | m/s  |

    The observation equals the state unless ``measurement_noise`` is set; with
    ``observe=("position",)`` it is the position alone (the true state stays in
    ``info["state"]``).

    ## Dynamics
    Exact zero-order-hold discretisation of x'' = F / m with dt = 1/30 s; the speed is
    clipped to +-max_speed and at the walls (+-max_position) the position is clipped
    and the velocity set to 0 (``info["clipped"]["speed"]``/``["wall"]``).

    ## Reward
    ``-|position - goal_position| / max_position`` per step.

    ## Starting State
    At rest at 0, or ``reset(options={"state": [p, v]})``.

    ## Episode End
    Never terminated; truncated after ``max_steps`` (500) steps.
    """

    params_class = CartParams
    state_names = ("position", "velocity")
    input_names = ("force",)
    plant_name = "cart"
    velocities = {"position": "velocity"}

    def __init__(self, *, process_noise=0.0, measurement_noise=0.0, noise_seed=None,
                 render_mode=None, observe=None, **params):
        super().__init__(make_params(CartParams, "make_env('cart')", params),
                         process_noise=process_noise, measurement_noise=measurement_noise,
                         noise_seed=noise_seed, render_mode=render_mode, observe=observe)
        p = self.params
        self.action_space = spaces.Box(-p.max_force, p.max_force, shape=(1,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)

    _dynamics = staticmethod(cart_dynamics)
    _casadi_dynamics = staticmethod(cart_dynamics_casadi)
    limit_fields = ("max_force", "max_speed", "max_position")
    # The exact ZOH step of the double integrator is linear: linear controllers skip linearising.
    linear_without_limits = True

    def _reset_state(self, rng):
        return np.zeros(2)

    def _reward(self, x, u):
        return -abs(x[0] - self.params.goal_position) / self.params.max_position

    def _draw(self, r):
        p = self.params
        scale = (r.width - 40) / (2 * p.max_position)
        cx = r.width / 2 + self.state[0] * scale
        r.clear()
        r.line((20, 300), (r.width - 20, 300), (0, 0, 0))
        for wall in (-p.max_position, p.max_position):
            r.line((r.width / 2 + wall * scale, 240), (r.width / 2 + wall * scale, 300), (200, 0, 0), 4)
        goal_x = r.width / 2 + p.goal_position * scale
        r.line((goal_x, 260), (goal_x, 300), (0, 150, 0), 2)
        r.rect(cx - 15, 280, 30, 20, (40, 40, 160))
        return r.frame()


# --- task presets ------------------------------------------------------------------------------

@task_preset
def cart_task(goal_position: float = 29.0, max_position: float = 30.0, *, wall_margin: float = 0.25,
              max_force: float = 10.0, max_speed: float | None = None, horizon: int = 45, Q=None, R=None) -> Task:
    """The cart from rest at 0 to ``goal_position`` without touching the wall.

    * Start (``x0``): at rest at 0.

    * Bounds: ``|force| <= max_force`` (the plant's clip, N).  The position must stay
      strictly below the wall: ``x_max[0] = max_position - wall_margin`` (29.75 m by
      default; the same on the other side), so that touching the wall (where the plant
      clips the position and zeroes the velocity) is a violation with room to spare for
      the tolerance of a QP solver and a small model error.  The speed is not bounded
      unless ``max_speed`` is given: the plant clips it at 10 m/s itself, a controller
      that plans through the clip only over-estimates its braking distance (the safe
      side), and a speed bound that is active over a long cruise makes the QP
      degenerate (OSQP needs 10x the iterations, Koopman MPC hits its cap).
    * Weights: ``Q = diag(1, 0.01)``, ``R = 0.001``: position error dominates and the
      force is cheap (10 N cost as much as 0.3 m of error), so the manoeuvre is nearly
      time-optimal and limited by the input bound, not by the weights.  That is the
      regime where constraints matter: the saturated LQR with these weights brakes too
      late and hits the wall, MPC does not.
    * Horizon: 45 steps = 1.5 s at dt = 1/30 s.  Braking from the speed limit at full
      force takes 1 s (30 steps, 5 m); the horizon must see the whole braking manoeuvre
      with some margin or the controller discovers the wall too late.
    """
    if not (np.isfinite(max_position) and max_position > 0):
        raise DataError(f"cart_task: max_position: expected a finite number > 0, received {max_position!r}")
    if not (0 < wall_margin < max_position):
        raise DataError(f"cart_task: wall_margin: expected 0 < wall_margin < max_position, received {wall_margin!r}")
    x_hi = max_position - wall_margin
    if not abs(goal_position) <= x_hi:
        raise DataError(f"cart_task: goal_position: expected |goal| <= max_position - wall_margin = {x_hi}, "
                        f"received {goal_position!r}")
    v_hi = np.inf if max_speed is None else float(max_speed)
    return Task(
        x_ref=[goal_position, 0.0],
        Q=np.diag([1.0, 0.01]) if Q is None else Q,
        R=np.array([[0.001]]) if R is None else R,
        u_min=[-max_force], u_max=[max_force],
        x_min=[-x_hi, -v_hi], x_max=[x_hi, v_hi],
        horizon=horizon, name="cart", x0=[0.0, 0.0],
    )


@task_preset(extends=cart_task, fixes=("goal_position",))
def cart_tracking_task(amplitude: float = 2.5, period: float = 5.5, *, horizon: int = 60, **options) -> Task:
    """The cart follows ``x_ref(t) = amplitude cos(2 pi t / period)`` (and its velocity), from rest at ``amplitude``.

    A tracking task that can see a model error: the reference needs at most
    ``amplitude (2 pi / period)^2`` = 3.3 N of force (mass 1 kg) against the 10 N bound,
    so the input does not saturate and the feed-forward the controller computes from
    its model decides the cost -- a wrong mass is a wrong feed-forward at every step
    (on the ``cart`` task any model with the right sign gives the same bang-bang input).
    The start ``x0 = (amplitude, 0)`` is on the reference.

    * Weights: ``Q = diag(1, 0.1)``, ``R = 0.01``: a tracking error of 0.1 m costs as
      much as 1 N of force.
    * Bounds: those of :func:`cart_task` (force 10 N, position 0.25 m inside the walls).
    * Horizon: 60 steps (2 s, a third of the period) of reference preview.

    Other keyword options go to :func:`cart_task` (``Q``, ``R``, ``max_force``, ...).
    """
    options.setdefault("Q", np.diag([1.0, 0.1]))
    options.setdefault("R", np.array([[0.01]]))
    base = cart_task(0.0, horizon=horizon, **options)
    reference = Reference.sines([0.0, 0.0], [amplitude, 0.0], period, phase=[np.pi / 2, 0.0], rates={0: 1})
    return base.with_(x_ref=reference.at(0.0), reference=reference, name="cart_tracking",
                      x0=[amplitude, 0.0])


#: the cart's registry entry (registered in :mod:`idcontrol.envs`)
PLANT = PlantSpec(
    name="cart", env_class=CartEnv, gym_id="idcontrol/Cart-v0",
    description="frictionless double integrator between walls, dt = 1/30 s",
    tasks={"cart": cart_task, "cart_tracking": cart_tracking_task}, default_task="cart",
    # the half-range a task allows, per state
    state_scales=(30.0, 10.0),
    # open loop on the (stable) cart
    signal_options={"prbs": {"amplitude": 10.0}},
)
