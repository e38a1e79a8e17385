"""Peer: the naive pattern -- build the sparse QP and call OSQP ``setup`` + ``solve`` every step."""

from __future__ import annotations

from .sparse_qp import SparseQP


class NaiveOSQP:
    """Build the QP and call ``OSQP().setup(...)`` + ``solve()`` from scratch every step."""

    def __init__(self, qp: SparseQP, settings: dict):
        self.qp, self.settings = qp, dict(settings)

    def step(self, x):
        import osqp
        H, q, A, lo, hi = self.qp.build(x)
        solver = osqp.OSQP()
        solver.setup(H, q, A, lo, hi, **self.settings)
        res = solver.solve(raise_error=False)
        ok = res.info.status_val == osqp.SolverStatus.OSQP_SOLVED
        return self.qp.first_input(res.x), {"ok": bool(ok), "iterations": int(res.info.iter)}
