"""The one step loop of the package: :func:`run_closed_loop`.

A run has three parts, each a method of the private ``_ClosedLoop``: the setup (every
argument checked, the plant built with its parameters, reset with the run's seed), one
step (measure, estimate, act, apply the input and the disturbances to the plant, feed the
learner) and the result (the records scored into a
:class:`~idcontrol.closed_loop.ClosedLoopResult`).  What the controller acts on -- the
measurement, an estimate, the window of a delay model -- is chosen by
:func:`~idcontrol.closed_loop.feedback.choose_feedback`.

A task on outputs (``task.y_ref``) is scored on the true plant's outputs: the components
of the true state named by ``task.output_names`` (else the plant's own output map applied
to it), noise-free, with ``Q_y`` about ``y_ref`` (or its reference).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import numpy as np

from ..control.offset_free import is_offset_free, set_disturbance
from ..control.tracking import SteadyStates
from ..data import _check_box_env, _env_dt
from ..envs import make_env
from ..envs.observe import measures_state
from ..envs.registry import PLANTS
from ..errors import (
    DataError,
    IncompatibleError,
    ShapeError,
    UnknownNameError,
    as_array,
    check_int,
    check_options,
)
from ..models.true import TrueModel
from .feedback import EstimatedState, choose_feedback
from .metrics import compute_metrics, estimation_metrics
from .perturbations import Disturbance
from .result import ClosedLoopResult

__all__ = ["run_closed_loop"]

_RUN_OPTIONS = {"x0", "reset_options", "measurement_noise", "disturbance", "plant_params", "oracle", "settle_band",
                "labels"}


def run_closed_loop(env, controller, task, n_steps: int = 300, seed: int | None = 0, *, model_update=None,
                    reference=None, on_step=None, estimator=None, **options) -> ClosedLoopResult:
    """Run ``controller`` on the true plant ``env`` and score it with ``task``.

    Each step: the measurement ``y_k`` (the plant's observation plus any measurement
    noise) goes to ``controller.act``, whose input ``u_k`` is applied (plus any input
    disturbance) for one sampling period; the plant's true state is recorded and
    scored.  With a ``model_update``, the transition ``(y_k, u_k, y_{k+1})`` then goes
    to the learner and, when its model changed, the new model to the controller.
    With an ``estimator``, the controller acts on the estimate
    ``x_hat_k = estimator.update(C y_k, u_{k-1})`` instead of ``y_k`` (``y_k`` itself on a
    plant that measures outputs).  A model on delay coordinates acts on the window of
    the recent outputs and inputs, a latent-state model with its own noise model (N4SID)
    on a Kalman filter the loop makes; see :mod:`idcontrol.closed_loop.feedback` (the
    warm-up of a delay model is there).

    Parameters
    ----------
    env : gymnasium.Env
        The true plant: an idcontrol plant or any env with Box spaces (its observation
        taken as the state).  The states recorded and scored are ``info["state"]`` where
        the env gives it: the true state, also of a plant that measures outputs.
    controller : object with ``reset()`` and ``act(x) -> u``
    task : Task
        Reference, weights and bounds the run is scored with: on the plant's state, or
        on its outputs (``task.y_ref``: scored on the true plant's outputs named by
        ``task.output_names``, see the module docstring).
    n_steps : int
        Inputs to apply; fewer if the plant terminates.
    seed : int or None
        Seeds the plant's reset, measurement noise and disturbances.
    model_update : object with ``update(x, u, x_next) -> bool`` and ``model``, optional
        An online learner (:class:`~idcontrol.learning.RecursiveDMDc`,
        :class:`~idcontrol.learning.SlidingWindowSINDYc`,
        :class:`~idcontrol.learning.KnownModels`): fed every measured transition after
        the plant's step; when ``update`` returns True, ``controller.update_model(
        model_update.model)`` is called (the controller must have it).  The wall time of
        both together is ``update_times``, apart from ``solve_times``.
    reference : ReferenceSchedule, optional
        A piecewise-constant reference (anything with ``at(t) -> x_ref``):
        ``controller.set_reference(x_ref)`` is called at step 0 and whenever it changes
        (the controller must have it), and the cost, RMSE, settling time and overshoot
        are taken about the reference in force at each step (``references``) instead
        of ``task.x_ref``.  ``u_ref`` stays the task's.  Without a schedule, a tracking
        task (``task.reference``) is scored about ``task.reference.at(k dt)`` and the
        true plant's steady-state input there (``u_references``; see the module
        docstring); the controller sees the reference itself, over its horizon.
    on_step : callable, optional
        ``on_step(k, controller)``, called after ``controller.reset()`` with ``k = 0``
        and after each step (model update included) with the number of steps done,
        for per-step records such as the controller's current model; not timed.
    estimator : Estimator, optional
        A state estimator (:func:`idcontrol.make_estimator`) on the controller's model,
        at the plant's sampling period.  It is reset at the first measurement (prior
        mean ``C^+ C y_0``, or ``C^+ y_0`` on a plant that measures outputs; its default
        prior covariance), is given ``C y_k`` (its measurement matrix applied to the
        noisy measurement of the whole state), or the measured outputs ``y_k`` as they
        are, and the input applied since the last step, and the controller acts on its
        estimate.  The result
        holds the estimates (``x_hat``) and their wall times (``estimate_times``,
        apart from ``solve_times``); the metrics, the estimation error
        (``estimation_rmse``, with ``measurement_rmse`` for comparison).

    Other Parameters
    ----------------
    x0 : array-like
        Initial state (idcontrol plants; any env whose reset takes ``options={"state": x0}``).
        Default: the task's start ``task.x0`` (every preset has one) unless
        ``reset_options`` names a ``"state"``; a task without a start leaves it to the
        plant's own reset (the seed's draw).
    reset_options : dict
        Passed to ``env.reset(options=...)`` (other Gymnasium envs).
    measurement_noise : float or array-like
        Standard deviation of Gaussian noise on what the controller sees, one per
        observed signal (true states are scored).
    disturbance : Disturbance or list of Disturbance
    plant_params : dict
        Run on a copy of the idcontrol plant with these parameters changed (model
        mismatch: e.g. ``{"masspole": 0.13}``).
    oracle : ClosedLoopResult
        A run of the same controller kind on the true model: fills ``metrics.cost_ratio``.
    settle_band : float
        Relative band for the settling time (default 0.02).
    labels : dict
        Names recorded with the result (controller, model, plant, ...).

    Returns
    -------
    ClosedLoopResult
    """
    check_options("run_closed_loop", options, _RUN_OPTIONS)
    check_int("run_closed_loop", "n_steps", n_steps, 1, error=DataError)
    run = _ClosedLoop(env, controller, task, seed, model_update=model_update, reference=reference, on_step=on_step,
                      estimator=estimator, options=options)
    run.start()
    for k in range(n_steps):
        if run.step(k, last=k + 1 == n_steps):
            break
    return run.result()


class _ClosedLoop:
    """One run of :func:`run_closed_loop`: its checked setup, the records of its steps, and its result.

    The measurement noise and the disturbances draw from one generator seeded by the run's
    seed, in the order of the steps, so the same seed gives the same run.
    """

    def __init__(self, env, controller, task, seed, *, model_update, reference, on_step, estimator,
                 options: dict[str, Any]):
        _check_hooks(controller, task, model_update, reference, on_step)
        _check_box_env(env)
        env = _with_params(env, options.get("plant_params"))
        dt = _env_dt(env, None)
        self.unwrapped = unwrapped = getattr(env, "unwrapped", env)
        self.n_obs = n_obs = int(np.prod(env.observation_space.shape))
        self.n_x = n_x = _state_size(env)
        self.n_u = n_u = int(np.prod(env.action_space.shape))
        if estimator is not None:
            _check_estimator(estimator, controller, env, dt)
        self.offset_free = is_offset_free(controller)
        if self.offset_free and (estimator is None or getattr(estimator, "disturbance_model", None) is None):
            got = "no estimator" if estimator is None else \
                f"an estimator with disturbance={getattr(estimator, 'disturbance_model', None)!r}"
            raise IncompatibleError("run_closed_loop: an offset-free controller needs an estimator of its input "
                                    "disturbance; expected estimator=ic.make_estimator(..., disturbance='input') "
                                    f"(or 'input_output' when it measures more outputs than it has inputs), "
                                    f"received {got}")
        if task.n_u != n_u:
            raise DataError(f"run_closed_loop: task has n_u={task.n_u}; the plant has n_u={n_u}")
        if not task.is_output_task and task.n_x != n_x:
            raise DataError(f"run_closed_loop: task has n_x={task.n_x}, n_u={task.n_u}; the plant has n_x={n_x}, "
                            f"n_u={n_u}")
        #: the task's outputs of the true state (None for a task on the state)
        self.C_task = _task_outputs(env, task, n_x) if task.is_output_task else None
        self.rng = np.random.default_rng([0 if seed is None else seed, 7])
        self.noise = np.broadcast_to(as_array("measurement_noise", options.get("measurement_noise", 0.0)), (n_obs,))
        self.noisy = bool(np.any(self.noise > 0))
        dists = options.get("disturbance") or []
        self.dists = [dists] if isinstance(dists, Disturbance) else list(dists)
        if any(d.target == "state" for d in self.dists) and not hasattr(unwrapped, "state"):
            raise DataError("run_closed_loop: a state disturbance needs an idcontrol plant (with a settable state)")
        x0 = options.get("x0")
        self.reset_opts = dict(options.get("reset_options") or {})
        if x0 is None and "state" not in self.reset_opts:
            x0 = task.x0        # the task's start (None: the plant's reset decides)
        if x0 is not None:
            self.reset_opts["state"] = as_array("x0", x0, shape=(n_x,))
        u_low, u_high = env.action_space.low.astype(float), env.action_space.high.astype(float)
        self.feed = choose_feedback(controller, env, estimator, u_low, u_high)
        estimator = self.feed.estimator
        self.env, self.controller, self.task, self.seed, self.dt = env, controller, task, seed, dt
        self.model_update, self.reference, self.on_step, self.estimator = model_update, reference, on_step, estimator
        self.options = options
        # the records of the steps
        self.xs, self.ys, self.us, self.times, self.infos = [], [], [], [], []
        self.refs, self.update_times, self.updated = [], [], []
        self.x_hats, self.estimate_times = [], []
        self.invalid = 0
        self.terminated = False
        self.x_ref = None

    # --- the start -------------------------------------------------------------------------------------
    def start(self) -> None:
        """Reset the plant, the controller and the estimator; take the first measurement."""
        env, controller = self.env, self.controller
        obs, info = env.reset(seed=self.seed, options=self.reset_opts or None)
        u_low, u_high = env.action_space.low.astype(float), env.action_space.high.astype(float)
        self.u_ref_safe = np.clip(self.task.u_ref, u_low, u_high)
        self.xs.append(self._true_state(obs, info))
        controller.reset()
        if self.on_step is not None:
            self.on_step(0, controller)
        self.y = self._measure(obs)
        self.feed.reset(self.y)

    def _true_state(self, obs, info) -> np.ndarray:
        if isinstance(info, dict) and "state" in info:
            return np.asarray(info["state"], dtype=float).ravel()
        return np.asarray(obs, dtype=float).ravel()

    def _measure(self, obs) -> np.ndarray:
        y = np.asarray(obs, dtype=float).ravel()
        return y + self.noise * self.rng.standard_normal(self.n_obs) if self.noisy else y

    # --- one step --------------------------------------------------------------------------------------
    def step(self, k: int, last: bool) -> bool:
        """Step ``k``: act on the measurement, apply the input, learn; True when the episode ended."""
        controller, model_update = self.controller, self.model_update
        y = self.y
        self._follow_reference(k)
        self.ys.append(y)
        u = self._act(self._estimate(y))
        obs, terminated, truncated, info = self._apply(k, u)
        self.xs.append(self._true_state(obs, info))
        done = terminated or truncated or last
        # the last measurement is recorded without noise: the controller never sees it
        y_next = np.asarray(obs, dtype=float).ravel() if done else self._measure(obs)
        if model_update is not None:
            t0 = time.perf_counter()
            changed = bool(model_update.update(y, u, y_next)) and bool(controller.update_model(model_update.model))
            self.update_times.append(time.perf_counter() - t0)
            self.updated.append(changed)
        if self.on_step is not None:
            self.on_step(k + 1, controller)
        self.y = y_next
        self.terminated = terminated
        return bool(terminated or truncated)

    def _follow_reference(self, k: int) -> None:
        """With a reference schedule: hand the controller the reference of step ``k`` when it changes."""
        if self.reference is None:
            return
        r = np.asarray(self.reference.at(k * self.dt), dtype=float)
        if self.x_ref is None or not np.array_equal(r, self.x_ref):
            self.controller.set_reference(r)
        self.x_ref = r
        self.refs.append(r)

    def _estimate(self, y: np.ndarray) -> np.ndarray:
        """What the controller acts on: the measurement, the estimator's estimate from it, or a delay window."""
        u_prev = self.us[-1] if self.us else None
        if not isinstance(self.feed, EstimatedState):
            return self.feed.state(y, u_prev)
        t0 = time.perf_counter()
        x_hat = self.feed.state(y, u_prev)
        self.estimate_times.append(time.perf_counter() - t0)
        self.x_hats.append(x_hat)
        return x_hat

    def _act(self, x_seen: np.ndarray) -> np.ndarray:
        """The controller's input, timed; a non-finite or misshapen one is replaced by the clipped ``u_ref``."""
        controller = self.controller
        t0 = time.perf_counter()
        if self.offset_free:        # the target calculation for the estimated disturbance is the controller's work
            set_disturbance(controller, self.estimator)
        u = controller.act(x_seen)
        self.times.append(time.perf_counter() - t0)
        u = np.asarray(u, dtype=float).reshape(-1)
        if u.shape != (self.n_u,) or not np.all(np.isfinite(u)):
            self.invalid += 1
            u = self.u_ref_safe.copy()
        self.infos.append(getattr(controller, "last_info", None))
        self.us.append(u)
        return u

    def _apply(self, k: int, u: np.ndarray):
        """One step of the plant under ``u`` and the disturbances: ``(obs, terminated, truncated, info)``."""
        env, unwrapped, dt = self.env, self.unwrapped, self.dt
        u_plant = u.copy()
        for d in self.dists:
            if d.target == "input":
                u_plant = u_plant + d.value(k, dt, self.n_u, self.rng)
        obs, _, terminated, truncated, info = env.step(u_plant.astype(env.action_space.dtype))
        state_d = [d.value(k, dt, self.n_x, self.rng) for d in self.dists if d.target == "state"]
        if state_d:
            unwrapped.state = unwrapped.state + np.sum(state_d, axis=0)
            obs = _observation(env)
            info = {**info, "state": unwrapped.state.copy()}
        return obs, terminated, truncated, info

    # --- the result ------------------------------------------------------------------------------------
    def result(self) -> ClosedLoopResult:
        """The records scored into a :class:`ClosedLoopResult` (with its cost ratio when given an oracle)."""
        task, dt, unwrapped, estimator, options = self.task, self.dt, self.unwrapped, self.estimator, self.options
        model_update, controller, n_x, n_u = self.model_update, self.controller, self.n_x, self.n_u
        self.ys.append(self.y)
        X, Y, U = np.array(self.xs), np.array(self.ys), np.array(self.us)
        # what the task weighs: the true states, or the true outputs of a task on outputs
        Z = X if self.C_task is None else X @ self.C_task.T
        scored = task.as_state_task()
        R = None if self.reference is None else np.array(self.refs + self.refs[-1:])
        U_ref = None
        if self.reference is None and task.reference is not None:
            R = np.asarray(task.reference.at(dt * np.arange(X.shape[0])), dtype=float)
            if task.input_reference != "fixed":
                U_ref = _plant_steady_inputs(unwrapped, task, R[:U.shape[0]], self.C_task)
        labels = {"controller": getattr(controller, "name", type(controller).__name__),
                  "model": getattr(getattr(controller, "model", None), "name", "?"),
                  "plant": getattr(unwrapped, "plant_name", getattr(getattr(self.env, "spec", None), "id", "?")),
                  "seed": self.seed, **({} if estimator is None else {"estimator": getattr(estimator, "name", "?")}),
                  **({"feedback": self.feed.kind} if self.feed.kind != "measured" else {}),
                  **dict(options.get("labels") or {})}
        times = np.array(self.times)
        metrics = compute_metrics(Z, U, dt, scored, times, self.infos, self.terminated, self.invalid,
                                  settle_band=float(options.get("settle_band", 0.02)), x_ref=R, u_ref=U_ref,
                                  solver=str(getattr(controller, "solver_name", "") or ""), states=X)
        X_hat = None
        if estimator is not None:
            X_hat = np.array(self.x_hats).reshape(len(self.x_hats), estimator.n_x)
            metrics = dataclasses.replace(metrics, **estimation_metrics(
                X, Y, X_hat, np.array(self.estimate_times), estimator.history, C=_plant_output_map(self.env, n_x),
                comparable=_same_state(estimator.model, self.env, n_x)))
        result = ClosedLoopResult(
            x=X, y=Y, u=U, dt=dt, x_ref=scored.x_ref, u_ref=task.u_ref, cost=metrics.cost,
            terminated=bool(self.terminated), constraint_violations=metrics.n_violations, solve_times=times,
            metrics=metrics, step_info=tuple(self.infos), x_min=scored.x_min, x_max=scored.x_max, u_min=task.u_min,
            u_max=task.u_max,
            state_names=tuple(getattr(unwrapped, "state_names", ())) or tuple(f"x{i}" for i in range(n_x)),
            input_names=tuple(getattr(unwrapped, "input_names", ())) or tuple(f"u{i}" for i in range(n_u)),
            labels=labels, references=R,
            update_times=None if model_update is None else np.array(self.update_times),
            updated=None if model_update is None else np.array(self.updated, dtype=bool),
            x_hat=X_hat, estimate_times=None if estimator is None else np.array(self.estimate_times),
            u_references=U_ref, outputs=None if self.C_task is None else Z,
            output_names=() if self.C_task is None else _task_output_names(task, self.C_task, unwrapped))
        if options.get("oracle") is not None:
            result = result.with_oracle(options["oracle"])
        return result


