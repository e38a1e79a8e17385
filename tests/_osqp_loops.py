"""The closed loops in which the tests solve with OSQP (test helper, not part of the package).

Every linear MPC the tests run with OSQP -- the sparse ``"mpc"``, the condensed
``"koopman_mpc"`` with ``qp_solver="osqp"``, the MPC whose model is replaced in the loop,
the relinearised MPC and the offset-free MPC -- appears in :data:`OSQP_LOOPS` once, with the
task, start and length the tests use.  ``tests/test_mpc_accuracy.py`` checks over
:data:`DATA_SEEDS` that none comes near OSQP's ``max_iter``; ``examples/osqp_iterations.py``
prints the same numbers under several OpenBLAS kernels and OSQP settings.  Import it in a
test as ``from _osqp_loops import ...`` (pytest puts ``tests/`` on the path).
"""

from __future__ import annotations

import warnings
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

import idcontrol as ic
from idcontrol.closed_loop import Disturbance
from idcontrol.control import make_controller
from idcontrol.experiment import Experiment, collect_training_data

__all__ = ["LOOPS", "DATA_SEEDS", "OSQPLoopCase", "OSQP_LOOPS", "EXTRA_LOOPS", "training_data", "closed_loop",
           "run_case", "blas_kernel"]

#: task preset -> (plant, start, closed-loop steps): from where the benchmark starts each task, through
#: the phases where the bounds are active (the cart's braking point; the hard pendulum's tilted start)
LOOPS = {"cart": ("cart", [0.0, 0.0], 140),
         "pendulum": ("pendulum", [0.0, 0.0, 0.1, 0.0], 60),
         "pendulum_hard": ("pendulum", [0.0, 0.0, 0.3, 0.0], 60)}

#: the data seeds over which the iteration counts are checked
DATA_SEEDS = tuple(range(5))


def training_data(plant: str, seed: int = 0):
    """400 training samples (the cart: PRBS; the pendulum: LQR plus PRBS dither)."""
    env = ic.make_env(plant)
    if plant == "cart":
        return ic.collect(env, ic.signals.PRBS(amplitude=10.0), n_steps=400, seed=seed)
    exc = ic.signals.closed_loop_excitation(env, dither=ic.signals.PRBS(amplitude=3.0, min_hold=3))
    return ic.collect(env, exc, n_steps=400, seed=seed)


def closed_loop(ctrl, plant: str, x0, n_steps: int,
                on_step: Callable | None = None) -> Iterator[tuple[int, np.ndarray]]:
    """Run ``ctrl`` on the true ``plant`` from ``x0``; yield ``(k, u)`` after each ``act``.

    ``on_step(k, ctrl)`` is called before each ``act`` (a model swap, say).  Stops, with an
    AssertionError, if the plant terminates.
    """
    env = ic.make_env(plant)
    obs, _ = env.reset(options={"state": np.asarray(x0, dtype=float)})
    for k in range(n_steps):
        if on_step is not None:
            on_step(k, ctrl)
        u = ctrl.act(obs)
        yield k, u
        obs, _, terminated, _, _ = env.step(u)
        assert not terminated, f"the plant terminated at step {k}"


@dataclass(frozen=True)
class OSQPLoopCase:
    """One closed loop solved by OSQP.

    Attributes
    ----------
    name : str
        ``"<controller>/<task>[-<identifier>]"``.
    run : callable
        ``run(seed, options) -> list of StepInfo``: the loop's step records, with ``options``
        (OSQP options of the controller, such as ``{"adaptive_rho_interval": 25}``) added.
    uses_data : bool
        The model is identified from :func:`training_data` of ``seed``; else the seed is unused.
    """

    name: str
    run: Callable
    uses_data: bool


def _plain(controller: str, task_name: str, identifier: str | None, **extra) -> Callable:
    def run(seed: int, options: dict) -> list:
        plant = LOOPS[task_name][0]
        model = ic.identify("true", plant=plant) if identifier is None else ic.identify(identifier,
                                                                                        training_data(plant, seed))
        ctrl = make_controller(controller, model, ic.control.TASKS[task_name](), qp_solver="osqp", **extra,
                               **options)
        for _ in closed_loop(ctrl, *LOOPS[task_name]):
            pass
        return ctrl.history
    return run


