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


def set_disturbance(controller, d) -> bool:
    """Give an offset-free controller a new disturbance estimate ``d`` (n_u,); recomputes its target.

    ``d`` may also be the estimator itself (its input disturbance is taken).  Returns what
    ``controller.update_model`` returns (False: the model with this ``d`` has no usable
    steady state, and the controller keeps its previous target).  Does nothing and
    returns True when ``d`` equals the current one.
    """
    family = controller.model.family
    if hasattr(d, "disturbance") and hasattr(d, "disturbance_model"):
        d = d.disturbance
    d = as_array("set_disturbance: d", d).reshape(-1)
    if d.shape != (family.n_u,):
        raise ShapeError(f"set_disturbance: d: expected shape ({family.n_u},) (one per input), received {d.shape}")
    if np.array_equal(d, controller.model.theta):
        return True
    return bool(controller.update_model(controller.model.with_theta(d)))
