"""Inverted pendulum on a cart (cart-pole) with a continuous force."""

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


@dataclass(frozen=True)
class PendulumParams:
    """Parameters of the cart-pole.

    Attributes
    ----------
    dt : float
        Sampling period, s (explicit Euler step, as Gymnasium's CartPole).
    masscart, masspole : float
        Masses of the cart and of the pole, kg.
    length : float
        Distance from the pivot to the pole's centre of mass (half the pole length), m.
    gravity : float
        m/s^2.
    force_max : float
        The force is clipped to [-force_max, force_max], N.
    x_threshold : float
        The episode terminates when |cart position| > x_threshold, m.
    theta_threshold : float
        The episode terminates when |pole angle| > theta_threshold, rad (24 degrees).
    reset_noise : float
        Reset draws every state uniformly from [-reset_noise, reset_noise].
    max_steps : int
        Episode length; the episode is truncated after it.
    """

    dt: float = 0.02
    masscart: float = 1.0
    masspole: float = 0.1
    length: float = 1.0
    gravity: float = 9.81
    force_max: float = 10.0
    x_threshold: float = 3.0
    theta_threshold: float = math.radians(24.0)
    reset_noise: float = 0.05
    max_steps: int = 500

    def __post_init__(self):
        for name in ("dt", "masscart", "masspole", "length", "gravity", "force_max", "x_threshold",
                     "theta_threshold"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise ValueError(f"PendulumParams.{name}: expected a finite number > 0, received {v!r}")
        if not (isinstance(self.reset_noise, (int, float)) and self.reset_noise >= 0):
            raise ValueError(f"PendulumParams.reset_noise: expected a number >= 0, received {self.reset_noise!r}")
        if not (isinstance(self.max_steps, int) and self.max_steps > 0):
            raise ValueError(f"PendulumParams.max_steps: expected an int > 0, received {self.max_steps!r}")


def _accelerations(x_dot, theta, theta_dot, force, p: PendulumParams, sin, cos):
    # Gymnasium CartPole's equations (Florian 2007), written once for numpy and CasADi.
    total_mass = p.masscart + p.masspole
    polemass_length = p.masspole * p.length
    s, c = sin(theta), cos(theta)
    temp = (force + polemass_length * theta_dot**2 * s) / total_mass
    theta_acc = (p.gravity * s - c * temp) / (p.length * (4.0 / 3.0 - p.masspole * c**2 / total_mass))
    x_acc = temp - polemass_length * theta_acc * c / total_mass
    return x_acc, theta_acc


def pendulum_dynamics(x, u, p: PendulumParams):
    """One explicit-Euler step of the cart-pole, batched over leading axes.

    State [x, x_dot, theta, theta_dot] (m, m/s, rad, rad/s), theta = 0 upright.
    Returns ``(x_next, flags)`` with ``flags["force"]`` true where the force was clipped.
    """
    x = np.asarray(x, dtype=float)
    u = np.asarray(u, dtype=float)
    force = np.clip(u[..., 0], -p.force_max, p.force_max)
    pos, pos_dot, theta, theta_dot = (x[..., i] for i in range(4))
    x_acc, theta_acc = _accelerations(pos_dot, theta, theta_dot, force, p, np.sin, np.cos)
    x_next = np.stack([pos + p.dt * pos_dot, pos_dot + p.dt * x_acc,
                       theta + p.dt * theta_dot, theta_dot + p.dt * theta_acc], axis=-1)
    return x_next, {"force": np.abs(u[..., 0]) > p.force_max}


def pendulum_dynamics_casadi(x, u, p: PendulumParams, saturate: bool = True):
    """The same step as a CasADi expression of symbolic ``x`` (4,) and ``u`` (1,)."""
    import casadi as ca
    force = u[0]
    if saturate:
        force = ca.fmin(ca.fmax(force, -p.force_max), p.force_max)
    x_acc, theta_acc = _accelerations(x[1], x[2], x[3], force, p, ca.sin, ca.cos)
    return ca.vertcat(x[0] + p.dt * x[1], x[1] + p.dt * x_acc, x[2] + p.dt * x[3], x[3] + p.dt * theta_acc)


class PendulumEnv(PlantEnv):
    """Inverted pendulum on a cart, pushed by a continuous force.

    ## Action Space
    ``Box(-force_max, force_max, (1,), float64)``: horizontal force on the cart, N.

    ## Observation Space
    ``Box(-inf, inf, (4,), float64)``:

    | index | observation          | unit  |
    |-------|----------------------|-------|
    | 0     | cart position        | m     |
    | 1     | cart velocity        | m/s   |
    | 2     | pole angle (0 = up)  | rad   |
    | 3     | pole angular velocity| rad/s |

    With ``observe=("x", "theta")`` (the encoders of a real rig) the observation is
    the cart position and the pole angle only; the true state stays in ``info["state"]``.

    ## Dynamics
    Gymnasium CartPole's equations with a continuous, clipped force, explicit Euler
    with dt = 0.02 s; masses, length and gravity configurable (model mismatch).

    ## Reward
    +1 for every step, including the terminating one.

    ## Starting State
    Every state uniform in [-0.05, 0.05] (``reset_noise``), seeded; or
    ``reset(options={"state": [...]})``.

    ## Episode End
    Terminated when |x| > x_threshold (3 m) or |theta| > theta_threshold (24 degrees);
    truncated after ``max_steps`` (500) steps.
    """

    params_class = PendulumParams
    state_names = ("x", "x_dot", "theta", "theta_dot")
    input_names = ("force",)
    plant_name = "pendulum"
    velocities = {"x": "x_dot", "theta": "theta_dot"}

    def __init__(self, *, process_noise=0.0, measurement_noise=0.0, noise_seed=None,
                 render_mode=None, observe=None, **params):
        super().__init__(make_params(PendulumParams, "make_env('pendulum')", params),
                         process_noise=process_noise, measurement_noise=measurement_noise,
                         noise_seed=noise_seed, render_mode=render_mode, observe=observe)
        p = self.params
        self.action_space = spaces.Box(-p.force_max, p.force_max, shape=(1,), dtype=np.float64)
        self.observation_space = spaces.Box(-np.inf, np.inf, shape=(4,), dtype=np.float64)

    _dynamics = staticmethod(pendulum_dynamics)
    _casadi_dynamics = staticmethod(pendulum_dynamics_casadi)
    limit_fields = ("force_max",)

    def _reset_state(self, rng):
        a = self.params.reset_noise
        return rng.uniform(-a, a, size=4)

    def _terminated(self, x):
        p = self.params
        return bool(abs(x[0]) > p.x_threshold or abs(x[2]) > p.theta_threshold)

    def _reward(self, x, u):
        return 1.0

    def _draw(self, r):
        p = self.params
        scale = (r.width - 40) / (2 * (p.x_threshold + 0.5))
        cx, cy = r.width / 2 + self.state[0] * scale, 300
        r.clear()
        r.line((20, cy), (r.width - 20, cy), (0, 0, 0))
        for b in (-p.x_threshold, p.x_threshold):
            r.line((r.width / 2 + b * scale, cy - 20), (r.width / 2 + b * scale, cy), (200, 0, 0), 3)
        r.rect(cx - 25, cy - 15, 50, 30, (40, 40, 160))
        tip = (cx + 2 * p.length * scale * math.sin(self.state[2]), cy - 2 * p.length * scale * math.cos(self.state[2]))
        r.line((cx, cy), tip, (200, 130, 60), 6)
        return r.frame()


# --- task presets ------------------------------------------------------------------------------

@task_preset
def pendulum_task(x_target: float = 1.0, *, x_limit: float = 3.0, theta_limit_deg: float = 24.0,
                  margin: float = 0.9, max_force: float = 10.0, horizon: int = 40, Q=None, R=None) -> Task:
    """Keep the pole upright while the cart moves to ``x_target``.

    * Start (``x0``): the pole at 0.1 rad, the cart at rest at 0.
    * Bounds: ``|force| <= max_force`` (N); the cart position and the pole angle are
      bounded at ``margin`` (90 %) of the plant's termination thresholds (3 m, 24
      degrees), so a soft-constraint violation is visible before the episode ends.
    * Weights: ``Q = diag(10, 1, 10, 1)`` (cart position in m, angle in rad),
      ``R = 0.1``: fast enough to reach 1 m well within 5 s while the pole leans
      only a few degrees.
    * Horizon: 40 steps = 0.8 s at dt = 0.02 s, longer than the unstable pole's time
      constant (about 0.3 s); the Riccati terminal cost covers the rest.
    """
    if not (0 < margin <= 1):
        raise DataError(f"pendulum_task: margin: expected 0 < margin <= 1, received {margin!r}")
    x_hi = margin * x_limit
    th_hi = margin * math.radians(theta_limit_deg)
    if not abs(x_target) <= x_hi:
        raise DataError(f"pendulum_task: x_target: expected |x_target| <= {x_hi:g} m, received {x_target!r}")
    return Task(
        x_ref=[x_target, 0.0, 0.0, 0.0],
        Q=np.diag([10.0, 1.0, 10.0, 1.0]) if Q is None else Q,
        R=np.array([[0.1]]) if R is None else R,
        u_min=[-max_force], u_max=[max_force],
        x_min=[-x_hi, -np.inf, -th_hi, -np.inf], x_max=[x_hi, np.inf, th_hi, np.inf],
        horizon=horizon, name="pendulum", x0=[0.0, 0.0, 0.1, 0.0],
    )


@task_preset(extends=pendulum_task)
def pendulum_hard_task(x_target: float = 2.5, **options) -> Task:
    """The pendulum task where the constraints and the nonlinearity matter.

    Start (``x0``): the pole at 0.3 rad (17 degrees, 70 % of the
    termination angle), the cart at rest at 0; target ``x = 2.5`` m, 0.2 m inside the
    2.7 m position bound; ``Q = diag(50, 1, 10, 1)``, ``R = 0.01``, horizon 40 (0.8 s);
    the other settings are those of :func:`pendulum_task`.  The optimal manoeuvre
    saturates the force and leans the pole to 20-21 degrees, against the 21.6-degree
    bound and far outside the few degrees of closed-loop identification data.

    Measured (NMPC, 250 steps, models from 2 x 500 closed-loop-excited samples, cost
    ratio to NMPC on the true model): linear models (DMDc 1.014) and SINDYc with its
    default degree-2 library (1.014) plan through the angle bound (5 violating
    steps); EDMDc with its sin/cos observables (1.001) and SINDYc with a
    trigonometric library (1.001) keep inside it; the naive MLP costs 1.034.  Near
    upright (the ``pendulum`` preset) every one of them is within 1e-4 of the oracle.
    """
    options.setdefault("Q", np.diag([50.0, 1.0, 10.0, 1.0]))
    options.setdefault("R", np.array([[0.01]]))
    task = pendulum_task(x_target, **options)
    return task.with_(name="pendulum_hard", x0=[0.0, 0.0, 0.3, 0.0])


@task_preset(extends=pendulum_task, fixes=("x_target",))
def pendulum_tracking_task(amplitude: float = 0.5, period: float = 2.0, *, horizon: int = 100, **options) -> Task:
    """Keep the pole up while the cart follows ``x = amplitude cos(2 pi t / period)``.

    Like safe-control-gym's cart-pole tracking task: the cart position (and its
    velocity) follow a sinusoid, the pole angle and rate are held at 0.  Start
    ``x0 = (amplitude, 0, 0, 0)``, on the reference.
    The weights and bounds are those of :func:`pendulum_task`
    (``Q = diag(10, 1, 10, 1)``, ``R = 0.1``, position 2.7 m, angle 21.6 degrees).

    * Reference: 0.5 m at a period of 2 s, fast enough that the cart mass matters:
      at 3 s a cart mass 30 % too high costs only 4 % more than the oracle.
    * Horizon: 100 steps (2 s, one period).  The oracle must be close to optimal for
      its verdict to mean anything: at a 0.8 s horizon a model with a wrong cart mass
      can beat the true model; at 2 s doubling the horizon changes the oracle's cost
      by less than 0.2 % (MPC and NMPC, 200 steps; the benchmark's horizon checks
      report the figure).

    Other keyword options go to :func:`pendulum_task`.
    """
    base = pendulum_task(0.0, horizon=horizon, **options)
    reference = Reference.sines([0.0, 0.0, 0.0, 0.0], [amplitude, 0.0, 0.0, 0.0], period,
                                phase=[np.pi / 2, 0.0, 0.0, 0.0], rates={0: 1})
    return base.with_(x_ref=reference.at(0.0), reference=reference, name="pendulum_tracking",
                      x0=[amplitude, 0.0, 0.0, 0.0])


#: the cart-pole's registry entry (registered in :mod:`idcontrol.envs`)
PLANT = PlantSpec(
    name="pendulum", env_class=PendulumEnv, gym_id="idcontrol/InvertedPendulum-v0",
    description="inverted pendulum on a cart, continuous force, dt = 0.02 s",
    tasks={"pendulum": pendulum_task, "pendulum_hard": pendulum_hard_task,
           "pendulum_tracking": pendulum_tracking_task}, default_task="pendulum_hard",
    # the half-range a task allows, per state
    state_scales=(3.0, 2.0, 0.42, 2.0),
    # closed loop on the (unstable) pendulum: the signal is a dither on a stabilising feedback
    signal_options={"prbs": {"amplitude": 3.0, "min_hold": 3}}, closed_loop_excitation=True,
)
