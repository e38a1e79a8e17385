"""Linear MPC with OSQP, sparse formulation, built once and only updated in the loop.

The optimal control problem, in deviations ``dx = x - x_s``, ``du = u - u_s`` from the
model's steady state (offset-free with respect to the model)::

    min   sum_{k<N} dx_k' Q dx_k + du_k' R du_k  +  dx_N' P dx_N  +  sum_k l1 s_k + l2 s_k^2
    s.t.  dx_0 = x - x_s                                    (measured state)
          dx_{k+1} = A_k dx_k + B_k du_k + c_k              (model, linearised)
          u_min - u_s <= du_k <= u_max - u_s                (hard)
          x_min - x_s - s_k <= dx_k <= x_max - x_s + s_k,  s_k >= 0,  k = 1..N   (soft)

States, inputs and slacks are all decision variables (sparse: the KKT matrix grows
linearly with the horizon).  ``P`` is the Riccati solution of the linearisation at
``(x_s, u_s)`` (or ``task.P``), so without active bounds the first input equals the
LQR input.  The QP is set up once in ``__init__``; each ``act`` only updates the
initial-state bounds (and, with ``relinearize=True``, the dynamics values in place,
keeping the sparsity pattern), warm-starts from the shifted previous solution and
solves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ModelError
from ._osqp import OSQPLoop, OSQPOptions, PatternedMatrix, osqp_settings, shift_index
from .base import Controller, Plan, check_bool, soft_bounded, terminal_weight

__all__ = ["LinearMPC", "MPCOptions"]

# The slack columns are scaled: the QP's variable is s / _SLACK_SCALE, so its linear cost
# is slack_l1 * _SLACK_SCALE (1e3, not 1e4).  Same problem, same solution; but OSQP's
# relative dual tolerance is eps_rel * max(||Px||, ||A'y||, ||q||), and with the exact
# penalty's 1e4 in q it was 1e4 * eps_rel even with every state bound inactive.  A much
# smaller scale makes the cost scaling of OSQP no longer normalise the penalty: when a
# soft bound is active (a start outside it) ADMM then needs thousands of iterations.
# Measured (with the MPCOptions defaults, on 6 closed loops each of the cart and the
# pendulum, first input against the exact QP solution from active-set DAQP, and the
# cart started 0.2 m outside its bound): 1e-1 is accurate to 6.5e-3 of the input range
# and never hits max_iter; 1e-2 and 1 each hit it once from the start outside.
_SLACK_SCALE = 1e-1


@dataclass(frozen=True)
class MPCOptions(OSQPOptions):
    """Options of ``"mpc"`` (the OSQP settings of :class:`~idcontrol.control._osqp.OSQPOptions`, plus:)

    The defaults differ from OSQP's where the answer needs it: ``eps_abs = eps_rel =
    1e-4`` and ``polishing = True``.  Along closed loops of the cart and pendulum tasks
    the first input is then within 6.5e-3 of the input range of the exact QP solution
    (active-set DAQP; ``idcontrol speed`` checks it every run); with OSQP's 1e-3 and no
    polishing it was up to 0.35 of the range off on the cart (near the braking point,
    where the optimal input swings from +10 to -10 N within three steps) and 0.08 on
    the pendulum.  Polishing costs about 0.05-0.1 ms a step.

    Attributes
    ----------
    relinearize : bool
        Re-linearise a nonlinear model along the previous plan every step (a real-time
        iteration); default: one linearisation at the steady state.  Ignored for a
        model that is linear (``model.is_linear``).
    """

    eps_abs: float = 1e-4
    eps_rel: float = 1e-4
    polishing: bool = True
    relinearize: bool = False

    def _validate(self, where: str) -> None:
        super()._validate(where)
        check_bool(where, "relinearize", self.relinearize)


class LinearMPC(Controller):
    """Linear MPC (OSQP, sparse).  See the module docstring for the problem solved.

    Attributes
    ----------
    P : ndarray, shape (n_x, n_x)
        Terminal weight used.
    solver : osqp.OSQP
        The solver, set up once.
    """

    name = "mpc"
    Options = MPCOptions

    def _solver_errors(self):
        import osqp
        return super()._solver_errors() + (osqp.OSQPException,)

    # --- build once -------------------------------------------------------------------------
    def _setup(self) -> None:
        import osqp
        task, opts = self.task, self.options
        N, n_x, n_u = task.horizon, task.n_x, task.n_u
        bidx = soft_bounded(task)
        n_b = bidx.size
        self.P = terminal_weight(self)
        self._relin = bool(opts.relinearize) and not bool(getattr(self.model, "is_linear", False))

        # decision variables: w = [dx_0..dx_N, du_0..du_{N-1}, s_1..s_N]
        ix, iu = 0, (N + 1) * n_x
        is_ = iu + N * n_u
        n_w = is_ + N * n_b
        self._layout = dict(N=N, n_x=n_x, n_u=n_u, n_b=n_b, ix=ix, iu=iu, is_=is_)

        # --- objective (OSQP minimises 1/2 w'Hw + q'w, hence the factors 2)
        H = PatternedMatrix((n_w, n_w))
        for k in range(N):
            H.add(ix + k * n_x, ix + k * n_x, 2.0 * task.Q, upper=True)
            H.add(iu + k * n_u, iu + k * n_u, 2.0 * task.R, upper=True)
        H.add(ix + N * n_x, ix + N * n_x, 2.0 * self.P, upper=True)
        if n_b:
            H.add_diag(is_, is_, np.full(N * n_b, 2.0 * opts.slack_l2 * _SLACK_SCALE ** 2))
        q = np.zeros(n_w)
        q[is_:] = opts.slack_l1 * _SLACK_SCALE

        # --- constraints: rows [initial | dynamics | inputs | soft upper | soft lower | slack >= 0]
        r_dyn = n_x
        r_u = r_dyn + N * n_x
        r_up = r_u + N * n_u
        r_lo = r_up + N * n_b
        r_s = r_lo + N * n_b
        m = r_s + N * n_b
        Acon = PatternedMatrix((m, n_w))
        Acon.add_diag(0, ix, np.ones(n_x))
        self._blk_A, self._blk_B = [], []
        for k in range(N):
            r = r_dyn + k * n_x
            self._blk_A.append(Acon.add(r, ix + k * n_x, self.A_s))
            self._blk_B.append(Acon.add(r, iu + k * n_u, self.B_s))
            Acon.add_diag(r, ix + (k + 1) * n_x, -np.ones(n_x))
        Acon.add_diag(r_u, iu, np.ones(N * n_u))
        for j in range(N):  # bound on dx_{j+1}
            for b, i in enumerate(bidx):
                col_x, col_s = ix + (j + 1) * n_x + i, is_ + j * n_b + b
                Acon.add(r_up + j * n_b + b, col_x, 1.0)
                Acon.add(r_up + j * n_b + b, col_s, -_SLACK_SCALE)
                Acon.add(r_lo + j * n_b + b, col_x, 1.0)
                Acon.add(r_lo + j * n_b + b, col_s, _SLACK_SCALE)
        if n_b:
            Acon.add_diag(r_s, is_, np.ones(N * n_b))
        self._Acon = Acon
        self._relin_active = False   # the solver holds a linearisation other than the steady one
        self._idx_A = np.concatenate([np.arange(b.start, b.stop) for b in self._blk_A])
        self._idx_B = np.concatenate([np.arange(b.start, b.stop) for b in self._blk_B])
        self._lin_map = self._linearisation_map(N) if self._relin else None

        # The target's own residual (0 for an exact equilibrium) enters as a constant drift.
        c_s = np.asarray(self.model.predict(self.x_s, self.u_s), dtype=float) - self.x_s
        lo, hi = np.zeros(m), np.zeros(m)
        lo[r_dyn:r_u] = hi[r_dyn:r_u] = np.tile(-c_s, N)
        lo[r_u:r_up] = np.tile(task.u_min - self.u_s, N)
        hi[r_u:r_up] = np.tile(task.u_max - self.u_s, N)
        lo[r_up:r_lo], hi[r_up:r_lo] = -np.inf, np.tile(task.x_max[bidx] - self.x_s[bidx], N)
        lo[r_lo:r_s], hi[r_lo:r_s] = np.tile(task.x_min[bidx] - self.x_s[bidx], N), np.inf
        lo[r_s:], hi[r_s:] = 0.0, np.inf
        self._l, self._u = lo, hi
        self._rows = dict(r_dyn=r_dyn, r_u=r_u, r_up=r_up, r_lo=r_lo, r_s=r_s, m=m)
        self._c_s = c_s

        self.solver = osqp.OSQP()
        self.solver.setup(H.build(), q, Acon.build(), lo, hi, **osqp_settings(opts, self._where))
        self._loop = OSQPLoop(self.solver)
        self._steady_values = Acon.values.copy()
        # per-step blocks of the primal and dual vectors, for the shifted warm start
        self._xblocks = [(ix, N + 1, n_x), (iu, N, n_u), (is_, N, n_b)]
        self._yblocks = [(r_dyn, N, n_x), (r_u, N, n_u), (r_up, N, n_b), (r_lo, N, n_b), (r_s, N, n_b)]
        self._shift_idx: dict[int, tuple[np.ndarray, np.ndarray]] = {}   # steps -> (primal, dual) gather index

    def _reset(self) -> None:
        self._warm = None
        if self._relin_active:
            self._set_linearisation(None)
            self._loop.update(l=self._l, u=self._u, Ax=self._Acon.csc_data())

    # --- relinearisation ---------------------------------------------------------------------
    def _set_linearisation(self, points):
        """Write the dynamics of every step into the constraint matrix and bounds.

        ``points``: ``(x_bar (N, n_x), u_bar (N, n_u))`` to linearise at, or None for the
        steady-state linearisation of setup.
        """
        N = self._layout["N"]
        r_dyn, r_u = self._rows["r_dyn"], self._rows["r_u"]
        if points is None:
            self._Acon.values[:] = self._steady_values
            self._l[r_dyn:r_u] = self._u[r_dyn:r_u] = np.tile(-self._c_s, N)
            self._relin_active = False
            return
        x_bar, u_bar = points
        n_x, n_u = self.task.n_x, self.task.n_u
        if self._lin_map is not None:
            F, JA, JB = self._lin_map(x_bar.T, u_bar.T)
            f_bar = np.asarray(F, dtype=float).T                                            # (N, n_x)
            A_all = np.asarray(JA, dtype=float).reshape(n_x, N, n_x).transpose(1, 0, 2)     # (N, n_x, n_x)
            B_all = np.asarray(JB, dtype=float).reshape(n_x, N, n_u).transpose(1, 0, 2)     # (N, n_x, n_u)
        else:
            f_bar = np.asarray(self.model.predict(x_bar, u_bar), dtype=float)
            AB = [self.model.linearize(x_bar[k], u_bar[k]) for k in range(N)]
            A_all, B_all = np.array([a for a, _ in AB]), np.array([b for _, b in AB])
        if not (np.all(np.isfinite(f_bar)) and np.all(np.isfinite(A_all)) and np.all(np.isfinite(B_all))):
            raise ModelError(f"{self.name}: the model's prediction or Jacobian along the previous plan is not finite")
        self._Acon.values[self._idx_A] = A_all.ravel()
        self._Acon.values[self._idx_B] = B_all.ravel()
        c = (f_bar - self.x_s - np.einsum("kij,kj->ki", A_all, x_bar - self.x_s)
             - np.einsum("kij,kj->ki", B_all, u_bar - self.u_s))
        self._l[r_dyn:r_u] = self._u[r_dyn:r_u] = -c.ravel()
        self._relin_active = True

    def _linearisation_map(self, N: int):
        """``(f, df/dx, df/du)`` at N points in one CasADi call (None if the model has no CasADi form)."""
        import casadi as ca
        try:
            f = self.model.casadi_step()
        except (NotImplementedError, RuntimeError):
            return None
        x, u = ca.SX.sym("x", self.task.n_x), ca.SX.sym("u", self.task.n_u)
        fx = f(x, u)
        lin = ca.Function("linearisation", [x, u], [fx, ca.jacobian(fx, x), ca.jacobian(fx, u)])
        return lin.map(N)

    # --- every step --------------------------------------------------------------------------
    def _solve(self, x: np.ndarray) -> Plan:
        L = self._layout
        N, n_x, n_u = L["N"], L["n_x"], L["n_u"]
        self._l[:n_x] = self._u[:n_x] = x - self.x_s
        update = dict(l=self._l, u=self._u)
        if self._relin:
            if self._plan is not None and self._plan.x is not None:
                shift = self._age + 1
                idx_x = np.minimum(np.arange(N) + shift, N)
                idx_u = np.minimum(np.arange(N) + shift, N - 1)
                x_bar = self._plan.x[idx_x].copy()
                x_bar[0] = x
                self._set_linearisation((x_bar, self._plan.u[idx_u]))
                update["Ax"] = self._Acon.csc_data()
            elif self._relin_active:
                self._set_linearisation(None)
                update["Ax"] = self._Acon.csc_data()
        self._loop.update(**update)
        if self.options.warm_start and self._warm is not None:
            steps = self._age + 1     # the last accepted solution is this many steps old
            idx = self._shift_idx.get(steps)
            if idx is None:
                idx = self._shift_idx[steps] = (shift_index(self._xblocks, self._warm[0].size, steps),
                                                shift_index(self._yblocks, self._warm[1].size, steps))
            self._loop.warm_start(self._warm[0][idx[0]], self._warm[1][idx[1]])
        w, y, success, status, iters, t_solver = self._loop.solve()
        dX = w[L["ix"]:L["iu"]].reshape(N + 1, n_x)
        dU = w[L["iu"]:L["is_"]].reshape(N, n_u)
        self._last = (w, y)
        return Plan(u=self.u_s + dU, x=self.x_s + dX, status=status, success=success, iterations=iters,
                    solver_time=t_solver)

    def _accepted(self, plan: Plan) -> None:
        self._warm = self._last
