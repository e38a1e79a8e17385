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
_PEND = ic.collect(ic.make_env("pendulum"), ic.signals.closed_loop_excitation(ic.make_env("pendulum")), n_steps=100,
                   seed=0)
_TASK = ic.control.cart_task()
_X = np.zeros((11, 2))
_U = np.zeros((10, 1))
_OUT = ic.collect(ic.make_env("cart", observe=("position",)), ic.signals.PRBS(amplitude=2.0), n_steps=100, seed=0)
_LOG = _OUT.to_dataframe()
_PEND4 = ic.collect(ic.make_env("pendulum"), ic.signals.closed_loop_excitation(ic.make_env("pendulum")), n_steps=200,
                    seed=0)


def _model():
    return ic.identify("dmdc", _GOOD)


# small PRBS episodes that stay clear of the walls and the speed clip (linear data), a sine, the position alone
_PRBS_SMALL = [ic.collect(_ENV, ic.signals.PRBS(amplitude=3.0), n_steps=100, seed=s) for s in (0, 1)]
_SINE = ic.collect(_ENV, ic.signals.make_signal("sine", amplitude=2.0, frequency=0.5), n_steps=300, seed=0)
_LONG = ic.collect(_ENV, ic.signals.PRBS(amplitude=3.0), n_steps=200, seed=0)
_POSITION = ic.Trajectory(x=_LONG.x[:, :1], u=_LONG.u, dt=_LONG.dt)


def _nan_data():
    """Recorded data with a NaN, as a duck-typed trajectory (a Trajectory refuses NaN itself)."""
    import types
    x = _LONG.x.copy()
    x[10, 1] = np.nan
    return types.SimpleNamespace(x=x, y=None, u=_LONG.u, dt=_LONG.dt, clipped=None, state_names=_LONG.state_names,
                                 input_names=_LONG.input_names)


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
     errors.UnknownNameError, "unknown controller 'pid'; expected one of: deepc, koopman_mpc, lqr, mpc, nmpc, spc"),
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
    ("too little data for the Hankel depth (DeePC, SPC)", "make_controller",
     lambda: ic.make_controller("deepc", _PRBS_SMALL[0].segment(0, 30), _TASK, T_ini=1),
     errors.DataError, "too little data for the Hankel depth T_ini + N = 1 + 45 = 46"),
    ("data not persistently exciting enough (too few samples)", "make_controller",
     lambda: ic.make_controller("deepc", _PRBS_SMALL[0].segment(0, 60), _TASK, T_ini=1),
     errors.DataError, "35 more samples needed"),
    ("data not persistently exciting enough (a poor input)", "make_controller",
     lambda: ic.make_controller("spc", _SINE, _TASK.with_(horizon=20), T_ini=1),
     errors.DataError, "persistently exciting of order 2 only"),
    ("T_ini shorter than the system's lag", "make_controller",
     lambda: ic.make_controller("deepc", _POSITION, ic.Task(x_ref=[1.0], Q=[[1.0]], R=[[0.01]], horizon=20),
                                T_ini=1),
     errors.DataError, "T_ini = 1 is shorter than the lag of the system in the data"),
    ("data with NaN (DeePC, SPC)", "make_controller",
     lambda: ic.make_controller("deepc", _nan_data(), _TASK.with_(horizon=20)),
     errors.DataError, "data[0].x: expected finite values, received nan at sample 10"),
    ("trajectories of different sampling periods", "make_controller",
     lambda: ic.make_controller("spc", [_PRBS_SMALL[0], ic.Trajectory(x=_PRBS_SMALL[1].x, u=_PRBS_SMALL[1].u, dt=0.1)],
                                _TASK.with_(horizon=20)),
     errors.DataError, "data[1]: expected the sampling period of data[0], dt = 0.0333333 s, received dt = 0.1 s"),
    ("a model given to a direct controller", "make_controller", lambda: ic.make_controller("deepc", _model(), _TASK),
     errors.IncompatibleError, "a direct controller is built from recorded data, no model"),
    ("data given to a model-based controller", "make_controller", lambda: ic.make_controller("mpc", _GOOD, _TASK),
     errors.IncompatibleError, "expected a model (ic.identify(...) gives one), received recorded data (Trajectory)"),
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
    ("an ensemble of 1", "identify", lambda: ic.identify("dmdc", _GOOD, ensemble=1),
     errors.DataError, "identify('dmdc'): ensemble: expected an int >= 2 members"),
    ("an ensemble larger than the data allows (segments too short)", "identify",
     lambda: ic.identify("dmdc", _GOOD, ensemble=50),
     errors.DataError, "cuts into segments of 4 transitions for 50 members, shorter than the 5 a segment needs"),
    ("an ensemble larger than the data allows (fewer segments than members)", "identify",
     lambda: ic.identify("dmdc", _GOOD, ensemble=10, ensemble_block_length=100),
     errors.DataError, "expected at least 10 segments of 100 transitions (one per member), received 2"),
    ("an ensemble whose members disagree in size", "EnsembleModel",
     lambda: __import__("idcontrol.models.ensemble").models.ensemble.EnsembleModel(
         _model(), [_model(), ic.identify("dmdc", _PEND)]),
     errors.ShapeError, "member 1: expected the nominal model's sizes n_x=2, n_u=1, dt=0.0333333, n_z=2, received "
                        "n_x=4"),
    ("a model covariance that is not positive semidefinite", "Model.residual_covariance",
     lambda: setattr(_model(), "residual_covariance", np.diag([1.0, -1.0])),
     errors.DataError, "dmdc.residual_covariance: value: expected a positive semidefinite matrix, received smallest "
                       "eigenvalue -1"),
    ("a start covariance that is not positive semidefinite", "propagate",
     lambda: __import__("idcontrol.models.uncertainty").models.uncertainty.propagate(
         _model(), np.zeros(2), np.zeros((3, 1)), Sigma0=np.diag([1.0, -1.0])),
     errors.DataError, "propagate('dmdc'): Sigma0: expected a positive semidefinite matrix"),
    ("an unknown keyword of a task preset", "ic.control.TASKS", lambda: ic.control.TASKS["cart_tracking"](horizn=3),
     errors.OptionError, "cart_tracking_task() got unknown option(s) 'horizn'; valid options: Q, R, amplitude"),
    ("a task start of the wrong shape", "Task", lambda: _TASK.with_(x0=[0.0, 0.0, 0.0]),
     errors.ShapeError, "Task.x0: expected shape (2), received shape (3,)"),
    ("state scales that are not positive", "PlantSpec",
     lambda: ic.envs.PlantSpec("cart", type(_ENV), "idcontrol/Cart-v0", "", state_scales=(30.0, 0.0)),
     errors.ConfigError, "state_scales: expected one finite scale > 0 per state, received (30.0, 0.0)"),
    ("a typo in a benchmark grid's nested options", "BenchmarkConfig",
     lambda: _grid(controller_options={"mpc": {"horizn": 3}}),
     errors.ConfigError, "BenchmarkConfig.controller_options.mpc: make_controller('mpc') got unknown option(s) "
                         "'horizn'; valid options: adaptive_rho_interval"),
    ("a typo in a benchmark grid's task options", "expand_grid",
     lambda: _expand(_grid(plant_options={"cart": {"task_options": {"horizn": 3}}})),
     errors.ConfigError, "BenchmarkConfig.plant_options.cart.task_options: cart_task() got unknown option(s) "
                         "'horizn'"),
    ("a benchmark executor that does not start", "run_benchmark", lambda: _no_scheduler(),
     errors.ExecutorError, "run_benchmark: executor 'dask' (scheduler tcp://127.0.0.1:"),
]


