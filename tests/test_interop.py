"""Models in and out: python-control StateSpace, CasADi one-step functions, ic.LinearModel."""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.errors import IncompatibleError
from idcontrol.models import CasadiModel, as_model

ct = pytest.importorskip("control")
ca = pytest.importorskip("casadi")

_EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "aircraft_mpc.py"


def _aircraft():
    spec = importlib.util.spec_from_file_location("aircraft_mpc", _EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.fixture(scope="module")
def cart_dmdc():
    traj = ic.collect(ic.make_env("cart"), ic.signals.PRBS(amplitude=5.0), n_steps=200, seed=0)
    return ic.identify("dmdc", traj, method="tls")


def test_model_to_statespace_and_back_keeps_A_B_dt_and_names(cart_dmdc):
    sys = cart_dmdc.to_statespace()
    assert ct.isdtime(sys, strict=True) and sys.dt == cart_dmdc.dt
    assert list(sys.state_labels) == ["position", "velocity"] and list(sys.input_labels) == ["force"]
    np.testing.assert_array_equal(sys.A, cart_dmdc.A)
    np.testing.assert_array_equal(sys.B, cart_dmdc.B)
    back = as_model(sys)
    assert isinstance(back, ic.LinearModel)
    np.testing.assert_array_equal(back.A, cart_dmdc.A)
    np.testing.assert_array_equal(back.B, cart_dmdc.B)
    assert back.dt == cart_dmdc.dt and back.state_names == cart_dmdc.state_names
    assert back.input_names == ("force",)
    assert ic.models.to_statespace(back).nstates == 2


def test_a_nonlinear_model_gives_its_linearisation():
    truth = ic.identify("true", plant="pendulum")
    x_eq, u_eq = np.array([0.0, 0.0, 0.1, 0.0]), np.array([0.5])
    sys = truth.to_statespace(x_eq, u_eq)
    A, B = truth.linearize(x_eq, u_eq)
    np.testing.assert_allclose(sys.A, A)
    np.testing.assert_allclose(sys.B, B)
    # the origin by default: the upright pole is unstable, one pole outside the unit circle
    assert np.sum(np.abs(ct.poles(truth.to_statespace())) > 1 + 1e-9) == 1


def test_a_continuous_statespace_is_discretised_by_zero_order_hold():
    # the cart is a double integrator: its exact ZOH step is what the true model is
    mass = 1.3
    sys = ct.ss([[0.0, 1.0], [0.0, 0.0]], [[0.0], [1.0 / mass]], np.eye(2), 0)
    model = as_model(sys, dt=1.0 / 30.0)
    truth = ic.identify("true", plant=ic.make_env("cart", mass=mass))
    A, B = truth.linearize(np.zeros(2), np.zeros(1))
    np.testing.assert_allclose(model.A, A, atol=1e-12)
    np.testing.assert_allclose(model.B, B, atol=1e-12)
    assert model.dt == pytest.approx(1.0 / 30.0)


def test_mpc_on_a_statespace_equals_mpc_on_the_linear_model():
    air = _aircraft()
    task = air.aircraft_task()
    sys = ct.ss(air.A, air.B, np.eye(5), 0, air.DT)
    lin = ic.LinearModel(air.A, air.B, dt=air.DT)
    plant = ic.envs.LinearEnv(air.A, air.B, dt=air.DT, u_min=air.U_MIN, u_max=air.U_MAX)
    runs = [ic.run_closed_loop(plant, ic.make_controller("mpc", m, task), task, n_steps=15, seed=0, x0=np.zeros(5))
            for m in (sys, lin)]
    np.testing.assert_array_equal(runs[0].u, runs[1].u)
    np.testing.assert_array_equal(runs[0].x, runs[1].x)
    assert np.any(np.isclose(np.abs(runs[0].u), air.U_MAX))       # the bounds were active


def test_aircraft_example_reduced_reaches_the_target_within_the_bounds():
    air = _aircraft()
    res = air.main(n_steps=40, verbose=False)
    task = air.aircraft_task()
    assert np.all(res.u >= air.U_MIN - 1e-9) and np.all(res.u <= air.U_MAX + 1e-9)
    np.testing.assert_allclose(res.u[0], air.U_MAX, atol=1e-6)         # starts saturated on both inputs
    y_err = lambda x: np.linalg.norm(air.C @ (x - task.x_ref))          # noqa: E731  (the weighted outputs)
    assert y_err(res.x[-1]) < 0.01 * y_err(res.x[0])


def test_a_casadi_function_is_a_model_for_every_controller():
    truth = ic.identify("true", plant="pendulum")
    f = truth.casadi_step()
    model = as_model(f, dt=truth.dt)
    assert isinstance(model, CasadiModel) and (model.n_x, model.n_u) == (4, 1)
    x = np.array([[0.1, 0.0, 0.05, -0.1], [0.0, 0.2, -0.02, 0.0]])
    u = np.array([[1.0], [-2.0]])
    np.testing.assert_allclose(model.predict(x, u), truth.predict(x, u), rtol=1e-12)
    task = ic.control.pendulum_task()
    x0 = np.array([0.0, 0.0, 0.05, 0.0])
    for kind, atol in (("lqr", 1e-9), ("mpc", 1e-6), ("nmpc", 1e-5)):
        u_fn = ic.make_controller(kind, model, task).act(x0)
        u_true = ic.make_controller(kind, truth, task).act(x0)
        np.testing.assert_allclose(u_fn, u_true, atol=atol, err_msg=kind)


def test_nmpc_takes_a_statespace_too():
    air = _aircraft()
    task = air.aircraft_task()
    sys = ct.ss(air.A, air.B, np.eye(5), 0, air.DT)
    u_nmpc = ic.make_controller("nmpc", sys, task).act(np.zeros(5))
    u_mpc = ic.make_controller("mpc", sys, task).act(np.zeros(5))
    np.testing.assert_allclose(u_nmpc, air.U_MAX, atol=1e-4)      # both saturate from rest
    np.testing.assert_allclose(u_mpc, u_nmpc, atol=1e-3)


def test_what_is_not_a_model_is_refused_naming_what_is_expected():
    task = ic.control.cart_task()
    with pytest.raises(IncompatibleError, match=r"expected an idcontrol Model .*StateSpace.*CasADi Function.*"
                                                r"received str"):
        ic.make_controller("mpc", "my model", task)
    with pytest.raises(IncompatibleError, match="continuous-time StateSpace needs dt="):
        ic.make_controller("lqr", ct.ss([[0.0]], [[1.0]], 1, 0), ic.Task(x_ref=[0.0], Q=[[1.0]], R=[[1.0]]))
    with pytest.raises(IncompatibleError, match="CasADi Function has no sampling period"):
        as_model(ic.identify("true", plant="cart").casadi_step())
    with pytest.raises(IncompatibleError, match="StateSpace's own dt = 0.1"):
        as_model(ct.ss([[1.0]], [[1.0]], 1, 0, 0.1), dt=0.2)
    x = ca.SX.sym("x", 2)
    with pytest.raises(IncompatibleError, match="2 inputs"):
        as_model(ca.Function("g", [x], [x]), dt=0.1)


def test_every_controller_takes_a_statespace_and_koopman_mpc_lifts_it_by_the_identity():
    import control

    sys = control.ss(np.array([[1.0, 0.1], [0.0, 1.0]]), np.array([[0.005], [0.1]]), np.eye(2), 0, dt=0.1)
    task = ic.Task(x_ref=[1.0, 0.0], Q=[1.0, 0.1], R=[[0.01]], u_min=[-1.0], u_max=[1.0], horizon=20)
    runs = {}
    for name in ("lqr", "mpc", "nmpc", "koopman_mpc"):
        ctrl = ic.make_controller(name, sys, task)
        env = ic.envs.LinearEnv(sys.A, sys.B, dt=0.1, u_min=[-1.0], u_max=[1.0])
        runs[name] = ic.run_closed_loop(env, ctrl, task, n_steps=60)
        assert abs(runs[name].x[-1, 0] - 1.0) < 1e-3, name
    # the condensed QP in the (identity-)lifted space is the same problem as the sparse one
    np.testing.assert_allclose(runs["koopman_mpc"].u, runs["mpc"].u, atol=1e-6)
    with pytest.raises(IncompatibleError, match="lifted"):
        ic.make_controller("koopman_mpc", ic.LinearModel(sys.A, sys.B, dt=0.1, c=[0.1, 0.0]), task)
