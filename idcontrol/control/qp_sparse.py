"""The sparse QP of the linear MPC: states, inputs and slacks as decision variables, solved by OSQP.

:class:`SparseQP` assembles the problem of :mod:`idcontrol.control.linear_mpc` once, on
a fixed sparsity pattern (:class:`~idcontrol.control._osqp.PatternedMatrix`), with the
decision variables ``w = [dz_0 .. dz_N, du_0 .. du_{N-1}, s_1 .. s_N]`` and the rows
``[initial state | dynamics | inputs | soft upper | soft lower | slacks >= 0]``; its KKT
matrix grows linearly with the horizon.  It is the assembly the condensed QP
(:mod:`idcontrol.control.qp_condensed`) eliminates the states from, and, solved by OSQP
itself, the ``"mpc"`` controller's own formulation:

* each step only the initial-state rows (``l``, ``u``) change, and on a tracking task
  the linear cost ``q`` (the stage costs about the preview's targets); OSQP is
  warm-started from the previous solution shifted one step;
* with ``relinearize=True`` the dynamics rows are the linearisation along the previous
  plan (:meth:`SparseQP.set_linearisation`: new values on the same pattern, all the
  stages' Jacobians in one mapped CasADi call);
* a new model or target is written into the same OSQP problem
  (``OSQP.update(Px=, Ax=, l=, u=)``).

The slack columns are scaled (:data:`SLACK_SCALE`), the same in both formulations.
"""

from __future__ import annotations

import numpy as np

from ..errors import ModelError
from ._osqp import OSQPLoop, PatternedMatrix, osqp_settings
from .base import Plan, Shift, soft_bounded

__all__ = ["SparseQP", "SLACK_SCALE", "osqp_problem", "osqp_step"]

#: The slack columns are scaled: the QP's variable is ``s / SLACK_SCALE``, so its linear cost
#: is ``slack_l1 * SLACK_SCALE`` (1e3, not 1e4).  Same problem, same solution; but OSQP's
#: relative dual tolerance is ``eps_rel * max(||Px||, ||A'y||, ||q||)``, and with the exact
#: penalty's 1e4 in ``q`` it was ``1e4 * eps_rel`` even with every state bound inactive.  A much
#: smaller scale makes the cost scaling of OSQP no longer normalise the penalty: when a
#: soft bound is active (a start outside it) ADMM then needs thousands of iterations.
#: Measured (on 6 closed loops each of the cart and the pendulum, first input against the
#: exact QP solution from active-set DAQP, and the cart started 0.2 m outside its bound):
#: 1e-1 is accurate to 6.5e-3 of the input range and never hits max_iter; 1e-2 and 1 each
#: hit it once from the start outside.
SLACK_SCALE = 1e-1


def osqp_problem(P, q, A, l, u, opts, where: str):
    """``(solver, loop)``: an OSQP problem set up once with the controller's settings, and its per-step calls.

    With polishing and ``refine > 0`` a solve whose polishing failed is refined at the tolerances
    ``eps * refine`` (:meth:`~idcontrol.control._osqp.OSQPLoop.set_refine`).
    """
    import osqp
    settings = osqp_settings(opts, where)
    solver = osqp.OSQP()
    solver.setup(P, q, A, l, u, **settings)
    loop = OSQPLoop(solver)
    if opts.polishing and opts.refine > 0:
        tight = (opts.eps_abs * opts.refine, opts.eps_rel * opts.refine)
        loop.set_refine((opts.eps_abs, opts.eps_rel), tight, opts.refine_max_iter)
    return solver, loop


def osqp_step(ctrl, loop: OSQPLoop, shift: Shift, update: dict):
    """One OSQP step of a formulation: the new vectors (``update``), the warm start, the solve.

    Returns what :meth:`~idcontrol.control._osqp.OSQPLoop.solve` returns.
    """
    loop.update(**update)
    warm = ctrl._warm_start()
    if warm is not None:
        (w0, y0), steps = warm
        loop.warm_start(*shift.shift((w0, y0), steps))
    return loop.solve()


