"""The exact solution of the very QP a linear MPC solved (``ctrl.qp_data()``), by DAQP: the reference answer."""

from __future__ import annotations

import numpy as np


def exact_first_input(qp) -> tuple[np.ndarray, bool]:
    """``(u_0, ok)``: the first input of the exact solution of ``qp`` (a :class:`~idcontrol.control.linear_mpc.QPData`).

    Solved cold by the active-set method DAQP through ``casadi.conic`` (exact up to
    round-off, unlike a first-order method's tolerance).
    """
    import casadi as ca
    H, A = _dm(qp.P_full()), _dm(qp.A)
    solver = ca.conic("exact_qp", "daqp", {"h": H.sparsity(), "a": A.sparsity()},
                      {"error_on_fail": False, "print_time": False})
    sol = solver(h=H, g=qp.q, a=A, lba=qp.l, uba=qp.u)
    ok = bool(solver.stats().get("success", False))
    return qp.first_input(np.asarray(sol["x"], dtype=float).ravel()), ok


def _dm(M):
    import casadi as ca
    M = M.tocsc()
    M.sort_indices()
    return ca.DM(ca.Sparsity(M.shape[0], M.shape[1], M.indptr.tolist(), M.indices.tolist()), M.data)
