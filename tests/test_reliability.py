"""Bad input gets a clear error at the entry point; every row of the README's table is a case here."""

import re
from pathlib import Path

import numpy as np
import pytest

import idcontrol as ic
from idcontrol import errors

_ENV = ic.make_env("cart")
_GOOD = ic.collect(_ENV, ic.signals.PRBS(amplitude=10.0), n_steps=200, seed=0)
_CONST = ic.collect(_ENV, ic.signals.Step(amplitude=3.0), n_steps=200, seed=0)
_TINY = ic.collect(_ENV, ic.signals.PRBS(amplitude=10.0), n_steps=2, seed=0)
_TASK = ic.control.cart_task()
_X = np.zeros((11, 2))
_U = np.zeros((10, 1))
_OUT = ic.collect(ic.make_env("cart", observe=("position",)), ic.signals.PRBS(amplitude=2.0), n_steps=100, seed=0)
_LOG = _OUT.to_dataframe()
_PEND4 = ic.collect(ic.make_env("pendulum"), ic.signals.closed_loop_excitation(ic.make_env("pendulum")), n_steps=200,
                    seed=0)


def _model():
    return ic.identify("dmdc", _GOOD)


#: (README row: what is wrong, entry point, call, expected error class, message fragment)
BAD_INPUTS = [
    ("NaN in the states", "Trajectory", lambda: ic.Trajectory(x=np.full((11, 2), np.nan), u=_U, dt=0.1),
     errors.DataError, "Trajectory.x: expected finite values, received nan"),
    ("inf in the inputs", "Trajectory", lambda: ic.Trajectory(x=_X, u=np.full((10, 1), np.inf), dt=0.1),
     errors.DataError, "Trajectory.u: expected finite values, received inf"),
    ("x and u of inconsistent lengths", "Trajectory", lambda: ic.Trajectory(x=_X, u=np.zeros((11, 1)), dt=0.1),
     errors.ShapeError, "expected len(x) == len(u) + 1"),
    ("x with 3 dimensions", "Trajectory", lambda: ic.Trajectory(x=np.zeros((11, 2, 1)), u=_U, dt=0.1),
     errors.ShapeError, "Trajectory.x: expected shape (n_steps + 1, n_x)"),
    ("dt <= 0", "Trajectory", lambda: ic.Trajectory(x=_X, u=_U, dt=0.0),
     errors.DataError, "Trajectory.dt: expected a finite sampling period > 0"),
    ("dt missing", "Trajectory", lambda: ic.Trajectory(x=_X, u=_U, dt=None),
     errors.DataError, "Trajectory.dt: expected a finite sampling period > 0 in seconds, received None"),
    ("trajectories of different sizes in one data set", "identify",
     lambda: ic.identify("dmdc", [_GOOD, ic.Trajectory(x=np.zeros((11, 3)), u=_U, dt=_GOOD.dt)]),
     errors.ShapeError, "data[1]: expected n_x=2"),
    ("data that is not a Trajectory", "identify", lambda: ic.identify("sindyc", np.zeros((10, 2))),
     errors.DataError, "data: expected a Trajectory or a non-empty list of Trajectory, received ndarray"),
    ("fewer samples than the model needs (SINDYc)", "identify", lambda: ic.identify("sindyc", _TINY),
     errors.DataError, "features but only 2 usable transitions"),
    ("fewer samples than the model needs (DMDc)", "identify", lambda: ic.identify("dmdc", _TINY),
     errors.DataError, "expected at least 3 usable transitions"),
    ("an input that never changes", "identify", lambda: ic.identify("dmdc", _CONST),
     errors.DataError, "the input never changes"),
    ("n_steps < 1", "collect", lambda: ic.collect(_ENV, ic.signals.PRBS(), n_steps=0),
     errors.DataError, "n_steps: expected an int >= 1, received 0"),
    ("a policy returning NaN", "collect", lambda: ic.collect(_ENV, lambda x, k: np.array([np.nan]), n_steps=5),
     errors.DataError, "the policy returned a non-finite input"),
    ("an env without Box spaces", "collect",
     lambda: ic.collect(__import__("gymnasium").make("CartPole-v1"), ic.signals.PRBS(), n_steps=5),
     errors.DataError, "expected Box observation and action spaces"),
    ("unknown plant", "make_env", lambda: ic.make_env("cartpole"),
     errors.UnknownNameError, "unknown plant 'cartpole'; expected one of: arm, cart, pendulum"),
    ("unknown signal", "make_signal", lambda: ic.signals.make_signal("prbss"),
     errors.UnknownNameError, "unknown signal 'prbss'; expected one of:"),
    ("unknown identifier", "identify", lambda: ic.identify("sindy", _GOOD),
     errors.UnknownNameError,
     "unknown identifier 'sindy'; expected one of: dmdc, edmdc, mlp, n4sid, residual, sindyc, true"),
    ("unknown controller", "make_controller", lambda: ic.make_controller("pid", _model(), _TASK),
     errors.UnknownNameError, "unknown controller 'pid'; expected one of: koopman_mpc, lqr, mpc, nmpc"),
    ("unknown option", "identify", lambda: ic.identify("dmdc", _GOOD, svd_rnk=2),
     errors.OptionError, "got unknown option(s) 'svd_rnk'"),
    ("a plant parameter out of range", "make_env", lambda: ic.make_env("pendulum", masspole=-1.0),
     ValueError, "PendulumParams.masspole: expected a finite number > 0, received -1.0"),
    ("a negative signal amplitude", "signals", lambda: ic.signals.PRBS(amplitude=-1.0),
     errors.DataError, "amplitude"),
    ("Q of the wrong shape", "Task", lambda: ic.Task(x_ref=[0, 0], Q=np.eye(3), R=[[1.0]]),
     errors.DataError, "Q"),
    ("Q not positive semidefinite", "Task", lambda: ic.Task(x_ref=[0, 0], Q=np.diag([1.0, -1.0]), R=[[1.0]]),
     errors.DataError, "Q"),
    ("R not positive definite", "Task", lambda: ic.Task(x_ref=[0, 0], Q=np.eye(2), R=[[0.0]]),
     errors.DataError, "R"),
    ("bounds with u_min > u_max", "Task", lambda: ic.Task(x_ref=[0, 0], Q=np.eye(2), R=[[1.0]], u_min=[1], u_max=[-1]),
     errors.DataError, "u_min[0] = 1.0 > u_max[0] = -1.0"),
    ("a task for another plant", "make_controller",
     lambda: ic.make_controller("mpc", _model(), ic.control.pendulum_task()),
     ValueError, "n_x"),
    ("koopman_mpc on a model that is not lifted-linear", "make_controller",
     lambda: ic.make_controller("koopman_mpc", ic.identify("sindyc", _GOOD), _TASK),
     errors.IncompatibleError, "koopman_mpc needs a model that is linear in a lifted space"),
    ("the oracle for data without plant metadata", "identify",
     lambda: ic.identify("true", ic.Trajectory(x=_X, u=_U, dt=0.1)),
     errors.DataError, "the true model exists only for"),
    ("an unknown disturbance kind", "Disturbance",
     lambda: ic.closed_loop.Disturbance("ramp"), errors.DataError, "Disturbance.kind"),
    ("a state disturbance on a foreign gymnasium plant", "run_closed_loop",
     lambda: ic.run_closed_loop(__import__("gymnasium").make("Pendulum-v1"), ic.make_controller("lqr", _model(), _TASK),
                                ic.Task(x_ref=[1.0, 0.0, 0.0], Q=np.eye(3), R=[[1.0]]), n_steps=3,
                                disturbance=ic.closed_loop.Disturbance("step", target="state")),
     errors.DataError, "a state disturbance needs an idcontrol plant"),
    ("unknown estimator", "make_estimator", lambda: ic.make_estimator("kalman", _model()),
     errors.UnknownNameError, "unknown estimator 'kalman'; expected one of: ekf, kf, mhe"),
    ("a noise covariance that is not positive semidefinite", "make_estimator",
     lambda: ic.make_estimator("kf", _model(), Q_w=np.diag([1.0, -1.0])),
     errors.DataError, "Q_w: expected a positive semidefinite matrix, received smallest eigenvalue -1"),
    ("a measurement noise covariance that is not positive definite", "make_estimator",
     lambda: ic.make_estimator("ekf", _model(), R_v=0.0),
     errors.DataError, "R_v: expected a positive definite matrix, received smallest eigenvalue 0"),
    ("a noise covariance of the wrong shape", "make_estimator",
     lambda: ic.make_estimator("kf", _model(), R_v=np.eye(3)),
     errors.ShapeError, "R_v: expected a matrix of shape (2, 2), received shape (3, 3)"),
    ("an undetectable disturbance model", "make_estimator",
     lambda: ic.make_estimator("kf", ic.LinearModel([[1.0, 0.1], [0.0, 1.0]], [[0.0], [0.1]], dt=0.1),
                               disturbance="output"),
     errors.IncompatibleError, "the disturbance is not detectable from the measurements"),
    ("an estimator for a model of another size than the plant", "run_closed_loop",
     lambda: ic.run_closed_loop(_ENV, ic.make_controller("lqr", _model(), _TASK), _TASK, n_steps=3,
                                estimator=ic.make_estimator("kf", ic.identify("true", plant=ic.make_env("pendulum")))),
     errors.IncompatibleError, "the plant 'cart' gives 2 measured signals (its observation) but the estimator's "
                               "model 'true' has n_x=4"),
    ("an estimator on a foreign gymnasium plant without the needed signals", "run_closed_loop",
     lambda: ic.run_closed_loop(__import__("gymnasium").make("Pendulum-v1"), ic.make_controller("lqr", _model(), _TASK),
                                ic.Task(x_ref=[1.0, 0.0, 0.0], Q=np.eye(3), R=[[1.0]]), n_steps=3,
                                estimator=ic.make_estimator("kf", _model())),
     errors.IncompatibleError, "the plant 'Pendulum-v1' gives 3 measured signals (its observation) but the "
                               "estimator's model 'dmdc' has n_x=2"),
    ("output-only data given to an identifier without delays or reconstruct", "identify",
     lambda: ic.identify("dmdc", _OUT), errors.DataError,
     "fits a model of the state; pass delays=d or reconstruct=True"),
    ("delays longer than the data allows", "identify", lambda: ic.identify("dmdc", _OUT, delays=150),
     errors.DataError, "expected trajectories of more than 150 transitions"),
    ("an output map of the wrong shape", "Model.set_output_map", lambda: _model().set_output_map(np.eye(3)),
     errors.ShapeError, "expected an output map of shape (n_y, 2) (the model has n_x=2), received shape (3, 3)"),
    ("a measurement matrix of the wrong shape", "Observe", lambda: ic.envs.Observe(_ENV, outputs=np.ones((1, 3))),
     errors.ShapeError, "expected a matrix C of shape (n_y, 2)"),
    ("NaN in the outputs", "Trajectory", lambda: ic.Trajectory(y=np.full((11, 1), np.nan), u=_U, dt=0.1),
     errors.DataError, "Trajectory.y: expected finite values, received nan at index (0, 0)"),
    ("a log with non-uniform time", "Trajectory.from_dataframe",
     lambda: ic.Trajectory.from_dataframe(_LOG.assign(t=_LOG["t"] + 0.01 * (_LOG.index >= 40)), inputs=["force"],
                                          outputs=["position"]),
     errors.DataError, "column 't': expected uniform sampling (every step within 1 % of dt"),
    ("a log with missing columns", "Trajectory.from_dataframe",
     lambda: ic.Trajectory.from_dataframe(_LOG, inputs=["force"], outputs=["position", "theta"]),
     errors.DataError, "missing ['theta']"),
    ("an observe= name the plant does not have", "make_env", lambda: ic.make_env("pendulum", observe=("x", "phi")),
     errors.UnknownNameError, "observe: unknown name 'phi'; expected one of: x, x_dot, theta, theta_dot"),
    ("a task on outputs of the wrong size for the model's outputs", "make_controller",
     lambda: ic.make_controller("mpc", ic.identify("dmdc", _OUT, delays=1),
                                ic.Task(y_ref=[1.0, 0.0], Q_y=[1.0, 1.0], R=[[1.0]])),
     errors.ShapeError, "the task is on 2 output(s) (y_ref of shape (2,)) but the model has 1"),
    ("an output disturbance the measurements cannot tell from the state", "make_estimator",
     lambda: ic.make_estimator("kf", ic.identify("dmdc", _PEND4), disturbance="input_output",
                               output_disturbances=("x", "x_dot", "theta")),
     errors.IncompatibleError, "not detectable: expected rank [[A - I, B_d], [C, C_d]] = n_x + n_d"),
    ("a model whose state the plant does not measure, without an estimator", "run_closed_loop",
     lambda: ic.run_closed_loop(ic.make_env("cart", observe=("position",)),
                                ic.make_controller("mpc", _model(), _TASK), _TASK, n_steps=3),
     errors.IncompatibleError, "but the plant measures 1 signal(s) (outputs); expected estimator="),
    ("an estimator with another sampling period than the plant", "run_closed_loop",
     lambda: ic.run_closed_loop(_ENV, ic.make_controller("lqr", _model(), _TASK), _TASK, n_steps=3,
                                estimator=ic.make_estimator("kf", ic.LinearModel(np.eye(2), np.ones((2, 1)), dt=0.5))),
     errors.IncompatibleError, "steps dt=0.5 s but the plant 'cart' is sampled every"),
]


