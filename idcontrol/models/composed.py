"""A model composed over several sampling periods: a coarser interval for a long horizon.

``ComposedModel(model, k)`` is the map of ``k`` steps of ``model`` with the input held
over all of them: its ``dt`` is ``k * model.dt``.  An NMPC built on it sees a horizon
``k`` times longer for the same number of decision variables (a swing-up needs 2-3 s
of look-ahead, 100-150 plant steps), while it still runs at the plant's rate: its
first input is applied for one plant step, then it plans again from the measured state
(the plan assumes the input held for ``k`` plant steps; re-planning every plant step
corrects it).  The CasADi step is the ``k``-fold composition of the inner model's
CasADi expression, so it stays exactly ``predict``.
"""

from __future__ import annotations

import numpy as np

from ..errors import DataError
from .base import Model

__all__ = ["ComposedModel", "compose"]


class ComposedModel(Model):
    """``k`` steps of ``model`` under one held input, as one step of ``k * model.dt``.

    Parameters
    ----------
    model : Model
        The inner model (identified or true), at the plant's sampling period.
    k : int
        Number of inner steps per step (>= 1).

    Attributes
    ----------
    inner : Model
    k : int
    """

    def __init__(self, model: Model, k: int):
        if not isinstance(model, Model):
            raise DataError(f"ComposedModel: model: expected an idcontrol Model, received {type(model).__name__}")
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 1:
            raise DataError(f"ComposedModel: k: expected an int >= 1 (inner steps per step), received {k!r}")
        super().__init__(dt=model.dt * int(k), n_x=model.n_x, n_u=model.n_u, state_names=model.state_names,
                         input_names=model.input_names, fit_time=model.fit_time,
                         info={**model.info, "composed_steps": int(k), "inner_dt": model.dt})
        self.inner = model
        self.k = int(k)
        self.set_output_map(model.output_matrix, model.output_names)
        self.name = f"{model.name}x{self.k}"
        self.is_linear = bool(getattr(model, "is_linear", False))

    def _predict(self, x, u):
        for _ in range(self.k):
            x = self.inner._predict(x, u)
        return x

    def _casadi_expr(self, x, u):
        for _ in range(self.k):
            x = self.inner._casadi_expr(x, u)
        return x

    def equations(self) -> str:
        return f"{self.k} steps of:\n{self.inner.equations()}"


def compose(model: Model, k: int) -> Model:
    """``model`` itself for ``k == 1``, else :class:`ComposedModel` ``(model, k)``."""
    return model if k == 1 else ComposedModel(model, k)
