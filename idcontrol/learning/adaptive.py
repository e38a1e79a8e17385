"""Controllers whose model changes in the loop without rebuilding their solver: the old names.

Every controller takes a new model and a new reference in place
(:meth:`~idcontrol.control.base.Controller.update_model`,
:meth:`~idcontrol.control.base.Controller.set_reference`); the two names here are the
controllers online learning has always used, kept as thin subclasses:

* :class:`AdaptiveMPC` is :class:`~idcontrol.control.linear_mpc.LinearMPC` (``"mpc"``):
  the same sparse QP, OSQP settings and accuracy; ``update_model`` writes the new
  ``A``, ``B``, terminal weight and bounds into the same OSQP problem.
* :class:`ParametricNMPC` is :class:`~idcontrol.control.nonlinear_mpc.NonlinearMPC`
  (``"nmpc"``) with ``parametric=True``: the model's coefficients ``theta`` (of its
  :class:`~idcontrol.models.parametric.ModelFamily`) are parameters of the CasADi
  NLP, so a refit changes only the parameter vector passed to the same solver.
"""

from __future__ import annotations

from dataclasses import dataclass

from ..control.linear_mpc import LinearMPC, MPCOptions
from ..control.nonlinear_mpc import NMPCOptions, NonlinearMPC

__all__ = ["AdaptiveMPC", "ParametricNMPC", "AdaptiveMPCOptions", "ParametricNMPCOptions"]

#: the options of :class:`AdaptiveMPC` are those of ``"mpc"``
AdaptiveMPCOptions = MPCOptions


class AdaptiveMPC(LinearMPC):
    """:class:`~idcontrol.control.linear_mpc.LinearMPC` under the name online learning uses."""

    name = "adaptive_mpc"


@dataclass(frozen=True)
class ParametricNMPCOptions(NMPCOptions):
    """Options of :class:`ParametricNMPC`: those of ``"nmpc"``, with ``parametric=True``."""

    parametric: bool = True


class ParametricNMPC(NonlinearMPC):
    """:class:`~idcontrol.control.nonlinear_mpc.NonlinearMPC` with the model's coefficients as NLP parameters."""

    name = "parametric_nmpc"
    Options = ParametricNMPCOptions