# --- the checks of the setup ---------------------------------------------------------------------------

def _check_hooks(controller, task, model_update, reference, on_step):
    """The hooks of :func:`run_closed_loop` and what each needs of the controller."""
    name = type(controller).__name__
    if model_update is not None:
        if not (callable(getattr(model_update, "update", None)) and hasattr(model_update, "model")):
            raise DataError(f"run_closed_loop: model_update: expected an object with update(x, u, x_next) -> bool "
                            f"and .model (e.g. idcontrol.learning.RecursiveDMDc), received "
                            f"{type(model_update).__name__}")
        if not callable(getattr(controller, "update_model", None)):
            raise DataError(f"run_closed_loop: model_update needs a controller with update_model(model), received "
                            f"{name} (use an idcontrol controller, e.g. make_controller('mpc', ...) or "
                            f"make_controller('nmpc', ..., parametric=True))")
    if reference is not None:
        if not callable(getattr(reference, "at", None)):
            raise DataError(f"run_closed_loop: reference: expected a ReferenceSchedule (an object with "
                            f"at(t) -> x_ref), received {type(reference).__name__}")
        shape = np.shape(reference.at(0.0))
        n = task.n_y if task.is_output_task else task.n_x
        if shape != (n,):
            raise ShapeError(f"run_closed_loop: reference: expected references of shape ({n},), "
                             f"received {shape}")
        if not callable(getattr(controller, "set_reference", None)):
            raise DataError(f"run_closed_loop: a reference schedule needs a controller with set_reference(x_ref), "
                            f"received {name}")
    if on_step is not None and not callable(on_step):
        raise DataError(f"run_closed_loop: on_step: expected a callable on_step(k, controller), received "
                        f"{type(on_step).__name__}")


