"""The steady-state target of a controller: the model's own steady state for the task, and what is known there.

Every controller regulates the deviation from the model's steady state ``(x_s, u_s)``
that realises the reference (``model.steady_state``), not from the reference itself:
that removes the steady offset a model with a slightly wrong equilibrium or gain would
otherwise leave (offset-free with respect to the model).  A :class:`Target` is that
steady state for one ``(model, task)``, computed once, together with what the
controllers build on it:

* the **linearisation** ``(A_s, B_s)`` at the target (in the lifted space of a
  DMDc/EDMDc model, the lifted recursion's own ``A``, ``B``);
* the **Riccati solution** for it (:mod:`idcontrol.control.riccati`): the MPCs'
  terminal weight and the backup LQR gain;
* the **targets along a reference** (``task.reference``, a tracking task):
  :class:`~idcontrol.control.tracking.SteadyStates` of the model, or of the affine
  model a linear MPC's QP predicts with (``tracking="linearisation"``), and the
  :meth:`Target.preview` over a horizon;
* with ``task.input_reference == "fixed"`` no steady-state input target: ``u_s`` is the
  task's ``u_ref`` and ``x_s`` the steady state with its tracked components on the
  reference, an equilibrium or not (the dynamics in deviations from it carry the drift
  ``f(x_s, u_s) - x_s``);
* the **shift for an input disturbance** (:meth:`Target.input_shifted`): an
  offset-free controller's new disturbance estimate moves the target by its
  derivative with respect to ``u_ref`` and keeps the linearisation, the Riccati
  solution and what the solvers built on them.

The controller holds its target (:attr:`Controller.target
<idcontrol.control.base.Controller.target>`) and replaces it when the model or the
reference changes (:meth:`~idcontrol.control.base.Controller.update_model`,
:meth:`~idcontrol.control.base.Controller.set_reference`); a target that cannot be
computed raises :class:`~idcontrol.errors.ModelError` and the controller keeps the
one it has.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from ..errors import NUMERICAL_ERRORS, ControllerWarning, ModelError
from ..task import Task
from ._arrays import all_finite, readonly
from .offset_free import same_base_model
from .riccati import RiccatiSolution, riccati, riccati_update
from .tracking import AffineModel, SteadyStates, input_sensitivity, moved_far

__all__ = ["Target", "TRACKING", "STEADY_TOL"]

#: values of ``tracking``: the targets along a reference are the steady states of the model itself, or
#: of its linearisation at the target (the affine model a linear MPC's QP predicts with)
TRACKING = ("model", "linearisation")

#: Relative residual ``||x_s - f(x_s, u_s)|| / (1 + ||x_s||)`` above which the target is reported as inexact.
STEADY_TOL = 1e-6


class Target:
    """The steady state a controller regulates to, for one model and task.

    Build it with :meth:`compute`; it is not changed afterwards (a new model or task
    gets a new target).

    Attributes
    ----------
    model, task
        What it was computed for.
    lifted : bool
        The controller regulates the lifted state of a DMDc/EDMDc model.
    x_s : ndarray, shape (n_x,)
        The model's steady state realising ``task.x_ref`` (read-only).
    u_s : ndarray, shape (n_u,)
        Its steady-state input (read-only).
    z_s : ndarray, shape (n_x,) or (n_z,)
        The regulated state there: ``x_s``, or ``lift(x_s)`` in the lifted space (read-only).
    residual : float
        ``||x_s - f(x_s, u_s)||`` (0 for an exact equilibrium).
    A_s, B_s : ndarray, shapes (n_z, n_z), (n_z, n_u)
        The linearisation at the target (the lifted ``A``, ``B`` in the lifted space).
    riccati : RiccatiSolution
        For ``(A_s, B_s)`` with the state weight ``Q`` (``C' Q C`` in the lifted space) and ``R``.
    along : SteadyStates or None
        The targets along ``task.reference``; None for a regulation task.
    tracking : {"model", "linearisation"}
        Whose steady states ``along`` holds (see :data:`TRACKING`).
    """

    def __init__(self, model, task: Task, *, lifted: bool, x_s, u_s, z_s, residual: float, A_s, B_s,
                 riccati: RiccatiSolution, along: SteadyStates | None, tracking: str, where: str,
                 prediction: np.ndarray | None = None, sensitivity=None):
        self.model, self.task, self.lifted = model, task, lifted
        self.x_s, self.u_s, self.z_s, self.residual = readonly(x_s), readonly(u_s), readonly(z_s), residual
        self.A_s, self.B_s, self.riccati, self.along = A_s, B_s, riccati, along
        self.tracking, self._where = tracking, where
        self._prediction = prediction       # model.predict(x_s, u_s), once evaluated
        self._sensitivity = sensitivity     # of the linearisation: shared by the targets shifted from it

    # --- computed from scratch ------------------------------------------------------------------
    @classmethod
    def compute(cls, model, task: Task, *, lifted: bool = False, tracking: str = "model", where: str = "target",
                previous: Target | None = None, warn: bool = False) -> Target:
        """The target of ``model`` for ``task``.

        In the lifted space (``lifted``) the target is ``z_s = lift(x_s)`` and the
        Riccati solution is for the lifted state with the state weight ``C' Q C``.  The
        lifted linear recursion need not have ``z_s`` as an equilibrium (the lifting is
        not exactly invariant); the controllers regulate ``dz = z - z_s`` with
        ``dz+ = A dz + B du`` all the same, so that at ``x = x_s`` they apply ``u_s``,
        which the model's one-step map (re-lifted every step, as the plant is measured
        every step) holds at rest: offset-free with respect to the model.

        Parameters
        ----------
        model : Model
        task : Task
        lifted : bool
            Regulate the lifted state (the model is a LiftedLinearModel).
        tracking : {"model", "linearisation"}
            Whose steady states the targets along ``task.reference`` are; outside the
            lifted space ``"linearisation"`` takes those of the affine model
            ``x_s + A_s dx + B_s du + c`` (an affine map of the reference, computed once);
            in it the lifted model is its own prediction model either way.
        where : str
            Prefix of the messages (the controller's ``make_controller(...)``).
        previous : Target, optional
            The target in use before a change: its Riccati solution starts this one's
            (:func:`~idcontrol.control.riccati.riccati_update`), or is this one's when
            the Riccati problem is the same; without it
            :func:`~idcontrol.control.riccati.riccati` solves from scratch.
        warn : bool
            Warn (:class:`~idcontrol.errors.ControllerWarning`) when the model has no exact
            equilibrium for the reference or needs an input outside the bounds to hold it.

        Raises
        ------
        ModelError
            No finite steady state, lift, linearisation or Riccati solution.
        """
        try:
            x_s, u_s, res = model.steady_state(task.x_ref, task.u_ref, selector=task.tracked)
        except NUMERICAL_ERRORS as exc:
            raise ModelError(f"{where}: the model's steady state at x_ref = {task.x_ref.tolist()} could "
                             f"not be computed ({type(exc).__name__}: {exc})") from exc
        x_s, u_s = np.asarray(x_s, dtype=float), np.asarray(u_s, dtype=float)
        fixed = task.input_reference == "fixed"
        if fixed and np.all(np.isfinite(x_s)):
            # no steady-state input target: the cost is about the task's own u_ref, and about the
            # reference itself on the tracked states (the point need not be an equilibrium)
            x_s, u_s = _on_reference(x_s, task), task.u_ref.copy()
            with np.errstate(all="ignore"):
                res = float(np.linalg.norm(x_s - np.asarray(model.predict(x_s, u_s), dtype=float)))
        if not (np.all(np.isfinite(x_s)) and np.all(np.isfinite(u_s)) and np.isfinite(res)):
            raise ModelError(f"{where}: the model has no finite steady state near x_ref = "
                             f"{task.x_ref.tolist()} (its prediction is not finite there)")
        scale = 1.0 + float(np.linalg.norm(x_s))
        # stacklevel: compute <- Controller._set_target <- Controller.__init__ <- make_controller <- the caller
        if warn and not fixed and res > STEADY_TOL * scale:
            warnings.warn(f"{where}: the model has no exact equilibrium realising x_ref = {task.x_ref.tolist()} "
                          f"(residual ||x_s - f(x_s, u_s)|| = {res:.3g}); regulating to the closest point "
                          f"x_s = {np.round(x_s, 6).tolist()}, u_s = {np.round(u_s, 6).tolist()}",
                          ControllerWarning, stacklevel=5)
        if warn and not fixed and (np.any(u_s < task.u_min - 1e-9) or np.any(u_s > task.u_max + 1e-9)):
            warnings.warn(f"{where}: the model needs u_s = {u_s.tolist()} to hold the reference, outside the "
                          f"input bounds [{task.u_min.tolist()}, {task.u_max.tolist()}]; the reference is not "
                          f"reachable for this model", ControllerWarning, stacklevel=5)
        if lifted:
            z_s = np.asarray(model.lift(x_s), dtype=float).reshape(-1)
            if not np.all(np.isfinite(z_s)):
                raise ModelError(f"{where}: the model's lift of x_s = {x_s.tolist()} is not finite")
            C = np.asarray(model.C, dtype=float)
            A_s, B_s = np.asarray(model.A, dtype=float), np.asarray(model.B, dtype=float)
            Q_reg = C.T @ task.Q @ C
        else:
            z_s = x_s
            try:
                A_s, B_s = model.linearize(x_s, u_s)
            except NUMERICAL_ERRORS as exc:
                raise ModelError(f"{where}: the model cannot be linearised at its steady state "
                                 f"({type(exc).__name__}: {exc})") from exc
            A_s, B_s = np.asarray(A_s, dtype=float), np.asarray(B_s, dtype=float)
            Q_reg = task.Q
        if not (np.all(np.isfinite(A_s)) and np.all(np.isfinite(B_s))):
            raise ModelError(f"{where}: the model's linearisation at its steady state is not finite")
        if previous is None:
            solution = riccati(A_s, B_s, Q_reg, task.R, where=where)
        elif previous._same_riccati_problem(model, A_s, B_s, task):
            solution = previous.riccati       # a new reference for a linear model: the same equation
        else:
            solution = riccati_update(A_s, B_s, Q_reg, task.R, previous.riccati, where=where)
            if solution is None:
                raise ModelError(f"{where}: no finite Riccati solution for the model's linearisation")
        along = None
        if task.reference is not None:
            try:
                along = _along(model, task, x_s, u_s, A_s, B_s, lifted=lifted, tracking=tracking, where=where)
            except NUMERICAL_ERRORS as exc:
                raise ModelError(f"{where}: the model's steady states along the reference could not be "
                                 f"computed ({type(exc).__name__}: {exc})") from exc
        return cls(model, task, lifted=lifted, x_s=x_s, u_s=u_s, z_s=z_s, residual=float(res), A_s=A_s, B_s=B_s,
                   riccati=solution, along=along, tracking=tracking, where=where)

    def _same_riccati_problem(self, model, A_s, B_s, task: Task) -> bool:
        """True when ``(A_s, B_s)``, the weights and (lifted) ``C`` are those of this target's Riccati solution."""
        return (np.array_equal(A_s, self.A_s) and np.array_equal(B_s, self.B_s) and np.array_equal(task.Q, self.task.Q)
                and np.array_equal(task.R, self.task.R)
                and (not self.lifted or np.array_equal(np.asarray(model.C), np.asarray(self.model.C))))

    # --- moved by a new input disturbance ------------------------------------------------------
    def input_shifted(self, model) -> Target | None:
        """The target for ``model``, this target's model with another input disturbance, as a shift; or None.

        An offset-free controller's new disturbance estimate ``d`` changes only the input
        offset of its model, ``f(x, u + d)``.  Its steady-state problem is that of the
        model in use with ``u_ref`` moved by ``dd`` (the change of ``d``), so the target
        moves by the derivative of the steady state with respect to ``u_ref``
        (:func:`~idcontrol.control.tracking.input_sensitivity`, computed once per
        linearisation): ``x_s + Kx dd``, ``u_s + (Ku - I) dd``.  The linearisation point
        ``(x_s, u_s + d)`` moves by ``(Kx dd, Ku dd)``: for a linear model the Jacobians do
        not depend on it, and for a nonlinear one they are kept while it stays within
        :data:`~idcontrol.control.tracking.RELINEARIZE_TOL` of where they were taken.  Then
        the linearisation, the Riccati solution and the targets' map along a reference
        (:meth:`~idcontrol.control.tracking.SteadyStates.input_shifted`) are this target's,
        and the linear MPCs write only vectors into their QP.

        None (compute the target anew) for any other model, in the lifted space, for a
        nonlinear model whose linearisation point moved further, or a non-finite result.
        """
        if self.lifted or not same_base_model(model, self.model) or self.task.input_reference == "fixed":
            return None
        d_old, d = np.asarray(self.model.theta, dtype=float), np.asarray(model.theta, dtype=float)
        Kx, Ku, x_l, v_l = self._input_sensitivity()
        dd = d - d_old
        dx, dv = Kx @ dd, Ku @ dd
        x_s, u_s = self.x_s + dx, self.u_s - dd + dv
        if not bool(getattr(model, "is_linear", False)) and moved_far(x_s, u_s + d, x_l, v_l):
            return None
        f_s = np.asarray(model.predict(x_s, u_s), dtype=float)
        res = float(np.linalg.norm(x_s - f_s))
        if not (all_finite(x_s) and all_finite(u_s) and math.isfinite(res)):
            return None
        along = None
        if self.along is not None:
            along = self.along.input_shifted(model, dx, dv - dd)
            if along is None:
                along = _along(model, self.task, x_s, u_s, self.A_s, self.B_s, lifted=False, tracking=self.tracking,
                               where=self._where)
        return Target(model, self.task, lifted=False, x_s=x_s, u_s=u_s, z_s=x_s, residual=res, A_s=self.A_s,
                      B_s=self.B_s, riccati=self.riccati, along=along, tracking=self.tracking, where=self._where,
                      prediction=f_s, sensitivity=self._sensitivity)

    def _input_sensitivity(self):
        """``(Kx, Ku, x_l, v_l)`` of the linearisation: its target's derivative with respect to ``u_ref`` and
        the point ``(x_l, v_l) = (x_s, u_s + d)`` it was taken at; computed once, on first use."""
        if self._sensitivity is None:
            c = np.asarray(self.model.predict(self.x_s, self.u_s), dtype=float) - self.x_s
            affine = AffineModel(self.A_s, self.B_s, self.x_s, self.u_s, c)
            Kx, Ku = input_sensitivity(affine, self.task)
            theta = np.asarray(getattr(self.model, "theta", np.zeros(self.task.n_u)), dtype=float)
            self._sensitivity = (Kx, Ku, self.x_s.copy(), self.u_s + theta)
        return self._sensitivity

    # --- what the controllers read -------------------------------------------------------------
    def prediction(self) -> np.ndarray:
        """``model.predict(x_s, u_s)`` (n_x,): the model's next state at the target (``x_s`` at an exact
        equilibrium); evaluated once."""
        if self._prediction is None:
            self._prediction = np.asarray(self.model.predict(self.x_s, self.u_s), dtype=float)
        return self._prediction

    def preview(self, k: int, n: int):
        """``(refs (n+1, n_x), X_t (n+1, n_x), U_t (n+1, n_u))`` over the ``n`` steps from step ``k``, or None.

        ``refs`` is ``task.reference.window(k dt, n, dt)``; ``X_t``, ``U_t`` are the
        targets there (the steady states with the tracked components on the
        reference).  None for a regulation task.
        """
        if self.along is None:
            return None
        dt = float(self.model.dt)
        refs = self.task.reference.window(k * dt, n, dt)
        X, U = self.along(refs)
        return refs, X, U

    def __repr__(self) -> str:
        return (f"<Target x_s={np.round(self.x_s, 6).tolist()} u_s={np.round(self.u_s, 6).tolist()} "
                f"residual={self.residual:.3g}{' lifted' if self.lifted else ''}"
                f"{' tracking' if self.along is not None else ''}>")


def _on_reference(x_s: np.ndarray, task: Task) -> np.ndarray:
    """``x_s`` with its tracked components on ``task.x_ref``."""
    x = np.array(x_s, dtype=float)
    x[task.tracked] = task.x_ref[task.tracked]
    return x


def _along(model, task: Task, x_s, u_s, A_s, B_s, *, lifted: bool, tracking: str, where: str) -> SteadyStates:
    """The targets along ``task.reference``: those of the model, or of its linearisation at ``(x_s, u_s)``."""
    if tracking == "model" or lifted:
        return SteadyStates(model, task, where=where)
    c = np.asarray(model.predict(x_s, u_s), dtype=float) - x_s
    return SteadyStates(AffineModel(A_s, B_s, x_s, u_s, c), task, linear=True, where=where)
