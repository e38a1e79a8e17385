"""The QP of idcontrol's linear MPC rebuilt outside the controller (scipy.sparse), shared by two peers."""

from __future__ import annotations

import numpy as np

from ...control.base import soft_bounded
from ...control.qp_sparse import SLACK_SCALE


class SparseQP:
    """The QP that idcontrol's ``LinearMPC`` solves, rebuilt from scratch with scipy.sparse.

    The same variables (``[dx_0..dx_N, du_0..du_{N-1}, s_1..s_N / scale]``), rows and
    values as :class:`idcontrol.control.linear_mpc.LinearMPC`; built the way OSQP's own
    MPC example builds it (``kron``, ``block_diag``, ``vstack``).  Used by the naive
    rebuild-every-step pattern (the whole build is in its timing) and by the exact
    reference solve.
    """

    def __init__(self, ctrl):
        task = ctrl.task
        self.N, self.n_x, self.n_u = task.horizon, task.n_x, task.n_u
        self.A, self.B = np.asarray(ctrl.A_s, dtype=float), np.asarray(ctrl.B_s, dtype=float)
        self.Q, self.R, self.P = np.asarray(task.Q), np.asarray(task.R), np.asarray(ctrl.P)
        self.x_s, self.u_s = np.asarray(ctrl.x_s), np.asarray(ctrl.u_s)
        self.c = np.asarray(ctrl.model.predict(ctrl.x_s, ctrl.u_s), dtype=float) - self.x_s
        self.bidx = soft_bounded(task)
        self.du_lo, self.du_hi = task.u_min - self.u_s, task.u_max - self.u_s
        self.db_lo = task.x_min[self.bidx] - self.x_s[self.bidx]
        self.db_hi = task.x_max[self.bidx] - self.x_s[self.bidx]
        self.l1, self.l2, self.scale = float(ctrl.options.slack_l1), float(ctrl.options.slack_l2), SLACK_SCALE
        self.iu = (self.N + 1) * self.n_x

    def build(self, x):
        """``(P_upper, q, A, l, u)`` for the measured state ``x`` (CSC matrices)."""
        import scipy.sparse as sp
        N, n_x, n_u, n_b, sc = self.N, self.n_x, self.n_u, self.bidx.size, self.scale
        eye = sp.identity
        H = sp.block_diag([sp.kron(eye(N), 2 * self.Q), 2 * self.P, sp.kron(eye(N), 2 * self.R),
                           2 * self.l2 * sc ** 2 * eye(N * n_b)], format="csc")
        q = np.concatenate([np.zeros(self.iu + N * n_u), np.full(N * n_b, self.l1 * sc)])
        Z = lambda r, c: sp.csc_matrix((r, c))  # noqa: E731
        # initial state: dx_0 = x - x_s;  dynamics: A dx_k + B du_k - dx_{k+1} = -c
        Ax = sp.vstack([sp.hstack([eye(n_x), Z(n_x, N * n_x)]),
                        sp.kron(sp.eye(N, N + 1), self.A) - sp.kron(sp.eye(N, N + 1, k=1), eye(n_x))])
        Bu = sp.vstack([Z(n_x, N * n_u), sp.kron(eye(N), self.B)])
        Aeq = sp.hstack([Ax, Bu, Z((N + 1) * n_x, N * n_b)])
        beq = np.concatenate([np.asarray(x, dtype=float) - self.x_s, np.tile(-self.c, N)])
        Ain = sp.hstack([Z(N * n_u, self.iu), eye(N * n_u), Z(N * n_u, N * n_b)])
        Sel = sp.csc_matrix((np.ones(n_b), (np.arange(n_b), self.bidx)), shape=(n_b, n_x))
        Xb = sp.hstack([Z(N * n_b, n_x), sp.kron(eye(N), Sel), Z(N * n_b, N * n_u)])
        Es = sc * eye(N * n_b)
        A = sp.vstack([Aeq, Ain, sp.hstack([Xb, -Es]), sp.hstack([Xb, Es]),
                       sp.hstack([Z(N * n_b, self.iu + N * n_u), eye(N * n_b)])], format="csc")
        inf = np.full(N * n_b, np.inf)
        lo = np.concatenate([beq, np.tile(self.du_lo, N), -inf, np.tile(self.db_lo, N), np.zeros(N * n_b)])
        hi = np.concatenate([beq, np.tile(self.du_hi, N), np.tile(self.db_hi, N), inf, inf])
        return sp.triu(H, format="csc"), q, A, lo, hi

    def first_input(self, w) -> np.ndarray:
        return np.asarray(w, dtype=float)[self.iu:self.iu + self.n_u] + self.u_s
