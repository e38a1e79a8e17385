"""What every controller shares: the steady-state target, the step record and the fallbacks.

A controller is built once from a model and a task (``__init__`` sets up its solver)
and then called once per sampling period with ``act(x) -> u``.  This module holds the
parts that do not depend on the solver:

* the **target**: the model's own steady state ``(x_s, u_s)`` that realises the
  reference (``model.steady_state``); controllers regulate the deviation from it,
  which removes the steady offset a model with a slightly wrong equilibrium or gain
  would otherwise leave (offset-free with respect to the model);
* the **preview** of a tracking task (``task.reference``): the controller counts its
  steps since :meth:`Controller.reset` (``step_index``), so ``act(x)`` at step k sees the
  reference ``task.reference.window(k dt, N, dt)`` over its horizon and, through
  :class:`~idcontrol.control.tracking.SteadyStates`, the model's target state and
  steady-state input at each of those points (:meth:`Controller._preview`);
* the **step record** :class:`StepInfo` of every ``act`` (status, iterations, wall
  and solver time, fallback, predictions) kept in ``history``;
* the **fallbacks**: a failed, inaccurate or non-finite solve is never silent and
  never reaches the plant.  ``act`` then applies the next input of the previous
  accepted plan (``"shifted_plan"``) while it lasts, then the saturated LQR about the
  target (``"lqr"``).  Whatever happens, the returned input is finite and inside
  ``[u_min, u_max]``.

* the **changes in the loop**: :meth:`Controller.update_model` (a refitted model)
  and :meth:`Controller.set_reference` (a new target) recompute what depends on the
  model -- steady state, linearisation, Riccati terminal weight (warm-started,
  :func:`~idcontrol.control.riccati.riccati_update`) and backup LQR -- and hand the
  new values to the solver (``_write``); a model that cannot be used is refused
  (``False``) and the previous one kept;
* the **warm start**: the solver vectors of the last accepted plan (``Plan.warm``)
  and how many steps old they are (:meth:`Controller._warm_start`; :class:`Shift`
  moves per-step blocks forward), the same bookkeeping the shifted-plan fallback uses.

A new controller subclasses :class:`Controller`, sets ``name`` and ``Options`` (a
frozen dataclass: its fields are the valid keyword options) and implements
``_setup()`` (build the solver once) and ``_solve(x) -> Plan``; ``_write()``
(values into the existing solver after a change) is optional: by default the
solver is built again.
"""

from __future__ import annotations

import abc
import dataclasses
import math
import time
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..errors import (
    ControllerWarning,
    DataError,
    IdcontrolError,
    IncompatibleError,
    ModelError,
    ShapeError,
    as_array,
    check_options,
)
from .offset_free import same_base_model
from .riccati import RiccatiSolution, riccati, riccati_update
from .task import Task
from .tracking import AffineModel, SteadyStates, input_sensitivity, moved_far

__all__ = ["Controller", "StepInfo", "Plan", "ControllerWarning", "FALLBACKS", "Shift", "shift_blocks", "shift_index"]

#: values of StepInfo.fallback besides None
FALLBACKS = ("shifted_plan", "lqr")

# Numerical failures that a solve may raise and that act() turns into a fallback.
# Programming errors (TypeError, AttributeError, ...) are not caught.
_NUMERICAL_ERRORS: tuple[type[BaseException], ...] = (ArithmeticError, ValueError, RuntimeError, np.linalg.LinAlgError)

# Relative residual ||x_s - f(x_s, u_s)|| above which the target is reported as inexact.
_STEADY_TOL = 1e-6


def _all_finite(a: np.ndarray) -> bool:
    """True when every entry of the float array ``a`` is finite.

    A sum is finite when every term is, unless it overflows: one reduction decides the
    common case, ``isfinite`` the rest (a third of the time on the small arrays of a step)."""
    return math.isfinite(a.sum()) or bool(np.isfinite(a).all())