def _check_estimator(estimator, controller, env, dt):
    """What :func:`run_closed_loop` needs of an ``estimator``: the plant's signals, the controller's state, its dt."""
    if not (callable(getattr(estimator, "update", None)) and callable(getattr(estimator, "reset", None))
            and hasattr(estimator, "C")):
        raise DataError(f"run_closed_loop: estimator: expected an idcontrol estimator (make_estimator) with "
                        f"reset(x0), update(y, u) and C, received {type(estimator).__name__}")
    unwrapped = getattr(env, "unwrapped", env)
    plant = getattr(unwrapped, "plant_name", getattr(getattr(env, "spec", None), "id", type(unwrapped).__name__))
    n_obs = int(np.prod(env.observation_space.shape))
    n_u = int(np.prod(env.action_space.shape))
    est = f"the estimator's model {getattr(estimator.model, 'name', '?')!r}"
    full = measures_state(env)
    if not ((full and estimator.n_x == n_obs) or estimator.n_y == n_obs):
        what = f"{n_obs} measured signals (its observation)" if full else f"{n_obs} measured outputs"
        raise IncompatibleError(
            f"run_closed_loop: estimator: the plant {plant!r} gives {what} but {est} has n_x={estimator.n_x} and "
            f"measures n_y={estimator.n_y}; expected an estimator that measures the plant's outputs (n_y={n_obs}), "
            f"or one on a model of the plant's whole state")
    if estimator.n_u != n_u:
        raise IncompatibleError(f"run_closed_loop: estimator: the plant {plant!r} has n_u={n_u} inputs but {est} "
                                f"has n_u={estimator.n_u}")
    model = getattr(controller, "model", None)
    if model is not None and getattr(model, "n_x", estimator.n_x) != estimator.n_x:
        raise IncompatibleError(f"run_closed_loop: estimator: {est} has n_x={estimator.n_x} but the controller's "
                                f"model {getattr(model, 'name', '?')!r} has n_x={model.n_x}; expected the same state")
    if not np.isclose(float(estimator.dt), dt, rtol=1e-9, atol=0.0):
        raise IncompatibleError(f"run_closed_loop: estimator: {est} steps dt={estimator.dt:g} s but the plant "
                                f"{plant!r} is sampled every {dt:g} s; expected the same sampling period")


