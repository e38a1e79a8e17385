"""Task: validation, cost, presets; the controller registry and its option checks."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import idcontrol as ic
from idcontrol.control import CONTROLLERS, TASKS, Task, cart_task, make_controller, pendulum_task
from idcontrol.errors import DataError, IncompatibleError, OptionError, ShapeError, UnknownNameError
from idcontrol.models.interop import IdentityLifted


def _task(**kw):
    base = dict(x_ref=[1.0, 0.0], Q=np.diag([1.0, 0.1]), R=[[0.5]])
    base.update(kw)
    return Task(**base)


# --- construction and validation ------------------------------------------------------------

def test_defaults_are_resolved_and_arrays_frozen():
    t = _task()
    assert (t.n_x, t.n_u) == (2, 1)
    np.testing.assert_array_equal(t.u_ref, [0.0])
    assert np.all(np.isneginf(t.u_min)) and np.all(np.isposinf(t.u_max))
    assert np.all(np.isneginf(t.x_min)) and np.all(np.isposinf(t.x_max))
    assert t.tracked.dtype == bool and t.tracked.all()
    assert t.P is None and t.horizon == 30
    for name in ("x_ref", "Q", "R", "u_ref", "u_min", "u_max", "x_min", "x_max", "tracked"):
        with pytest.raises(ValueError):
            getattr(t, name)[0] = 1  # read-only
    with pytest.raises(AttributeError):
        t.horizon = 3  # frozen


def test_vector_weights_are_diagonals_and_scalar_bounds_broadcast():
    t = Task(x_ref=[0, 0, 0], Q=[1, 2, 3], R=[4], u_min=-2.0, u_max=2.0)
    np.testing.assert_array_equal(t.Q, np.diag([1, 2, 3]))
    np.testing.assert_array_equal(t.R, [[4]])
    np.testing.assert_array_equal(t.u_min, [-2.0])


@pytest.mark.parametrize("changes, field, fragment", [
    (dict(Q=np.ones((3, 3))), "Task.Q", "shape (2, 2)"),
    (dict(Q=[[1.0, 0.5], [0.0, 1.0]]), "Task.Q", "symmetric"),
    (dict(Q=np.diag([1.0, -1.0])), "Task.Q", "semidefinite"),
    (dict(R=[[0.0]]), "Task.R", "positive definite"),
    (dict(R=[[-1.0]]), "Task.R", "positive definite"),
    (dict(P=np.diag([1.0, -0.1])), "Task.P", "semidefinite"),
    (dict(u_min=[1.0], u_max=[-1.0]), "Task.u_min <= Task.u_max", "u_min[0] = 1.0 > u_max[0] = -1.0"),
    (dict(x_min=[0.0, 5.0], x_max=[2.0, 4.0]), "Task.x_min <= Task.x_max", "x_min[1] = 5.0"),
    (dict(u_min=[np.inf]), "Task.u_min", "u_min < +inf"),
    (dict(u_ref=[np.inf]), "Task.u_ref", "finite"),
    (dict(x_min=[np.nan, 0.0]), "Task.x_min", "no NaN"),
    (dict(u_min=[0.0, 1.0]), "Task.u_min", "shape (1,)"),
    (dict(horizon=0), "Task.horizon", "int >= 1"),
    (dict(horizon=2.5), "Task.horizon", "received 2.5"),
    (dict(horizon=True), "Task.horizon", "received True"),
    (dict(tracked=[1, 0]), "Task.tracked", "bool mask"),
    (dict(x_max=[0.5, np.inf]), "Task.x_ref", "outside"),
    (dict(name=3), "Task.name", "str"),
    (dict(x0=[0.0, 0.0, 0.0]), "Task.x0", "shape (2)"),
    (dict(x0=[0.0, np.nan]), "Task.x0", "finite"),
    (dict(x0=[np.inf, 0.0]), "Task.x0", "finite"),
])
def test_invalid_fields_are_named(changes, field, fragment):
    with pytest.raises((DataError, ShapeError)) as err:
        _task(**changes)
    assert field in str(err.value) and fragment in str(err.value)


def test_x_ref_must_be_a_vector():
    with pytest.raises(ShapeError, match=r"Task.x_ref: expected shape \(n_x,\)"):
        Task(x_ref=[[1.0]], Q=[[1.0]], R=[[1.0]])


def test_untracked_reference_may_lie_outside_the_bounds():
    t = _task(x_max=[0.5, np.inf], tracked=[False, True])
    assert not t.tracked[0]


def test_with_revalidates_and_rejects_unknown_fields():
    t = _task()
    t2 = t.with_(horizon=7)
    assert t2.horizon == 7 and t.horizon == 30
    assert t2 == t.with_(horizon=7) and t2 != t
    with pytest.raises(DataError, match="Task.horizon"):
        t.with_(horizon=-1)
    with pytest.raises(OptionError, match="'horizn'"):
        t.with_(horizn=3)


# --- cost ---------------------------------------------------------------------------------------

def test_stage_cost_is_batched_and_matches_the_formula():
    rng = np.random.default_rng(0)
    M = rng.normal(size=(3, 3))
    t = Task(x_ref=rng.normal(size=3), Q=M @ M.T, R=np.diag([0.3, 2.0]), u_ref=[0.1, -0.2])
    x, u = rng.normal(size=(5, 4, 3)), rng.normal(size=(5, 4, 2))
    c = t.stage_cost(x, u)
    assert c.shape == (5, 4)
    dx, du = x[2, 1] - t.x_ref, u[2, 1] - t.u_ref
    assert c[2, 1] == pytest.approx(dx @ t.Q @ dx + du @ t.R @ du, rel=1e-12)
    assert isinstance(t.stage_cost(x[0, 0], u[0, 0]), float)
    assert t.stage_cost(t.x_ref, t.u_ref) == 0.0
    # broadcasting: one input against many states
    np.testing.assert_allclose(t.stage_cost(x[0], u[0, 0]), [t.stage_cost(xi, u[0, 0]) for xi in x[0]])
    with pytest.raises(ShapeError, match="last axis 3"):
        t.stage_cost(np.zeros(2), np.zeros(2))


def test_violation():
    t = _task(x_min=[-1.0, -2.0], x_max=[2.0, 2.0])
    assert t.violation([0.0, 0.0]) == 0.0
    assert t.violation([2.5, -3.0]) == pytest.approx(1.0)
    np.testing.assert_allclose(t.violation([[3.0, 0.0], [0.0, 0.0]]), [1.0, 0.0])


# --- presets --------------------------------------------------------------------------------------

def test_cart_preset_keeps_strictly_off_the_wall():
    t = cart_task()
    env = ic.make_env("cart")
    p = env.unwrapped.params
    assert t.x_ref[0] == p.goal_position == 29.0
    assert t.x_max[0] < p.max_position and t.x_min[0] > -p.max_position   # touching the wall violates
    assert t.x_ref[0] < t.x_max[0]
    np.testing.assert_array_equal(t.u_max, env.action_space.high)
    np.testing.assert_array_equal(t.u_min, env.action_space.low)
    # the horizon sees a full braking manoeuvre from the speed limit (1 s at 10 m/s^2)
    assert t.horizon * p.dt >= p.max_speed / p.max_force
    assert cart_task(goal_position=10.0, max_position=12.0).x_max[0] == pytest.approx(11.75)
    assert cart_task(max_speed=9.0).x_max[1] == 9.0
    with pytest.raises(DataError, match="goal_position"):
        cart_task(goal_position=29.9)


def test_pendulum_preset_is_inside_the_termination_thresholds():
    t = pendulum_task()
    p = ic.make_env("pendulum").unwrapped.params
    assert t.x_ref[0] == 1.0 and np.all(t.x_ref[1:] == 0)
    assert 0 < t.x_max[0] < p.x_threshold and 0 < t.x_max[2] < p.theta_threshold
    assert t.x_max[2] == pytest.approx(0.9 * math.radians(24.0))
    assert t.u_max[0] == p.force_max
    assert pendulum_task(x_target=-0.5).x_ref[0] == -0.5
    with pytest.raises(DataError, match="x_target"):
        pendulum_task(x_target=2.9)


def test_tasks_registry():
    assert set(TASKS) == {"cart", "cart_tracking", "pendulum", "pendulum_hard", "pendulum_swingup", "pendulum_tracking",
                          "arm_tracking"}
    for name, fn in TASKS.items():
        assert fn().name == name
    assert ic.Task is Task


def test_a_task_carries_its_start_validated_and_read_only():
    t = _task(x0=[2, 0])
    assert t.x0.dtype == float and t.x0.tolist() == [2.0, 0.0] and not t.x0.flags.writeable
    assert _task().x0 is None                                       # no start: the plant's reset decides
    assert t.with_(horizon=5).x0.tolist() == [2.0, 0.0]             # kept through with_
    assert t == _task(x0=[2.0, 0.0]) and t != _task() and t != _task(x0=[1.0, 0.0])


def test_every_preset_starts_where_its_docstring_says_inside_the_plant():
    starts = {"cart": [0.0, 0.0], "cart_tracking": [2.5, 0.0], "pendulum": [0.0, 0.0, 0.1, 0.0],
              "pendulum_hard": [0.0, 0.0, 0.3, 0.0], "pendulum_tracking": [0.5, 0.0, 0.0, 0.0],
              "pendulum_swingup": [0.0, 0.0, math.pi, 0.0], "arm_tracking": [math.radians(30.0), 0.0]}
    assert set(starts) == set(TASKS)
    for name, fn in TASKS.items():
        task = fn()
        assert task.x0.tolist() == starts[name], name
        plant = ic.make_env(ic.envs.task_plant(name)).unwrapped
        assert not plant.terminates(task.x0), name
        if task.reference is not None:      # a tracking task starts on its reference, also when it is moved
            np.testing.assert_allclose(task.x0, task.reference.at(0.0), atol=1e-12)
            moved = fn(**({"low_deg": 45.0} if name == "arm_tracking" else {"amplitude": 1.0}))
            np.testing.assert_allclose(moved.x0, moved.reference.at(0.0), atol=1e-12)


@pytest.mark.parametrize("name", sorted(TASKS))
def test_every_preset_rejects_an_unknown_keyword_naming_the_valid_ones(name):
    preset = TASKS[name]
    with pytest.raises(OptionError) as err:
        preset(horizn=3)
    message = str(err.value)
    assert "'horizn'" in message and "valid options:" in message
    valid = message.split("valid options: ")[1].split(", ")
    assert "horizon" in valid and valid == sorted(preset.options)
    for option in valid:                     # every option it lists is one it takes
        assert preset(**{option: _A_VALID_VALUE[option]}).name == name, option


#: a value every preset taking the option accepts
_A_VALID_VALUE = {"Q": None, "R": None, "horizon": 7, "max_force": 9.0, "max_position": 30.0, "max_speed": None,
                  "wall_margin": 0.25, "goal_position": 1.0, "amplitude": 0.4, "period": 3.0, "margin": 0.9,
                  "theta_limit_deg": 24.0, "x_limit": 3.0, "x_target": 0.5, "angle_tol": 0.1, "deadline": 5.0,
                  "rate_tol": 0.5, "low_deg": 40.0, "high_deg": 130.0, "bound_deg": 135.0, "max_torque": 7.0}


def test_a_preset_that_forwards_its_options_takes_its_bases_but_those_it_sets_itself():
    tracking = TASKS["cart_tracking"]
    assert {"amplitude", "period", "max_force", "Q"} <= tracking.options and "goal_position" not in tracking.options
    assert tracking(max_force=5.0).u_max.tolist() == [5.0]
    with pytest.raises(OptionError, match=r"cart_tracking_task\(\) got unknown option\(s\) 'goal_position'"):
        tracking(goal_position=1.0)
    with pytest.raises(OptionError, match=r"cart_task\(\) got unknown option\(s\) 'horizn'; valid options: Q, R, "
                                          r"goal_position, horizon, max_force, max_position, max_speed, wall_margin$"):
        cart_task(horizn=3)


# --- the controller registry --------------------------------------------------------------------

def test_registry_names_and_lazy_import():
    assert set(CONTROLLERS) == {"lqr", "mpc", "nmpc", "koopman_mpc", "deepc", "spc"}
    for module, cls, desc in CONTROLLERS.values():
        assert module and cls and desc
    assert ic.make_controller is make_controller


def test_unknown_controller_lists_the_valid_ones():
    model = ic.LinearModel(np.eye(2), [[0.0], [1.0]], dt=0.1)
    with pytest.raises(UnknownNameError, match="deepc, koopman_mpc, lqr, mpc, nmpc, spc"):
        make_controller("pid", model, _task())


_DT = 0.1
_A = [[1.0, _DT], [0.0, 1.0]]
_B = [[0.5 * _DT**2], [_DT]]


def _linear_data(n_steps=60):
    """Recorded data of the double integrator (x+ = A x + B u) under a random input: what a direct controller takes."""
    rng = np.random.default_rng(0)
    u = rng.uniform(-1.0, 1.0, (n_steps, 1))
    x = np.zeros((n_steps + 1, 2))
    for k in range(n_steps):
        x[k + 1] = np.asarray(_A) @ x[k] + np.asarray(_B) @ u[k]
    return ic.Trajectory(x=x, u=u, dt=_DT)


@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_every_controller_rejects_unknown_options(name):
    """As python-control's kwargs test: a misspelled option is an error, never ignored."""
    direct = getattr(ic.control.controller_class(name), "direct", False)
    model = _linear_data() if direct else IdentityLifted(_A, _B, dt=_DT)
    task = _task(horizon=5, u_min=[-1.0], u_max=[1.0])
    ctrl = make_controller(name, model, task)
    assert ctrl.name == name and ctrl.task is task and (direct or ctrl.model is model)
    u = ctrl.act([0.0, 0.0])
    assert u.shape == (1,) and ctrl.last_info is ctrl.history[-1]
    with pytest.raises(OptionError, match=r"make_controller\('%s'\) got unknown option\(s\) 'horizonn'" % name):
        make_controller(name, model, task, horizonn=3)
    # the check without a model (a benchmark grid's, before it runs): the same options, and make_controller's own
    from idcontrol.control import check_controller_options, controller_class
    with pytest.raises(OptionError) as by_check:
        check_controller_options(name, {"horizonn": 3})
    fields = [f.name for f in dataclasses.fields(controller_class(name).Options)]
    assert str(by_check.value) == (f"make_controller('{name}') got unknown option(s) 'horizonn'; valid options: "
                                   f"{', '.join(sorted(fields + ['offset_free']))}")
    check_controller_options(name, {"offset_free": False})


