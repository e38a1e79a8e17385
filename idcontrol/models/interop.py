"""Models in and out: python-control ``StateSpace`` and CasADi one-step functions.

Out: :func:`to_statespace` (also ``model.to_statespace(x_eq, u_eq)``) gives a linear or
linearised model as a discrete python-control ``StateSpace`` with its ``dt`` and its
state and input names, so python-control's analysis tools (poles, controllability,
``lqr``, frequency responses, ...) apply to identified models.

In: :func:`as_model` turns a user's own model into an idcontrol :class:`Model` that
every controller accepts (:func:`idcontrol.make_controller` calls it):

* an idcontrol ``Model`` (returned as it is), e.g. ``ic.LinearModel(A, B, dt=0.1)``;
* a python-control ``StateSpace``: discrete (its ``dt``), or continuous with ``dt=``
  (discretised under zero-order hold, as idcontrol's inputs are held);
* a CasADi ``Function`` ``(x, u) -> x_next`` with ``dt=`` (the sampling period it steps).

python-control and CasADi are imported only when such an object is converted.
"""

from __future__ import annotations

import numpy as np

from ..errors import IncompatibleError, ShapeError, check_positive
from .base import LiftedLinearModel, LinearModel, Model

__all__ = ["as_model", "to_statespace", "CasadiModel", "IdentityLifted", "as_lifted"]

#: what a controller needs of a model (the duck-typed check of ``Controller``)
_MODEL_ATTRS = ("n_x", "n_u", "predict", "linearize", "steady_state")

_EXPECTED = ("an idcontrol Model (e.g. ic.LinearModel(A, B, dt=...)), a python-control StateSpace (discrete, "
             "or continuous with dt=) or a CasADi Function (x, u) -> x_next with dt=")


class CasadiModel(Model):
    """A CasADi one-step map ``x_next = f(x, u)`` as an idcontrol model.

    Parameters
    ----------
    function : casadi.Function
        Two inputs (x of shape (n_x, 1), u of shape (n_u, 1)), one output x_next of
        shape (n_x, 1).
    dt : float
        The sampling period the map steps, s.
    state_names, input_names : sequence of str, optional
        Default: the function's input names are not used; ``x0, x1, ...`` and ``u0, ...``.
    """

    name = "casadi"

    def __init__(self, function, *, dt: float, state_names=None, input_names=None):
        if function.n_in() != 2 or function.n_out() != 1:
            raise IncompatibleError(f"as_model: CasADi Function: expected 2 inputs (x, u) and 1 output (x_next), "
                                    f"received {function.n_in()} inputs and {function.n_out()} outputs")
        (n_x, cx), (n_u, cu), (n_y, cy) = function.size_in(0), function.size_in(1), function.size_out(0)
        if cx != 1 or cu != 1 or cy != 1 or n_y != n_x:
            raise ShapeError(f"as_model: CasADi Function: expected x ({n_x}, 1), u ({n_u}, 1) -> x_next ({n_x}, 1), "
                             f"received x {function.size_in(0)}, u {function.size_in(1)} -> {function.size_out(0)}")
        super().__init__(dt=dt, n_x=n_x, n_u=n_u, state_names=state_names, input_names=input_names)
        self.function = function
        self._batched = {}

    def _predict(self, x, u):
        n = x.shape[0]
        if n not in self._batched:
            self._batched[n] = self.function.map(n)
        return np.array(self._batched[n](x.T, u.T), dtype=float).reshape(self.n_x, n).T

    def _casadi_expr(self, x, u):
        return self.function(x, u)

    def equations(self) -> str:
        return f"x[k+1] = {self.function.name()}(x[k], u[k]) (CasADi, n_x={self.n_x}, n_u={self.n_u}, dt={self.dt:g})"


def _is_statespace(obj) -> bool:
    return type(obj).__module__.split(".")[0] == "control" and all(hasattr(obj, a) for a in ("A", "B", "dt"))


def _is_casadi_function(obj) -> bool:
    return type(obj).__module__.split(".")[0] == "casadi" and type(obj).__name__ == "Function"


def _labels(obj, attr: str, n: int):
    labels = list(getattr(obj, attr, []) or [])
    return tuple(labels) if len(labels) == n else None