def _readonly(a):
    if a is None:
        return None
    if isinstance(a, np.ndarray) and a.dtype == np.float64 and not a.flags.writeable:
        return a            # already a frozen float array (act freezes its plans): no copy
    a = np.array(a, dtype=float)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class StepInfo:
    """What happened in one ``act`` call.

    Attributes
    ----------
    status : str
        The solver's own status string (``"solved"``, ``"Solve_Succeeded"``,
        ``"maximum iterations reached"``, ...), or ``"error: ..."`` when it raised.
    success : bool
        True when the solver's answer was accepted and its first input applied.
    iterations : int
        Solver iterations (0 for LQR).
    solve_time : float
        Wall time of the whole ``act`` call, s.
    solver_time : float
        Time the solver itself reported, s (OSQP ``info.solve_time``, IPOPT
        ``t_wall_total``); 0 where there is no iterative solver.
    fallback : {None, "shifted_plan", "lqr"}
        Which fallback produced the applied input, if any.
    predicted_x : ndarray, shape (N + 1, n_x) or None
        The plan's predicted states (row 0 = the measured state), when there is one.
    predicted_u : ndarray, shape (N, n_u) or None
        The plan's inputs; ``predicted_u[0]`` is the applied input unless a fallback
        was used.
    message : str
        Details of a failure (exception text), empty otherwise.
    cpu_time : float
        CPU time of the calling thread in ``act``, s, where the controller measures it
        (``"nmpc"``: ``time.thread_time``); 0 otherwise.
    """

    status: str
    success: bool
    iterations: int
    solve_time: float
    solver_time: float
    fallback: str | None
    predicted_x: np.ndarray | None = None
    predicted_u: np.ndarray | None = None
    message: str = ""
    cpu_time: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "predicted_x", _readonly(self.predicted_x))
        object.__setattr__(self, "predicted_u", _readonly(self.predicted_u))

    @classmethod
    def _record(cls, status, success, iterations, solve_time, solver_time, fallback, predicted_x, predicted_u,
                message) -> "StepInfo":
        """The record ``act`` keeps, built without the frozen dataclass's per-field ``object.__setattr__``
        (a third of the bookkeeping of a microsecond-scale step); the predictions must already
        be frozen float arrays (or None), as ``act`` makes them."""
        info = object.__new__(cls)
        info.__dict__.update(status=status, success=success, iterations=iterations, solve_time=solve_time,
                             solver_time=solver_time, fallback=fallback, predicted_x=predicted_x,
                             predicted_u=predicted_u, message=message)
        return info


@dataclass
class Plan:
    """A solver's answer, as ``_solve`` returns it to :meth:`Controller.act`.

    ``u`` (N, n_u) and ``x`` (N + 1, n_x) are absolute inputs and states (not
    deviations); ``success`` is the solver's strict success (an inaccurate solution
    is not a success).
    """

    u: np.ndarray
    x: np.ndarray | None
    status: str
    success: bool
    iterations: int = 0
    solver_time: float = 0.0
    #: the solver's own vectors of this solve (primal, dual, ...), kept by :meth:`Controller.act`
    #: when the plan is accepted and handed back by :meth:`Controller._warm_start`
    warm: Any = None


@dataclass(frozen=True)
class NoOptions:
    """This controller takes no options."""


