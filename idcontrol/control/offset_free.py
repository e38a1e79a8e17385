"""Offset-free MPC: a constant input disturbance in the model, estimated in the loop.

``make_controller(name, model, task, offset_free=True)`` builds the controller on the
model with a constant input disturbance ``d`` added to its input,

    x_{k+1} = f(x_k, u_k + d),

(Pannocchia and Rawlings 2003; Maeder, Borrelli and Morari 2009) and ``d`` as the
parameter of an :class:`InputDisturbanceFamily`.  In the loop, an estimator built with
``disturbance="input"`` (``ic.make_estimator(..., disturbance="input")``) estimates
``d`` jointly with the state; before every step :func:`run_closed_loop
<idcontrol.closed_loop.run_closed_loop>` hands the estimate to the controller
(:func:`set_disturbance`), which recomputes its steady-state target for it (the target
calculation: the ``(x_s, u_s)`` with ``x_s = f(x_s, u_s + d)`` that realises the
reference) through the controller's own in-place ``update_model``.  With the
disturbance estimated, the tracked states reach the reference with zero steady-state
error under a constant push or a parameter mismatch that a constant input offset can
explain at the target.

With as many measured outputs as inputs, one input disturbance per input is enough.  With
more outputs (a cart-pole that measures its four states) one input disturbance cannot
reconcile them all with a model that is wrong: the estimate of the state is biased, and
the position settles off the reference.  An estimator with
``disturbance="input_output"`` carries as many disturbances as outputs (input ones where
they are detectable, output ones on the rest, :mod:`idcontrol.estimation.base`), and the
output disturbances ``d_y`` move the target as well: the model's state reference, bounds
and reference by ``-C^+ d_y``, so that the *measured* outputs reach the reference
(:func:`set_disturbance`; Pannocchia and Rawlings 2003).

Why an input disturbance: on the cart and the pendulum the position is an integrator,
so an output disturbance on it cannot be told apart from a shifted position (the
estimator refuses it as undetectable), while an input disturbance can; and the input
disturbance keeps the model's own dynamics (its Jacobians at the target are those of
``f`` at ``(x_s, u_s + d)``).

The solver is not rebuilt: the linear MPCs write the new target and bounds into the
same QP; the NMPC is built with ``parametric=True`` so ``d`` is a parameter of its NLP.
Nor is the target solved again: a new ``d`` moves it by its derivative with respect to
``u_ref`` (in ``v = u + d`` the problem is the same with ``u_ref`` moved), and the
linearisation, Riccati solution and QP matrices stay
(:meth:`Target.input_shifted <idcontrol.control.target.Target.input_shifted>`,
:meth:`SteadyStates.input_shifted <idcontrol.control.tracking.SteadyStates.input_shifted>`);
``examples/offset_free_cost.py`` measures what a step costs.

``koopman_mpc`` is refused: its lifted recursion has no input-disturbance form here.
``lqr``, ``mpc`` and ``nmpc`` take a DMDc or EDMDc model through its one-step map (so
offset-free LQR on a lifted model acts on the physical state, not the lifted one).
"""

from __future__ import annotations

import numpy as np

from ..errors import IncompatibleError, ShapeError, as_array
from ..models.parametric import ModelFamily, ParametricModel
from ..reference import Reference

__all__ = ["InputDisturbanceFamily", "offset_free_model", "set_disturbance", "is_offset_free", "same_base_model",
           "input_disturbance"]


class InputDisturbanceFamily(ModelFamily):
    """``x+ = f(x, u + theta)``: a model with a constant input disturbance ``theta`` (n_u,)."""

    name = "input_disturbance"

    def __init__(self, model):
        super().__init__(n_x=model.n_x, n_u=model.n_u, n_theta=model.n_u, dt=model.dt,
                         state_names=model.state_names, input_names=model.input_names)
        self.base = model
        self.is_linear = bool(getattr(model, "is_linear", False))

    def _numpy_step(self, x, u, theta):
        return self.base.predict(x, u + theta[None, :])

    def _casadi_step(self, x, u, theta):
        return self.base.casadi_step()(x, u + theta)

    def same_structure(self, other) -> bool:
        return other is self or (isinstance(other, InputDisturbanceFamily) and other.base is self.base)

    def theta_of(self, model) -> np.ndarray:
        if isinstance(model, ParametricModel) and self.same_structure(model.family):
            return np.asarray(model.theta, dtype=float)
        if model is self.base:
            return np.zeros(self.n_u)
        raise IncompatibleError("InputDisturbanceFamily: it holds one model only; build a new family for another "
                                "model")

    def parameter_names(self) -> list[str]:
        return [f"d[{name}]" for name in self.input_names]