def _grid(**options):
    from idcontrol.benchmark import BenchmarkConfig
    return BenchmarkConfig(plants=("cart",), identifiers=("dmdc",), controllers=("mpc",), seeds=1, **options)


def _expand(cfg):
    from idcontrol.benchmark import expand_grid
    return expand_grid(cfg)


def _no_scheduler():
    """``run_benchmark`` on Dask with nothing listening at the scheduler's address (a 1 s connect timeout)."""
    import socket
    import tempfile

    from idcontrol.benchmark import run_benchmark
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        port = sock.getsockname()[1]
    cfg = _grid(conditions=({"name": "nominal", "n_steps": 5, "n_train": 40},), evaluate=False)
    try:
        import dask
        import distributed  # noqa: F401 -- its config defaults loaded before the config is set, and kept after
        timeout = dask.config.set({"distributed.comm.timeouts.connect": "1s"})
    except ImportError:                           # without Dask the executor does not start either
        import contextlib
        timeout = contextlib.nullcontext()
    with timeout, tempfile.TemporaryDirectory() as out:
        run_benchmark(cfg, out, executor="dask", scheduler_address=f"tcp://127.0.0.1:{port}", progress=False)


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
    data = {c: _GOOD for c in CONTROLLERS if getattr(ic.control.controller_class(c), "direct", False)}
    points += [(f"make_controller({c!r})", lambda c=c: ic.make_controller(
        c, data.get(c, lifted if c == "koopman_mpc" else model), _TASK, bogus_kw=1)) for c in CONTROLLERS]
    points += [
        ("collect", lambda: ic.collect(_ENV, ic.signals.PRBS(), n_steps=3, bogus_kw=1)),
        ("run_closed_loop", lambda: ic.run_closed_loop(_ENV, ic.make_controller("lqr", model, _TASK), _TASK,
                                                       n_steps=3, bogus_kw=1)),
        ("evaluate_model", lambda: ic.evaluate_model(model, _GOOD, bogus_kw=1)),
        ("Task.with_", lambda: _TASK.with_(bogus_kw=1)),
        ("cart_task", lambda: ic.control.cart_task(bogus_kw=1)),
        ("pendulum_task", lambda: ic.control.pendulum_task(bogus_kw=1)),
        ("pendulum_hard_task", lambda: ic.control.pendulum_hard_task(bogus_kw=1)),
        *[(f"TASKS[{t!r}]", lambda t=t: ic.control.TASKS[t](bogus_kw=1)) for t in ic.control.TASKS],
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
