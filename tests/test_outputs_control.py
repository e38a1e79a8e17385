"""Control from measured outputs: tasks on outputs, output feedback, offset-free with output disturbances.

Each closed-loop test runs on a plant that measures outputs only and compares with an
independent reference: the same-measurement oracle (the true model behind an EKF on the
same outputs), a state task written by hand, or the finite-horizon problem solved here by
least squares.  ``python -m pytest -q -s tests/test_outputs_control.py`` prints the figures.
"""

from __future__ import annotations

import warnings

import numpy as np
import pytest
from _toys import ForeignCartPole

import idcontrol as ic
from idcontrol.closed_loop import Disturbance, same_measurement_oracle
from idcontrol.closed_loop.feedback import DelayState
from idcontrol.errors import DataError, IncompatibleError, OptionError, ShapeError

CART_STATES = ("position", "velocity")


@pytest.fixture(autouse=True)
def _quiet():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        yield


def _cart_positions(n_steps=300, seeds=(0, 1), noise=0.0):
    env = ic.make_env("cart", observe=("position",), measurement_noise=noise, max_steps=n_steps)
    return [ic.collect(env, ic.signals.PRBS(amplitude=5.0, min_hold=3), n_steps=n_steps, seed=s) for s in seeds]


def _cart_tracking_on_position():
    return ic.control.TASKS["cart_tracking"]().on_outputs(("position",), CART_STATES)


# --- tasks on outputs -----------------------------------------------------------------------------------

def test_an_output_task_weighs_the_outputs_of_the_models_state():
    full = ic.control.TASKS["pendulum_tracking"]()
    env = ic.make_env("pendulum", observe=("x", "theta"))
    task = full.on_outputs(env)
    assert task.is_output_task and task.output_names == ("x", "theta") and task.n_x is None and task.n_y == 2
    np.testing.assert_array_equal(task.Q_y, full.Q[np.ix_([0, 2], [0, 2])])
    np.testing.assert_array_equal(task.y_max, full.x_max[[0, 2]])
    np.testing.assert_allclose(task.reference.at([0.3, 1.1]), full.reference.at([0.3, 1.1])[:, [0, 2]])
    C = np.eye(4)[[0, 2]]
    on_states = task.for_output_map(C, ("x", "theta"))
    rng = np.random.default_rng(0)
    x, u = rng.normal(size=(20, 4)), rng.normal(size=(20, 1))
    np.testing.assert_allclose(on_states.stage_cost(x, u), task.stage_cost(x @ C.T, u), rtol=1e-12)
    assert on_states.tracked.tolist() == [True, False, True, False]
    assert np.isinf(on_states.x_max[1]) and on_states.x_max[2] == task.y_max[1]
    np.testing.assert_allclose(on_states.reference.at(0.7) @ C.T, task.reference.at(0.7))
    np.testing.assert_array_equal(task.as_state_task().x_ref, task.y_ref)


def test_mpc_on_an_output_task_acts_as_on_the_state_task_written_by_hand():
    model = ic.identify("true", plant=ic.make_env("cart", observe=("position",)))
    task = ic.control.cart_task(5.0).on_outputs(("position",), CART_STATES)
    by_hand = ic.Task(x_ref=[5.0, 0.0], Q=np.diag([1.0, 0.0]), R=task.R, u_min=task.u_min, u_max=task.u_max,
                      x_min=[task.y_min[0], -np.inf], x_max=[task.y_max[0], np.inf], tracked=np.array([True, False]),
                      horizon=task.horizon)
    a, b = ic.make_controller("mpc", model, task), ic.make_controller("mpc", model, by_hand)
    for x in ([0.0, 0.0], [3.0, 2.0], [4.9, -1.0]):
        np.testing.assert_allclose(a.act(x), b.act(x), atol=1e-9)


