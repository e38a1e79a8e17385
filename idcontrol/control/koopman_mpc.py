"""Koopman MPC: linear MPC in the lifted space of a DMDc/EDMDc model (Korda & Mezic 2018).

The model predicts with ``z+ = A z + B u``, ``x = C z`` from ``z_0 = lift(x)``.  The
controller is :class:`~idcontrol.control.linear_mpc.LinearMPC` on that predictor --
the same builder, slack scaling and OSQP accuracy settings -- in its *condensed* form:
with deviations ``dz = z - z_s``, ``du = u - u_s`` from the model's steady state
(``z_s = lift(x_s)``, see :meth:`~idcontrol.control.target.Target.compute`) the
lifted states are eliminated through the dynamics,

    dZ = Phi dz_0 + Gamma dU,     dX = (I_N kron C) dZ,

so the QP has only the inputs (and the slacks of the soft state bounds) as variables::

    min  dU' H dU + 2 dU' F dz_0 + sum l1 s + l2 s^2
    s.t. u_min - u_s <= du_k <= u_max - u_s                    (hard)
         x_min - x_s - s_k <= C dz_k <= x_max - x_s + s_k      (soft, k = 1..N)

``H`` (N n_u x N n_u) is dense and fixed; an ``act`` costs one lift, a few products
with ``dz_0`` and a QP solve (DAQP by default, or OSQP: option ``qp_solver``) whose
size does not depend on the lift dimension.
Stage cost on the outputs ``C z``, terminal cost ``dz_N' P_z dz_N`` with ``P_z`` the
Riccati solution for ``(A, B, C'QC, R)`` (or ``C' task.P C``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import IncompatibleError
from .lifted import is_lifted
from .linear_mpc import LinearMPC, LinearMPCOptions

__all__ = ["KoopmanMPC", "KoopmanMPCOptions"]


@dataclass(frozen=True)
class KoopmanMPCOptions(LinearMPCOptions):
    """Options of ``"koopman_mpc"``: the settings of :class:`~idcontrol.control.linear_mpc.LinearMPCOptions`."""


class KoopmanMPC(LinearMPC):
    """Condensed linear MPC on the lifted predictor of a :class:`~idcontrol.models.LiftedLinearModel`.

    Attributes
    ----------
    P : ndarray, shape (n_z, n_z)
        Terminal weight on the lifted state.
    H : ndarray, shape (N n_u, N n_u)
        Hessian of the condensed QP in the inputs (without the factor 2).
    solver : daqp.Model or osqp.OSQP
        The QP solver in use (``qp_solver``).
    """

    name = "koopman_mpc"
    Options = KoopmanMPCOptions
    condensed = True

    def _lifted_space(self) -> bool:
        if not is_lifted(self.model):
            name = getattr(self.model, "name", type(self.model).__name__)
            raise IncompatibleError(
                f"koopman_mpc needs a model that is linear in a lifted space (dmdc, edmdc: a LiftedLinearModel "
                f"with A, B, C and lift); {name!r} ({type(self.model).__name__}) is not. Use 'mpc' or 'nmpc' for it")
        return True

    @property
    def H(self) -> np.ndarray:
        nU = self.task.horizon * self.task.n_u
        return 0.5 * self.qp.Hc[:nU, :nU]
