"""Koopman MPC: condensed linear MPC in the lifted space of a DMDc/EDMDc model."""

from __future__ import annotations

import numpy as np
import pytest
from _rollout import rollout  # tests/_rollout.py: the controller tests' own minimal loop

import idcontrol as ic
from idcontrol.control import Task, cart_task, make_controller
from idcontrol.control.riccati import RiccatiWarning
from idcontrol.errors import IncompatibleError
from idcontrol.models import LiftedLinearModel
from idcontrol.models.interop import IdentityLifted

TIGHT = dict(eps_abs=1e-10, eps_rel=1e-10, polishing=True, max_iter=200000)


class PolyLift(LiftedLinearModel):
    """Test lifting z = [x, x_0^2, ..., 1]: a constant observable (eigenvalue 1, uncontrollable)."""

    name = "poly_lift"

    def _lift(self, x):
        return np.hstack([x, x[:, :1] ** 2, np.ones((x.shape[0], 1))])

    def _casadi_lift(self, x):
        import casadi as ca
        return ca.vertcat(x, x[0] ** 2, 1.0)


def _fit_poly_lift(traj):
    """EDMDc by hand for PolyLift: least squares of z+ on (z, u) over the data."""
    X, U, Y = traj.transitions()
    model = PolyLift(np.eye(4), np.zeros((4, 1)), np.eye(2, 4), dt=traj.dt, n_x=2, n_u=1)
    Z, Zp = model.lift(X), model.lift(Y)
    AB = np.linalg.lstsq(np.hstack([Z, U]), Zp[:, :3], rcond=None)[0].T
    AB = np.vstack([AB, [0.0, 0.0, 0.0, 1.0, 0.0]])      # the constant stays 1, exactly
    return PolyLift(AB[:, :4], AB[:, 4:], np.eye(2, 4), dt=traj.dt, n_x=2, n_u=1)


@pytest.mark.parametrize("seed", range(6))
def test_unconstrained_koopman_mpc_with_identity_lift_is_lqr(seed):
    import control
    rng = np.random.default_rng(100 + seed)
    n_x = int(rng.integers(2, 5))
    A = rng.normal(size=(n_x, n_x))
    A *= rng.uniform(0.6, 1.2) / np.max(np.abs(np.linalg.eigvals(A)))
    B = rng.normal(size=(n_x, 1))
    Q, R = np.diag(rng.uniform(0.5, 2.0, n_x)), np.array([[rng.uniform(0.1, 1.0)]])
    task = Task(x_ref=np.zeros(n_x), Q=Q, R=R, horizon=int(rng.integers(1, 20)))
    ctrl = make_controller("koopman_mpc", IdentityLifted(A, B, dt=0.1), task, **TIGHT)
    K, _, _ = control.dlqr(A, B, Q, R)
    x0 = rng.normal(size=n_x)
    np.testing.assert_allclose(ctrl.act(x0), -K @ x0, atol=1e-4)
    assert ctrl.last_info.success


def test_condensed_predictions_equal_the_lifted_recursion(cart):
    _, traj, task = cart
    model = _fit_poly_lift(traj)
    with pytest.warns(RiccatiWarning):
        ctrl = make_controller("koopman_mpc", model, task)
    x = np.array([3.0, 1.0])
    ctrl.act(x)
    info = ctrl.last_info
    np.testing.assert_allclose(info.predicted_x, model.simulate_lifted(x, info.predicted_u), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("which", ["edmdc", "poly_lift"])
def test_koopman_mpc_controls_the_cart_to_the_goal_within_the_bounds(cart, which):
    env, traj, task = cart
    if which == "edmdc":
        # degree-2 polynomials: the data (seed 0) cover positions -30..0 only, and the goal is at
        # +29, where RBF observables extrapolate badly; polynomials extrapolate smoothly
        model = ic.identify("edmdc", traj, observables="polynomial")
        ctrl = make_controller("koopman_mpc", model, task)
    else:
        model = _fit_poly_lift(traj)
        with pytest.warns(RiccatiWarning, match="discounted"):     # the constant observable
            ctrl = make_controller("koopman_mpc", model, task)
    assert model.n_z > model.n_x
    res = rollout(env, ctrl, task, [0.0, 0.0], 300)
    assert not res.wall and np.all(task.violation(res.x) == 0)
    assert np.all(np.abs(res.u) <= 10.0)
    assert abs(res.x[-1, 0] - 29.0) < 1e-2 and abs(res.x[-1, 1]) < 1e-2
    assert res.n_fallbacks == 0


def test_qp_size_does_not_grow_with_the_lift(cart):
    """Only the inputs and the slacks are QP variables: n_z changes nothing."""
    _, traj, task = cart
    small = make_controller("koopman_mpc", ic.identify("edmdc", traj, observables="state"), task)
    large = make_controller("koopman_mpc", ic.identify("edmdc", traj, observables="polynomial", degree=3), task)
    assert large.model.n_z > small.model.n_z
    n_b = 1  # cart_task bounds the position only
    assert small.qp_data().P.shape[0] == large.qp_data().P.shape[0] == task.horizon * (task.n_u + n_b)
    assert small.H.shape == large.H.shape == (task.horizon, task.horizon)


def test_soft_bounds_recover_from_outside(cart):
    env, traj, task = cart
    ctrl = make_controller("koopman_mpc", ic.identify("edmdc", traj, observables="polynomial"), task)
    res = rollout(env, ctrl, task, [29.95, 0.0], 90)
    assert all(i.success for i in res.infos)
    assert np.all(task.violation(res.x[15:]) == 0) and not res.wall


@pytest.mark.parametrize("identifier, options", [("true", {}), ("sindyc", {})])
def test_refuses_a_model_that_is_not_lifted_linear(identifier, options):
    env = ic.make_env("cart")
    traj = ic.collect(env, ic.signals.PRBS(amplitude=5.0), n_steps=300, seed=1)
    model = ic.identify(identifier, traj, **options)
    with pytest.raises(IncompatibleError, match=f"koopman_mpc needs a model that is linear in a lifted space.*"
                                                f"'{model.name}'"):
        make_controller("koopman_mpc", model, cart_task())


def test_lqr_on_a_lifted_model_acts_on_the_lifted_state(cart):
    _, traj, task = cart
    model = ic.identify("edmdc", traj, observables="polynomial")
    lqr = make_controller("lqr", model, task)
    assert lqr.lifted and lqr.K.shape == (1, model.n_z)
    np.testing.assert_allclose(lqr.z_s, model.lift(lqr.x_s))
    # at the model's steady state the input is the steady input: offset-free w.r.t. the model
    np.testing.assert_allclose(lqr.act(lqr.x_s), lqr.u_s, atol=1e-9)
    np.testing.assert_allclose(model.predict(lqr.x_s, lqr.u_s), lqr.x_s, atol=1e-6)