@pytest.mark.parametrize("name", ["lqr", "mpc", "nmpc", "koopman_mpc"])
def test_every_controller_runs_an_output_task_on_a_delay_model(name):
    data = _cart_positions()
    model = ic.identify("dmdc", data, delays=1)
    task = _cart_tracking_on_position()
    env = ic.make_env("cart", observe=("position",), max_steps=250)
    res = ic.run_closed_loop(env, ic.make_controller(name, model, task), task, n_steps=200, x0=[2.5, 0.0])
    oracle = same_measurement_oracle(env, task, name, n_steps=200, x0=[2.5, 0.0])
    assert res.labels["feedback"] == "delays" and res.outputs.shape == (201, 1)
    np.testing.assert_allclose(res.outputs[:, 0], res.x[:, 0])
    print(f"\n{name}: cost {res.cost:.5f}, same-measurement oracle ({oracle.labels['controller']}) {oracle.cost:.5f}")
    # the ARX model of noise-free data is exact: the oracle's cost to 0.1 % (the saturated LQR, which
    # follows the moving target through its gain alone, to 1 %: measured 0.24 %)
    assert res.cost == pytest.approx(oracle.cost, rel=1e-2 if name == "lqr" else 1e-3)


@pytest.mark.parametrize("name", ["mpc", "koopman_mpc"])
def test_a_fixed_input_reference_is_the_finite_horizon_problem_about_u_ref(name):
    # a cart on a slope: holding a position takes a force, so the steady-state input is not u_ref = 0
    A = np.array([[1.0, 0.05], [0.0, 1.0]])
    B = np.array([[0.00125], [0.05]])
    c = np.array([0.0, -0.02])
    model = ic.LinearModel(A, B, c=c, dt=0.05) if name == "mpc" else ic.identify("dmdc", ic.collect(
        ic.make_env("cart"), ic.signals.PRBS(amplitude=5.0, min_hold=3), n_steps=300, seed=0))
    if name == "koopman_mpc":
        A, B, c = np.asarray(model.A), np.asarray(model.B), np.zeros(2)
    model.set_output_map(np.array([[1.0, 0.0]]), ("position",))
    task = ic.Task(y_ref=[1.0], Q_y=[[1.0]], R=[[0.01]], horizon=20, input_reference="fixed")
    ctrl = ic.make_controller(name, model, task)
    assert ctrl.u_s[0] == 0.0 and ctrl.x_s[0] == 1.0
    steady = ic.make_controller(name, model, task.with_(input_reference="steady"))
    assert name == "koopman_mpc" or abs(steady.u_s[0]) > 0.1       # the slope needs a force at rest
    x0 = np.array([0.2, 0.1])
    N, Qx, R, P, x_s = task.horizon, np.diag([1.0, 0.0]), task.R, ctrl.P, ctrl.x_s
    # the states as affine functions of the inputs: x_k = Phi_k x0 + sum_j G_kj u_j + h_k
    Phi, G, h = [np.eye(2)], [np.zeros((2, N))], [np.zeros(2)]
    for k in range(N):
        Phi.append(A @ Phi[-1])
        Gk = A @ G[-1]
        Gk[:, k:k + 1] += B
        G.append(Gk)
        h.append(A @ h[-1] + c)
    H, f = R[0, 0] * np.eye(N), np.zeros(N)
    for k in range(N + 1):
        W = P if k == N else Qx
        r = Phi[k] @ x0 + h[k] - x_s
        H += G[k].T @ W @ G[k]
        f += G[k].T @ W @ r
    u = np.linalg.solve(H, -f)
    np.testing.assert_allclose(ctrl.act(x0), u[:1], atol=1e-6)


def test_bad_output_tasks_are_refused_where_they_enter():
    model = ic.identify("dmdc", _cart_positions(), delays=1)
    with pytest.raises(ShapeError, match=r"task is on 2 output\(s\) \(y_ref of shape \(2,\)\) but the model has 1"):
        ic.make_controller("mpc", model, ic.Task(y_ref=[1.0, 0.0], Q_y=[1.0, 1.0], R=[[1.0]]))
    with pytest.raises(IncompatibleError, match=r"task is on the outputs \('x',\) but the model measures"):
        ic.make_controller("mpc", model, ic.Task(y_ref=[1.0], Q_y=[1.0], R=[[1.0]], output_names=("x",)))
    dense = ic.identify("true", plant="cart").set_output_map([[1.0, 0.5]], ("y",))
    with pytest.raises(IncompatibleError, match="output map selects states"):
        ic.make_controller("mpc", dense, ic.Task(y_ref=[1.0], Q_y=[1.0], R=[[1.0]]))
    with pytest.raises(DataError, match="received both"):
        ic.Task(x_ref=[0.0], Q=[1.0], y_ref=[1.0], Q_y=[1.0], R=[[1.0]])
    with pytest.raises(DataError, match=r"Task.Q: expected None in a task on outputs"):
        ic.Task(y_ref=[1.0], Q=[1.0], Q_y=[1.0], R=[[1.0]])
    with pytest.raises(DataError, match="Task.input_reference: expected one of 'steady', 'fixed'"):
        ic.Task(x_ref=[0.0], Q=[1.0], R=[[1.0]], input_reference="zero")
    with pytest.raises(DataError, match=r"Task.y_ref: expected tracked components inside \[y_min, y_max\]"):
        ic.Task(y_ref=[3.0], Q_y=[1.0], R=[[1.0]], y_max=[2.0])


