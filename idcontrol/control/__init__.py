"""Controllers built on identified models (LQR, linear MPC, nonlinear MPC, Koopman MPC) and from data (DeePC, SPC).

>>> task = ic.control.cart_task()
>>> ctrl = ic.make_controller("mpc", model, task)
>>> ctrl.reset(); u = ctrl.act(x); ctrl.last_info.status

A new controller is one new module with a :class:`~idcontrol.control.base.Controller`
subclass plus one line in :data:`CONTROLLERS`.  Controller modules (and the solvers
they import: OSQP, CasADi, python-control) are loaded only when a controller of that
kind is made.

The task and its presets are offered here where the controllers use them: :class:`Task`
lives in :mod:`idcontrol.task`, each preset with its plant (:func:`cart_task` in
:mod:`idcontrol.envs.cart`, :func:`pendulum_task` and :func:`pendulum_hard_task` in
:mod:`idcontrol.envs.pendulum`), and :data:`TASKS` is the plant registry's table of every
registered plant's presets (:func:`~idcontrol.envs.registry.register_plant` keeps it up to date).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..data import Trajectory
from ..envs.cart import cart_task
from ..envs.pendulum import pendulum_hard_task, pendulum_task
from ..envs.registry import TASKS
from ..errors import IncompatibleError, check_bool, check_options
from ..models.base import LinearModel
from ..models.interop import as_lifted, as_model
from ..reference import Reference
from ..registry import registered
from ..task import Task
from .base import Controller, ControllerWarning, StepInfo
from .offset_free import offset_free_model
from .riccati import RiccatiWarning

#: name -> ("module", "class", one-line description)
CONTROLLERS: dict[str, tuple[str, str, str]] = {
    "lqr": ("lqr", "LQR", "saturated discrete LQR about the model's steady state (python-control)"),
    "mpc": ("linear_mpc", "LinearMPC", "linear MPC on the model's linearisation, condensed QP (DAQP) or sparse (OSQP)"),
    "nmpc": ("nonlinear_mpc", "NonlinearMPC", "nonlinear MPC, multiple shooting on the model (CasADi/IPOPT)"),
    "koopman_mpc": ("koopman_mpc", "KoopmanMPC",
                    "linear MPC in the lifted space of a DMDc/EDMDc model, condensed QP (DAQP or OSQP)"),
    "deepc": ("deepc", "DeePC", "DeePC from recorded data, no model: g eliminated, QP in the inputs (DAQP or OSQP)"),
    "spc": ("deepc", "SPC", "subspace predictive control from recorded data: the least-squares multi-step predictor"),
}


def controller_class(name: str) -> type[Controller]:
    """The class registered under ``name`` (imports its module)."""
    return registered("controller", name, CONTROLLERS, __name__)


def make_controller(name: str, model, task: Task, *, offset_free: bool = False, **options) -> Controller:
    """Build a controller on ``model`` (or, for a direct controller, on recorded data) for ``task``.

    Parameters
    ----------
    name : {"lqr", "mpc", "nmpc", "koopman_mpc", "deepc", "spc"}
    model : Model, control.StateSpace, casadi.Function, or Trajectory / list of Trajectory
        Any idcontrol model (``"koopman_mpc"`` needs a lifted linear one: DMDc/EDMDc),
        e.g. ``ic.LinearModel(A, B, dt=...)``, or a discrete python-control
        ``StateSpace``; other forms (a continuous ``StateSpace``, a CasADi one-step
        ``Function``) need a ``dt``: convert them with
        :func:`idcontrol.models.as_model` ``(obj, dt=...)`` first.  The direct
        controllers ``"deepc"`` and ``"spc"`` (:mod:`idcontrol.control.deepc`) take the
        recorded data instead: a Trajectory or a list of them, one sampling period.
    task : Task
        Reference, weights, bounds, horizon (see :func:`cart_task`, :func:`pendulum_task`).
    offset_free : bool
        Offset-free control (:mod:`idcontrol.control.offset_free`): the controller is
        built on the model with a constant input disturbance ``d``, and
        :func:`~idcontrol.closed_loop.run_closed_loop` hands it the estimate of ``d`` from
        an estimator made with ``disturbance="input"`` before every step, so the target
        is recomputed every step.  Not for ``koopman_mpc``.
    **options
        Options of the controller (the fields of its ``Options`` dataclass); an
        unknown one raises :class:`~idcontrol.errors.OptionError`.

    Returns
    -------
    Controller
        Call ``reset()`` at the start of an episode and ``act(x)`` every step.
    """
    cls = controller_class(name)
    if getattr(cls, "direct", False):
        return _direct_controller(name, cls, model, task, offset_free, options)
    if _is_data(model):
        raise IncompatibleError(f"make_controller({name!r}): expected a model (ic.identify(...) gives one), received "
                                f"recorded data ({_what(model)}); identify a model first, or build a controller from "
                                f"the data directly: {', '.join(repr(k) for k in _direct_names())}")
    model = as_model(model)
    if name == "koopman_mpc" and isinstance(model, LinearModel) and not np.any(model.c):
        model = as_lifted(model)        # a plain linear model is lifted-linear with the identity lift
    offset_free = check_bool(f"make_controller({name!r})", "offset_free", offset_free)
    if not offset_free:
        return cls(model, task, **options)
    if name == "koopman_mpc":
        raise IncompatibleError("make_controller('koopman_mpc', offset_free=True): the lifted recursion has no "
                                "input-disturbance form here; expected lqr, mpc or nmpc (they take the same DMDc or "
                                "EDMDc model through its one-step map)")
    if "parametric" in {f.name for f in dataclasses.fields(cls.Options)}:
        options.setdefault("parametric", True)      # d is a parameter of the NLP: no rebuild per estimate
    ctrl = cls(offset_free_model(model), task, **options)
    ctrl.offset_free = True
    return ctrl


def _is_data(obj) -> bool:
    """A Trajectory or a non-empty list of them (recorded data, not a model)."""
    if isinstance(obj, (list, tuple)):
        return bool(obj) and all(isinstance(o, Trajectory) for o in obj)
    return isinstance(obj, Trajectory)


def _what(obj) -> str:
    return f"a list of {len(obj)} Trajectory" if isinstance(obj, (list, tuple)) else type(obj).__name__


def _direct_names() -> list[str]:
    return [k for k, (module, cls, _) in CONTROLLERS.items() if module == "deepc"]


def _direct_controller(name, cls, data, task, offset_free, options) -> Controller:
    """A controller built from data: refuses a model, and offset-free control (it has no model to disturb)."""
    if check_bool(f"make_controller({name!r})", "offset_free", offset_free):
        raise IncompatibleError(f"make_controller({name!r}, offset_free=True): a direct controller has no model "
                                f"with an input disturbance; expected offset_free=False")
    if hasattr(data, "predict") or hasattr(data, "A") or callable(data):
        raise IncompatibleError(f"make_controller({name!r}): a direct controller is built from recorded data, no "
                                f"model; expected a Trajectory or a list of Trajectory (inputs and outputs), received "
                                f"the model {getattr(data, 'name', type(data).__name__)!r} ({type(data).__name__})")
    return cls(data, task, **options)       # the data are checked where the Hankel matrices are built


def check_controller_options(name: str, options) -> None:
    """Check the keyword options ``make_controller(name, model, task, **options)`` would get, without a model.

    Their names (the fields of the controller's ``Options`` and ``offset_free``) and
    their values (the ``Options`` validated as the controller validates them).

    Raises
    ------
    UnknownNameError
        ``name`` is not a controller.
    OptionError
        An option the controller does not take; the message names it and the valid ones.
    """
    cls = controller_class(name)
    where = f"make_controller({name!r})"
    check_options(where, options, [f.name for f in dataclasses.fields(cls.Options)] + ["offset_free"])
    if "offset_free" in options:
        check_bool(where, "offset_free", options["offset_free"])
    opts = cls.Options(**{k: v for k, v in options.items() if k != "offset_free"})
    if hasattr(opts, "_validate"):
        opts._validate(where)


__all__ = ["Task", "Reference", "cart_task", "pendulum_task", "pendulum_hard_task", "TASKS", "make_controller",
           "check_controller_options",
           "CONTROLLERS", "Controller",
           "StepInfo", "ControllerWarning", "RiccatiWarning", "controller_class"]