class Controller(abc.ABC):
    """Base class of the controllers built by :func:`idcontrol.make_controller`.

    Parameters
    ----------
    model : Model
        The (identified) model the controller is designed on.
    task : Task
        Reference, weights, bounds, horizon.
    **options
        The fields of the subclass's ``Options`` dataclass; an unknown one raises
        :class:`~idcontrol.errors.OptionError`.

    Attributes
    ----------
    name : str
        Registry name (``"lqr"``, ``"mpc"``, ...).
    model, task, options
        As given (``options`` as the frozen Options dataclass).
    x_s, u_s : ndarray
        The model's steady state realising the reference (the regulation target).
    z_s : ndarray
        The regulated state at the target: ``x_s``, or ``lift(x_s)`` for a controller
        working in the lifted space of a DMDc/EDMDc model (``lifted`` is then True).
    steady_residual : float
        ``||x_s - f(x_s, u_s)||`` of that target (0 for an exact equilibrium).
    history : list of StepInfo
        One record per ``act`` call since the last :meth:`reset`.
    """

    name: ClassVar[str] = "controller"
    Options: ClassVar[type] = NoOptions
    #: ``act`` silences numpy's floating-point warnings around ``_solve`` (a model evaluated
    #: far from its data may overflow; the result is checked for finiteness either way).  A
    #: controller whose solve is only products of finite matrices with the checked state may
    #: set it False and save the context switch (a few microseconds a step).
    _quiet_solve: bool = True
    #: wall time of the last :meth:`update_model`, s; counts of accepted and refused updates
    last_update_time: float = 0.0
    n_model_updates: int = 0
    n_refused_updates: int = 0

    def __init__(self, model, task: Task, **options):
        self._where = f"make_controller({self.name!r})"
        check_options(self._where, options, [f.name for f in dataclasses.fields(self.Options)])
        self.options = self.Options(**options)
        if hasattr(self.options, "_validate"):
            self.options._validate(self._where)
        if not isinstance(task, Task):
            raise DataError(f"{self._where}: task: expected an idcontrol Task, received {type(task).__name__}")
        self.model, self.task = self._check_model(model, task), task
        self.history: list[StepInfo] = []
        self._warned = False
        self._set_target()
        self._setup()
        self.reset()

    def _check_model(self, model, task: Task):
        """The model the controller is built on, checked against ``task`` (a direct controller builds its
        predictor from data here instead)."""
        for attr in ("n_x", "n_u", "predict", "linearize", "steady_state"):
            if not hasattr(model, attr):
                raise IncompatibleError(f"{self._where}: model: expected an idcontrol Model (with {attr}), "
                                        f"received {type(model).__name__}")
        if (model.n_x, model.n_u) != (task.n_x, task.n_u):
            raise IncompatibleError(f"{self._where}: the task is for n_x={task.n_x}, n_u={task.n_u} but the model "
                                    f"{getattr(model, 'name', type(model).__name__)!r} has n_x={model.n_x}, "
                                    f"n_u={model.n_u}")
        return model

    # --- to implement ----------------------------------------------------------------------
    @abc.abstractmethod
    def _setup(self) -> None:
        """Build the solver once (called at the end of ``__init__``)."""

    @abc.abstractmethod
    def _solve(self, x: np.ndarray) -> Plan:
        """Solve for the measured state ``x`` (n_x,) and return the plan."""

    def _reset(self) -> None:
        """Hook: forget per-episode solver state (called by :meth:`reset`)."""

    def _accepted(self, plan: Plan) -> None:
        """Hook: the plan was accepted (its ``warm`` vectors are already kept by ``act``)."""

    # --- the previous plan: warm start and shifted-plan fallback --------------------------------
    def _warm_start(self):
        """``(warm, steps)``: the solver vectors of the last accepted solve and how many steps old
        they are (shift them that far, e.g. with :class:`Shift`), or None for a cold start
        (no accepted solve since :meth:`reset`, or the option ``warm_start`` is False)."""
        if self._warm is None or not getattr(self.options, "warm_start", True):
            return None
        return self._warm, self._age + 1

    def _shifted_plan(self, x: np.ndarray):
        """``(x_bar (N, n_x), u_bar (N, n_u))``: the plan still in use, shifted to now (``x_bar[0] = x``),
        last step repeated; None when there is none (first step, or after the LQR fallback)."""
        plan = self._plan
        if plan is None or plan.x is None:
            return None
        N = plan.u.shape[0]
        shift = self._age + 1
        x_bar = plan.x[np.minimum(np.arange(N) + shift, N)].copy()
        x_bar[0] = x
        return x_bar, plan.u[np.minimum(np.arange(N) + shift, N - 1)]

    # --- target and backup LQR -----------------------------------------------------------------
    def _lifted_space(self) -> bool:
        """True when the controller regulates the lifted state of a LiftedLinearModel."""
        return False

    def _set_target(self) -> None:
        """Steady state ``(x_s, u_s)`` of the model and the backup LQR gain about it.

        In the lifted space (``_lifted_space()``) the target is ``z_s = lift(x_s)``
        and the gain is for the lifted state with the state weight ``C' Q C``.  The
        lifted linear recursion need not have ``z_s`` as an equilibrium (the lifting is
        not exactly invariant); the controllers regulate ``dz = z - z_s`` with
        ``dz+ = A dz + B du`` all the same, so that at ``x = x_s`` they apply ``u_s``,
        which the model's one-step map (re-lifted every step, as the plant is
        measured every step) holds at rest: offset-free with respect to the model.
        """
        self.lifted = bool(self._lifted_space())
        self._apply_target(self._target_for(self.model, self.task, warn=True))

    def _target_for(self, model, task: Task, *, warn: bool = False, previous: RiccatiSolution | None = None):
        """``(x_s, u_s, z_s, residual, A_s, B_s, backup)`` for ``(model, task)``; raises ModelError.

        ``previous`` (the Riccati solution for the model before a change) starts the
        Riccati solve by :func:`~idcontrol.control.riccati.riccati_update`; without it
        :func:`~idcontrol.control.riccati.riccati` solves from scratch.
        """
        try:
            x_s, u_s, res = model.steady_state(task.x_ref, task.u_ref, selector=task.tracked)
        except _NUMERICAL_ERRORS as exc:
            raise ModelError(f"{self._where}: the model's steady state at x_ref = {task.x_ref.tolist()} could "
                             f"not be computed ({type(exc).__name__}: {exc})") from exc
        x_s, u_s = np.asarray(x_s, dtype=float), np.asarray(u_s, dtype=float)
        if not (np.all(np.isfinite(x_s)) and np.all(np.isfinite(u_s)) and np.isfinite(res)):
            raise ModelError(f"{self._where}: the model has no finite steady state near x_ref = "
                             f"{task.x_ref.tolist()} (its prediction is not finite there)")
        scale = 1.0 + float(np.linalg.norm(x_s))
        if warn and res > _STEADY_TOL * scale:
            warnings.warn(f"{self._where}: the model has no exact equilibrium realising x_ref = {task.x_ref.tolist()} "
                          f"(residual ||x_s - f(x_s, u_s)|| = {res:.3g}); regulating to the closest point "
                          f"x_s = {np.round(x_s, 6).tolist()}, u_s = {np.round(u_s, 6).tolist()}",
                          ControllerWarning, stacklevel=5)
        if warn and (np.any(u_s < task.u_min - 1e-9) or np.any(u_s > task.u_max + 1e-9)):
            warnings.warn(f"{self._where}: the model needs u_s = {u_s.tolist()} to hold the reference, outside the "
                          f"input bounds [{task.u_min.tolist()}, {task.u_max.tolist()}]; the reference is not "
                          f"reachable for this model", ControllerWarning, stacklevel=5)
        if self.lifted:
            z_s = np.asarray(model.lift(x_s), dtype=float).reshape(-1)
            if not np.all(np.isfinite(z_s)):
                raise ModelError(f"{self._where}: the model's lift of x_s = {x_s.tolist()} is not finite")
            C = np.asarray(model.C, dtype=float)
            A_s, B_s = np.asarray(model.A, dtype=float), np.asarray(model.B, dtype=float)
            Q_reg = C.T @ task.Q @ C
        else:
            z_s = x_s
            try:
                A_s, B_s = model.linearize(x_s, u_s)
            except _NUMERICAL_ERRORS as exc:
                raise ModelError(f"{self._where}: the model cannot be linearised at its steady state "
                                 f"({type(exc).__name__}: {exc})") from exc
            A_s, B_s = np.asarray(A_s, dtype=float), np.asarray(B_s, dtype=float)
            Q_reg = task.Q
        if not (np.all(np.isfinite(A_s)) and np.all(np.isfinite(B_s))):
            raise ModelError(f"{self._where}: the model's linearisation at its steady state is not finite")
        if previous is None:
            backup = riccati(A_s, B_s, Q_reg, task.R, where=self._where)
        elif self._same_riccati_problem(model, A_s, B_s, task):
            backup = previous       # a new reference for a linear model: the same equation
        else:
            backup = riccati_update(A_s, B_s, Q_reg, task.R, previous, where=self._where)
            if backup is None:
                raise ModelError(f"{self._where}: no finite Riccati solution for the model's linearisation")
        along = None
        if task.reference is not None:
            try:
                along = self._tracking_for(model, task, x_s, u_s, A_s, B_s)
            except _NUMERICAL_ERRORS as exc:
                raise ModelError(f"{self._where}: the model's steady states along the reference could not be "
                                 f"computed ({type(exc).__name__}: {exc})") from exc
        return x_s, u_s, z_s, float(res), A_s, B_s, backup, along

    def _tracking_for(self, model, task: Task, x_s, u_s, A_s, B_s) -> SteadyStates:
        """The targets along ``task.reference`` (:class:`~idcontrol.control.tracking.SteadyStates` of the model;
        a linear MPC overrides it with those of its prediction model)."""
        return SteadyStates(model, task, where=self._where)

    def _same_riccati_problem(self, model, A_s, B_s, task: Task) -> bool:
        """True when ``(A_s, B_s)``, the weights and (lifted) ``C`` are those of the solution in use."""
        return (np.array_equal(A_s, self.A_s) and np.array_equal(B_s, self.B_s) and np.array_equal(task.Q, self.task.Q)
                and np.array_equal(task.R, self.task.R)
                and (not self.lifted or np.array_equal(np.asarray(model.C), np.asarray(self.model.C))))

    def _apply_target(self, target) -> None:
        x_s, u_s, z_s, res, A_s, B_s, backup, along = target
        self.x_s, self.u_s, self.z_s, self.steady_residual = _readonly(x_s), _readonly(u_s), _readonly(z_s), res
        self.A_s, self.B_s, self._backup, self._along = A_s, B_s, backup, along

    def _saved_target(self):
        return (self.x_s, self.u_s, self.z_s, self.steady_residual, self.A_s, self.B_s, self._backup, self._along)

    # --- the reference over the horizon (tracking tasks) ---------------------------------------
    @property
    def step_index(self) -> int:
        """Steps taken since :meth:`reset`: ``act`` at step k plans from ``t = k dt``."""
        return self._k

    @property
    def tracking(self) -> bool:
        """True for a tracking task (``task.reference`` set): the target moves along the reference."""
        return self._along is not None

    def _preview(self, n: int):
        """``(refs (n+1, n_x), X_t (n+1, n_x), U_t (n+1, n_u))`` over the ``n`` steps from now, or None.

        ``refs`` is ``task.reference.window(k dt, n, dt)`` at the current step k;
        ``X_t``, ``U_t`` are the model's targets there (the steady states with the
        tracked components on the reference).  None for a regulation task.
        """
        if self._along is None:
            return None
        dt = float(self.model.dt)
        refs = self.task.reference.window(self._k * dt, n, dt)
        X, U = self._along(refs)
        return refs, X, U

    # --- a model or a reference that changes in the loop ---------------------------------------
    def update_model(self, model) -> bool:
        """Use ``model`` from the next ``act`` on, without rebuilding the solver.

        Recomputes what depends on the model, as the construction does: its steady
        state for the reference, the linearisation there, the Riccati terminal weight
        and the backup LQR (the Riccati equation warm-started from the previous
        solution, :func:`~idcontrol.control.riccati.riccati_update`); then the
        controller writes the new values into its existing solver (``_write``).

        Parameters
        ----------
        model : Model
            A model of the same structure (same ``n_x``, ``n_u``; what else must match
            depends on the controller: the lift dimension for a lifted one, the model
            family for the NMPC).

        Returns
        -------
        bool
            False when ``model`` cannot be used (another structure, a non-finite
            prediction or Jacobian, no steady state): the controller then keeps the
            previous model.  ``n_model_updates``, ``n_refused_updates`` count both
            outcomes; ``last_update_time`` is the wall time of the call, s.
        """
        t0 = time.perf_counter()
        accepted = self._accept_model(model)
        ok = accepted is not None and self._retarget(accepted, self.task)
        if ok:
            self.n_model_updates += 1
        else:
            self.n_refused_updates += 1
        self.last_update_time = time.perf_counter() - t0
        return ok

    def set_reference(self, x_ref, u_ref=None) -> bool:
        """Track ``x_ref`` (and ``u_ref``) from the next ``act`` on; the solver stays.

        Returns False (and keeps the previous reference) when the model has no usable
        steady state for it.
        """
        changes = {"x_ref": x_ref} if u_ref is None else {"x_ref": x_ref, "u_ref": u_ref}
        return self._retarget(self.model, self.task.with_(**changes))

    def _accept_model(self, model):
        """``model`` in the form the controller uses, or None when it cannot take it."""
        if not all(hasattr(model, a) for a in ("n_x", "n_u", "predict", "linearize", "steady_state")):
            return None
        if (model.n_x, model.n_u) != (self.task.n_x, self.task.n_u):
            return None
        return model

    def _retarget(self, model, task: Task) -> bool:
        """Target and Riccati solution for ``(model, task)`` written into the solver; False keeps the old."""
        saved = (self.model, self.task, self._saved_target())
        try:
            with warnings.catch_warnings():
                # an inexact equilibrium or a Riccati fallback is recorded, not warned, at every refit
                warnings.simplefilter("ignore")
                target = self._input_shift_target(model, task)
                if target is None:
                    target = self._target_for(model, task, previous=self._backup)
        except (IdcontrolError,) + _NUMERICAL_ERRORS:
            return False
        self.model, self.task = model, task
        self._apply_target(target)
        try:
            with np.errstate(all="ignore"):
                self._write()
        except (IdcontrolError,) + self._solver_errors():
            self.model, self.task = saved[0], saved[1]
            self._apply_target(saved[2])
            self._write()
            return False
        return True

    def _input_shift_target(self, model, task: Task):
        """The target for ``model``, the model in use with another input disturbance, as a shift; or None.

        An offset-free controller's new disturbance estimate ``d`` changes only the input
        offset of its model, ``f(x, u + d)``.  Its steady-state problem is that of the
        model in use with ``u_ref`` moved by ``dd`` (the change of ``d``), so the target
        moves by the derivative of the steady state with respect to ``u_ref``
        (:func:`~idcontrol.control.tracking.input_sensitivity`, computed once per
        linearisation): ``x_s + Kx dd``, ``u_s + (Ku - I) dd``.  The linearisation point
        ``(x_s, u_s + d)`` moves by ``(Kx dd, Ku dd)``: for a linear model the Jacobians do
        not depend on it, and for a nonlinear one they are kept while it stays within
        :data:`~idcontrol.control.tracking.RELINEARIZE_TOL` of where they were taken.  Then the linearisation, the
        Riccati solution and the backup LQR stay the objects in use (the linear MPCs then
        write only vectors into their QP), and the targets along a reference move the same
        way (:meth:`~idcontrol.control.tracking.SteadyStates.input_shifted`).

        None (the full recomputation of :meth:`_target_for`) for any other change: another
        task, another model, the lifted space, a nonlinear model whose linearisation point
        moved further, a non-finite result.
        """
        if task is not self.task or self.lifted or not same_base_model(model, self.model):
            return None
        d_old, d = np.asarray(self.model.theta, dtype=float), np.asarray(model.theta, dtype=float)
        lin = self._linearisation_record()
        Kx, Ku, x_l, v_l = lin[2:]
        dd = d - d_old
        dx, dv = Kx @ dd, Ku @ dd
        x_s, u_s = self.x_s + dx, self.u_s - dd + dv
        if not bool(getattr(model, "is_linear", False)) and moved_far(x_s, u_s + d, x_l, v_l):
            return None
        f_s = np.asarray(model.predict(x_s, u_s), dtype=float)
        res = float(np.linalg.norm(x_s - f_s))
        if not (_all_finite(x_s) and _all_finite(u_s) and math.isfinite(res)):
            return None
        self._prediction_memo = (model, x_s, u_s, f_s)
        along = None
        if self._along is not None:
            along = self._along.input_shifted(model, dx, dv - dd)
            if along is None:
                along = self._tracking_for(model, task, x_s, u_s, self.A_s, self.B_s)
        return x_s, u_s, x_s, res, self.A_s, self.B_s, self._backup, along

    def _target_prediction(self) -> np.ndarray:
        """``model.predict(x_s, u_s)`` at the target in use (kept from the target's own computation when it
        made one: an input-disturbance shift evaluates it for the residual)."""
        memo = getattr(self, "_prediction_memo", None)
        if memo is not None and memo[0] is self.model and np.array_equal(memo[1], self.x_s) \
                and np.array_equal(memo[2], self.u_s):
            return memo[3]
        return np.asarray(self.model.predict(self.x_s, self.u_s), dtype=float)

    def _linearisation_record(self):
        """``(A_s, task, Kx, Ku, x_l, v_l)`` of the linearisation in use: its target's derivative with respect
        to ``u_ref`` and the point ``(x_l, v_l) = (x_s, u_s + d)`` it was taken at; computed once per ``A_s``
        and task."""
        lin = getattr(self, "_lin_record", None)
        if lin is None or lin[0] is not self.A_s or lin[1] is not self.task:
            c = np.asarray(self.model.predict(self.x_s, self.u_s), dtype=float) - self.x_s
            affine = AffineModel(self.A_s, self.B_s, self.x_s, self.u_s, c)
            Kx, Ku = input_sensitivity(affine, self.task)
            theta = np.asarray(getattr(self.model, "theta", np.zeros(self.task.n_u)), dtype=float)
            lin = self._lin_record = (self.A_s, self.task, Kx, Ku, self.x_s.copy(), self.u_s + theta)
        return lin

    def _write(self) -> None:
        """Write the current model, target and terminal weight into the solver (after a change).

        The default builds the solver again (``_setup``), which is always right; the MPC
        controllers override it to change values in the solver they have.
        """
        self._setup()

    def _regulated_state(self, x: np.ndarray) -> np.ndarray:
        """The state the controller regulates: ``x`` itself, or ``lift(x)`` in the lifted space."""
        if self.lifted:
            return np.asarray(self.model.lift(x), dtype=float).reshape(-1)
        return x

    def _lqr_input(self, x: np.ndarray) -> np.ndarray:
        """LQR about the target (saturated by the caller): the last fallback.

        On a tracking task the target is the current one, with its feed-forward:
        ``u = u_t(t) - K (z - z_t(t))``.
        """
        pre = self._preview(0)
        if pre is None:
            return self.u_s - self._backup.K @ (self._regulated_state(x) - self.z_s)
        _, X, U = pre
        return U[0] - self._backup.K @ (self._regulated_state(x) - self._regulated_state(X[0]))

    def _clip(self, u: np.ndarray) -> np.ndarray:
        # two ufuncs: np.clip's Python dispatch costs more than the clip on these small arrays
        return np.minimum(np.maximum(u, self.task.u_min), self.task.u_max)

    # --- the loop --------------------------------------------------------------------------
    def reset(self) -> None:
        """Start a new episode: clear the history, the previous plan and the warm starts."""
        self.history = []
        self._plan: Plan | None = None     # the plan the shifted-plan fallback uses
        self._warm = None                  # Plan.warm of the last accepted solve
        self._age = 0                      # steps since that solve
        self._k = 0                        # steps since reset: the time of the preview
        self._warned = False
        self._reset()

    @property
    def last_info(self) -> StepInfo | None:
        """The :class:`StepInfo` of the last ``act`` call (None before the first)."""
        return self.history[-1] if self.history else None

    def _check_state(self, x) -> np.ndarray:
        if not (isinstance(x, np.ndarray) and x.dtype == np.float64):
            x = as_array(f"{self.name}.act: x", x, finite=False)
        x = x.reshape(-1)
        if x.shape != (self.task.n_x,):
            raise ShapeError(f"{self.name}.act: x: expected shape ({self.task.n_x},), received shape {x.shape}")
        if not _all_finite(x):
            raise DataError(f"{self.name}.act: x: expected a finite measured state, received {x.tolist()}")
        return x

    def act(self, x) -> np.ndarray:
        """The input to apply at measured state ``x``.

        Parameters
        ----------
        x : array-like, shape (n_x,)
            Measured state (finite).

        Returns
        -------
        ndarray, shape (n_u,)
            Finite and inside ``[task.u_min, task.u_max]``, always; how it was obtained
            is in :attr:`last_info`.
        """
        t0 = time.perf_counter()
        x = self._check_state(x)
        plan, message = None, ""
        try:
            if self._quiet_solve:
                with np.errstate(all="ignore"):
                    plan = self._solve(x)
            else:
                plan = self._solve(x)
        except self._solver_errors() as exc:
            message = f"{type(exc).__name__}: {exc}"
        if plan is not None:
            # Solvers meet the bounds and x_0 = x only to their tolerance: the record (and a
            # later shifted-plan fallback) uses inputs inside the bounds and the measured x_0.
            # Both are new arrays, frozen: the record shares them instead of copying.
            plan.u = self._clip(np.asarray(plan.u, dtype=float))
            plan.u.setflags(write=False)
            if plan.x is not None:
                px = np.asarray(plan.x, dtype=float)
                plan.x = px = px if px.flags.writeable else px.copy()
                px[0] = x
                plan.x.setflags(write=False)
        ok = plan is not None and plan.success and _all_finite(plan.u) and (plan.x is None or _all_finite(plan.x))
        if plan is not None and not ok and not message:
            message = "non-finite plan" if plan.success else f"solver status {plan.status!r}"
        fallback, pred_x, pred_u = None, None, None
        if ok:
            u = plan.u[0].reshape(self.task.n_u).copy()      # clipped and finite already
            self._plan, self._age = plan, 0
            if plan.warm is not None:
                self._warm = plan.warm
            pred_x, pred_u = plan.x, plan.u
            self._accepted(plan)
        elif self._plan is not None and self._age + 1 < self._plan.u.shape[0]:
            self._age += 1
            u = self._plan.u[self._age]
            fallback = "shifted_plan"
            pred_u = self._plan.u[self._age:]
            pred_x = None if self._plan.x is None else self._plan.x[self._age:]
        else:
            self._plan = None
            u = self._lqr_input(x)
            fallback = "lqr"
        if fallback is not None:
            if not np.isfinite(u).all():
                u = self.u_s.copy()
            u = self._clip(np.asarray(u, dtype=float).reshape(self.task.n_u))
        if fallback is not None and not self._warned:
            self._warned = True
            warnings.warn(f"{self.name}: solve failed at step {len(self.history)} ({message}); using fallback "
                          f"{fallback!r} (recorded in history; warned once per episode)", ControllerWarning,
                          stacklevel=2)
        status = plan.status if plan is not None else f"error: {message}"
        self.history.append(StepInfo._record(
            status, bool(ok), int(plan.iterations) if plan is not None else 0, time.perf_counter() - t0,
            float(plan.solver_time) if plan is not None else 0.0, fallback, _readonly(pred_x), _readonly(pred_u),
            message))
        self._k += 1
        return u

    def _solver_errors(self) -> tuple[type[BaseException], ...]:
        """Exceptions of ``_solve`` that mean "this solve failed" (subclasses add solver-specific ones)."""
        return _NUMERICAL_ERRORS

    def __repr__(self) -> str:
        model = getattr(self.model, "name", "?")
        return f"<{type(self).__name__} {self.name!r} model={model!r} task={self.task.name!r}>"


