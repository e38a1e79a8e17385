"""Peer: the exact solution of the same QP (active-set DAQP through ``casadi.conic``), the reference."""

from __future__ import annotations

import numpy as np

from .sparse_qp import SparseQP


class ExactQP:
    """The same QP solved exactly by an active-set method (DAQP through ``casadi.conic``)."""

    def __init__(self, qp: SparseQP):
        import casadi as ca
        import scipy.sparse as sp
        self.qp = qp
        H, q, A, lo, hi = qp.build(qp.x_s)
        H_full = H + H.T - sp.diags(H.diagonal())      # conic takes the whole Hessian, OSQP its upper triangle
        self._H, self._A = self._dm(H_full), self._dm(A)
        self.solver = ca.conic("exact_qp", "daqp", {"h": self._H.sparsity(), "a": self._A.sparsity()},
                               {"error_on_fail": False, "print_time": False})

    @staticmethod
    def _dm(M):
        import casadi as ca
        M = M.tocsc()
        M.sort_indices()
        return ca.DM(ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist()), M.data)

    def step(self, x):
        _, q, _, lo, hi = self.qp.build(x)
        sol = self.solver(h=self._H, g=q, a=self._A, lba=lo, uba=hi)
        ok = bool(self.solver.stats().get("success", False))
        return self.qp.first_input(np.asarray(sol["x"]).ravel()), ok