@pytest.mark.parametrize("name, options, fragment", [
    ("mpc", dict(eps_abs=-1.0), "eps_abs"),
    ("mpc", dict(max_iter=0), "max_iter"),
    ("mpc", dict(relinearize="yes"), "relinearize"),
    ("mpc", dict(osqp_settings={"polsh": True}), "unknown OSQP setting"),
    ("mpc", dict(osqp_settings={"eps_abs": 1e-3}), "pass them directly"),
    ("koopman_mpc", dict(slack_l1=np.nan), "slack_l1"),
    ("nmpc", dict(solver="snopt"), "solver"),
    ("nmpc", dict(qpsol="gurobi"), "qpsol"),
    ("nmpc", dict(tol=0.0), "tol"),
    ("nmpc", dict(solver_options=[1]), "solver_options"),
])
def test_bad_option_values_raise_option_error(name, options, fragment):
    with pytest.raises(OptionError, match=fragment):
        make_controller(name, IdentityLifted(_A, _B, dt=_DT), _task(horizon=5), **options)


def test_model_and_task_dimensions_must_agree():
    model = ic.LinearModel(np.eye(3), np.ones((3, 1)), dt=0.1)
    with pytest.raises(IncompatibleError, match="n_x=2.*n_x=3"):
        make_controller("lqr", model, _task())
    with pytest.raises(DataError, match="expected an idcontrol Task"):
        make_controller("lqr", model, {"x_ref": [0, 0, 0]})
