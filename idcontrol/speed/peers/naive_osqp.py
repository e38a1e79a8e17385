"""Peer: the naive pattern -- assemble the sparse QP in Python and call OSQP ``setup`` + ``solve`` every step."""

from __future__ import annotations

import time

from ..passes import PeerStep
from .sparse_qp import SparseQP


class NaiveOSQP:
    """Assemble the QP (scipy.sparse) and call ``OSQP().setup(...)`` + ``solve()`` from scratch every step.

    The two parts are timed apart: ``"assembly"`` (building the matrices in Python,
    the way OSQP's own MPC example does) and ``"osqp setup + solve"``.

    Parameters
    ----------
    qp : SparseQP
        The problem (the same QP idcontrol's sparse MPC sets up once).
    settings : dict
        OSQP settings (the controller's: ``osqp_settings(ctrl.options, ...)``).
    """

    def __init__(self, qp: SparseQP, settings: dict):
        self.qp, self.settings = qp, dict(settings)

    def step(self, x):
        import osqp
        t0 = time.perf_counter()
        H, q, A, lo, hi = self.qp.build(x)
        t1 = time.perf_counter()
        solver = osqp.OSQP()
        solver.setup(H, q, A, lo, hi, **self.settings)
        res = solver.solve(raise_error=False)
        t2 = time.perf_counter()
        ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        return self.qp.first_input(res.x), PeerStep(ok=bool(ok), iterations=int(res.info.iter),
                                                    parts=(("assembly", t1 - t0), ("osqp setup + solve", t2 - t1)))