# --- the plant's state and outputs ------------------------------------------------------------------------

def _wrapper_attr(env, name, default=None):
    try:
        return env.get_wrapper_attr(name)
    except AttributeError:
        return getattr(getattr(env, "unwrapped", env), name, default)


def _state_size(env) -> int:
    """The size of the true state the run records (``info["state"]``): the observation's for a plant that
    measures its state, else the plant's (an idcontrol plant's ``n_x``, a wrapped env's own observation)."""
    if measures_state(env):
        return int(np.prod(env.observation_space.shape))
    unwrapped = getattr(env, "unwrapped", env)
    if hasattr(unwrapped, "state_names"):
        return len(unwrapped.state_names)
    return int(np.prod(unwrapped.observation_space.shape))


def _plant_output_map(env, n_x: int) -> np.ndarray:
    """The plant's measurement map ``y = C x`` of its true state (the identity when it measures its state)."""
    if measures_state(env):
        return np.eye(n_x)
    return np.asarray(_wrapper_attr(env, "output_matrix"), dtype=float)


def _same_state(model, env, n_x: int) -> bool:
    """True when ``model``'s state is the plant's (an estimate of it can be compared with the true state)."""
    if getattr(model, "n_x", None) != n_x:
        return False
    names = getattr(getattr(env, "unwrapped", env), "state_names", None)
    return measures_state(env) or names is None or tuple(getattr(model, "state_names", ())) == tuple(names)


