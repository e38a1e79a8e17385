"""The peer solvers ``idcontrol speed`` measures idcontrol against, one module each.

* :mod:`~idcontrol.speed.peers.sparse_qp`: the QP of idcontrol's linear MPC assembled
  with scipy.sparse, the way a user would (what the naive peer solves; a test checks it
  is the QP the controller reports with ``qp_data()``);
* :mod:`~idcontrol.speed.peers.naive_osqp`: assembly + OSQP ``setup`` + ``solve`` every step;
* :mod:`~idcontrol.speed.peers.condensed_daqp`: the condensed QP, DAQP set up once (the near-limit reference);
* :mod:`~idcontrol.speed.peers.exact_qp`: the exact solution of the QP a controller solved (the reference answer);
* :mod:`~idcontrol.speed.peers.hand_nlp`: the NMPC problem written by hand with ``casadi.nlpsol``;
* :mod:`~idcontrol.speed.peers.dompc`: do-mpc's MPC (optional);
* :mod:`~idcontrol.speed.peers.deepctools`: deepctools' Robust DeePC (optional);
* :mod:`~idcontrol.speed.peers.exact_deepc`: the exact solution of the full DeePC problem in ``g`` (the reference
  answer of the DeePC section).

Their libraries (OSQP, DAQP, CasADi, do-mpc, deepctools) are imported when a peer is built.
"""

from __future__ import annotations

from .condensed_daqp import CondensedDAQP, daqp_available
from .deepctools import DeepcTools, deepctools_available
from .dompc import DoMPC, dompc_available
from .exact_deepc import deepc_objective, exact_deepc
from .exact_qp import exact_first_input
from .hand_nlp import HandNLP, ipopt_options, ipopt_settings
from .naive_osqp import NaiveOSQP
from .sparse_qp import SparseQP

__all__ = ["SparseQP", "NaiveOSQP", "CondensedDAQP", "daqp_available", "exact_first_input", "HandNLP",
           "ipopt_options", "ipopt_settings", "DoMPC", "dompc_available", "DeepcTools", "deepctools_available",
           "exact_deepc", "deepc_objective"]
