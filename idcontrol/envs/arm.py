"""A motor-driven arm lifting a load against gravity: one joint, one measured angle, strongly nonlinear.

The gravity torque of the load is ``m g l sin(angle)``: over the arm's working range
(30 to 150 degrees) the torque that holds it varies from half its peak to its peak and
back, and its slope (the stiffness a linear model sees) changes sign at 90 degrees.  A
linear model fitted on data from the whole range gets both wrong at every angle but one;
a lifting of the measured angle (its sine and cosine) makes the dynamics linear in the
lifted state, apart from the input, which enters additively.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from gymnasium import spaces

from ..errors import DataError
from ..reference import Reference
from ..task import Task, task_preset
from .base import PlantEnv, make_params
from .registry import PlantSpec

_SUBSTEPS = 4       # RK4 steps per sampling period


@dataclass(frozen=True)
class ArmParams:
    """Parameters of the arm.

    Attributes
    ----------
    dt : float
        Sampling period, s.
    inertia : float
        Moment of inertia of the arm and its load about the joint, kg m^2.
    gravity_torque : float
        ``m g l``: the load's weight times its distance to the joint, N m (the torque
        that holds the arm horizontal).
    damping : float
        Viscous friction of the joint, N m s/rad.
    max_torque : float
        The motor torque is clipped to [-max_torque, max_torque], N m.
    stop_low, stop_high : float
        The joint's mechanical stops at ``-stop_low`` and ``+stop_high``, rad (0: hanging
        down; ``inf``: none): the angle is clipped there and the rate set to 0.
    max_steps : int
        Episode length; the episode is truncated after it.
    """

    dt: float = 0.05
    inertia: float = 1.0
    gravity_torque: float = 5.0
    damping: float = 0.5
    max_torque: float = 8.0
    stop_low: float = 0.3
    stop_high: float = 3.0
    max_steps: int = 1000

    def __post_init__(self):
        for name in ("dt", "inertia", "gravity_torque", "max_torque"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"ArmParams.{name}: expected a finite number > 0, received {v!r}")
        for name in ("stop_low", "stop_high"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and v > 0):
                raise ValueError(f"ArmParams.{name}: expected a number > 0 (inf: no stop), received {v!r}")
        if not (isinstance(self.damping, (int, float)) and np.isfinite(self.damping) and self.damping >= 0):
            raise ValueError(f"ArmParams.damping: expected a finite number >= 0, received {self.damping!r}")
        if not (isinstance(self.max_steps, int) and self.max_steps > 0):
            raise ValueError(f"ArmParams.max_steps: expected an int > 0, received {self.max_steps!r}")


def _field(angle, rate, torque, p: ArmParams, sin):
    return rate, (torque - p.gravity_torque * sin(angle) - p.damping * rate) / p.inertia


def arm_dynamics(x, u, p: ArmParams):
    """One step of the true arm, batched over leading axes: RK4 (4 steps) under the held torque, then the stops.

    Returns
    -------
    x_next : ndarray, shape (..., 2)
    flags : dict of bool arrays
        ``torque`` and ``stop``: which limit was active in this step.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    torque = np.clip(u[..., 0], -p.max_torque, p.max_torque)
    q, w = x[..., 0], x[..., 1]
    h = p.dt / _SUBSTEPS
    for _ in range(_SUBSTEPS):
        k1 = _field(q, w, torque, p, np.sin)
        k2 = _field(q + 0.5 * h * k1[0], w + 0.5 * h * k1[1], torque, p, np.sin)
        k3 = _field(q + 0.5 * h * k2[0], w + 0.5 * h * k2[1], torque, p, np.sin)
        k4 = _field(q + h * k3[0], w + h * k3[1], torque, p, np.sin)
        q = q + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        w = w + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    stop = (q < -p.stop_low) | (q > p.stop_high)
    q = np.clip(q, -p.stop_low, p.stop_high)
    w = np.where(stop, 0.0, w)
    flags = {"torque": np.abs(u[..., 0]) > p.max_torque, "stop": stop}
    return np.stack([q, w], axis=-1), flags


def arm_dynamics_casadi(x, u, p: ArmParams, saturate: bool = True):
    """The same step as a CasADi expression of ``x`` (2,) and ``u`` (1,); ``saturate=False`` leaves out the torque
    clip and the stops."""
    import casadi as ca
    torque = u[0]
    if saturate:
        torque = ca.fmin(ca.fmax(torque, -p.max_torque), p.max_torque)
    q, w = x[0], x[1]
    h = p.dt / _SUBSTEPS
    for _ in range(_SUBSTEPS):
        k1 = _field(q, w, torque, p, ca.sin)
        k2 = _field(q + 0.5 * h * k1[0], w + 0.5 * h * k1[1], torque, p, ca.sin)
        k3 = _field(q + 0.5 * h * k2[0], w + 0.5 * h * k2[1], torque, p, ca.sin)
        k4 = _field(q + h * k3[0], w + h * k3[1], torque, p, ca.sin)
        q = q + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        w = w + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
    if saturate:
        stop = ca.logic_or(q < -p.stop_low, q > p.stop_high)
        q = ca.fmin(ca.fmax(q, -p.stop_low), p.stop_high)
        w = ca.if_else(stop, 0.0, w)
    return ca.vertcat(q, w)