def regulated_deviation(ctrl, x: np.ndarray) -> np.ndarray:
    """``dz_0 = z - z_s`` of the measured state ``x`` (lifted in the lifted space); raises ArithmeticError if
    it is not finite."""
    dz0 = ctrl._regulated_state(x) - ctrl.z_s
    if not np.all(np.isfinite(dz0)):
        raise ArithmeticError(f"{ctrl.name}: the regulated state is not finite at x = {x.tolist()}")
    return dz0


class SparseQP:
    """The sparse QP of a :class:`~idcontrol.control.linear_mpc.LinearMPC`, assembled once.

    Parameters
    ----------
    ctrl : LinearMPC
        The controller: its task, options, model and target are read when the
        problem is assembled and when new values are written.
    relinearize : bool
        The dynamics rows follow the previous plan (a real-time iteration).

    Attributes
    ----------
    layout : dict
        ``N``, ``n_z``, ``n_x``, ``n_u``, ``n_b`` (bounded states), and the offsets
        ``ix``, ``iu``, ``is_`` of the state, input and slack blocks in ``w`` (length ``n_w``).
    rows : dict
        Offsets of the row blocks ``r_dyn``, ``r_u``, ``r_up``, ``r_lo``, ``r_s`` and their total ``m``.
    H, Acon : PatternedMatrix
        The Hessian's upper triangle and the constraint matrix, on their fixed patterns.
    q, l, u : ndarray
        The linear cost of the regulation problem and the bounds in use.
    solver : osqp.OSQP or None
        OSQP on this problem, once :meth:`setup_solver` made it the formulation in use.
    """

    condensed = False

    def __init__(self, ctrl, *, relinearize: bool = False):
        self.ctrl, self.relinearize = ctrl, relinearize
        self.sparse = self
        task, opts = ctrl.task, ctrl.options
        N, n_u = task.horizon, task.n_u
        n_z = ctrl.A_s.shape[0]
        self.bidx = bidx = soft_bounded(task)
        n_b = bidx.size

        # decision variables: w = [dz_0..dz_N, du_0..du_{N-1}, s_1..s_N]
        ix, iu = 0, (N + 1) * n_z
        is_ = iu + N * n_u
        n_w = is_ + N * n_b
        self.layout = dict(N=N, n_z=n_z, n_x=task.n_x, n_u=n_u, n_b=n_b, ix=ix, iu=iu, is_=is_, n_w=n_w)
        C = ctrl._output_matrix()

        # --- objective (OSQP minimises 1/2 w'Hw + q'w, hence the factors 2)
        H = PatternedMatrix((n_w, n_w))
        Qz = ctrl._stage_weight(C)
        self._slot_Q = [H.add(ix + k * n_z, ix + k * n_z, 2.0 * Qz, upper=True) for k in range(N)]
        for k in range(N):
            H.add(iu + k * n_u, iu + k * n_u, 2.0 * task.R, upper=True)
        self._slot_P = H.add(ix + N * n_z, ix + N * n_z, 2.0 * ctrl.P, upper=True)
        if n_b:
            H.add_diag(is_, is_, np.full(N * n_b, 2.0 * opts.slack_l2 * SLACK_SCALE ** 2))
        q = np.zeros(n_w)
        q[is_:] = opts.slack_l1 * SLACK_SCALE

        # --- constraints: rows [initial | dynamics | inputs | soft upper | soft lower | slack >= 0]
        r_dyn = n_z
        r_u = r_dyn + N * n_z
        r_up = r_u + N * n_u
        r_lo = r_up + N * n_b
        r_s = r_lo + N * n_b
        m = r_s + N * n_b
        Acon = PatternedMatrix((m, n_w))
        Acon.add_diag(0, ix, np.ones(n_z))
        blk_A, blk_B = [], []
        for k in range(N):
            r = r_dyn + k * n_z
            blk_A.append(Acon.add(r, ix + k * n_z, ctrl.A_s))
            blk_B.append(Acon.add(r, iu + k * n_u, ctrl.B_s))
            Acon.add_diag(r, ix + (k + 1) * n_z, -np.ones(n_z))
        Acon.add_diag(r_u, iu, np.ones(N * n_u))
        self._slot_C = []
        for j in range(N):  # bound on the output C dz_{j+1}
            for b, i in enumerate(bidx):
                col_z, col_s = ix + (j + 1) * n_z, is_ + j * n_b + b
                for row in (r_up + j * n_b + b, r_lo + j * n_b + b):
                    if C is None:
                        Acon.add(row, col_z + i, 1.0)
                    else:
                        self._slot_C.append((Acon.add(row, col_z, C[i]), i))
                Acon.add(r_up + j * n_b + b, col_s, -SLACK_SCALE)
                Acon.add(r_lo + j * n_b + b, col_s, SLACK_SCALE)
        if n_b:
            Acon.add_diag(r_s, is_, np.ones(N * n_b))
        self.H, self.Acon = H, Acon
        self.relin_active = False   # the solver holds a linearisation other than the steady one
        self._idx_A = np.concatenate([np.arange(b.start, b.stop) for b in blk_A])
        self._idx_B = np.concatenate([np.arange(b.start, b.stop) for b in blk_B])
        self._lin_map = self._linearisation_map(N) if relinearize else None
        self.rows = dict(r_dyn=r_dyn, r_u=r_u, r_up=r_up, r_lo=r_lo, r_s=r_s, m=m)
        self.l, self.u = np.zeros(m), np.zeros(m)
        self.q = q
        self.reference_weights()
        self.fill_bounds()
        self._Hm, self._Am = H.build(), Acon.build()
        self._steady_values = Acon.values.copy()
        self.solver = None
        self.qp_vectors = None

    # --- what depends on the target and the model ----------------------------------------------
    def fill_bounds(self) -> None:
        """Bounds that depend on the target: the drift of an inexact equilibrium and the shifted boxes."""
        ctrl = self.ctrl
        task, N, r, bidx = ctrl.task, self.layout["N"], self.rows, self.bidx
        c_s = ctrl._drift()
        if not np.all(np.isfinite(c_s)):
            raise ModelError(f"{ctrl._where}: the model's prediction at its steady state is not finite")
        self._c_s = c_s
        l, u = self.l, self.u
        x_s, u_s = ctrl.x_s, ctrl.u_s
        l[r["r_dyn"]:r["r_u"]] = u[r["r_dyn"]:r["r_u"]] = np.tile(-c_s, N)
        l[r["r_u"]:r["r_up"]] = np.tile(task.u_min - u_s, N)
        u[r["r_u"]:r["r_up"]] = np.tile(task.u_max - u_s, N)
        l[r["r_up"]:r["r_lo"]], u[r["r_up"]:r["r_lo"]] = -np.inf, np.tile(task.x_max[bidx] - x_s[bidx], N)
        l[r["r_lo"]:r["r_s"]], u[r["r_lo"]:r["r_s"]] = np.tile(task.x_min[bidx] - x_s[bidx], N), np.inf
        l[r["r_s"]:], u[r["r_s"]:] = 0.0, np.inf

    def reference_weights(self) -> None:
        """The matrices of the tracking term of the linear cost (from the current model and P)."""
        ctrl = self.ctrl
        C = ctrl._output_matrix()
        self.C_out = C
        self._QC2 = 2.0 * (ctrl.task.Q if C is None else ctrl.task.Q @ C)
        self._R2, self._P2 = 2.0 * ctrl.task.R, 2.0 * ctrl.P
        self._q_ref = np.zeros(self.layout["n_w"])

    def reference_cost(self, pre) -> np.ndarray:
        """``q_ref`` (n_w,): the linear cost that puts the stage costs about the preview's targets.

        OSQP's ``1/2 w'Hw + q'w`` with ``H = 2 blockdiag(C'QC, ..., P, R, ...)``: the quadratic
        ``(C dz - dx_t)' Q (C dz - dx_t)`` adds ``-2 C'Q dx_t`` to ``q`` (its constant drops out).
        """
        ctrl, L = self.ctrl, self.layout
        N, n_z, ix, iu, is_ = L["N"], L["n_z"], L["ix"], L["iu"], L["is_"]
        _, X, U = pre
        dX = X - ctrl.x_s
        q = self._q_ref
        q[ix:ix + N * n_z] = -(dX[:N] @ self._QC2).ravel()
        dz_N = dX[N] if not ctrl.lifted else np.asarray(ctrl.model.lift(X[N]), dtype=float).reshape(-1) - ctrl.z_s
        q[ix + N * n_z:iu] = -self._P2 @ dz_N
        q[iu:is_] = -((U[:N] - ctrl.u_s) @ self._R2).ravel()
        return q

    def write_matrices(self) -> None:
        """The controller's model, terminal weight and target into the patterns (before a solver update)."""
        ctrl, N = self.ctrl, self.layout["N"]
        C = ctrl._output_matrix()
        if C is not None:
            Qz = 2.0 * ctrl._stage_weight(C)
            for slot in self._slot_Q:
                self.H.values[slot] = Qz[np.triu_indices(Qz.shape[0])]
        P = 2.0 * ctrl.P
        self.H.values[self._slot_P] = P[np.triu_indices(P.shape[0])]
        v = self.Acon.values
        v[:] = self._steady_values          # (drops a relinearisation)
        v[self._idx_A] = np.tile(ctrl.A_s.ravel(), N)
        v[self._idx_B] = np.tile(ctrl.B_s.ravel(), N)
        for slot, i in self._slot_C:
            v[slot] = C[i]
        self._steady_values = v.copy()
        self.relin_active = False
        if self.relinearize:      # the relinearisation follows the new model
            self._lin_map = self._linearisation_map(N)
        self.fill_bounds()
        self.reference_weights()

    # --- relinearisation ---------------------------------------------------------------------
    def set_linearisation(self, points) -> None:
        """Write the dynamics of every step into the constraint matrix and bounds.

        ``points``: ``(x_bar (N, n_x), u_bar (N, n_u))`` to linearise at, or None for the
        steady-state linearisation of setup.
        """
        ctrl, N = self.ctrl, self.layout["N"]
        r_dyn, r_u = self.rows["r_dyn"], self.rows["r_u"]
        if points is None:
            self.Acon.values[:] = self._steady_values
            self.l[r_dyn:r_u] = self.u[r_dyn:r_u] = np.tile(-self._c_s, N)
            self.relin_active = False
            return
        x_bar, u_bar = points
        n_x, n_u = ctrl.task.n_x, ctrl.task.n_u
        if self._lin_map is not None:
            F, JA, JB = self._lin_map(x_bar.T, u_bar.T)
            f_bar = np.asarray(F, dtype=float).T                                            # (N, n_x)
            A_all = np.asarray(JA, dtype=float).reshape(n_x, N, n_x).transpose(1, 0, 2)     # (N, n_x, n_x)
            B_all = np.asarray(JB, dtype=float).reshape(n_x, N, n_u).transpose(1, 0, 2)     # (N, n_x, n_u)
        else:
            f_bar = np.asarray(ctrl.model.predict(x_bar, u_bar), dtype=float)
            AB = [ctrl.model.linearize(x_bar[k], u_bar[k]) for k in range(N)]
            A_all, B_all = np.array([a for a, _ in AB]), np.array([b for _, b in AB])
        if not (np.all(np.isfinite(f_bar)) and np.all(np.isfinite(A_all)) and np.all(np.isfinite(B_all))):
            raise ModelError(f"{ctrl.name}: the model's prediction or Jacobian along the previous plan is not finite")
        self.Acon.values[self._idx_A] = A_all.ravel()
        self.Acon.values[self._idx_B] = B_all.ravel()
        c = (f_bar - ctrl.x_s - np.einsum("kij,kj->ki", A_all, x_bar - ctrl.x_s)
             - np.einsum("kij,kj->ki", B_all, u_bar - ctrl.u_s))
        self.l[r_dyn:r_u] = self.u[r_dyn:r_u] = -c.ravel()
        self.relin_active = True

    def _linearisation_map(self, N: int):
        """``(f, df/dx, df/du)`` at N points in one CasADi call (None if the model has no CasADi form)."""
        import casadi as ca
        ctrl = self.ctrl
        try:
            f = ctrl.model.casadi_step()
        except (NotImplementedError, RuntimeError):
            return None
        x, u = ca.SX.sym("x", ctrl.task.n_x), ca.SX.sym("u", ctrl.task.n_u)
        fx = f(x, u)
        lin = ca.Function("linearisation", [x, u], [fx, ca.jacobian(fx, x), ca.jacobian(fx, u)])
        return lin.map(N)

    # --- OSQP on this problem ------------------------------------------------------------------
    def setup_solver(self) -> None:
        """Make this problem the formulation in use: OSQP set up once on it, with its warm-start shift."""
        L, r = self.layout, self.rows
        N, n_z, n_u, n_b = L["N"], L["n_z"], L["n_u"], L["n_b"]
        self.solver, self.loop = osqp_problem(self._Hm, self.q, self._Am, self.l, self.u, self.ctrl.options,
                                              self.ctrl._where)
        xblocks = [(L["ix"], N + 1, n_z), (L["iu"], N, n_u), (L["is_"], N, n_b)]
        yblocks = [(r["r_dyn"], N, n_z), (r["r_u"], N, n_u), (r["r_up"], N, n_b), (r["r_lo"], N, n_b),
                   (r["r_s"], N, n_b)]
        self._shift = Shift((xblocks, L["n_w"]), (yblocks, r["m"]))
        self._qp_last = (self._Hm.data.copy(), self._Am.data.copy())
        self.qp_vectors = None

    def write(self) -> None:
        """A new model (or terminal weight, weights): all values into the same OSQP problem."""
        self.write_matrices()
        Px, Ax = self.H.csc_data(), self.Acon.csc_data()
        self.loop.update(Px=Px, Ax=Ax, l=self.l, u=self.u)
        self._qp_last = (Px, Ax)

    def write_vectors(self) -> None:
        """A new target with the matrices in the solver: the bounds only."""
        self.fill_bounds()
        self.loop.update(l=self.l, u=self.u)

    def reset(self) -> None:
        """Back to the steady-state linearisation of setup (after a relinearised episode)."""
        if self.relin_active:
            self.set_linearisation(None)
            self.loop.update(l=self.l, u=self.u, Ax=self.Acon.csc_data())
            self._qp_last = (self._qp_last[0], self.Acon.csc_data())

    def solve(self, x: np.ndarray) -> Plan:
        """The plan at measured state ``x`` (n_x,)."""
        ctrl, L = self.ctrl, self.layout
        N, n_z, n_u = L["N"], L["n_z"], L["n_u"]
        dz0 = regulated_deviation(ctrl, x)
        pre = ctrl._preview(N)
        q_ref = None if pre is None else self.reference_cost(pre)
        self.l[:n_z] = self.u[:n_z] = dz0
        update = dict(l=self.l, u=self.u)
        q = self.q
        if q_ref is not None:
            q = update["q"] = self.q + q_ref
        if self.relinearize:
            points = ctrl._shifted_plan(x)
            if points is not None:
                self.set_linearisation(points)
                update["Ax"] = self.Acon.csc_data()
            elif self.relin_active:
                self.set_linearisation(None)
                update["Ax"] = self.Acon.csc_data()
            if "Ax" in update:
                self._qp_last = (self._qp_last[0], update["Ax"])
        self.qp_vectors = (q.copy(), self.l.copy(), self.u.copy())
        w, y, success, status, iters, t_solver = osqp_step(ctrl, self.loop, self._shift, update)
        dZ = w[L["ix"]:L["iu"]].reshape(N + 1, n_z)
        dU = w[L["iu"]:L["is_"]]
        dX = dZ if not ctrl.lifted else dZ @ np.asarray(ctrl.model.C, dtype=float).T
        return Plan(u=ctrl.u_s + dU.reshape(N, n_u), x=ctrl.x_s + dX, status=status, success=success,
                    iterations=iters, solver_time=t_solver, warm=(w, y))

    def qp_data(self):
        """``(P, q, A, l, u, u_index)`` of the QP solved at the last step (before the first: at ``z = z_s``)."""
        if self.qp_vectors is None:
            l, u = self.l.copy(), self.u.copy()
            n_z = self.layout["n_z"]
            l[:n_z] = u[:n_z] = 0.0
            q, l, u = self.q.copy(), l, u
        else:
            q, l, u = self.qp_vectors
        Px, Ax = self._qp_last
        iu = self.layout["iu"]
        return self.H.matrix(Px), q, self.Acon.matrix(Ax), l, u, slice(iu, iu + self.ctrl.task.n_u)