def as_model(obj, dt: float | None = None) -> Model:
    """The idcontrol model for ``obj``, converting a python-control or CasADi model.

    Parameters
    ----------
    obj : Model, control.StateSpace or casadi.Function
        See the module docstring.  A ``StateSpace``'s outputs (``C``, ``D``) are not
        used: the controllers are state feedback, the state is the model's state.
    dt : float, optional
        Required for a continuous ``StateSpace`` (ZOH discretisation step) and for a
        CasADi ``Function``; for a discrete ``StateSpace`` or a Model it must equal
        their own ``dt`` if given.

    Returns
    -------
    Model
        ``obj`` itself, a :class:`~idcontrol.models.base.LinearModel` (from a
        ``StateSpace``, with its state and input labels) or a :class:`CasadiModel`.

    Raises
    ------
    IncompatibleError
        For any other object (the message names what is expected), a missing ``dt`` or
        a ``dt`` that contradicts the object's own.
    """
    if dt is not None:
        dt = check_positive("as_model", "dt", dt, error=IncompatibleError)
    if isinstance(obj, Model) or (not _is_statespace(obj) and all(hasattr(obj, a) for a in _MODEL_ATTRS)):
        if dt is not None and hasattr(obj, "dt") and not np.isclose(obj.dt, dt):
            raise IncompatibleError(f"as_model: dt: expected the model's own dt = {obj.dt:g} (or None), "
                                    f"received {dt:g}")
        return obj
    if _is_statespace(obj):
        return _from_statespace(obj, dt)
    if _is_casadi_function(obj):
        if dt is None:
            raise IncompatibleError("as_model: a CasADi Function has no sampling period: expected dt= (s), "
                                    "received None")
        return CasadiModel(obj, dt=dt)
    kind = type(obj).__name__ if type(obj).__module__ == "builtins" else f"{type(obj).__module__}.{type(obj).__name__}"
    raise IncompatibleError(f"as_model: model: expected {_EXPECTED}, received {kind}")


def _from_statespace(sys, dt):
    import control as ct
    if ct.isctime(sys, strict=True):
        if dt is None:
            raise IncompatibleError("as_model: a continuous-time StateSpace needs dt= (s) to be discretised "
                                    "(zero-order hold), received None")
        sys = ct.c2d(sys, dt, method="zoh")
    elif sys.dt is True or sys.dt is None:
        if dt is None:
            raise IncompatibleError("as_model: a discrete StateSpace with unspecified sampling period "
                                    f"(dt={sys.dt}) needs dt= (s), received None")
    else:
        if dt is not None and not np.isclose(sys.dt, dt):
            raise IncompatibleError(f"as_model: dt: expected the StateSpace's own dt = {sys.dt:g} (or None), "
                                    f"received {dt:g}")
        dt = float(sys.dt)
    A, B = np.asarray(sys.A, dtype=float), np.asarray(sys.B, dtype=float)
    return LinearModel(A, B, dt=dt, state_names=_labels(sys, "state_labels", A.shape[0]),
                       input_names=_labels(sys, "input_labels", B.shape[1]))


def to_statespace(model: Model, x_eq=None, u_eq=None):
    """``model.to_statespace(x_eq, u_eq)``: see :meth:`~idcontrol.models.base.Model.to_statespace`."""
    return model.to_statespace(x_eq, u_eq)


class IdentityLifted(LiftedLinearModel):
    """A linear model ``x+ = A x + B u`` seen as lifted-linear with the identity lift (``C = I``).

    What lets a plain :class:`~idcontrol.models.base.LinearModel` (or a python-control
    ``StateSpace``) go to ``koopman_mpc``, whose QP is written in the lifted space.
    """

    name = "linear"

    def __init__(self, A, B, *, dt: float, **kwargs):
        A = np.asarray(A, dtype=float)
        super().__init__(A, B, np.eye(A.shape[0]), dt=dt, n_x=A.shape[0], n_u=np.shape(B)[1], **kwargs)

    def _lift(self, x):
        return x

    def _casadi_lift(self, x):
        return x

    def _predict(self, x, u):
        return x @ self.A.T + u @ self.B.T

    def _casadi_expr(self, x, u):
        return self.A @ x + self.B @ u

    def _jacobians(self, x_eq, u_eq):
        return self.A.copy(), self.B.copy()


def as_lifted(model) -> LiftedLinearModel:
    """``model`` as a lifted-linear model: itself if it is one, the identity lift of a linear model without
    an affine term; anything else is refused, saying why."""
    if isinstance(model, LiftedLinearModel):
        return model
    if isinstance(model, LinearModel) and not np.any(model.c):
        return IdentityLifted(model.A, model.B, dt=model.dt, state_names=model.state_names,
                              input_names=model.input_names)
    raise IncompatibleError(f"koopman_mpc needs a model that is linear in a lifted space (dmdc, edmdc, or a linear "
                            f"model x+ = A x + B u); received {type(model).__name__}")
