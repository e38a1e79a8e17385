"""Saturated discrete LQR about the model's steady state.

``u = clip(u_s - K (x - x_s), u_min, u_max)`` with ``K`` from python-control's
discrete Riccati solution for the model's linearisation at its steady state
``(x_s, u_s)``.  For a model linear in a lifted space (DMDc/EDMDc) the gain acts on
the lifted state, ``u = u_s - K (lift(x) - z_s)``, with state weight ``C' Q C``.

LQR knows the input bounds only through the clip and the state bounds not at all:
it is the baseline that shows what the constraint handling of MPC buys.
"""

from __future__ import annotations

import numpy as np

from .base import Controller, Plan
from .lifted import is_lifted

__all__ = ["LQR"]


class LQR(Controller):
    """Saturated LQR (no options).

    Attributes
    ----------
    K : ndarray, shape (n_u, n_x) or (n_u, n_z)
        The gain (on the lifted state for a lifted model).
    riccati_method : str
        ``"dare"``, or the fallback used when the Riccati equation has no stabilising
        solution (see :func:`idcontrol.control.riccati.riccati`).
    """

    name = "lqr"

    def _lifted_space(self) -> bool:
        return is_lifted(self.model)

    def _setup(self) -> None:
        self._write()

    def _write(self) -> None:
        self.K = self.target.riccati.K
        self.riccati_method = self.target.riccati.method

    def _accept_model(self, model):
        model = super()._accept_model(model)
        n_z = self.K.shape[1]
        if model is not None and self.lifted and not (is_lifted(model) and np.shape(model.A) == (n_z, n_z)):
            return None     # the gain acts on a lift of this dimension
        return model

    def _solve(self, x: np.ndarray) -> Plan:
        u = self._lqr_input(x)
        return Plan(u=u[None, :], x=None, status="solved", success=True)
