"""Toys of the tests: the identifier and the controller test_extending.py registers, and a foreign plant."""

from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from idcontrol.control.base import Controller, Plan
from idcontrol.models import LinearModel


def fit_toy_lstsq(data, **options):
    """x+ = A x + B u by least squares on all transitions (no masking, no options)."""
    if options:
        raise TypeError(f"fit_toy_lstsq got unknown option(s) {sorted(options)}")
    X, U, Y = data.x[:-1], data.u, data.x[1:]
    theta, *_ = np.linalg.lstsq(np.hstack([X, U]), Y, rcond=None)
    n_x = X.shape[1]
    return LinearModel(theta[:n_x].T, theta[n_x:].T, dt=data.dt)


@dataclass(frozen=True)
class ToyPDOptions:
    kp: float = 1.0
    kd: float = 2.0


class ToyPD(Controller):
    """u = -kp (x0 - x_ref0) - kd x1, saturated by the base class."""

    name = "toy_pd"
    Options = ToyPDOptions

    def _setup(self):
        pass

    def _solve(self, x):
        u = np.array([-self.options.kp * (x[0] - self.task.x_ref[0]) - self.options.kd * x[1]])
        return Plan(u=u[None, :], x=None, status="solved", success=True)


def fit_toy_ridge(data, alpha: float = 0.0):
    """x+ = A x + B u by ridge regression on all transitions; one option, in its signature."""
    X, U, Y = data.x[:-1], data.u, data.x[1:]
    Z = np.hstack([X, U])
    theta = np.linalg.solve(Z.T @ Z + alpha * np.eye(Z.shape[1]), Z.T @ Y)
    n_x = X.shape[1]
    return LinearModel(theta[:n_x].T, theta[n_x:].T, dt=data.dt)


class ForeignCartPole(gym.Env):
    """A cart-pole written for the tests, not an idcontrol plant: what a user brings.

    Gymnasium's CartPole equations (Barto, Sutton and Anderson 1983; a pole of half-length
    0.5 m and 0.1 kg on a 1 kg cart) with a continuous force ``|u| <= 10`` N, explicit Euler
    at dt = 0.02 s, and what a linear model fitted to random inputs does not know: viscous
    friction on the cart (0.4 N s/m) and at the pivot (0.005 N m s/rad), a track that slopes
    (0.4 N pulling the cart back) and a pole whose angle sensor reads ``bend`` (default
    0.01 rad) off its balance point (a bent pole): the pole balances at ``theta = bend``.
    The observation is the state ``(x, x_dot, theta, theta_dot)`` as measured; an episode
    ends when ``|theta| > 12`` degrees or ``|x| > 2.4`` m.  The start is uniform in ``+-0.05``
    per state (``options={"state": ...}`` sets it).
    """

    metadata = {"render_modes": []}
    dt = 0.02

    def __init__(self, max_steps: int = 500, bend: float = 0.01):
        high = np.array([4.8, np.inf, 0.42, np.inf])
        self.observation_space = gym.spaces.Box(-high, high, dtype=np.float64)
        self.action_space = gym.spaces.Box(-10.0, 10.0, shape=(1,), dtype=np.float64)
        self.max_steps, self.bend = max_steps, float(bend)
        self.state = np.zeros(4)
        self._k = 0

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        state = (options or {}).get("state")
        self.state = self.np_random.uniform(-0.05, 0.05, 4) if state is None else np.array(state, dtype=float)
        self._k = 0
        return self.state.copy(), {}

    def step(self, action):
        force = float(np.clip(np.asarray(action, dtype=float).reshape(-1)[0], -10.0, 10.0)) - 0.4
        x, x_dot, theta, theta_dot = self.state
        g, m_c, m_p, half = 9.8, 1.0, 0.1, 0.5
        total = m_c + m_p
        phi = theta - self.bend                      # the pole's own angle from its balance point
        cos, sin = np.cos(phi), np.sin(phi)
        temp = (force - 0.4 * x_dot + m_p * half * theta_dot**2 * sin) / total
        theta_acc = (g * sin - cos * temp - 0.005 * theta_dot / (m_p * half)) / (
            half * (4.0 / 3.0 - m_p * cos**2 / total))
        x_acc = temp - m_p * half * theta_acc * cos / total
        self.state = np.array([x + self.dt * x_dot, x_dot + self.dt * x_acc, theta + self.dt * theta_dot,
                               theta_dot + self.dt * theta_acc])
        self._k += 1
        terminated = bool(abs(self.state[2]) > np.radians(12.0) or abs(self.state[0]) > 2.4)
        return self.state.copy(), 1.0, terminated, bool(self._k >= self.max_steps and not terminated), {}


class ToyDirect(ToyPD):
    """The PD law registered as a controller built directly from data (``direct = True``, as DeePC and SPC):
    the report tests mark its rows "direct" by this class attribute alone."""

    name = "toy_direct"
    direct = True