def _swapped(task_name: str) -> Callable:
    """DMDc fitted on two stretches of the data, written into the same QP every 10 steps."""
    def run(seed: int, options: dict) -> list:
        traj = training_data(LOOPS[task_name][0], seed)
        models = [ic.identify("dmdc", traj.segment(0, 250)), ic.identify("dmdc", traj.segment(150, 400))]
        ctrl = make_controller("mpc", models[0], ic.control.TASKS[task_name](), qp_solver="osqp", **options)

        def swap(k, c):
            if k and k % 10 == 0:
                assert c.update_model(models[(k // 10) % 2])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ic.control.ControllerWarning)
            for _ in closed_loop(ctrl, *LOOPS[task_name], on_step=swap):
                pass
        return ctrl.history
    return run


def _offset_free(seed: int, options: dict) -> list:
    """The default benchmark's "mismatch + offset-free" cell of ``cart_tracking`` (DMDc on 500 PRBS samples
    of the nominal cart, the closed loop on a cart 15 % heavier through a Kalman filter that estimates an
    input disturbance, 200 steps), solved by OSQP."""
    exp = Experiment(plant="cart", task="cart_tracking", identifier="dmdc", controller="mpc", n_train=500, seed=seed)
    data = collect_training_data(exp)
    model = ic.identify("dmdc", data)
    task = ic.control.TASKS["cart_tracking"]()
    ctrl = make_controller("mpc", model, task, offset_free=True, qp_solver="osqp", **options)
    est = ic.make_estimator("kf", model, data=data, disturbance="input")
    ic.run_closed_loop(ic.make_env("cart", mass=1.15), ctrl, task, n_steps=200, x0=task.x0,
                       estimator=est, seed=seed)
    return ctrl.history


#: every OSQP loop of the tests
OSQP_LOOPS = (
    [OSQPLoopCase(f"mpc/{t}", _plain("mpc", t, None), False) for t in LOOPS]
    + [OSQPLoopCase(f"koopman_mpc/{t}-{i}", _plain("koopman_mpc", t, i), True)
       for t, i in (("cart", "edmdc"), ("pendulum", "dmdc"), ("pendulum_hard", "edmdc"), ("pendulum_hard", "dmdc"))]
    + [OSQPLoopCase(f"mpc, model replaced/{t}-dmdc", _swapped(t), True) for t in LOOPS]
    + [OSQPLoopCase("mpc, relinearized/pendulum_hard", _plain("mpc", "pendulum_hard", None, relinearize=True), False),
       OSQPLoopCase("mpc, offset-free/cart_tracking-dmdc", _offset_free, True)]
)


def _pushed_into_the_bound(seed: int, options: dict) -> list:
    """The cart under a constant 1 N push toward its goal, offset-free: near the goal the plan runs
    through the soft position bound (slacks of 8 m in the prediction), where ADMM is slowest."""
    model = ic.identify("true", plant="cart")
    task = ic.control.cart_task()
    ctrl = make_controller("mpc", model, task, offset_free=True, qp_solver="osqp", **options)
    est = ic.make_estimator("kf", model, disturbance="input")
    push = Disturbance(kind="step", magnitude=1.0, target="input")
    ic.run_closed_loop(ic.make_env("cart"), ctrl, task, n_steps=200, disturbance=push, estimator=est, seed=0)
    return ctrl.history


#: loops measured by examples/osqp_iterations.py, not held to half of max_iter by the tests: the exact
#: penalty of soft bounds active over much of the horizon is where ADMM needs most iterations (DAQP,
#: the default at these sizes, solves it exactly)
EXTRA_LOOPS = [OSQPLoopCase("mpc, offset-free, pushed through its soft bound/cart", _pushed_into_the_bound, False)]


def run_case(case: OSQPLoopCase, seed: int, options: dict | None = None) -> tuple[int, int]:
    """``(worst iterations of a step, its step)`` of ``case`` for data ``seed``."""
    its = [info.iterations for info in case.run(seed, dict(options or {}))]
    k = int(np.argmax(its))
    return int(its[k]), k


def blas_kernel() -> str:
    """The BLAS kernel(s) numpy and scipy use in this process (threadpoolctl), e.g. ``"Haswell"``."""
    import scipy.linalg  # noqa: F401 - scipy's BLAS loads with it
    import threadpoolctl
    kernels = sorted({str(lib.get("architecture") or lib.get("internal_api")) for lib in threadpoolctl.threadpool_info()
                      if lib.get("user_api") == "blas"})
    return "/".join(kernels) or "unknown"