class ArmEnv(PlantEnv):
    """A motor-driven arm lifting a load against gravity.

    ## Action Space
    ``Box(-max_torque, max_torque, (1,), float64)``: the motor torque, N m (clipped,
    ``info["clipped"]["torque"]``).

    ## Observation Space
    ``Box(-stop_low, stop_high) x Box(-inf, inf)``, float64:

    | index | observation | unit |
    |-------|-------------|------|
    | 0     | angle       | rad, 0 hanging down |
    | 1     | rate        | rad/s |

    With ``observe=("angle",)`` the observation is the angle alone (an encoder); the true
    state stays in ``info["state"]``.

    ## Dynamics
    ``inertia * angle'' = torque - gravity_torque * sin(angle) - damping * angle'``, four
    RK4 steps per period of 0.05 s under the held torque; at the mechanical stops
    (``-stop_low``, ``stop_high``) the angle is clipped and the rate set to 0
    (``info["clipped"]["stop"]``).

    ## Reward
    ``-|angle - pi/2|`` per step.

    ## Starting State
    Hanging at rest with a seeded perturbation of up to 0.05 rad and 0.05 rad/s, or
    ``reset(options={"state": [angle, rate]})``.

    ## Episode End
    Never terminated; truncated after ``max_steps`` (1000) steps.
    """

    params_class = ArmParams
    state_names = ("angle", "rate")
    input_names = ("torque",)
    plant_name = "arm"
    velocities = {"angle": "rate"}
    limit_fields = ("max_torque", "stop_low", "stop_high")

    def __init__(self, *, process_noise=0.0, measurement_noise=0.0, noise_seed=None, render_mode=None, observe=None,
                 **params):
        super().__init__(make_params(ArmParams, "make_env('arm')", params), process_noise=process_noise,
                         measurement_noise=measurement_noise, noise_seed=noise_seed, render_mode=render_mode,
                         observe=observe)
        p = self.params
        self.action_space = spaces.Box(-p.max_torque, p.max_torque, shape=(1,), dtype=np.float64)
        self.observation_space = spaces.Box(np.array([-p.stop_low, -np.inf]), np.array([p.stop_high, np.inf]),
                                            dtype=np.float64)

    _dynamics = staticmethod(arm_dynamics)
    _casadi_dynamics = staticmethod(arm_dynamics_casadi)

    def _reset_state(self, rng):
        return rng.uniform(-0.05, 0.05, size=2)

    def _reward(self, x, u):
        return -abs(x[0] - math.pi / 2)

    def _draw(self, r):
        cx, cy, length = r.width / 2, r.height / 2, 0.4 * min(r.width, r.height)
        q = self.state[0]
        r.clear()
        r.line((cx, cy), (cx + length * math.sin(q), cy + length * math.cos(q)), (40, 40, 160), 6)
        return r.frame()


# --- task preset ---------------------------------------------------------------------------------

@task_preset
def arm_tracking_task(low_deg: float = 30.0, high_deg: float = 150.0, period: float = 6.0, *,
                      bound_deg: float = 140.0, max_torque: float = 8.0, horizon: int = 30, Q=None, R=None) -> Task:
    """The arm follows a sinusoid between ``low_deg`` and ``high_deg``, and must not pass ``bound_deg``.

    * Reference: ``angle(t)`` from ``low_deg`` (at t = 0, at rest) up to ``high_deg`` and
      back every ``period`` s, with its rate.  The arm's working range, where the
      gravity torque's slope changes sign (at 90 degrees).
    * Bound: the angle at most ``bound_deg`` (140 degrees, soft): below the reference's
      peak, so the bound is active near every peak -- a controller must hold the arm at
      the bound, and a model that misjudges the torque there overshoots it.
    * Weights: ``Q = diag(10, 0)`` (the angle; the rate is free), ``R = 0.01``: a
      tracking error of 0.1 rad costs as much as 3 N m of torque.
    * Horizon: 30 steps (1.5 s, a quarter of the period).

    Start (``x0``): at rest at ``low_deg``, on the reference.
    """
    if not (0.0 < low_deg < high_deg < 170.0):
        raise DataError(f"arm_tracking_task: expected 0 < low_deg < high_deg < 170 degrees, received "
                        f"{low_deg!r}, {high_deg!r}")
    if not low_deg < bound_deg:
        raise DataError(f"arm_tracking_task: bound_deg: expected above low_deg = {low_deg}, received {bound_deg!r}")
    centre, amplitude = math.radians(0.5 * (low_deg + high_deg)), math.radians(0.5 * (high_deg - low_deg))
    reference = Reference.sines([centre, 0.0], [amplitude, 0.0], period, phase=[-math.pi / 2, 0.0], rates={0: 1})
    return Task(x_ref=reference.at(0.0), Q=np.diag([10.0, 0.0]) if Q is None else Q,
                R=np.array([[0.01]]) if R is None else R, u_min=[-max_torque], u_max=[max_torque],
                x_max=[math.radians(bound_deg), np.inf], horizon=horizon, reference=reference, name="arm_tracking",
                x0=[math.radians(low_deg), 0.0])


#: the arm's registry entry (registered in :mod:`idcontrol.envs`)
PLANT = PlantSpec(
    name="arm", env_class=ArmEnv, gym_id="idcontrol/Arm-v0",
    description="motor-driven arm lifting a load against gravity, one joint, dt = 0.05 s",
    tasks={"arm_tracking": arm_tracking_task}, default_task="arm_tracking",
    # the half-range a task allows, per state
    state_scales=(math.pi / 2, 5.0),
    # stable hanging down: open-loop torque steps swing the arm over its range (the stops catch it)
    signal_options={"prbs": {"amplitude": 8.0, "min_hold": 5}},
)