@pytest.mark.parametrize("what, where, call, exc, fragment", BAD_INPUTS, ids=[b[0] for b in BAD_INPUTS])
def test_bad_input_gets_a_clear_error(what, where, call, exc, fragment):
    with pytest.raises(exc) as info:
        call()
    assert fragment in str(info.value)
    # raised on purpose by idcontrol (or a plant's params), not from deep inside a library
    assert isinstance(info.value, errors.IdcontrolError) or where == "make_env"


def test_readme_lists_every_bad_input():
    readme = (Path(__file__).resolve().parents[1] / "docs" / "reliability.md").read_text()
    for what, where, *_ in BAD_INPUTS:
        assert re.search(rf"\|\s*{re.escape(what)}\s*\|\s*`?{re.escape(where)}", readme), what


# --- every public **kwargs entry point rejects unknown keys ----------------------------------------------

def _kwargs_entry_points():
    from idcontrol.control import CONTROLLERS
    from idcontrol.envs import PLANTS
    from idcontrol.models import IDENTIFIERS
    from idcontrol.signals import SIGNALS
    pend = [ic.collect(ic.make_env("pendulum"), ic.signals.closed_loop_excitation(ic.make_env("pendulum")),
                       n_steps=120, seed=0)]
    model = _model()
    points = [(f"make_env({p!r})", lambda p=p: ic.make_env(p, bogus_kw=1)) for p in PLANTS]
    points += [(f"make_signal({s!r})", lambda s=s: ic.signals.make_signal(s, bogus_kw=1)) for s in SIGNALS]
    points += [(f"identify({m!r})", lambda m=m: ic.identify(m, _GOOD if m != "residual" else pend, bogus_kw=1))
               for m in IDENTIFIERS]
    lifted = ic.identify("edmdc", _GOOD)
    points += [(f"make_controller({c!r})", lambda c=c: ic.make_controller(c, lifted if c == "koopman_mpc" else model,
                                                                       _TASK, bogus_kw=1)) for c in CONTROLLERS]
    points += [
        ("collect", lambda: ic.collect(_ENV, ic.signals.PRBS(), n_steps=3, bogus_kw=1)),
        ("run_closed_loop", lambda: ic.run_closed_loop(_ENV, ic.make_controller("lqr", model, _TASK), _TASK,
                                                       n_steps=3, bogus_kw=1)),
        ("evaluate_model", lambda: ic.evaluate_model(model, _GOOD, bogus_kw=1)),
        ("Task.with_", lambda: _TASK.with_(bogus_kw=1)),
        ("cart_task", lambda: ic.control.cart_task(bogus_kw=1)),
        ("pendulum_task", lambda: ic.control.pendulum_task(bogus_kw=1)),
        ("pendulum_hard_task", lambda: ic.control.pendulum_hard_task(bogus_kw=1)),
        ("LinearEnv", lambda: ic.envs.LinearEnv(np.eye(2), np.ones((2, 1)), dt=0.1, bogus_kw=1)),
        ("PlantSpec", lambda: ic.envs.PlantSpec("cart", type(_ENV), "idcontrol/Cart-v0", "", bogus_kw=1)),
    ]
    from idcontrol.models.dmdc import DMDcOptions
    from idcontrol.models.edmdc import EDMDcOptions
    from idcontrol.models.n4sid import N4SIDOptions
    from idcontrol.models.neural import MLPOptions
    from idcontrol.models.reconstruct import ReconstructOptions
    from idcontrol.models.residual import ResidualOptions, SparseResidualOptions
    from idcontrol.models.sindyc import SINDyCOptions
    from idcontrol.models.true import TrueOptions
    points += [(cls.__name__, lambda cls=cls: cls(bogus_kw=1))
               for cls in (DMDcOptions, EDMDcOptions, SINDyCOptions, TrueOptions, MLPOptions,
                           ResidualOptions, SparseResidualOptions, N4SIDOptions, ReconstructOptions)]
    points.append(("identify(reconstruct=)", lambda: ic.identify("sindyc", _OUT, reconstruct={"bogus_kw": 1})))
    try:
        from idcontrol.learning import learn_episodic
        points.append(("learn_episodic", lambda: learn_episodic(ic.make_env("pendulum"), "dmdc", "lqr",
                                                                ic.control.pendulum_task(), 1, bogus_kw=1)))
    except ImportError:
        pass
    return points


def test_every_public_kwargs_entry_point_rejects_unknown_keys():
    for name, call in _kwargs_entry_points():
        with pytest.raises(TypeError, match="bogus_kw") as info:
            call()
        assert "bogus_kw" in str(info.value), name


# --- failures in the loop -------------------------------------------------------------------------------

def test_stress_reduced_no_nan_no_out_of_bounds():
    from idcontrol.scenarios.stress import StressConfig, run_stress
    res = run_stress(StressConfig(total_steps=600, episode_steps=30, seed=1))
    assert res.steps == 600 and res.ok, res
    # the broken models were really exercised: some combinations were refused or fell back
    assert res.fallback_steps > 0 or any("refused" in v for v in res.per_combination.values())
