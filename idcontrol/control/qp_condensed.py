"""The condensed QP of the linear MPC: the states eliminated, solved by DAQP or OSQP.

:class:`CondensedQP` takes the assembled :class:`~idcontrol.control.qp_sparse.SparseQP`
and eliminates the states through its initial-state and dynamics rows: only the inputs
and the slacks, ``v = [du, s]``, stay as variables, so the QP's size does not depend on
the state or lift dimension.  With ``w = T v + W dz_0 + t_0`` the QP in ``v`` is

    min 1/2 v' Hc v + (q_0 + F dz_0)' v    s.t.  l_0 - G dz_0 <= Ac v <= u_0 - G dz_0,

``Hc`` and ``Ac`` dense and fixed (on a structural sparsity pattern, so a new model
changes values only); a step costs a few products with the measured ``dz_0`` and the solve.

* **DAQP** (a dual active-set method, :mod:`idcontrol.control.daqp_qp`) solves it
  exactly, set up once with the dense Hessian and rows in DAQP's order (the input and
  slack rows, the identity on ``v``, as its simple bounds), then per step updated with
  the linear term and the bounds and started from the previous solve's active set.
* **OSQP** solves it with the accuracy settings of
  :class:`~idcontrol.control.linear_mpc.LinearMPCOptions` (``"koopman_mpc"`` with
  ``qp_solver="osqp"``).

A new target with the same matrices (an offset-free controller's new disturbance
estimate) rewrites only the vectors (:meth:`CondensedQP.write_vectors`): no new
condensing and no new factorisation of DAQP's Hessian.
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from ._osqp import FixedPattern
from .base import Plan, Shift
from .daqp_qp import DAQPLoop, active_set, daqp_settings
from .qp_sparse import SparseQP, osqp_problem, osqp_step, regulated_deviation

__all__ = ["CondensedQP"]


class CondensedQP:
    """The condensed QP of a :class:`~idcontrol.control.linear_mpc.LinearMPC`, set up once in its solver.

    Parameters
    ----------
    sparse : SparseQP
        The assembled problem (the controller's), whose states are eliminated.
    qp_solver : {"daqp", "osqp"}

    Raises
    ------
    ValueError
        DAQP refused the condensed Hessian (numerically indefinite).
    ModelError
        The condensed QP is not finite.

    Attributes
    ----------
    Hc : ndarray, shape (n_v, n_v)
        The condensed Hessian (OSQP's ``P``: twice the cost's quadratic form).
    solver : daqp.Model or osqp.OSQP
    """

    condensed = True

    def __init__(self, sparse: SparseQP, qp_solver: str):
        self.sparse, self.ctrl, self.qp_solver = sparse, sparse.ctrl, qp_solver
        self._pat_P = self._pat_A = None
        self.qp_vectors = None
        self.condense()
        if qp_solver == "daqp":
            self._setup_daqp()
        else:
            self._setup_osqp()

    # --- condensing: the states eliminated through the dynamics rows ---------------------------
    def condense(self) -> None:
        """``w = T v + W dz_0 + t_0`` from the initial-state and dynamics rows, and the QP in ``v``.

        ``v = [du, s]`` are the columns after the states.  With ``E_Z dZ + E_V v = b``
        (the equality rows, ``E_Z`` square and triangular) ``dZ = E_Z^-1 (b - E_V v)``;
        the cost and the inequality rows are then rewritten in ``v``, with the part
        that depends on the measured ``dz_0`` kept apart (``q = q_0 + F dz_0``, bounds
        shifted by ``G dz_0``).  The sparsity pattern of the condensed matrices is
        structural (every state may depend on every input), so a new model changes
        only values.
        """
        import scipy.sparse as sp
        import scipy.sparse.linalg as spla
        sparse = self.sparse
        L, r = sparse.layout, sparse.rows
        iu, n_z, n_w, r_u = L["iu"], L["n_z"], L["n_w"], r["r_u"]
        H = sparse.H.matrix()
        Acon = sparse.Acon.matrix().tocsr()
        Hfull = (H + sp.triu(H, k=1).T).tocsc()
        E = Acon[:r_u]
        E_Z, E_V = E[:, :iu].tocsc(), E[:, iu:].toarray()
        S = np.zeros((r_u, n_z))
        S[:n_z] = np.eye(n_z)
        lu = spla.splu(E_Z)
        sol = lu.solve(np.hstack([-E_V, S]))
        n_v = n_w - iu
        M_V, M_0 = sol[:, :n_v], sol[:, n_v:]
        T = np.vstack([M_V, np.eye(n_v)])
        W = np.vstack([M_0, np.zeros((n_v, n_z))])
        HT = Hfull @ T
        self.Hc = 0.5 * (T.T @ HT + HT.T @ T)
        self._F = HT.T @ W
        Ai = Acon[r_u:]
        self._Ac = np.asarray(Ai @ T)
        self._G = np.asarray(Ai @ W)
        # the plan's states from v and dz_0
        self._ZV, self._Z0 = M_V, M_0
        # what the vectors need, now and for a new target with the same matrices
        self._cond_parts = (lu, T, Hfull, Ai)
        self.condense_vectors()
        if self._pat_P is None:
            # structure: every state may depend on every input (not on the slacks)
            touched = np.zeros(n_v, dtype=bool)
            touched[:L["N"] * L["n_u"]] = True
            Ts = np.vstack([np.repeat(touched[None, :], iu, axis=0), np.eye(n_v, dtype=bool)]).astype(float)
            Hs = abs(Hfull).astype(bool).astype(float)
            mask_P = np.triu((Ts.T @ (Hs @ Ts)) > 0)
            mask_A = (abs(Ai).astype(bool).astype(float) @ Ts) > 0
            self._pat_P, self._pat_A = FixedPattern(mask_P), FixedPattern(mask_A)
        where = self.ctrl._where
        if not (np.all(np.isfinite(self.Hc)) and np.all(np.isfinite(self._Ac))):
            raise ModelError(f"{where}: the condensed QP of the model is not finite")
        if not (self._pat_P.covers(np.triu(self.Hc)) and self._pat_A.covers(self._Ac)):
            raise ModelError(f"{where}: the condensed QP of the model has entries outside the pattern of setup")

    def condense_vectors(self) -> None:
        """The condensed vectors (``q_0``, bounds, the plan's constant) for the bounds and drift in use,
        from the condensing matrices of :meth:`condense`: one triangular solve."""
        sparse = self.sparse
        lu, T, Hfull, Ai = self._cond_parts
        L, r = sparse.layout, sparse.rows
        n_z, r_u, n_v = L["n_z"], r["r_u"], L["n_w"] - L["iu"]
        b_c = sparse.l[:r_u].copy()
        b_c[:n_z] = 0.0
        m_c = lu.solve(b_c)
        t0 = np.concatenate([m_c, np.zeros(n_v)])
        self._qc0 = T.T @ (Hfull @ t0 + sparse.q)
        shift0 = Ai @ t0
        self._lc0, self._uc0 = sparse.l[r_u:] - shift0, sparse.u[r_u:] - shift0
        self._lc, self._uc, self._qc = self._lc0.copy(), self._uc0.copy(), self._qc0.copy()
        self._zc = m_c

    # --- OSQP on the condensed QP ----------------------------------------------------------------
    def _setup_osqp(self) -> None:
        L = self.sparse.layout
        N, n_u, n_b = L["N"], L["n_u"], L["n_b"]
        Pc, Ac = self._pat_P.matrix(self.Hc), self._pat_A.matrix(self._Ac)
        self.solver, self.loop = osqp_problem(Pc, self._qc0.copy(), Ac, self._lc0.copy(), self._uc0.copy(),
                                              self.ctrl.options, self.ctrl._where)
        nU, nS = N * n_u, N * n_b
        xblocks = [(0, N, n_u), (nU, N, n_b)]
        yblocks = [(0, N, n_u), (nU, N, n_b), (nU + nS, N, n_b), (nU + 2 * nS, N, n_b)]
        self._shift = Shift((xblocks, nU + nS), (yblocks, nU + 3 * nS))
        self._qp_last = (Pc.data.copy(), Ac.data.copy())

    def _solve_osqp(self, x: np.ndarray) -> Plan:
        ctrl, L = self.ctrl, self.sparse.layout
        N, n_z, n_u = L["N"], L["n_z"], L["n_u"]
        dz0 = regulated_deviation(ctrl, x)
        pre = ctrl._preview(N)
        q_ref = None if pre is None else self.sparse.reference_cost(pre)
        np.matmul(self._F, dz0, out=self._qc)
        self._qc += self._qc0
        if q_ref is not None:
            iu = L["iu"]
            self._qc += self._ZV.T @ q_ref[:iu] + q_ref[iu:]
        shift = self._G @ dz0
        np.subtract(self._lc0, shift, out=self._lc)
        np.subtract(self._uc0, shift, out=self._uc)
        update = dict(q=self._qc, l=self._lc, u=self._uc)
        self.qp_vectors = (self._qc.copy(), self._lc.copy(), self._uc.copy())
        w, y, success, status, iters, t_solver = osqp_step(ctrl, self.loop, self._shift, update)
        dU = w[:N * n_u]
        dZ = (self._ZV @ w + self._Z0 @ dz0 + self._zc).reshape(N + 1, n_z)
        dX = dZ if not ctrl.lifted else dZ @ np.asarray(ctrl.model.C, dtype=float).T
        return Plan(u=ctrl.u_s + dU.reshape(N, n_u), x=ctrl.x_s + dX, status=status, success=success,
                    iterations=iters, solver_time=t_solver, warm=(w, y))

    # --- DAQP on the condensed QP ----------------------------------------------------------------
    def _setup_daqp(self) -> None:
        """The condensed QP in DAQP's row order (simple bounds of ``v = [du, s]`` first), set up once.

        The builder's condensed rows are ``[inputs | soft upper | soft lower | slacks >= 0]``;
        the input and slack rows are the identity on ``du`` and ``s``, so they become DAQP's
        simple bounds and the soft rows its general rows.  ``G``, the bounds of setup and
        the warm-start shift are kept in that order, so a step permutes nothing.
        """
        L = self.sparse.layout
        N, n_u, n_b = L["N"], L["n_u"], L["n_b"]
        nU, nS = N * n_u, N * n_b
        n_v = nU + nS
        self._dperm = np.concatenate([np.arange(nU), np.arange(nU + 2 * nS, nU + 3 * nS), np.arange(nU, nU + 2 * nS)])
        self._daqp_rows()
        self._dloop = DAQPLoop(self.Hc, self._dA, self._qc0, self._dl0, self._du0,
                               daqp_settings(self.ctrl.options.daqp_settings, self.ctrl._where))
        self.solver = self._dloop.model
        blocks = [(0, N, n_u), (nU, N, n_b), (nU + nS, N, n_b), (nU + 2 * nS, N, n_b)]
        self._shift = Shift((blocks[:2], n_v), (blocks, nU + 3 * nS))
        self._dcold = np.zeros(nU + 3 * nS, dtype=np.int32)
        self._daqp_previous = self.ctrl.options.daqp_warm_start == "previous"
        self._qp_last = (self._pat_P.data(self.Hc), self._pat_A.data(self._Ac))

    def _daqp_rows(self) -> None:
        """``G``, bounds and general rows of the condensed QP permuted into DAQP's order."""
        perm, n_v = self._dperm, self.Hc.shape[0]
        simple = self._Ac[perm[:n_v]]
        if not np.array_equal(simple, np.eye(n_v)):
            raise ModelError(f"{self.ctrl._where}: the condensed input and slack rows are not the identity "
                             f"(max deviation {np.max(np.abs(simple - np.eye(n_v))):.3g})")
        self._dA = np.ascontiguousarray(self._Ac[perm[n_v:]])
        L = self.sparse.layout
        self._dims_daqp = (L["N"], L["n_z"], L["n_u"])
        # C-ordered copies for the products of every step (the condensing leaves strided views:
        # a matrix-vector product on them takes several times as long)
        self._dF, self._dZV, self._dZ0 = (np.ascontiguousarray(M) for M in (self._F, self._ZV, self._Z0))
        self._dG = np.ascontiguousarray(self._G[perm])
        self._daqp_vectors()

    def _daqp_vectors(self) -> None:
        """DAQP's bounds (its row order) and the plan's absolute constant, from the condensed vectors."""
        self._zc_abs = self._zc + np.tile(self.ctrl.z_s, self.sparse.layout["N"] + 1)
        self._dl0, self._du0 = self._lc0[self._dperm], self._uc0[self._dperm]

    def _solve_daqp(self, x: np.ndarray) -> Plan:
        ctrl = self.ctrl
        target = ctrl.target
        N, n_z, n_u = self._dims_daqp
        if ctrl.lifted:
            dz0 = ctrl._regulated_state(x) - target.z_s
            if not np.isfinite(dz0).all():
                raise ArithmeticError(f"{ctrl.name}: the lifted state is not finite at x = {x.tolist()}")
        else:
            dz0 = x - target.z_s      # x is finite (act checked it)
        f = self._dF @ dz0
        f += self._qc0
        pre = target.preview(ctrl._k, N)
        if pre is not None:
            q_ref = self.sparse.reference_cost(pre)
            iu = self.sparse.layout["iu"]
            f += self._dZV.T @ q_ref[:iu] + q_ref[iu:]
        shift = self._dG @ dz0
        warm = ctrl._warm_start()
        if warm is None:
            sense = self._dcold         # an empty active set, not the one DAQP kept from the last episode
        else:
            (_, lam), steps = warm
            sense = None if steps == 1 and self._daqp_previous else active_set(lam)[self._shift.index(steps)[1]]
        v, lam, success, status, iters, t_solver = self._dloop.solve(f, self._dl0 - shift, self._du0 - shift, sense)
        self.qp_vectors = (dz0, f)
        Z = self._dZV @ v
        Z += self._dZ0 @ dz0
        Z += self._zc_abs           # zc + z_s: the absolute (lifted) states of the plan
        Z = Z.reshape(N + 1, n_z)
        X = Z if not ctrl.lifted else (Z - target.z_s) @ self.sparse.C_out.T + target.x_s
        return Plan(u=target.u_s + v[:N * n_u].reshape(N, n_u), x=X, status=status, success=success,
                    iterations=iters, solver_time=t_solver, warm=(v, lam))

    # --- the formulation's interface to the controller -----------------------------------------
    def write(self) -> None:
        """A new model (or terminal weight, weights): condensed again, the matrices into the same solver."""
        self.sparse.write_matrices()
        self.condense()
        if self.qp_solver == "daqp":
            self._daqp_rows()
            self._dloop.set_matrices(self.Hc, self._dA)
            self._qp_last = (self._pat_P.data(self.Hc), self._pat_A.data(self._Ac))
            return
        Px, Ax = self._pat_P.data(self.Hc), self._pat_A.data(self._Ac)
        self.loop.update(Px=Px, Ax=Ax, q=self._qc0, l=self._lc0, u=self._uc0)
        self._qp_last = (Px, Ax)

    def write_vectors(self) -> None:
        """A new target with the matrices in the solver: the bounds and the condensed vectors only.

        The same values as a full :meth:`write` (the condensed vectors are computed by the
        same formulas from the stored condensing), without the condensing's matrix products
        and DAQP's refactorisation of the Hessian.
        """
        self.sparse.fill_bounds()
        self.condense_vectors()
        if self.qp_solver == "daqp":
            self._daqp_vectors()
            return
        self.loop.update(q=self._qc0, l=self._lc0, u=self._uc0)

    def reset(self) -> None:
        """Nothing to undo: the condensed QP has one linearisation."""

    def solve(self, x: np.ndarray) -> Plan:
        """The plan at measured state ``x`` (n_x,)."""
        if self.qp_solver == "daqp":
            return self._solve_daqp(x)
        return self._solve_osqp(x)

    def qp_data(self):
        """``(P, q, A, l, u, u_index)`` of the QP solved at the last step (before the first: at ``z = z_s``).

        With DAQP it is the condensed QP in the builder's row order (DAQP sees the same rows
        permuted, the input and slack rows as simple bounds).
        """
        if self.qp_solver == "daqp":
            # the step kept only dz_0 and the linear term; the bounds follow from them
            dz0, f = self.qp_vectors if self.qp_vectors is not None else (np.zeros(self._F.shape[1]), self._qc0)
            shift = self._G @ dz0
            q, l, u = f, self._lc0 - shift, self._uc0 - shift
        elif self.qp_vectors is None:
            q, l, u = self._qc0.copy(), self._lc0.copy(), self._uc0.copy()
        else:
            q, l, u = self.qp_vectors
        Px, Ax = self._qp_last
        return (self._pat_P.matrix(data=Px), q, self._pat_A.matrix(data=Ax), l, u,
                slice(0, self.ctrl.task.n_u))
