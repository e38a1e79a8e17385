"""Every controller takes a new model or reference in place (``Controller.update_model``,
``set_reference``): the result equals a controller built afresh, with the same solver."""

from __future__ import annotations

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.control import make_controller

TIGHT = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=100000, warm_start=False)


@pytest.fixture(scope="module")
def cart_data():
    env = ic.make_env("cart")
    return ic.collect(env, ic.signals.PRBS(amplitude=10.0), n_steps=400, seed=0)


def test_koopman_mpc_update_in_place_equals_a_rebuild(cart_data):
    """The condensed QP is re-condensed for the new lifted model and written into the same OSQP problem."""
    task = ic.control.cart_task()
    a = ic.identify("edmdc", cart_data.segment(0, 200), observables="polynomial")
    b = ic.identify("edmdc", cart_data.segment(150, 400), observables="polynomial")
    ctrl = make_controller("koopman_mpc", a, task, **TIGHT)
    solver = ctrl.solver
    x = np.array([20.0, 2.0])
    u_a = ctrl.act(x)
    assert ctrl.update_model(b) and ctrl.solver is solver and ctrl.n_model_updates == 1
    u_b = ctrl.act(x)
    np.testing.assert_allclose(u_b, make_controller("koopman_mpc", b, task, **TIGHT).act(x), atol=1e-6)
    assert not np.allclose(u_a, u_b, atol=1e-4)
    assert ctrl.set_reference([25.0, 0.0]) and ctrl.solver is solver
    fresh = make_controller("koopman_mpc", b, task.with_(x_ref=[25.0, 0.0]), **TIGHT)
    np.testing.assert_allclose(ctrl.act(x), fresh.act(x), atol=1e-6)


def test_koopman_mpc_refuses_another_lift_dimension(cart_data):
    task = ic.control.cart_task()
    ctrl = make_controller("koopman_mpc", ic.identify("edmdc", cart_data, observables="polynomial"), task)
    other = ic.identify("edmdc", cart_data, observables="state")
    x_s = ctrl.x_s.copy()
    assert not ctrl.update_model(other) and ctrl.n_refused_updates == 1
    assert ctrl.model.n_z != other.n_z and np.array_equal(ctrl.x_s, x_s)
    assert np.all(np.isfinite(ctrl.act([10.0, 0.0])))


def test_lqr_update_model_gives_the_new_models_gain():
    import control
    task = ic.control.pendulum_task()
    a, b = ic.identify("true", plant="pendulum"), ic.identify("true", plant=ic.make_env("pendulum", length=1.5))
    ctrl = make_controller("lqr", a, task)
    assert ctrl.update_model(b)
    A, B = b.linearize(ctrl.x_s, ctrl.u_s)
    K, _, _ = control.dlqr(A, B, task.Q, task.R)
    np.testing.assert_allclose(ctrl.K, K, rtol=1e-7)
    x = np.array([0.1, 0.0, 0.05, 0.0])
    np.testing.assert_allclose(ctrl.act(x), make_controller("lqr", b, task).act(x), rtol=1e-7)


def test_mpc_update_model_and_set_reference_equal_a_rebuild():
    task = ic.control.pendulum_task()
    a, b = ic.identify("true", plant="pendulum"), ic.identify("true", plant=ic.make_env("pendulum", length=1.5))
    ctrl = make_controller("mpc", a, task, **TIGHT)
    solver = ctrl.solver
    x = np.array([0.2, 0.0, 0.08, -0.1])
    assert ctrl.update_model(b) and ctrl.solver is solver
    np.testing.assert_allclose(ctrl.act(x), make_controller("mpc", b, task, **TIGHT).act(x), atol=1e-6)
    np.testing.assert_allclose(ctrl.P, make_controller("mpc", b, task).P, rtol=1e-8)
    assert ctrl.set_reference([0.5, 0.0, 0.0, 0.0]) and ctrl.solver is solver
    fresh = make_controller("mpc", b, task.with_(x_ref=[0.5, 0.0, 0.0, 0.0]), **TIGHT)
    np.testing.assert_allclose(ctrl.act(x), fresh.act(x), atol=1e-6)


def test_nmpc_takes_new_coefficients_only_when_parametric():
    """With fixed coefficients the NLP has no room for another model; with parametric=True the
    refit's coefficients go into the same solver's parameter vector."""
    task = ic.control.pendulum_task().with_(horizon=10)
    a = ic.identify("true", plant="pendulum")
    A, B = a.linearize(np.zeros(4), np.zeros(1))
    A2, B2 = ic.identify("true", plant=ic.make_env("pendulum", length=1.5)).linearize(np.zeros(4), np.zeros(1))
    lin_a, lin_b = ic.LinearModel(A, B, dt=a.dt), ic.LinearModel(A2, B2, dt=a.dt)
    fixed = make_controller("nmpc", lin_a, task)
    assert not fixed.update_model(lin_b) and fixed.family.n_theta == 0
    ctrl = make_controller("nmpc", lin_a, task, parametric=True, tol=1e-9, warm_start=False)
    solver = ctrl.solver
    x = np.array([0.1, 0.0, 0.06, 0.0])
    assert ctrl.family.n_theta == 20 and ctrl.update_model(lin_b) and ctrl.solver is solver
    fresh = make_controller("nmpc", lin_b, task, tol=1e-9, warm_start=False)
    np.testing.assert_allclose(ctrl.act(x), fresh.act(x), atol=1e-6)