def _task_outputs(env, task, n_x: int) -> np.ndarray:
    """``C`` (n_y, n_x): the outputs of the true state a task on outputs is scored on."""
    unwrapped = getattr(env, "unwrapped", env)
    names = getattr(unwrapped, "state_names", None)
    if task.output_names is not None and names is not None:
        missing = [n for n in task.output_names if n not in names]
        if missing:
            raise UnknownNameError(f"run_closed_loop: the task is on the output(s) {list(task.output_names)}; the "
                                   f"plant has no state {missing[0]!r}; expected names among: {', '.join(names)}")
        return np.eye(n_x)[[list(names).index(n) for n in task.output_names]]
    if not measures_state(env):
        C = _plant_output_map(env, n_x)
        if C.shape[0] == task.n_y:
            return C
    raise ShapeError(f"run_closed_loop: the task is on {task.n_y} output(s); expected output_names naming states of "
                     f"the plant (Task.on_outputs), or a plant that measures {task.n_y} output(s), received a plant "
                     f"that {'measures its state' if measures_state(env) else 'measures other outputs'}")


def _task_output_names(task, C: np.ndarray, plant) -> tuple:
    if task.output_names is not None:
        return tuple(task.output_names)
    names = getattr(plant, "state_names", None)
    if names is not None and np.all(np.sum(C != 0, axis=1) == 1):
        return tuple(names[int(i)] for i in np.argmax(C != 0, axis=1))
    return tuple(f"y{i}" for i in range(C.shape[0]))


