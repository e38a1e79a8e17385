"""Offset-free MPC and NMPC: a constant disturbance or a model mismatch leaves no steady-state offset.

Each case runs the same controller with and without ``offset_free=True`` (and an estimator
of the input disturbance), so a test fails if the disturbance model or the target
calculation stops working: without it the offset is centimetres, with it below 5 mm.
"""

import warnings

import gymnasium as gym
import numpy as np
import pytest

import idcontrol as ic
from idcontrol.closed_loop import Disturbance
from idcontrol.errors import IncompatibleError


def _final_offset(env, model, task, controller, n_steps, *, offset_free, disturbance=None, estimator="kf"):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ctrl = ic.make_controller(controller, model, task, offset_free=offset_free)
        est = ic.make_estimator(estimator, model, disturbance="input") if offset_free else None
        res = ic.run_closed_loop(env, ctrl, task, n_steps=n_steps, disturbance=disturbance, estimator=est)
    assert not res.terminated
    return abs(res.x[-1, 0] - task.x_ref[0]), res


def test_cart_mpc_under_a_constant_push():
    env = ic.make_env("cart")
    model = ic.identify("true", plant="cart")
    task = ic.control.cart_task()
    push = Disturbance(kind="step", magnitude=1.0, target="input")
    plain, _ = _final_offset(env, model, task, "mpc", 400, offset_free=False, disturbance=push)
    free, res = _final_offset(env, model, task, "mpc", 400, offset_free=True, disturbance=push)
    assert plain > 0.02                      # measured 3.7 cm: the target ignores the push
    assert free < 0.005                      # measured 4e-14 m
    assert np.all(np.abs(res.u) <= 10.0 + 1e-12)


@pytest.mark.slow
def test_pendulum_nmpc_under_a_constant_push():
    env = ic.make_env("pendulum")
    model = ic.identify("true", plant="pendulum")
    task = ic.control.pendulum_task()
    push = Disturbance(kind="step", magnitude=0.3, target="input")
    plain, _ = _final_offset(env, model, task, "nmpc", 400, offset_free=False, disturbance=push, estimator="ekf")
    free, res = _final_offset(env, model, task, "nmpc", 400, offset_free=True, disturbance=push, estimator="ekf")
    assert plain > 0.02                      # measured 3.4 cm
    assert free < 0.005
    assert res.metrics.n_fallbacks == 0


class SpringOnASlope(gym.Env):
    """A plant of our own that no identified linear model gets right at the target.

    A unit mass on a hardening spring, with damping and a slope:
    x'' = u - 2 x - 3 x^3 - 0.5 x' - 0.4, semi-implicit Euler at dt = 0.05 s, |u| <= 5.
    A linear model fitted around the origin has the wrong static gain at x = 0.5 m.
    """

    dt = 0.05

    def __init__(self):
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
        self.action_space = gym.spaces.Box(-5.0, 5.0, shape=(1,), dtype=np.float64)
        self.state = np.zeros(2)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        self.state = np.zeros(2)
        return self.state.copy(), {}

    def step(self, action):
        u = float(np.clip(action, -5.0, 5.0)[0])
        x, v = self.state
        acc = u - 2.0 * x - 3.0 * x**3 - 0.5 * v - 0.4
        v = v + self.dt * acc
        self.state = np.array([x + self.dt * v, v])
        return self.state.copy(), 0.0, False, False, {}


def test_identified_linear_model_on_a_mismatched_plant_of_our_own():
    env = SpringOnASlope()
    data = [ic.collect(env, ic.signals.PRBS(amplitude=2.0, min_hold=10), n_steps=400, seed=s) for s in range(2)]
    model = ic.identify("dmdc", data)
    task = ic.Task(x_ref=[0.5, 0.0], Q=[10.0, 1.0], R=[[0.01]], u_min=[-5.0], u_max=[5.0], horizon=30,
                   tracked=np.array([True, False]))
    plain, _ = _final_offset(env, model, task, "mpc", 300, offset_free=False)
    free, _ = _final_offset(env, model, task, "mpc", 300, offset_free=True)
    assert plain > 0.01                      # measured 1.8 cm: DMDc has no affine term for the slope
    assert free < 0.005                      # measured 8e-12 m
    lqr_free, _ = _final_offset(env, model, task, "lqr", 300, offset_free=True)
    assert lqr_free < 0.005


def test_offset_free_needs_an_estimator_of_the_input_disturbance():
    model = ic.identify("true", plant="cart")
    task = ic.control.cart_task()
    ctrl = ic.make_controller("mpc", model, task, offset_free=True)
    with pytest.raises(IncompatibleError, match="disturbance='input'"):
        ic.run_closed_loop(ic.make_env("cart"), ctrl, task, n_steps=5)
    with pytest.raises(IncompatibleError, match="disturbance='input'"):
        ic.run_closed_loop(ic.make_env("cart"), ctrl, task, n_steps=5, estimator=ic.make_estimator("kf", model))


def test_offset_free_refuses_a_lifted_model_and_a_non_bool():
    env = ic.make_env("cart")
    dmdc = ic.identify("dmdc", ic.collect(env, ic.signals.PRBS(amplitude=5.0), n_steps=200, seed=0))
    with pytest.raises(IncompatibleError, match="lifted recursion"):
        ic.make_controller("koopman_mpc", dmdc, ic.control.cart_task(), offset_free=True)
    with pytest.raises(TypeError, match="offset_free"):
        ic.make_controller("mpc", dmdc, ic.control.cart_task(), offset_free="yes")