# --- output feedback --------------------------------------------------------------------------------------

def test_positions_only_pendulum_from_data_to_a_closed_loop():
    env = ic.make_env("pendulum", observe=("x", "theta"))
    excitation = ic.signals.closed_loop_excitation(env, dither=ic.signals.PRBS(amplitude=3.0, min_hold=3))
    assert isinstance(excitation, ic.signals.OutputFeedback)
    data = [ic.collect(env, excitation, n_steps=400, seed=s) for s in (0, 1)]
    assert all(tr.x is None and tr.n_steps == 400 for tr in data)     # the pole stayed up on the outputs alone
    task = ic.control.TASKS["pendulum_tracking"]().on_outputs(env)
    envc = ic.make_env("pendulum", observe=("x", "theta"), max_steps=250)
    oracle = same_measurement_oracle(envc, task, "mpc", n_steps=200, x0=[0.5, 0, 0, 0])
    for name, options, feed in (("dmdc", {"delays": 1}, "delays"), ("n4sid", {}, "estimated")):
        model = ic.identify(name, data, **options)
        res = ic.run_closed_loop(envc, ic.make_controller("mpc", model, task), task, n_steps=200, x0=[0.5, 0, 0, 0])
        print(f"\n{name}: cost ratio to the same-measurement oracle {res.cost / oracle.cost:.4f}")
        assert not res.terminated and res.labels["feedback"] == feed
        assert res.cost / oracle.cost < 1.01


def test_the_delay_window_warms_up_as_the_plant_at_rest_then_holds_the_measured_past():
    model = ic.identify("dmdc", _cart_positions(), delays=2)
    feed = DelayState(model.delays, np.array([0.3]))
    ys, us = np.arange(5.0).reshape(5, 1), np.array([[1.0], [2.0], [3.0], [4.0]])
    feed.reset(ys[0])
    z = [feed.state(ys[0], None)] + [feed.state(ys[k], us[k - 1]) for k in range(1, 5)]
    np.testing.assert_array_equal(z[0], [0.0, 0.0, 0.0, 0.3, 0.3])        # y_0 repeated, u_s before the run
    np.testing.assert_array_equal(z[1], [1.0, 0.0, 0.0, 1.0, 0.3])
    window = model.delays.window()
    states = [window.update(ys[0])] + [window.update(ys[k], us[k - 1]) for k in range(1, 5)]
    for k in (2, 3, 4):                                                     # after the warm-up: the measured past
        np.testing.assert_array_equal(z[k], states[k])


def test_a_latent_model_runs_its_own_kalman_filter_in_the_loop():
    data = _cart_positions(noise=0.01)
    model = ic.identify("n4sid", data)
    est = ic.make_estimator("kf", model)
    assert est.covariance_source == "model" and est.n_y == 1
    np.testing.assert_allclose(est.R, model.noise["R"], rtol=1e-6)
    task = _cart_tracking_on_position()
    env = ic.make_env("cart", observe=("position",), measurement_noise=0.01, max_steps=250)
    res = ic.run_closed_loop(env, ic.make_controller("mpc", model, task), task, n_steps=200, x0=[2.5, 0.0])
    assert res.labels["feedback"] == "estimated" and res.labels["estimator"] == "kf"
    assert res.metrics.estimation_rmse is None and res.x_hat.shape == (200, model.n_x)     # a latent state
    assert res.metrics.rmse[0] < 0.1


