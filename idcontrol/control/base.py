"""What every controller shares: the ``act`` template, the step record, the fallbacks and the updates.

A controller is built once from a model and a task (``__init__`` sets up its solver)
and then called once per sampling period with ``act(x) -> u``.  This module holds the
parts that do not depend on the solver:

* the **target** it holds, a :class:`~idcontrol.control.target.Target`: the model's own
  steady state ``(x_s, u_s)`` that realises the reference, the linearisation and the
  Riccati solution there, and the targets along a tracking task's reference; the
  controller regulates the deviation from it (:mod:`idcontrol.control.target`);
* the **preview** of a tracking task (``task.reference``): the controller counts its
  steps since :meth:`Controller.reset` (``step_index``), so ``act(x)`` at step k sees the
  reference ``task.reference.window(k dt, N, dt)`` over its horizon and the target's
  states and steady-state inputs at each of those points (:meth:`Controller._preview`);
* the **step record** :class:`StepInfo` of every ``act`` (status, iterations, wall
  and solver time, fallback, predictions) kept in ``history``;
* the **fallbacks**: a failed, inaccurate or non-finite solve is never silent and
  never reaches the plant.  ``act`` then applies the next input of the previous
  accepted plan (``"shifted_plan"``) while it lasts, then the saturated LQR about the
  target (``"lqr"``).  Whatever happens, the returned input is finite and inside
  ``[u_min, u_max]``;
* the **changes in the loop**: :meth:`Controller.update_model` (a refitted model)
  and :meth:`Controller.set_reference` (a new target) replace the target -- steady
  state, linearisation, Riccati terminal weight (warm-started,
  :func:`~idcontrol.control.riccati.riccati_update`) and backup LQR, or, for a new
  input-disturbance estimate, the shifted target
  (:meth:`~idcontrol.control.target.Target.input_shifted`) -- and hand the new values
  to the solver (``_write``); a model that cannot be used is refused (``False``) and
  the previous one kept;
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
import time
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from ..errors import (
    NUMERICAL_ERRORS,
    ControllerWarning,
    DataError,
    IdcontrolError,
    IncompatibleError,
    ShapeError,
    as_array,
    check_options,
)
from ..task import Task
from ._arrays import all_finite, readonly
from .target import Target

__all__ = ["Controller", "StepInfo", "Plan", "ControllerWarning", "FALLBACKS", "Shift", "shift_blocks", "shift_index"]

#: values of StepInfo.fallback besides None
FALLBACKS = ("shifted_plan", "lqr")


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
        object.__setattr__(self, "predicted_x", readonly(self.predicted_x))
        object.__setattr__(self, "predicted_u", readonly(self.predicted_u))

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
        Reference, weights, bounds, horizon: on the model's state, or on its outputs
        (``y_ref``; taken to the state through the model's output map).
    **options
        The fields of the subclass's ``Options`` dataclass; an unknown one raises
        :class:`~idcontrol.errors.OptionError`.

    Attributes
    ----------
    name : str
        Registry name (``"lqr"``, ``"mpc"``, ...).
    model, task, options
        The model and task in use (a change in the loop replaces them), and the options
        as the frozen Options dataclass.
    target : Target
        The steady-state target for ``(model, task)`` (:mod:`idcontrol.control.target`):
        ``x_s``, ``u_s``, ``z_s``, ``steady_residual``, ``A_s`` and ``B_s`` below are its.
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
        #: the task on outputs as given (None for a task on the state, and for a controller that takes it as it
        #: is); ``task`` is then its form in the model's state (:meth:`Task.for_output_map
        #: <idcontrol.task.Task.for_output_map>`)
        self.output_task = None
        self.model, self.task = self._check_model(model, task)
        self.history: list[StepInfo] = []
        self._warned = False
        self._set_target()
        self._setup()
        self.reset()

    def _check_model(self, model, task: Task):
        """``(model, task)``: the model the controller is built on, checked against ``task``, and the task in the
        model's state (a task on outputs through the model's output map; a direct controller builds its
        predictor from data here instead)."""
        for attr in ("n_x", "n_u", "predict", "linearize", "steady_state"):
            if not hasattr(model, attr):
                raise IncompatibleError(f"{self._where}: model: expected an idcontrol Model (with {attr}), "
                                        f"received {type(model).__name__}")
        self.output_task = task if task.is_output_task else None
        if self.output_task is not None:
            task = self._in_model_state(task, model)
        if (model.n_x, model.n_u) != (task.n_x, task.n_u):
            raise IncompatibleError(f"{self._where}: the task is for n_x={task.n_x}, n_u={task.n_u} but the model "
                                    f"{getattr(model, 'name', type(model).__name__)!r} has n_x={model.n_x}, "
                                    f"n_u={model.n_u}")
        return model, task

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

    # --- the target ----------------------------------------------------------------------------
    def _lifted_space(self) -> bool:
        """True when the controller regulates the lifted state of a LiftedLinearModel."""
        return False

    #: whose steady states the targets along a reference are (:data:`~idcontrol.control.target.TRACKING`):
    #: the model's own, or those of its linearisation at the target (a linear MPC's prediction model)
    _tracking: ClassVar[str] = "model"

    def _set_target(self) -> None:
        """The target of the model and task given to ``__init__`` (warns when it is inexact or out of bounds)."""
        self.lifted = bool(self._lifted_space())
        self.target = self._compute_target(self.model, self.task, warn=True)

    def _compute_target(self, model, task: Task, *, previous: Target | None = None, warn: bool = False) -> Target:
        """The :class:`~idcontrol.control.target.Target` of ``(model, task)`` (a controller built from data
        computes it from its data's predictor instead)."""
        return Target.compute(model, task, lifted=self.lifted, tracking=self._tracking, where=self._where,
                              previous=previous, warn=warn)

    @property
    def x_s(self) -> np.ndarray:
        """The target state (n_x,): the model's steady state realising the reference."""
        return self.target.x_s

    @property
    def u_s(self) -> np.ndarray:
        """The target input (n_u,): the model's steady-state input there."""
        return self.target.u_s

    @property
    def z_s(self) -> np.ndarray:
        """The regulated state at the target: ``x_s``, or ``lift(x_s)`` in the lifted space."""
        return self.target.z_s

    @property
    def steady_residual(self) -> float:
        """``||x_s - f(x_s, u_s)||`` of the target (0 for an exact equilibrium)."""
        return self.target.residual

    @property
    def A_s(self) -> np.ndarray:
        """The linearisation's ``A`` at the target (the lifted ``A`` in the lifted space)."""
        return self.target.A_s

    @property
    def B_s(self) -> np.ndarray:
        """The linearisation's ``B`` at the target (the lifted ``B`` in the lifted space)."""
        return self.target.B_s

    # --- the reference over the horizon (tracking tasks) ---------------------------------------
    @property
    def step_index(self) -> int:
        """Steps taken since :meth:`reset`: ``act`` at step k plans from ``t = k dt``."""
        return self._k

    @property
    def tracking(self) -> bool:
        """True for a tracking task (``task.reference`` set): the target moves along the reference."""
        return self.target.along is not None

    def _preview(self, n: int):
        """The target's :meth:`~idcontrol.control.target.Target.preview` over the ``n`` steps from now, or None."""
        return self.target.preview(self._k, n)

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

        For a task on outputs ``x_ref`` is the new ``y_ref`` (n_y,).  Returns False (and
        keeps the previous reference) when the model has no usable steady state for it.
        """
        key = "x_ref" if self.output_task is None else "y_ref"
        changes = {key: x_ref} if u_ref is None else {key: x_ref, "u_ref": u_ref}
        if self.output_task is None:
            return self._retarget(self.model, self.task.with_(**changes))
        output_task = self.output_task.with_(**changes)
        ok = self._retarget(self.model, self._in_model_state(output_task, self.model))
        if ok:
            self.output_task = output_task
        return ok

    def _in_model_state(self, task: Task, model) -> Task:
        """A task on outputs in ``model``'s state, through its output map (raises when it does not fit).

        A task on named outputs that the model measures among others (a full-state model,
        whose outputs are its states) takes the rows of the model's output map of those names.
        """
        C = getattr(model, "output_matrix", None)
        C = np.eye(model.n_x) if C is None else np.asarray(C, dtype=float)
        names = tuple(getattr(model, "output_names", ()) or ())
        if task.output_names is not None and names != task.output_names and set(task.output_names) <= set(names):
            C, names = C[[names.index(n) for n in task.output_names]], task.output_names
        return task.for_output_map(C, names or None, where=self._where)

    def _accept_model(self, model):
        """``model`` in the form the controller uses, or None when it cannot take it."""
        if not all(hasattr(model, a) for a in ("n_x", "n_u", "predict", "linearize", "steady_state")):
            return None
        if (model.n_x, model.n_u) != (self.task.n_x, self.task.n_u):
            return None
        return model

    def _retarget(self, model, task: Task) -> bool:
        """The target for ``(model, task)`` written into the solver; False keeps the old one.

        A new input disturbance of the model in use (the same task) shifts the target
        (:meth:`~idcontrol.control.target.Target.input_shifted`); anything else computes it
        anew, the Riccati equation started from the solution in use.
        """
        saved = (self.model, self.task, self.target)
        try:
            with warnings.catch_warnings():
                # an inexact equilibrium or a Riccati fallback is recorded, not warned, at every refit
                warnings.simplefilter("ignore")
                target = self.target.input_shifted(model) if task is self.task else None
                if target is None:
                    target = self._compute_target(model, task, previous=self.target)
        except (IdcontrolError,) + NUMERICAL_ERRORS:
            return False
        self.model, self.task, self.target = model, task, target
        try:
            with np.errstate(all="ignore"):
                self._write()
        except (IdcontrolError,) + self._solver_errors():
            self.model, self.task, self.target = saved
            self._write()
            return False
        return True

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
        target = self.target
        pre = target.preview(self._k, 0)
        if pre is None:
            return target.u_s - target.riccati.K @ (self._regulated_state(x) - target.z_s)
        _, X, U = pre
        return U[0] - target.riccati.K @ (self._regulated_state(x) - self._regulated_state(X[0]))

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
    def solver_name(self) -> str:
        """The name of the solver behind ``act`` ("osqp", "daqp", "ipopt", ...), "" for a controller without
        one; the closed loop names the statuses of the failed solves with it."""
        return ""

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
        if not all_finite(x):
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
        ok = plan is not None and plan.success and all_finite(plan.u) and (plan.x is None or all_finite(plan.x))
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
            float(plan.solver_time) if plan is not None else 0.0, fallback, readonly(pred_x), readonly(pred_u),
            message))
        self._k += 1
        return u

    def _solver_errors(self) -> tuple[type[BaseException], ...]:
        """Exceptions of ``_solve`` that mean "this solve failed" (subclasses add solver-specific ones)."""
        return NUMERICAL_ERRORS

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
    return np.array(ctrl.target.riccati.P)