# --- shared by the MPC formulations -------------------------------------------------------------

def shift_blocks(v: np.ndarray, blocks, steps: int = 1) -> np.ndarray:
    """Shift per-step blocks of ``v`` ``steps`` steps forward, repeating the last step.

    ``blocks`` is a list of ``(offset, n_steps, width)``: ``v[offset:offset + n_steps*width]``
    holds ``n_steps`` consecutive per-step vectors of size ``width``.
    """
    out = np.array(v, dtype=float, copy=True)
    for off, n, w in blocks:
        if n < 2 or w == 0:
            continue
        seg = out[off:off + n * w].reshape(n, w)
        idx = np.minimum(np.arange(n) + steps, n - 1)
        out[off:off + n * w] = seg[idx].ravel()
    return out


def shift_index(blocks, size: int, steps: int = 1) -> np.ndarray:
    """Gather index ``idx`` such that ``v[idx]`` equals ``shift_blocks(v, blocks, steps)``.

    ``size`` is the length of the vectors to shift.  Computed once per ``steps``, it
    replaces a Python loop over the blocks by one fancy-indexing call per step.
    """
    return shift_blocks(np.arange(size, dtype=float), blocks, steps).astype(np.intp)


class Shift:
    """The warm start of a solver whose vectors hold per-step blocks: shift them forward.

    Parameters
    ----------
    layouts : tuple of (blocks, size)
        Given as separate positional arguments, one per solver vector (primal, dual, ...): its per-step blocks (as for
        :func:`shift_blocks`) and its length.

    Notes
    -----
    ``index(steps)`` gives one gather index per vector, computed once per ``steps``;
    ``shift(vectors, steps)`` applies them to numpy vectors.
    """

    def __init__(self, *layouts):
        self.layouts = tuple((list(blocks), int(size)) for blocks, size in layouts)
        self._cache: dict[int, tuple[np.ndarray, ...]] = {}

    def index(self, steps: int) -> tuple[np.ndarray, ...]:
        idx = self._cache.get(steps)
        if idx is None:
            idx = self._cache[steps] = tuple(shift_index(b, n, steps) for b, n in self.layouts)
        return idx

    def shift(self, vectors, steps: int) -> tuple[np.ndarray, ...]:
        return tuple(np.asarray(v)[i] for v, i in zip(vectors, self.index(steps)))


def soft_bounded(task: Task) -> np.ndarray:
    """Indices of the state components with at least one finite bound (they get slacks)."""
    return np.flatnonzero(np.isfinite(task.x_min) | np.isfinite(task.x_max))


def terminal_weight(ctrl: Controller) -> np.ndarray:
    """``task.P`` if given (``C' P C`` in the lifted space), else the Riccati solution behind the
    backup LQR (with its fallback)."""
    if ctrl.task.P is not None:
        if ctrl.lifted:
            C = np.asarray(ctrl.model.C, dtype=float)
            return C.T @ np.asarray(ctrl.task.P) @ C
        return np.array(ctrl.task.P)
    return np.array(ctrl._backup.P)
