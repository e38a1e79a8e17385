"""The arm plant and the prediction metric: a load lifted against gravity, measured by its angle alone."""

from __future__ import annotations

import math
import warnings

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import idcontrol as ic
from idcontrol.evaluation import prediction_error_percent

LO, HI = np.array([math.radians(30.0), -1.0]), np.array([math.radians(150.0), 1.0])


@pytest.fixture(scope="module")
def angle_data():
    env = ic.make_env("arm", observe=("angle",), max_steps=1000)
    return env, [ic.collect(env, ic.signals.PRBS(amplitude=8.0, min_hold=5), n_steps=1000, seed=e) for e in range(2)]


def test_the_arm_is_a_registered_plant_whose_numpy_and_casadi_steps_agree():
    env = ic.make_env("arm", observe=("angle",))
    check_env(env, skip_render_check=True)
    plant = env.unwrapped
    f = plant.casadi_dynamics()
    rng = np.random.default_rng(0)
    for _ in range(20):
        x, u = rng.uniform([-0.2, -3.0], [2.9, 3.0]), rng.uniform(-8.0, 8.0, size=1)
        np.testing.assert_allclose(np.asarray(f(x, u)).ravel(), plant.dynamics(x, u), atol=1e-12)
    # holding the arm at an angle takes the gravity torque m g l sin(angle)
    held = plant.dynamics([math.pi / 3, 0.0], [5.0 * math.sin(math.pi / 3)])
    np.testing.assert_allclose(held, [math.pi / 3, 0.0], atol=1e-12)
    task = ic.control.TASKS["arm_tracking"]().on_outputs(env)
    assert task.output_names == ("angle",) and task.y_max[0] == pytest.approx(math.radians(140.0))
    assert task.reference.at(np.linspace(0, 6, 61)).max() > task.y_max[0]      # the bound is active at the peaks


def test_the_prediction_metric_is_zero_for_the_true_model_and_ranks_the_lifted_models(angle_data):
    env, data = angle_data
    true = ic.identify("true", plant=env)
    # without the stops (which the oracle's smooth model leaves out) the true model predicts exactly
    free = ic.make_env("arm", observe=("angle",), stop_low=np.inf, stop_high=np.inf)
    assert prediction_error_percent(true, free, x_low=LO, x_high=HI) < 1e-9
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dmdc = ic.identify("dmdc", data, delays=1)
        edmdc = ic.identify("edmdc", data, delays=1)
    e_dmdc = prediction_error_percent(dmdc, env, x_low=LO, x_high=HI)
    e_map = prediction_error_percent(edmdc, env, x_low=LO, x_high=HI, lifted=False)
    print(f"\n1 s prediction error: DMDc (delays=1) {e_dmdc:.1f} %, EDMDc one-step map {e_map:.1f} %, lifted "
          f"recursion {prediction_error_percent(edmdc, env, x_low=LO, x_high=HI):.1f} %")
    assert e_map < 0.5 * e_dmdc             # measured 5.9 % against 21.4 %


def test_nmpc_on_edmdc_of_the_angle_is_the_oracle_and_keeps_the_bound(angle_data):
    env, data = angle_data
    task = ic.control.TASKS["arm_tracking"]().on_outputs(env)
    x0 = ic.control.TASKS["arm_tracking"]().x0
    plant = ic.make_env("arm", observe=("angle",), max_steps=300)
    true = ic.identify("true", plant=plant)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        oracle = ic.run_closed_loop(plant, ic.make_controller("nmpc", true, task), task, n_steps=200, x0=x0,
                                    estimator=ic.make_estimator("ekf", true, R_v=1e-8, Q_w=1e-8))
        edmdc = ic.identify("edmdc", data, delays=1)
        res = ic.run_closed_loop(plant, ic.make_controller("nmpc", edmdc, task), task, n_steps=200, x0=x0)
        dmdc = ic.run_closed_loop(plant, ic.make_controller("mpc", ic.identify("dmdc", data, delays=1), task), task,
                                  n_steps=200, x0=x0)
    print(f"\narm_tracking: EDMDc + NMPC {res.cost / oracle.cost:.4f}, DMDc (delays=1) + MPC "
          f"{dmdc.cost / oracle.cost:.4f} of the oracle")
    assert res.cost / oracle.cost < 1.01 and res.metrics.max_violation < 1e-3
    assert dmdc.cost / oracle.cost > 1.2


def test_the_arm_presets_nmpc_oracle_is_near_optimal():
    """NMPC on the true model, 200 steps, at the preset's horizon and twice it: the cost changes by < 1 %."""
    true = ic.identify("true", plant="arm")
    x0 = ic.control.TASKS["arm_tracking"]().x0
    costs = []
    for horizon in (30, 60):
        task = ic.control.TASKS["arm_tracking"](horizon=horizon)
        res = ic.run_closed_loop(ic.make_env("arm", max_steps=300), ic.make_controller("nmpc", true, task), task,
                                 n_steps=200, x0=x0)
        assert not res.terminated and res.metrics.max_violation < 1e-3
        costs.append(res.cost)
    assert abs(costs[1] - costs[0]) / costs[0] < 0.01          # measured 3e-5