def _observation(env) -> np.ndarray:
    """The observation of an idcontrol plant's current state through its wrappers (after a state disturbance)."""
    import gymnasium as gym
    chain, e = [], env
    while isinstance(e, gym.Wrapper):
        chain.append(e)
        e = e.env
    obs = e._observe()
    for w in reversed(chain):
        if isinstance(w, gym.ObservationWrapper):
            obs = w.observation(obs)
        elif callable(getattr(w, "_measure", None)):
            obs = w._measure(obs)
    return obs


def _plant_steady_inputs(plant, task, refs: np.ndarray, C_task: np.ndarray | None = None) -> np.ndarray:
    """The true plant's steady-state input at each reference point (n, n_u); ``task.u_ref`` repeated
    for an env that is not an idcontrol plant.  For a task on outputs, ``refs`` are of its outputs,
    ``C_task`` their map from the true state."""
    name = getattr(plant, "plant_name", None)
    if name not in PLANTS or not hasattr(plant, "params"):
        return np.tile(task.u_ref, (refs.shape[0], 1))
    if C_task is not None:
        try:
            task = task.for_output_map(C_task)
        except IncompatibleError:
            return np.tile(task.u_ref, (refs.shape[0], 1))
        refs = refs @ C_task
    return SteadyStates(TrueModel(name, plant.params), task, where="run_closed_loop: the plant")(refs)[1]


def _with_params(env, plant_params):
    if not plant_params:
        return env
    unwrapped = getattr(env, "unwrapped", env)
    if not hasattr(unwrapped, "params"):
        raise DataError("run_closed_loop: plant_params needs an idcontrol plant (make_env); for another "
                        "gymnasium env, build it with the parameters you want")
    params = {**dataclasses.asdict(unwrapped.params), **dict(plant_params)}
    return make_env(unwrapped.plant_name, process_noise=unwrapped.process_noise,
                    measurement_noise=unwrapped.measurement_noise, noise_seed=unwrapped.noise_seed, **params)
