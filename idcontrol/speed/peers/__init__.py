"""The peer solvers ``idcontrol speed`` measures idcontrol against, one module each.

* :mod:`~idcontrol.speed.peers.sparse_qp`: the QP of idcontrol's linear MPC rebuilt with
  scipy.sparse (what the next two solve);
* :mod:`~idcontrol.speed.peers.naive_osqp`: build + OSQP ``setup`` + ``solve`` every step;
* :mod:`~idcontrol.speed.peers.exact_qp`: the exact solution (DAQP), the reference of the answers;
* :mod:`~idcontrol.speed.peers.python_control`: python-control's ``OptimalControlProblem``;
* :mod:`~idcontrol.speed.peers.dompc`: do-mpc's MPC (optional).

Their libraries (OSQP, CasADi, python-control, do-mpc) are imported when a peer is built.
"""

from __future__ import annotations

from .dompc import DoMPC, dompc_available
from .exact_qp import ExactQP
from .naive_osqp import NaiveOSQP
from .python_control import PythonControlMPC
from .sparse_qp import SparseQP

__all__ = ["SparseQP", "NaiveOSQP", "ExactQP", "PythonControlMPC", "DoMPC", "dompc_available"]