def test_a_model_whose_state_the_plant_does_not_measure_needs_an_estimator():
    model = ic.identify("sindyc", _cart_positions(), reconstruct=True)
    task = ic.control.cart_task(5.0)
    env = ic.make_env("cart", observe=("position",))
    with pytest.raises(IncompatibleError, match="expected estimator=ic.make_estimator"):
        ic.run_closed_loop(env, ic.make_controller("mpc", model, task), task, n_steps=5)
    est = ic.make_estimator("ekf", model, data=_cart_positions())
    res = ic.run_closed_loop(env, ic.make_controller("mpc", model, task), task, n_steps=5, estimator=est)
    assert res.x_hat.shape == (5, 2) and res.metrics.estimation_rmse is not None


def test_a_state_disturbance_is_measured_through_the_observe_wrapper():
    env = ic.envs.Observe(ic.make_env("cart"), outputs=[0], names=("position",))
    model = ic.identify("true", plant="cart").set_output_map([[1.0, 0.0]], ("position",))
    task = ic.control.cart_task(1.0)
    kick = Disturbance(kind="impulse", magnitude=[0.5, 0.0], start=0.1, target="state")
    est = ic.make_estimator("kf", model, R_v=1e-6)
    res = ic.run_closed_loop(env, ic.make_controller("mpc", model, task), task, n_steps=10, estimator=est,
                             disturbance=kick)
    np.testing.assert_allclose(res.y[:, 0], res.x[:, 0])       # what was measured is the disturbed state


# --- offset-free with as many disturbances as outputs ----------------------------------------------------

def _random_input_data(n=278, seed=0):
    """Episodes of the foreign cart-pole under uniform random forces until ``n`` samples (the pole falls)."""
    env, trajs, total, e = ForeignCartPole(), [], 0, 0
    while total < n:
        tr = ic.collect(env, ic.signals.UniformRandom(amplitude=10.0), n_steps=n - total, seed=1000 * seed + e)
        trajs.append(tr)
        total, e = total + tr.n_steps, e + 1
    return trajs


def test_offset_free_holds_the_cart_target_on_a_foreign_cart_pole_with_as_many_disturbances_as_outputs():
    data = _random_input_data()
    model = ic.identify("dmdc", data)
    task = ic.Task(x_ref=[0.5, 0, 0, 0], Q=[10.0, 1.0, 10.0, 1.0], R=[[0.1]], u_min=[-10.0], u_max=[10.0],
                   x_min=[-2.2, -np.inf, -0.19, -np.inf], x_max=[2.2, np.inf, 0.19, np.inf], horizon=40,
                   tracked=np.array([True, False, False, False]))
    errors = {}
    for label, disturbance in (("plain", None), ("input", "input"), ("input_output", "input_output")):
        ctrl = ic.make_controller("mpc", model, task, offset_free=disturbance is not None)
        est = None if disturbance is None else ic.make_estimator("kf", model, disturbance=disturbance, data=data)
        res = ic.run_closed_loop(ForeignCartPole(max_steps=2000), ctrl, task, n_steps=1200, estimator=est,
                                 reset_options={"state": [0.0, 0.0, 0.0, 0.0]})
        assert not res.terminated
        errors[label] = abs(res.x[-1, 0] - 0.5)
    print("\nforeign cart-pole, DMDc from 278 random-input samples, final position error [m]: "
          + ", ".join(f"{k} {v:.2g}" for k, v in errors.items()))
    assert errors["plain"] > 0.05 and errors["input"] > 0.05      # measured 0.20 and 0.22 m
    assert errors["input_output"] < 0.01                           # measured 2e-6 m


def test_the_disturbance_model_keeps_the_rank_condition_and_names_it_when_it_fails():
    model = ic.identify("dmdc", _random_input_data())
    est = ic.make_estimator("kf", model, disturbance="input_output", data=_random_input_data())
    assert est.n_d == 4 and est.disturbance_inputs == (0,) and 0 not in est.disturbance_outputs
    A, B = np.asarray(model.A), np.asarray(model.B)
    B_d, C_d = B @ est.E_in, est.E_out
    M = np.block([[A - np.eye(4), B_d], [np.eye(4), C_d]])
    assert np.linalg.matrix_rank(M) == 4 + 4
    with pytest.raises(IncompatibleError, match=r"rank \[\[A - I, B_d\], \[C, C_d\]\] = n_x \+ n_d"):
        ic.make_estimator("kf", model, disturbance="input_output", output_disturbances=("x0", "x1", "x2"))
    with pytest.raises(OptionError, match="output_disturbances: expected it only with disturbance='input_output'"):
        ic.make_estimator("kf", model, disturbance="input", output_disturbances=(1,))