def offset_free_model(model) -> ParametricModel:
    """``model`` with a constant input disturbance, at ``d = 0``: what an offset-free controller is built on."""
    return InputDisturbanceFamily(model).model(np.zeros(model.n_u))


def same_base_model(model, other) -> bool:
    """True when ``model`` and ``other`` are the same model with (possibly) different input disturbances.

    Both members of one :class:`InputDisturbanceFamily` (the same ``base``): the
    controllers then take the new target as a shift of the old one
    (:func:`idcontrol.control.tracking.input_sensitivity`) instead of recomputing it.
    """
    fam = getattr(model, "family", None)
    return (isinstance(fam, InputDisturbanceFamily) and isinstance(other, ParametricModel)
            and fam.same_structure(other.family))


def input_disturbance(model) -> np.ndarray | None:
    """The constant input disturbance ``d`` of a model built by :func:`offset_free_model` (a member of an
    :class:`InputDisturbanceFamily`), or None for any other model."""
    if isinstance(model, ParametricModel) and isinstance(model.family, InputDisturbanceFamily):
        return np.asarray(model.theta, dtype=float)
    return None


def is_offset_free(controller) -> bool:
    """True when ``controller`` was built with ``offset_free=True``."""
    return bool(getattr(controller, "offset_free", False))


def set_disturbance(controller, d, *, output=None, C=None) -> bool:
    """Give an offset-free controller new disturbance estimates; recomputes its target.

    Parameters
    ----------
    controller : Controller
        Built with ``offset_free=True``.
    d : array-like, shape (n_u,), or Estimator
        The input disturbance; or an estimator, whose ``input_disturbance``,
        ``output_disturbance`` and ``C`` are taken.
    output : array-like, shape (n_y,), optional
        The output disturbance ``d_y`` of the measurement ``y = C x + d_y``: the target is
        the model's steady state with ``C x_s = r - d_y`` on the tracked outputs (its state
        reference, bounds and reference shifted by ``-C^+ d_y``), so that the measured
        outputs, not the model's, reach the reference.
    C : array-like, shape (n_y, n_x), optional
        The measurement map of ``output`` (default the model's output map).

    Returns
    -------
    bool
        What the retargeting returns (False: the model with these disturbances has no
        usable steady state, and the controller keeps its previous target).  True, doing
        nothing, when the estimates are the current ones.
    """
    if hasattr(d, "input_disturbance") and hasattr(d, "disturbance_model"):
        est = d
        d, C = est.input_disturbance, est.C
        output = est.output_disturbance if len(getattr(est, "disturbance_outputs", ())) else None
    family = controller.model.family
    d = as_array("set_disturbance: d", d).reshape(-1)
    if d.shape != (family.n_u,):
        raise ShapeError(f"set_disturbance: d: expected shape ({family.n_u},) (one per input), received {d.shape}")
    model = controller.model if np.array_equal(d, controller.model.theta) else controller.model.with_theta(d)
    task = controller.task if output is None else _offset_task(controller, output, C)
    if model is controller.model and task is controller.task:
        return True
    if task is controller.task:
        return bool(controller.update_model(model))
    ok = bool(controller._retarget(model, task))
    controller.n_model_updates += ok
    controller.n_refused_updates += not ok
    return ok


def _offset_task(controller, output, C):
    """The controller's task with its state reference, bounds and reference moved by ``-C^+ d_y``
    (the same task object while ``d_y`` does not change)."""
    cache = controller.__dict__.get("_output_offset")
    if cache is None or controller.task is not cache[2]:
        base = controller.task          # no offset yet, or the task changed (a new reference): shift from it
    else:
        base = cache[0]
    C = np.asarray(controller.model.output_matrix if C is None else C, dtype=float)
    output = as_array("set_disturbance: output", output).reshape(-1)
    if C.shape != (output.size, base.n_x):
        raise ShapeError(f"set_disturbance: output: expected an output disturbance of shape ({C.shape[0]},) and a "
                         f"map C of shape (n_y, {base.n_x}), received shapes {output.shape} and {C.shape}")
    shift = -np.linalg.pinv(C) @ output
    if cache is not None and controller.task is cache[2] and np.array_equal(shift, cache[1]):
        return controller.task
    if not np.any(shift):
        task = base
    else:
        reference = None if base.reference is None else Reference.affine(base.reference, offset=shift)
        task = base.with_(x_ref=base.x_ref + shift, x_min=base.x_min + shift, x_max=base.x_max + shift,
                          reference=reference)
    controller._output_offset = (base, shift, task)
    return task
