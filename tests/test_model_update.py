"""Every controller takes a new model or reference in place (``Controller.update_model``,
``set_reference``): the result equals a controller built afresh, with the same solver."""

from __future__ import annotations

import numpy as np
import pytest
from _data import record_cart_prbs

import idcontrol as ic
from idcontrol.control import make_controller

TIGHT = dict(eps_abs=1e-9, eps_rel=1e-9, max_iter=100000, warm_start=False)


@pytest.fixture(scope="module")
def cart_data():
    return record_cart_prbs(0, n_steps=400)


def test_koopman_mpc_update_in_place_equals_a_rebuild(pendulum_data):
    """The condensed QP is re-condensed for the new lifted model and written into the same OSQP problem."""
    task = ic.control.pendulum_task()
    # DMDc: a lifted model (z = x) whose Riccati equation is well conditioned.  (An EDMDc lift here
    # has a closed-loop mode at 0.999996 and a terminal weight of condition 2e10: two correct Riccati
    # solvers then differ by percents, and so would the inputs.)
    a, b = ic.identify("dmdc", pendulum_data.segment(0, 200)), ic.identify("dmdc", pendulum_data.segment(150, 400))
    ctrl = make_controller("koopman_mpc", a, task, **TIGHT)
    solver = ctrl.solver
    x = np.array([0.2, 0.0, 0.08, -0.1])
    u_a = ctrl.act(x)
    assert ctrl.update_model(b) and ctrl.solver is solver and ctrl.n_model_updates == 1
    u_b = ctrl.act(x)
    assert np.all(np.abs(u_b) < task.u_max)      # not saturated: the clip would hide a difference
    np.testing.assert_allclose(u_b, make_controller("koopman_mpc", b, task, **TIGHT).act(x), atol=1e-6)
    assert not np.allclose(u_a, u_b, atol=1e-3)
    assert ctrl.set_reference([0.5, 0.0, 0.0, 0.0]) and ctrl.solver is solver
    fresh = make_controller("koopman_mpc", b, task.with_(x_ref=[0.5, 0.0, 0.0, 0.0]), **TIGHT)
    u_r = ctrl.act(x)
    assert np.all(np.abs(u_r) < task.u_max) and not np.allclose(u_r, u_b, atol=1e-3)
    np.testing.assert_allclose(u_r, fresh.act(x), atol=1e-6)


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
    u = ctrl.act(x)
    assert np.all(np.abs(u) < task.u_max) and not np.allclose(u, make_controller("lqr", a, task).act(x), atol=1e-3)
    np.testing.assert_allclose(u, make_controller("lqr", b, task).act(x), rtol=1e-7)


def test_mpc_update_model_and_set_reference_equal_a_rebuild():
    task = ic.control.pendulum_task()
    a, b = ic.identify("true", plant="pendulum"), ic.identify("true", plant=ic.make_env("pendulum", length=1.5))
    ctrl = make_controller("mpc", a, task, **TIGHT)
    solver = ctrl.solver
    x = np.array([0.2, 0.0, 0.08, -0.1])
    u_a = ctrl.act(x)
    assert ctrl.update_model(b) and ctrl.solver is solver
    u_b = ctrl.act(x)
    assert np.all(np.abs(u_b) < task.u_max) and not np.allclose(u_a, u_b, atol=1e-3)
    np.testing.assert_allclose(u_b, make_controller("mpc", b, task, **TIGHT).act(x), atol=1e-6)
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


def test_relinearizing_mpc_follows_the_new_model():
    """With relinearize=True the linearisations along the plan come from the model in use."""
    task = ic.control.pendulum_task()
    a, b = ic.identify("true", plant="pendulum"), ic.identify("true", plant=ic.make_env("pendulum", length=1.5))
    x0 = np.array([0.0, 0.0, 0.15, 0.0])        # tilted, and the input not saturated
    ctrl = make_controller("mpc", a, task, relinearize=True, **TIGHT)
    fresh = make_controller("mpc", b, task, relinearize=True, **TIGHT)
    ctrl.act(x0)
    assert ctrl.update_model(b)
    ctrl.reset()
    env_a, env_b = ic.make_env("pendulum"), ic.make_env("pendulum")
    xa, _ = env_a.reset(options={"state": x0})
    xb, _ = env_b.reset(options={"state": x0})
    for _ in range(5):     # from the second step on the QP holds linearisations along the previous plan
        ua, ub = ctrl.act(xa), fresh.act(xb)
        assert np.all(np.abs(ub) < task.u_max)
        np.testing.assert_allclose(ua, ub, atol=1e-6)
        xa, *_ = env_a.step(ua)
        xb, *_ = env_b.step(ub)
