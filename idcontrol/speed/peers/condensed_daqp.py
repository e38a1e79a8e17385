"""Peer: the bare condensed QP solved by DAQP, set up once -- the near-limit reference of linear MPC.

The states are eliminated through the dynamics (``dz_{k+1} = A dz_k + B du_k + c``),
so the variables are the inputs and the slacks of the soft state bounds,
``v = [du_0..du_{N-1}, s_1..s_N]``::

    min 1/2 v' H v + (F dz_0 + f_0)' v
    s.t. du_min <= du_k <= du_max,  s_k >= 0                     (simple bounds)
         db_lo - s_k <= S (Phi_k dz_0 + G_k du + w_k) <= db_hi + s_k   (soft state bounds)

with the same weights, Riccati terminal weight and exact penalty ``l1 s + l2 s^2`` as
idcontrol's linear MPC (:class:`~idcontrol.speed.peers.sparse_qp.SparseQP` gives the
data).  ``H`` and the constraint matrix are constant: :class:`daqp.Model` is set up
once; a step computes the linear cost and the bounds for the measured state (two
small matrix-vector products), updates them and solves, DAQP starting from the
previous step's active set.  Nothing else: no fallback, no clipping, no step record --
the least a Python MPC step can cost with this solver.
"""

from __future__ import annotations

import numpy as np

from ..passes import PeerStep
from .sparse_qp import SparseQP


def daqp_available() -> str:
    """Empty if the ``daqp`` package imports, else why not."""
    try:
        import daqp  # noqa: F401
    except ImportError as exc:
        return f"daqp is not installed (pip install -e \".[peers]\"): the bare condensed DAQP row is missing ({exc})"
    return ""


class CondensedDAQP:
    """The condensed QP of idcontrol's linear MPC, DAQP set up once, updated and solved every step.

    Parameters
    ----------
    qp : SparseQP
        The problem data (model linearisation, weights, bounds, penalty).
    """

    def __init__(self, qp: SparseQP):
        import daqp
        N, n_x, n_u = qp.N, qp.n_x, qp.n_u
        A, B, c = qp.A, qp.B, qp.c
        # dz_{k+1} = Phi_{k+1} dz_0 + sum_j G_{k,j} du_j + w_{k+1}, k = 0..N-1
        Phi = np.zeros((N * n_x, n_x))
        G = np.zeros((N * n_x, N * n_u))
        w = np.zeros(N * n_x)
        Ak, wk = np.eye(n_x), np.zeros(n_x)
        for k in range(N):
            Ak = A @ Ak
            wk = A @ wk + c
            Phi[k * n_x:(k + 1) * n_x] = Ak
            w[k * n_x:(k + 1) * n_x] = wk
            for j in range(k + 1):
                G[k * n_x:(k + 1) * n_x, j * n_u:(j + 1) * n_u] = np.linalg.matrix_power(A, k - j) @ B
        Qbar = np.zeros((N * n_x, N * n_x))
        for k in range(N):
            Qbar[k * n_x:(k + 1) * n_x, k * n_x:(k + 1) * n_x] = qp.P if k == N - 1 else qp.Q
        n_b = qp.bidx.size
        Hu = 2.0 * (G.T @ Qbar @ G + np.kron(np.eye(N), qp.R))
        H = np.zeros((N * (n_u + n_b),) * 2)
        H[:N * n_u, :N * n_u] = Hu
        H[N * n_u:, N * n_u:] = 2.0 * qp.l2 * np.eye(N * n_b)
        self.F = np.zeros((N * (n_u + n_b), n_x))
        self.F[:N * n_u] = 2.0 * G.T @ Qbar @ Phi
        self.f0 = np.concatenate([2.0 * G.T @ Qbar @ w, np.full(N * n_b, qp.l1)])
        # soft state bounds: rows [S G, -I] v <= db_hi - S(Phi dz_0 + w) and [S G, I] v >= db_lo - S(Phi dz_0 + w)
        Sel = np.zeros((N * n_b, N * n_x))
        for k in range(N):
            Sel[k * n_b + np.arange(n_b), k * n_x + qp.bidx] = 1.0
        SG, self.SPhi, Sw = Sel @ G, Sel @ Phi, Sel @ w
        I_b = np.eye(N * n_b)
        Acon = np.vstack([np.hstack([SG, -I_b]), np.hstack([SG, I_b])])
        big = 1e30                                   # DAQP's infinity
        hi, lo = np.minimum(np.tile(qp.db_hi, N), big) - Sw, np.maximum(np.tile(qp.db_lo, N), -big) - Sw
        self._hi, self._lo = hi, lo
        self._m_simple = N * (n_u + n_b)
        self.bu = np.concatenate([np.tile(qp.du_hi, N), np.full(N * n_b, big), hi, np.full(N * n_b, big)])
        self.bl = np.concatenate([np.tile(qp.du_lo, N), np.zeros(N * n_b), np.full(N * n_b, -big), lo])
        self.n_u, self.u_s, self.x_s = n_u, qp.u_s, qp.x_s
        self.n_b, self.N = n_b, N
        self.model = daqp.Model()
        flag, _ = self.model.setup(H, self.f0.copy(), Acon, self.bu.copy(), self.bl.copy(),
                                   np.zeros(self.bu.size, dtype=np.int32))
        if flag < 0:
            raise RuntimeError(f"daqp setup failed: expected exitflag >= 0, received {flag}")

    @staticmethod
    def describe() -> str:
        """The options it runs with, as text."""
        return ("daqp.Model set up once (default settings), condensed QP in the inputs and slacks, "
                "update(f, bupper, blower) + solve every step, warm start: DAQP's previous active set")

    def step(self, x):
        dz0 = np.asarray(x, dtype=float) - self.x_s
        f = self.F @ dz0 + self.f0
        m, nb2 = self._m_simple, self.N * self.n_b
        y = self.SPhi @ dz0
        self.bu[m:m + nb2] = self._hi - y
        self.bl[m + nb2:] = self._lo - y
        self.model.update(f=f, bupper=self.bu, blower=self.bl)
        v, _, flag, info = self.model.solve()
        return v[:self.n_u] + self.u_s, PeerStep(ok=flag > 0, iterations=int(info["iterations"]),
                                                 solver_time=float(info["solve_time"]))
